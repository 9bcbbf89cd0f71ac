"""The real-time simulator's physics chunks: short enough to answer each SYNC within the driver's reply window,
and phase-locked to end just before each SYNC."""

import numpy as np
import pytest

from sim_device.station import LOCK_GAIN, SYNC_LEAD, PhysicsGrid, SimulatedStation, realtime_chunk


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


# The physics grid: in real time a chunk ends SYNC_LEAD before each SYNC arrives, whatever the start-up phase.

PERIOD = 1e-3  # 1 kHz: one 1-ms chunk per SYNC, the tightest case


def _chunk_end_phase(grid: PhysicsGrid, sync_time: float) -> float:
    """s from the nearest chunk end to ``sync_time - lead`` (0 when locked), in [-chunk/2, chunk/2)."""
    return grid.phase_error(sync_time)


@pytest.mark.parametrize("start_phase", [0.0, 0.1, 0.299, 0.3, 0.5, 0.7, 0.999])
def test_the_chunks_lock_to_end_just_before_each_sync_from_any_start_phase(start_phase: float) -> None:
    grid = PhysicsGrid(origin=100.0 + start_phase * PERIOD, chunk=PERIOD)
    origin0 = grid.origin
    syncs = [100.0 + 0.37e-3 + k * PERIOD for k in range(120)]  # the driver's grid, another phase
    for t in syncs:
        grid.on_sync(t)
    assert abs(_chunk_end_phase(grid, syncs[-1] + PERIOD)) < 1e-6  # within 1 us
    assert grid.lead == pytest.approx(SYNC_LEAD)
    # a one-time shift of the simulated clock against the wall clock, never more than half a chunk
    assert abs(grid.origin - origin0) <= PERIOD / 2 + 1e-12


def test_jittered_and_late_syncs_move_the_lock_little() -> None:
    rng = np.random.default_rng(7)
    grid = PhysicsGrid(origin=0.0, chunk=PERIOD)
    t = 0.0
    for k in range(400):
        t = k * PERIOD
        late = 0.5e-3 if k == 300 else 0.0  # one SYNC handled half a period late (the simulator was held)
        grid.on_sync(t + rng.uniform(0.0, 60e-6) + late)  # the loop's wake-up and the hub's relay
        if k > 100:
            # the chunk before the next SYNC ends 0.2-0.5 ms before it: room for its computation, and fresh
            assert -0.2e-3 < _chunk_end_phase(grid, t + PERIOD) < 0.1e-3, k
            assert abs(_chunk_end_phase(grid, t + PERIOD + 30e-6)) < 30e-6, k  # locked on the mean arrival


def test_the_lead_is_at_most_half_a_chunk() -> None:
    assert PhysicsGrid(origin=0.0, chunk=0.2e-3).lead == pytest.approx(0.1e-3)


def test_a_real_time_station_takes_each_sync_as_a_phase_sample() -> None:
    """``SimulatedStation.on_sync`` feeds its grid in real time (lockstep has none: its time moves on SYNC)."""
    import time

    import can

    from titan_driver.config import load_config

    config = load_config()
    with can.Bus(interface="virtual", channel="grid-test", receive_own_messages=False) as bus:
        station = SimulatedStation(config, bus, lockstep=False)
        assert station._grid is None
        t0 = time.monotonic()
        grid = PhysicsGrid(origin=t0 - SYNC_LEAD + 0.1 * PERIOD, chunk=PERIOD)  # ends 0.1 ms late for a SYNC at t0
        station._grid = grid
        station.on_sync()
        elapsed = time.monotonic() - t0  # the SYNC's arrival lies in [t0, t0 + elapsed]: the error shrinks by it
        moved = t0 - SYNC_LEAD + 0.1 * PERIOD - grid.origin
        assert LOCK_GAIN * (0.1 * PERIOD - elapsed) - 1e-12 <= moved <= LOCK_GAIN * 0.1 * PERIOD + 1e-12
