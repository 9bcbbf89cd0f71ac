"""Tests of the ramps: cosine/linear/first-order shapes, and bumpless impedance changes."""

import math

import numpy as np
import pytest

from titan_driver.control.impedance import ImpedanceParams
from titan_driver.control.position_impedance import PositionImpedanceController
from titan_driver.control.ramp import VectorRamp
from titan_driver.errors import ConfigError

T = 0.02


@pytest.mark.parametrize("shape", ["cosine", "linear", "first_order"])
def test_ramp_reaches_target_without_steps(shape):
    r = VectorRamp([0.0, 5.0], T, shape=shape)
    r.set_target([10.0, 5.0], 1.0)
    values = [r.value.copy()]
    for _ in range(60):
        values.append(r.step().copy())
    v = np.array(values)
    assert v[-1].tolist() == [10.0, 5.0]
    assert not r.active
    steps = np.diff(v[:, 0])
    assert np.all(steps >= 0.0)  # monotone
    bound = {"cosine": math.pi / 2, "linear": 1.0, "first_order": 5.0}[shape] * 10.0 * T / 1.0
    assert steps.max() <= bound + 1e-12
    if shape == "cosine":  # zero slope at both ends
        assert steps[0] < 0.01 * 10.0 and steps[49] < 0.01 * 10.0
    assert np.all(v[:, 1] == 5.0)


def test_retarget_mid_ramp_starts_from_present_value():
    r = VectorRamp([0.0], T)
    r.set_target([10.0], 1.0)
    for _ in range(25):
        r.step()
    mid = float(r.value[0])
    r.set_target([0.0], 1.0)
    first = float(r.step()[0])
    assert abs(first - mid) < 0.01 * 10.0


def _reference_step(r: VectorRamp) -> None:
    """VectorRamp.step as it was written on numpy elements (the float version must match it bit for bit)."""
    if not r.active:
        return
    for i in np.flatnonzero(r._active):
        r._elapsed[i] += r.period
        s = r._elapsed[i] / r._duration[i]
        if s >= 1.0:
            r.value[i] = r._end[i]
            r._active[i] = False
            continue
        if r.shape == "cosine":
            f = 0.5 * (1.0 - math.cos(math.pi * s))
        elif r.shape == "linear":
            f = s
        else:
            f = -math.expm1(-5.0 * s)
        r.value[i] = r._start[i] + (r._end[i] - r._start[i]) * f
    r.active = bool(r._active.any())


@pytest.mark.parametrize("shape", ["cosine", "linear", "first_order"])
def test_ramp_steps_bit_for_bit_as_on_numpy_elements(shape):
    ramps = [VectorRamp([0.1, -2.0, 3.0, 0.0], T, shape=shape) for _ in range(2)]
    for r in ramps:
        r.set_target([7.3, -2.0, -1.0 / 3.0, 1e-9], 0.37)
        r.set_target(2.5, 0.11, index=3)
    for k in range(40):
        if k == 9:  # a new target mid-ramp on one element
            for r in ramps:
                r.set_target(-4.0, 0.29, index=0)
        ramps[0].step()
        _reference_step(ramps[1])
        assert ramps[0].value.tobytes() == ramps[1].value.tobytes()
        assert ramps[0]._elapsed.tobytes() == ramps[1]._elapsed.tobytes()
        assert ramps[0]._active.tolist() == ramps[1]._active.tolist()
        assert ramps[0].active == ramps[1].active
    assert not ramps[0].active


def test_zero_time_is_immediate_and_bad_input_is_rejected():
    r = VectorRamp([1.0, 2.0], T)
    r.set_target([3.0, 4.0], 0.0)
    assert r.value.tolist() == [3.0, 4.0]
    with pytest.raises(ConfigError, match="ramp time must be >= 0"):
        r.set_target([1.0, 1.0], -1.0)
    with pytest.raises(ConfigError, match="ramp target must be finite"):
        r.set_target([math.inf, 1.0], 1.0)
    with pytest.raises(ConfigError, match="ramp shape"):
        VectorRamp([0.0], T, shape="square")


def _run_with_change(ramp_time, n_before=300, n_after=700):
    params = ImpedanceParams(100.0, 8e4, 6.86e4)
    c = PositionImpedanceController(params, T, ramp_time=0.5)
    x_o = np.zeros(6)
    wrench = np.array([0.0, 0.0, 89.0, 0.0, 0.0, 0.0])
    out = []
    for n in range(n_before + n_after):
        if n == n_before:
            c.set_params(params.with_dof("Z", stiffness=3.43e4, damping=4e4), ramp_time=ramp_time)
        out.append(c.step(x_o, wrench)[2])
    return np.array(out)


@pytest.mark.parametrize("ramp_time", [0.0, 0.5])
def test_impedance_change_gives_no_step_in_the_command(ramp_time):
    z = _run_with_change(ramp_time)
    change = 89.0 / 3.43e4 - 89.0 / 6.86e4
    assert z[-1] == pytest.approx(89.0 / 3.43e4, rel=1e-3)  # the new static gain
    steps = np.abs(np.diff(z[300:]))
    # no jump: the largest per-sample change is a small part of the total change (a step would be all of it)
    assert steps.max() < 0.06 * change
    if ramp_time > 0.0:
        # the ramp starts with zero slope: the command accelerates smoothly, its rate does not jump
        assert steps[0] < 0.1 * steps.max()
        assert np.abs(np.diff(np.diff(z[298:]))).max() < 0.01 * change
