"""The rolling counter of outgoing frames (the receive gate is tested in test_e2e.py)."""

from __future__ import annotations

from titan_driver.protocol.counter import RollingCounter


def test_rolling_counter_is_8_bits_starts_at_zero_and_wraps() -> None:
    counter = RollingCounter()
    assert [counter.next() for _ in range(258)] == [*range(256), 0, 1]


def test_rolling_counter_width() -> None:
    counter = RollingCounter(bits=2)
    assert [counter.next() for _ in range(6)] == [0, 1, 2, 3, 0, 1]
