"""Tests of the hand controller's rate command: limits, expiry, integration, freeze, bounds."""

import numpy as np
import pytest

from titan_driver.control.rate_command import RateCommand
from titan_driver.errors import CommandRejected, ConfigError

T = 0.02
LIMITS = [0.1, 0.1, 0.1, 0.5, 0.5, 0.5]


def test_integrates_the_rate_into_the_virtual_trajectory():
    rc = RateCommand(LIMITS, T, initial_position=[1.0, 0, 0, 0, 0, 0])
    rate = np.array([0.05, 0.0, -0.0127, 0.1, 0.0, 0.0])
    for n in range(50):
        rc.command(n * T, rate)
        xv = rc.step(n * T)
    assert xv.position[0] == pytest.approx(1.0 + 0.05 * 50 * T - 0.05 * T / 2)  # trapezoid from rest
    assert xv.position[2] == pytest.approx(-0.0127 * (50 * T - T / 2))
    np.testing.assert_allclose(xv.velocity, rate)
    assert np.all(xv.acceleration == 0.0)


def test_beyond_limits_is_rejected_and_the_arm_keeps_its_command():
    rc = RateCommand(LIMITS, T)
    rc.command(0.0, [0.01, 0, 0, 0, 0, 0])
    with pytest.raises(CommandRejected, match=r"DOF Z: -0.2 m/s exceeds the limit 0.1 m/s"):
        rc.command(0.01, [0, 0, -0.2, 0, 0, 0])
    with pytest.raises(CommandRejected, match=r"DOF yaw: 0.6 rad/s exceeds the limit 0.5 rad/s"):
        rc.command(0.01, [0, 0, 0, 0, 0, 0.6])
    with pytest.raises(CommandRejected, match="DOF pitch is not a finite number"):
        rc.command(0.01, [0, 0, 0, 0, float("nan"), 0])
    with pytest.raises(CommandRejected, match="must be 6 numbers"):
        rc.command(0.01, [0, 0])
    assert rc.step(0.02).velocity[0] == 0.01


def test_expiry_after_200_ms():
    rc = RateCommand(LIMITS, T)
    rc.command(0.0, [0, 0, 0.05, 0, 0, 0])
    assert rc.step(0.18).velocity[2] == 0.05 and not rc.expired
    assert rc.step(0.20).velocity[2] == 0.05  # exactly 200 ms old: still fresh
    xv = rc.step(0.22)
    assert rc.expired and xv.velocity[2] == 0.0
    held = xv.position[2]
    assert rc.step(0.24).position[2] == held
    rc.command(0.25, [0, 0, 0.05, 0, 0, 0])
    assert rc.step(0.26).velocity[2] == 0.05
    with pytest.raises(ConfigError, match="expiry"):
        RateCommand(LIMITS, T, expiry=0.0)


def test_freeze_holds_and_release_resumes():
    rc = RateCommand(LIMITS, T)
    for n in range(10):
        rc.command(n * T, [0.05, 0.05, 0, 0, 0, 0])
        rc.step(n * T)
    rc.freeze("X")
    x_before = rc.trajectory.position.copy()
    for n in range(10, 20):
        rc.command(n * T, [0.05, 0.05, 0, 0, 0, 0])
        xv = rc.step(n * T)
    assert xv.position[0] == x_before[0] and xv.velocity[0] == 0.0
    assert xv.position[1] > x_before[1]  # the other DOFs still move
    rc.release("X")
    rc.command(20 * T, [0.05, 0.05, 0, 0, 0, 0])
    assert rc.step(20 * T).position[0] > x_before[0]


def test_bounds_stop_without_windup_and_accel_limit():
    rc = RateCommand(LIMITS, T, initial_position=[0, 0, 0.01, 0, 0, 0])
    rc.set_bounds("Z", lower=0.0)
    for n in range(100):
        rc.command(n * T, [0, 0, -0.05, 0, 0, 0])
        xv = rc.step(n * T)
    assert xv.position[2] == 0.0 and xv.velocity[2] == 0.0
    rc.command(2.0, [0, 0, 0.05, 0, 0, 0])
    assert rc.step(2.0).position[2] > 0.0  # moves away at once: nothing wound up
    with pytest.raises(ConfigError, match="lower <= upper"):
        rc.set_bounds("Z", 1.0, 0.0)
    slew = RateCommand(LIMITS, T, max_accel=[0.5] * 6)
    v = []
    for n in range(15):
        slew.command(n * T, [0.1, 0, 0, 0, 0, 0])
        v.append(slew.step(n * T).velocity[0])
    assert v[0] == pytest.approx(0.01) and v[-1] == pytest.approx(0.1)
    assert np.diff(v).max() <= 0.5 * T + 1e-12


def test_command_time_is_the_last_accepted_command_and_a_rejected_one_leaves_it():
    rc = RateCommand(LIMITS, T)
    assert rc.command_time == -np.inf
    rc.command(1.5, [0, 0, 0.01, 0, 0, 0])
    assert rc.command_time == 1.5
    with pytest.raises(CommandRejected):
        rc.command(2.0, [0, 0, 1e3, 0, 0, 0])  # beyond the limit: not taken
    assert rc.command_time == 1.5
    rc.reset()
    assert rc.command_time == -np.inf


def test_the_frozen_dofs_and_bounds_change_only_through_their_methods():
    """The per-cycle step reads its own copies of them: a write into the arrays it would not see fails loudly."""
    rc = RateCommand([0.1] * 6, 0.02)
    with pytest.raises(ValueError, match="read-only"):
        rc.frozen[2] = True
    with pytest.raises(ValueError, match="read-only"):
        rc.upper[2] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        rc.max_rate[2] = 10.0  # the rate limit: the per-command check reads its own floats
    rc.command(0.0, [0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
    rc.freeze("Z")
    assert rc.frozen.tolist() == [False, False, True, False, False, False]
    z0 = rc.step(0.02).position[2]
    assert rc.step(0.04).position[2] == z0  # frozen: held
    rc.release("Z")
    rc.set_bounds("Z", -1.0, z0)
    assert rc.upper[2] == z0
    assert rc.step(0.06).position[2] <= z0  # the bound the step sees
