"""Servo valves and actuator chambers: spool bandwidth, pressure bounds, torque, stiffness."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim_device.hydraulics import HydraulicJoints, HydraulicParams, titan_hydraulic_params
from titan_driver.errors import ConfigError

PARAMS = titan_hydraulic_params()


def _spool_gain(freq_hz: float, dt: float, amplitude: float = 0.1) -> np.ndarray:
    """Amplitude ratio of the spool response to a sinusoidal command, per joint (steady state)."""
    hyd = HydraulicJoints(PARAMS, dt)
    w = np.zeros(6)
    cycles = 12
    n = round(cycles / (freq_hz * dt))
    t = np.arange(n) * dt
    x = np.empty((n, 6))
    for i in range(n):
        hyd.step(np.full(6, amplitude * math.sin(2 * math.pi * freq_hz * t[i])), w)
        x[i] = hyd.spool
    keep = t >= 4 / freq_hz  # let the transient die
    basis = np.column_stack([np.sin(2 * math.pi * freq_hz * t[keep]), np.cos(2 * math.pi * freq_hz * t[keep])])
    coef, *_ = np.linalg.lstsq(basis, x[keep], rcond=None)
    return np.hypot(coef[0], coef[1]) / amplitude


def _minus_3db(dt: float) -> float:
    lo, hi = 10.0, 100.0  # bracket: gain > 0.707 at lo, < 0.707 at hi
    for _ in range(12):
        mid = math.sqrt(lo * hi)
        if _spool_gain(mid, dt)[1] > 1 / math.sqrt(2):
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def test_valve_bandwidth_matches_configured_natural_frequency():
    # Second order with zeta = 0.7: the -3 dB frequency is 1.010 x the natural frequency.
    fn = PARAMS[1].valve_natural_freq_hz
    zeta = PARAMS[1].valve_damping
    a = 1 - 2 * zeta**2
    expected = fn * math.sqrt(a + math.sqrt(a * a + 1))
    f3 = _minus_3db(dt=1e-4)
    print(f"\nvalve -3 dB: {f3:.2f} Hz (configured natural frequency {fn:g} Hz, theory {expected:.2f})")
    assert abs(f3 - fn) / fn < 0.20
    assert f3 == pytest.approx(expected, rel=0.02)
    # At the plant's own 1 kHz step (exact ZOH spool) the bandwidth still holds within 20 %.
    f3_1k = _minus_3db(dt=1e-3)
    print(f"valve -3 dB at dt = 1 ms: {f3_1k:.2f} Hz")
    assert abs(f3_1k - fn) / fn < 0.20


def test_valve_step_rise_time_of_second_order():
    hyd = HydraulicJoints(PARAMS, 1e-4)
    x = []
    for _ in range(1000):
        hyd.step(np.full(6, 0.5), np.zeros(6))
        x.append(hyd.spool[0])
    x = np.array(x) / 0.5
    t = np.arange(1, 1001) * 1e-4
    t10, t90 = t[np.argmax(x > 0.1)], t[np.argmax(x > 0.9)]
    wn = 2 * math.pi * PARAMS[0].valve_natural_freq_hz
    # 10-90 % rise of a zeta = 0.7 second order is about 2.2 / wn.
    assert (t90 - t10) * wn == pytest.approx(2.2, rel=0.1)
    assert x.max() - 1 == pytest.approx(math.exp(-math.pi * 0.7 / math.sqrt(1 - 0.49)), abs=0.01)


def test_stroke_limit_clips_spool():
    hyd = HydraulicJoints(PARAMS, 1e-3)
    for _ in range(200):
        hyd.step(np.full(6, 5.0), np.zeros(6))
        assert np.all(np.abs(hyd.spool) <= 1.0)
    assert hyd.spool == pytest.approx(np.ones(6))


def test_pressures_stay_in_physical_range_under_bang_bang_valve_and_fast_motion():
    hyd = HydraulicJoints(PARAMS, 1e-3)
    margin = np.array([p.pressure_margin for p in PARAMS])
    rng = np.random.default_rng(3)
    lo, hi = np.inf, -np.inf
    for i in range(3000):
        u = np.sign(np.sin(2 * math.pi * 7 * i * 1e-3)) * np.ones(6)
        w = 3.0 * rng.standard_normal(6)  # the load drags the actuator around hard
        hyd.step(u, w)
        lo, hi = min(lo, hyd.p.min()), max(hi, (hyd.p - np.tile(hyd.ps + margin, 2)).max())
    assert lo >= 0.0
    assert hi <= 0.0
    # They must actually have reached both bounds (the test could not fail otherwise).
    assert lo == 0.0
    assert hi == pytest.approx(0.0, abs=1.0)


def test_blocked_actuator_builds_stall_torque_with_open_valve():
    hyd = HydraulicJoints(PARAMS, 1e-3)
    for _ in range(2000):
        hyd.step(np.full(6, 0.2), np.zeros(6))
    stall = np.array([p.stall_torque for p in PARAMS])
    # Zero flow at a blocked port: p_A -> supply, p_B -> tank (leakage costs a little).
    assert hyd.torque() == pytest.approx(stall, rel=0.01)
    assert stall[1] == pytest.approx(1.5e-4 * 207e5)


def test_no_load_speed_flow_balance():
    # Actuator moving at the no-load speed with the valve fully open: pressures settle about half
    # supply (each metering edge drops half), i.e. almost no torque.
    hyd = HydraulicJoints(PARAMS, 1e-4)
    w = np.array([p.no_load_speed for p in PARAMS])
    for _ in range(5000):
        hyd.step(np.ones(6), w)
    stall = np.array([p.stall_torque for p in PARAMS])
    assert np.all(np.abs(hyd.torque()) < 0.02 * stall)
    assert hyd.p_a == pytest.approx(0.5 * hyd.ps, rel=0.02)


def test_closed_valve_oil_column_stiffness():
    # Valve closed, actuator forced through a small angle: torque = 2 beta D^2 / V * angle.
    hyd = HydraulicJoints(PARAMS, 1e-4)
    angle = 1e-3
    speed = angle / 0.01
    for _ in range(100):
        hyd.step(np.zeros(6), np.full(6, speed))
    k = np.array([p.hydraulic_stiffness() for p in PARAMS])
    assert -hyd.torque() == pytest.approx(k * angle, rel=0.01)


def test_bad_parameters_are_rejected_by_name():
    with pytest.raises(ConfigError, match="displacement"):
        dataclasses.replace(PARAMS[0], displacement=0.0)
    with pytest.raises(ConfigError, match="leakage"):
        dataclasses.replace(PARAMS[0], leakage=-1.0)
    with pytest.raises(ConfigError, match="sub-step"):
        HydraulicJoints(PARAMS, 0.5)
    assert isinstance(PARAMS[0], HydraulicParams)


def test_the_per_joint_step_gives_the_vectorised_model_to_the_bit() -> None:
    """step (floats, joint by joint) and step_vectorised (numpy) from the same random states, over the whole
    stroke (into the stops), both flow directions and the pressure clamps: identical spools and pressures."""
    rng = np.random.default_rng(7)
    fast, reference = HydraulicJoints(PARAMS, 1e-3), HydraulicJoints(PARAMS, 1e-3)
    top = np.tile(fast.p_max, 2)
    stops = clamps = 0
    for trial in range(40):
        fast.spool = reference.spool = rng.uniform(-1.0, 1.0, 6)
        fast.spool_rate = reference.spool_rate = rng.normal(0.0, 50.0, 6)
        fast.p = reference.p = rng.uniform(-0.05, 1.05, 12) * top  # a few outside the clamps
        for _ in range(25):
            command = rng.uniform(-1.5, 1.5, 6)  # beyond the stroke now and then
            w = rng.normal(0.0, 0.5, 6)
            fast.step(command, w)
            reference.step_vectorised(command, w)
            assert fast.spool.tolist() == reference.spool.tolist(), trial
            assert fast.spool_rate.tolist() == reference.spool_rate.tolist(), trial
            assert fast.p.tolist() == reference.p.tolist(), trial
            stops += int((np.abs(fast.spool) == 1.0).sum())
            clamps += int(((fast.p == 0.0) | (fast.p == top)).sum())
    assert stops > 0 and clamps > 0  # the stroke limit and the pressure clamps were both exercised
