"""The driver's cartesian mode: the stability guard at start-up and on run-time changes."""

from __future__ import annotations

import pytest

from titan_driver.apps.station import Station
from titan_driver.config import load_config
from titan_driver.control.impedance import ImpedanceParams
from titan_driver.errors import CommandRejected, StabilityError


def test_driver_refuses_to_start_with_an_impedance_outside_the_boundary() -> None:
    cfg = load_config()
    damping = list(cfg.control.impedance.damping)
    stiffness = list(cfg.control.impedance.stiffness)
    damping[2], stiffness[2] = 100.0, 5000.0  # soft: inside the position-based unstable region
    cfg.control.impedance.damping = damping
    cfg.control.impedance.stiffness = stiffness
    with pytest.raises(StabilityError, match="DOF Z"):
        Station.create(cfg, in_process_sim=False, bus_argument="virtual:guard-test", zenoh=False)


def test_run_time_change_is_guarded_and_rates_need_cartesian_mode() -> None:
    cfg = load_config()
    station = Station.create(cfg, in_process_sim=True, lockstep=True, zenoh=False)
    try:
        d = station.driver
        for _ in range(100):
            d.cycle()
            if d.mode.value == "hold":
                break
        with pytest.raises(CommandRejected):
            d.set_cartesian_rate([0.0] * 6)
        for _ in range(30):
            d.cycle()
        d.enter_cartesian()
        assert d.mode.value == "cartesian"
        p = d.cartesian_controller.params
        bad = ImpedanceParams(
            p.mass, [*p.damping[:2], 100.0, *p.damping[3:]], [*p.stiffness[:2], 5000.0, *p.stiffness[3:]]
        )
        with pytest.raises(StabilityError):
            d.set_impedance(bad)
        assert any(e.kind == "impedance_rejected" for e in d.events)
        d.set_impedance(p)  # the configured one passes
        d.set_cartesian_rate([0.0, 0.0, -0.0127, 0.0, 0.0, 0.0])
        z0 = d.tool_pose.position[2]
        for _ in range(50):
            d.set_cartesian_rate([0.0, 0.0, -0.0127, 0.0, 0.0, 0.0])
            d.cycle()
        assert d.tool_pose.position[2] - z0 == pytest.approx(-0.0127, abs=0.002)  # 1 s at 0.5 in/s
    finally:
        station.close()
