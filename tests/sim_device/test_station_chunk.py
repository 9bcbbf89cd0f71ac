"""The real-time simulator's physics chunk: short enough to answer each SYNC within the driver's reply window."""

import random

import pytest

from sim_device.station import PHASE_AFTER_SYNC, PHASE_STEP, phase_shift, realtime_chunk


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


@pytest.mark.parametrize("chunk", [0.001, 0.0005])
@pytest.mark.parametrize("start", [0.0, 0.0001, 0.0004, 0.00049, 0.0009])
def test_the_physics_grid_locks_to_the_syncs_and_stays_near_the_wall_clock(chunk: float, start: float) -> None:
    """SYNCs every millisecond, each answered ``start`` s (mod a chunk) before the next chunk is due: the grid
    moves until chunks start :data:`PHASE_AFTER_SYNC` after each answer (a SYNC then never waits for one), at most
    :data:`PHASE_STEP` per SYNC, and in all by less than a chunk (the physics stays within a chunk of the wall)."""
    rng = random.Random(1)
    origin = 0.0  # the grid's offset from where it started (s)
    to_next = start
    for _ in range(200):
        jitter = rng.uniform(-20e-6, 20e-6)  # the SYNC's arrival varies a little from period to period
        shift = phase_shift((to_next + jitter) % chunk, chunk)
        assert abs(shift) <= PHASE_STEP + 1e-12
        origin += shift
        to_next = (to_next + shift) % chunk  # the SYNCs keep their period; the grid moved by ``shift``
    assert abs(to_next - PHASE_AFTER_SYNC) < 30e-6, "locked: a chunk starts soon after each SYNC's answer"
    assert abs(origin) < chunk, "the grid moved by less than a chunk in all"
