"""Inner joint loops: hold, saturation, the torque loop on a blocked actuator, mode changes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_device.hydraulics import HydraulicJoints, titan_hydraulic_params
from sim_device.joint_servo import JointServo, ServoGains, ServoMode, default_servo_gains
from titan_driver.errors import ConfigError

PARAMS = titan_hydraulic_params()
ZERO = np.zeros(6)


def _servo() -> JointServo:
    return JointServo(default_servo_gains(PARAMS), 1000.0, PARAMS)


def test_hold_closes_the_valve_whatever_the_error():
    s = _servo()
    u = s.update(np.full(6, ServoMode.HOLD), np.ones(6), ZERO, np.ones(6), np.full(6, 100.0))
    assert np.array_equal(u, ZERO)


def test_position_command_is_proportional_then_saturates():
    s = _servo()
    gains = default_servo_gains(PARAMS)
    mode = np.full(6, ServoMode.POSITION)
    small = s.update(mode, np.full(6, 1e-3), ZERO, ZERO, ZERO)
    assert small == pytest.approx(np.array([g.kp * 1e-3 for g in gains]))
    big = s.update(mode, np.full(6, 1.0), ZERO, ZERO, ZERO)
    assert np.array_equal(big, np.ones(6))
    neg = s.update(mode, np.full(6, -1.0), ZERO, ZERO, ZERO)
    assert np.array_equal(neg, -np.ones(6))


def test_default_gains_give_each_joint_its_designed_crossover():
    # kp * no-load speed is the position loop's crossover (rad/s): the same design on every joint
    # regardless of the very different valve and actuator sizes.
    gains = default_servo_gains(PARAMS)
    crossover = np.array([g.kp * p.no_load_speed for g, p in zip(gains, PARAMS, strict=True)])
    assert crossover == pytest.approx([10.0, 18.0, 18.0, 22.0, 22.0, 22.0])
    assert gains[1].kp != gains[5].kp


def test_torque_loop_follows_a_step_on_a_blocked_actuator():
    hyd = HydraulicJoints(PARAMS, 1e-3)
    s = _servo()
    stall = np.array([p.stall_torque for p in PARAMS])
    target = 0.2 * stall
    mode = np.full(6, ServoMode.TORQUE)
    y = []
    for _ in range(150):
        u = s.update(mode, target, ZERO, ZERO, hyd.torque())
        hyd.step(u, ZERO)
        y.append(hyd.torque() / target)
    y = np.array(y)
    t = np.arange(1, 151) * 1e-3
    t90 = np.array([t[np.argmax(y[:, j] > 0.9)] for j in range(6)])
    print("\ntorque step 90 % times (ms):", np.round(t90 * 1e3))
    assert np.all(t90 < 0.030)
    assert np.all(y.max(axis=0) < 1.10)
    assert np.all(np.abs(y[50:] - 1.0) < 0.05)  # within 5 % from 50 ms on


def test_mode_change_clears_the_integrators():
    gains = tuple(dataclasses.replace(g, ki=5.0, kti=0.0) for g in default_servo_gains(PARAMS))
    s = JointServo(gains, 1000.0)
    pos = np.full(6, ServoMode.POSITION)
    for _ in range(100):
        s.update(pos, np.full(6, 1e-3), ZERO, ZERO, ZERO)
    with_integral = s.update(pos, np.full(6, 1e-3), ZERO, ZERO, ZERO)
    s.update(np.full(6, ServoMode.HOLD), ZERO, ZERO, ZERO, ZERO)
    fresh = s.update(pos, np.full(6, 1e-3), ZERO, ZERO, ZERO)
    assert np.all(with_integral > fresh)
    assert fresh == pytest.approx(np.array([g.kp * 1e-3 for g in gains]), rel=0.01)


def test_bad_gains_and_rates_are_named():
    with pytest.raises(ConfigError, match="kp"):
        ServoGains(kp=-1, ki=0, kv=0, kpf=0, pf_corner_hz=1, kt=0, kti=0, kw=0)
    with pytest.raises(ConfigError, match="inner rate"):
        JointServo(default_servo_gains(PARAMS), 10.0)
    with pytest.raises(ConfigError, match="hydraulics"):
        JointServo(default_servo_gains(PARAMS), 1000.0, PARAMS[:3])
