"""The real-time simulator's physics chunk: short enough to answer each SYNC within the driver's reply window."""

import pytest

from sim_device.station import realtime_chunk


@pytest.mark.parametrize(
    ("inner_dt", "period", "expected"),
    [
        (0.001, 1 / 50, 0.001),  # the thesis's 50 Hz: one inner step (the 1 ms cap)
        (0.001, 1 / 500, 0.001),  # 500 Hz: one inner step (half a period is 1 ms)
        (0.001, 1 / 1000, 0.001),  # 1 kHz: never below one inner step
        (0.0005, 1 / 500, 0.001),  # a 2 kHz inner loop at 500 Hz: two steps
        (0.0002, 1 / 50, 0.001),  # a 5 kHz inner loop at 50 Hz: five steps (the 1 ms cap)
    ],
)
def test_chunk_is_at_most_half_a_period_in_whole_inner_steps(inner_dt: float, period: float, expected: float) -> None:
    chunk = realtime_chunk(inner_dt, period)
    assert chunk == pytest.approx(expected)
    assert chunk >= inner_dt
    assert chunk <= max(inner_dt, min(0.001, period / 2)) + 1e-12
