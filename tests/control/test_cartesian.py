"""The cartesian controller of both approaches on the in-process simulated station (lockstep, short runs)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from titan_driver.apps.station import Station
from titan_driver.config import load_config
from titan_driver.control.cartesian import ESTIMATE_REST, TORQUE_RATE_ACCEL
from titan_driver.errors import CommandRejected
from titan_driver.units import INCH

SPEED = 0.5 * INCH  # m/s


def _station(approach: str) -> Iterator[Station]:
    cfg = load_config()
    cfg.control.approach = approach  # type: ignore[assignment]
    station = Station.create(cfg, in_process_sim=True, lockstep=True, zenoh=False)
    d = station.driver
    for _ in range(100):
        d.cycle()
        if d.mode.value == "hold":
            break
    for _ in range(30):
        d.cycle()
    d.enter_cartesian()
    try:
        yield station
    finally:
        station.close()


@pytest.fixture(params=["position", "torque"])
def station(request: pytest.FixtureRequest) -> Iterator[Station]:
    yield from _station(request.param)


def _run(d, rate, seconds: float) -> None:
    for _ in range(round(seconds / d.period)):
        d.set_cartesian_rate(rate)
        d.cycle()


def test_a_rate_moves_the_tool_by_rate_times_time_and_holds_the_rest(station: Station) -> None:
    d = station.driver
    p0 = d.tool_pose.position.copy()
    _run(d, [0.0, 0.0, -SPEED, 0.0, 0.0, 0.0], 1.0)
    _run(d, [0.0] * 6, 1.5)  # let it come to rest
    moved = d.tool_pose.position - p0
    # (the torque approach's slew loses SPEED^2 / 2a when the rate starts and gains it back when it stops)
    tol = 0.1e-3 if d.cartesian_controller.approach == "position" else 0.3e-3
    assert moved[2] == pytest.approx(-SPEED * 1.0, abs=tol)
    assert abs(moved[0]) < 0.5e-3 and abs(moved[1]) < 0.5e-3
    assert d.mode.value == "cartesian"
    assert np.abs(d.base_wrench[:3]).max() < 5.0  # free space: the tared JR3 reads ~0


def test_torque_approach_slews_the_rate_and_position_does_not() -> None:
    for approach in ("position", "torque"):
        for station in _station(approach):
            d = station.driver
            d.set_cartesian_rate([0.0, 0.0, -SPEED, 0.0, 0.0, 0.0])
            d.cycle()
            v = d.cartesian_controller.rate.trajectory.velocity[2]
            expected = -SPEED if approach == "position" else -TORQUE_RATE_ACCEL[2] * d.period
            assert v == pytest.approx(expected)


def test_force_target_past_the_setpoint_is_rejected_and_estimator_waits_at_rest(station: Station) -> None:
    d = station.driver
    z = float(d.tool_pose.position[2])
    with pytest.raises(CommandRejected, match="already past the contact setpoint"):
        d.set_force_target("Z", z + 0.05, 89.0)  # the "surface" above the tool
    d.set_force_target("Z", z - 0.05, 89.0, estimate=True)
    ctl = d.cartesian_controller
    _run(d, [0.0] * 6, ESTIMATE_REST - 5 * d.period)
    assert ctl.estimator is not None and ctl.estimator._count == 0  # not yet at rest long enough
    _run(d, [0.0] * 6, 10 * d.period)
    assert ctl._rest >= round(ESTIMATE_REST / d.period)
    assert ctl.estimate.state.value == "not_in_contact"  # fed, and there is no contact force
