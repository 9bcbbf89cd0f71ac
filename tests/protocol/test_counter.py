"""Rolling counters, the counter check and the sequence gate that keeps stray frames out of the feedback."""

from __future__ import annotations

import pytest

from titan_driver.protocol.counter import CounterCheck, RollingCounter, SequenceGate


def test_rolling_counter_starts_at_zero_and_wraps() -> None:
    counter = RollingCounter()
    assert [counter.next() for _ in range(18)] == [*range(16), 0, 1]


def test_rolling_counter_width() -> None:
    counter = RollingCounter(bits=2)
    assert [counter.next() for _ in range(6)] == [0, 1, 2, 3, 0, 1]


def test_counter_check_in_sequence_across_the_wrap() -> None:
    check = CounterCheck()
    assert [check.check(v) for v in (13, 14, 15, 0, 1)] == [0, 0, 0, 0, 0]
    assert check.jumps == 0


@pytest.mark.parametrize(("first", "second", "skipped"), [(3, 6, 2), (14, 2, 3), (5, 5, -1), (0, 0, -1), (7, 6, 14)])
def test_counter_check_reports_the_gap(first: int, second: int, skipped: int) -> None:
    check = CounterCheck()
    check.check(first)
    assert check.check(second) == skipped
    assert check.jumps == 1


def test_counter_check_reset_forgets_the_last_value() -> None:
    check = CounterCheck()
    check.check(3)
    check.reset()
    assert check.check(9) == 0
    assert check.jumps == 0


def test_gate_accepts_the_first_frame_and_a_sequence() -> None:
    gate = SequenceGate()
    assert [gate.admit(c) for c in (9, 10, 11, 12, 13, 14, 15, 0, 1)] == [True] * 9
    assert (gate.accepted, gate.rejected) == (9, 0)


def test_lone_forged_frame_is_rejected_and_genuine_flow_continues() -> None:
    gate = SequenceGate()
    assert gate.admit(4) and gate.admit(5)
    assert not gate.admit(11)  # forged or stray: not the next counter
    assert gate.admit(6)  # the genuine sequence is undisturbed
    assert gate.admit(7)
    assert (gate.accepted, gate.rejected) == (4, 1)


def test_forged_frame_with_a_follow_up_only_after_the_genuine_sequence_broke() -> None:
    gate = SequenceGate()
    gate.admit(4)
    assert not gate.admit(11)
    assert gate.admit(5)  # genuine frame clears the candidate
    assert not gate.admit(12)  # so the forger's "follow-up" is out of sequence too
    assert gate.rejected == 2


def test_resync_after_loss_takes_two_in_sequence_frames() -> None:
    gate = SequenceGate()
    gate.admit(2)
    gate.admit(3)
    # frames 4, 5, 6 lost
    assert not gate.admit(7)  # out of sequence: dropped
    assert gate.admit(8)  # follows the dropped one: re-synchronised
    assert gate.admit(9)
    assert (gate.accepted, gate.rejected) == (4, 1)


def test_repeated_frame_is_rejected() -> None:
    gate = SequenceGate()
    gate.admit(3)
    assert not gate.admit(3)
    assert gate.admit(4)


def test_gate_wraps_at_the_counter_width() -> None:
    gate = SequenceGate(bits=16)
    assert gate.admit(0xFFFF) and gate.admit(0)
    assert not gate.admit(0xFFFF)


def test_gate_reset_accepts_anything_next() -> None:
    gate = SequenceGate()
    gate.admit(1)
    gate.reset()
    assert gate.admit(13)
    assert gate.admit(14)
