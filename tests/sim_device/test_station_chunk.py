"""The real-time simulator's physics chunk: short enough to answer each SYNC within the driver's reply window."""

import pytest

from sim_device.station import realtime_chunk


@pytest.mark.parametrize(
    ("inner_dt", "period", "expected"),
    [
        (0.001, 1 / 50, 0.005),  # the thesis's 50 Hz: 5 ms chunks, as before
        (0.001, 1 / 500, 0.001),  # 500 Hz: one inner step (half a period is 1 ms)
        (0.001, 1 / 1000, 0.001),  # 1 kHz: never below one inner step
        (0.0005, 1 / 500, 0.001),  # a 2 kHz inner loop at 500 Hz: two steps
    ],
)
def test_chunk_is_at_most_half_a_period_in_whole_inner_steps(inner_dt: float, period: float, expected: float) -> None:
    chunk = realtime_chunk(inner_dt, period)
    assert chunk == pytest.approx(expected)
    assert chunk >= inner_dt
    assert chunk <= max(inner_dt, period / 2) + 1e-12
