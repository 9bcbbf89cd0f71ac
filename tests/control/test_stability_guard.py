"""The stability guard: per-DOF verdicts, refusal messages, skipped DOFs, construction checks."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from titan_driver.control.stability import (
    PositionLoopModel,
    TorqueLoopModel,
    classify_position,
    classify_torque,
    position_boundary,
)
from titan_driver.control.stability_guard import DOF_NAMES, StabilityGuard
from titan_driver.errors import ConfigError, StabilityError

POS = PositionLoopModel(km=1e6, bm=2e4, mc=100.0, ke=3.43e6, td=0.02)
TRQ = TorqueLoopModel(m=100.0, td=0.02)


def _imp(mass, damping, stiffness):
    return SimpleNamespace(mass=list(mass), damping=list(damping), stiffness=list(stiffness))


def test_all_stable_with_margin_passes_and_reports_each_dof():
    guard = StabilityGuard("position", POS, phase_margin_deg=30.0)
    imp = _imp([0] * 6, [1e5] * 6, [3e6] * 6)
    verdicts = guard.check(imp)
    expected = classify_position(POS, 0.0, 3e6, 1e5)
    assert [v.dof for v in verdicts] == list(DOF_NAMES)
    assert all(v.ok and v.verdict == expected for v in verdicts)
    assert expected.phase_margin_deg > 30


def test_unstable_dof_is_named_with_values_and_margins():
    guard = StabilityGuard("position", POS, phase_margin_deg=30.0)
    k, b = 1e6, 3e4  # inside the position boundary: soft, unstable
    imp = _imp([0] * 6, [1e5, 1e5, b, 1e5, 1e5, 1e5], [3e6, 3e6, k, 3e6, 3e6, 3e6])
    found = classify_position(POS, 0.0, k, b)
    assert not found.stable
    with pytest.raises(StabilityError) as err:
        guard.check(imp)
    msg = str(err.value)
    assert "DOF Z" in msg and "DOF X" not in msg and "DOF yaw" not in msg
    assert "b = 30000 N s/m" in msg and "k = 1e+06 N/m" in msg
    assert f"phase margin {found.phase_margin_deg:.2f} deg" in msg
    assert "required 30 deg" in msg and "UNSTABLE" in msg


def test_stable_but_inside_the_margin_is_refused():
    k, b = 1e6, 1e5
    found = classify_position(POS, 0.0, k, b)
    assert found.stable
    imp = _imp([0] * 6, [b] * 6, [k] * 6)
    below = found.phase_margin_deg - 1.0
    above = found.phase_margin_deg + 1.0
    assert all(v.ok for v in StabilityGuard("position", POS, below).check(imp))
    with pytest.raises(StabilityError, match=rf"required {above:g} deg"):
        StabilityGuard("position", POS, above).check(imp)
    verdicts = StabilityGuard("position", POS, above).verdicts(imp)  # display never raises
    assert not any(v.ok for v in verdicts) and all(v.verdict.stable for v in verdicts)


def test_points_either_side_of_the_boundary_with_zero_margin_required():
    guard = StabilityGuard("position", POS, phase_margin_deg=0.0)
    p = position_boundary(POS, 0.0, points=9)[4]
    outside = _imp([0] * 6, [p.b] * 6, [p.k * 1.02] * 6)
    inside = _imp([0] * 6, [p.b] * 6, [p.k * 0.98] * 6)
    guard.check(outside)
    with pytest.raises(StabilityError):
        guard.check(inside)


def test_zero_dofs_are_skipped():
    guard = StabilityGuard("torque", TRQ, phase_margin_deg=30.0)
    k, b = 1e4, 3e3
    imp = _imp([0] * 6, [b, b, b, 0, 0, 0], [k, k, k, 0, 0, 0])
    verdicts = guard.check(imp)
    assert [v.skipped for v in verdicts] == [False] * 3 + [True] * 3
    assert verdicts[0].verdict == classify_torque(TRQ, 0.0, k, b)
    assert "not impedance-controlled" in verdicts[4].describe()


def test_torque_guard_refuses_large_stiffness():
    guard = StabilityGuard("torque", TRQ)
    imp = _imp([0] * 6, [1e3] * 6, [1e5] * 6)
    assert not classify_torque(TRQ, 0.0, 1e5, 1e3).stable
    with pytest.raises(StabilityError, match="DOF roll: j = 0 kg m\\^2, b = 1000 N m s/rad, k = 100000 N m/rad"):
        guard.check(imp)


def test_one_model_per_dof_and_diagonal_matrices():
    soft_rot = TorqueLoopModel(m=1.0, td=0.02)  # a rotational loop with a small inertia
    guard = StabilityGuard("torque", [TRQ] * 3 + [soft_rot] * 3)
    k, b = 1e4, 3e3
    imp = {"mass": np.zeros((6, 6)), "damping": np.diag([b] * 6), "stiffness": np.diag([k] * 6)}
    verdicts = guard.verdicts(imp)
    assert verdicts[0].verdict == classify_torque(TRQ, 0.0, k, b)
    assert verdicts[3].verdict == classify_torque(soft_rot, 0.0, k, b)
    assert verdicts[0].ok and not verdicts[3].ok


def test_impedance_config_model_is_accepted():
    from titan_driver.config.models import ImpedanceConfig

    imp = ImpedanceConfig(mass=[0.0] * 6, damping=[1e5] * 6, stiffness=[3e6] * 6)
    assert all(v.ok for v in StabilityGuard("position", POS).check(imp))


def test_from_config_uses_one_period_when_delay_is_none():
    stab = SimpleNamespace(
        joint_loop=SimpleNamespace(km=1e6, bm=2e4, mc=100.0),
        environment_stiffness=3.43e6,
        delay=None,
        torque_loop_mass=100.0,
        phase_margin_deg=45.0,
    )
    guard = StabilityGuard.from_config(stab, "position", control_period=0.02)
    assert guard.models[0] == POS and guard.phase_margin_deg == 45.0
    stab.delay = 0.01
    guard = StabilityGuard.from_config(stab, "torque", control_period=0.02)
    assert guard.models[5] == TorqueLoopModel(100.0, 0.01)


@pytest.mark.parametrize(
    ("imp", "match"),
    [
        (_imp([0] * 6, [1.0] * 5, [1.0] * 6), "damping must have 6 values"),
        (_imp([0] * 6, [1.0] * 6, [1.0, -2.0, 1, 1, 1, 1]), "DOF Y: impedance stiffness"),
        ({"mass": [0] * 6, "damping": [1] * 6}, "no 'stiffness'"),
        ({"mass": np.ones((6, 6)), "damping": [1] * 6, "stiffness": [1] * 6}, "not diagonal"),
    ],
)
def test_bad_impedance_raises(imp, match):
    with pytest.raises(StabilityError, match=match):
        StabilityGuard("torque", TRQ).check(imp)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("sideways", POS), "approach"),
        (("torque", POS), "needs a TorqueLoopModel"),
        (("position", [POS] * 5), "one loop model or 6"),
        (("position", POS, 180.0), "phase margin"),
        (("position", POS, -1.0), "phase margin"),
    ],
)
def test_bad_construction_raises_config_error(args, match):
    with pytest.raises(ConfigError, match=match):
        StabilityGuard(*args)
