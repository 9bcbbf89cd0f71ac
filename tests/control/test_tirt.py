"""Tests of the TIRT (eq. 4.10) and its contact detector."""

import math

import numpy as np
import pytest

from titan_driver.control.impedance import ImpedanceParams
from titan_driver.control.tirt import ContactDetector, Tirt
from titan_driver.errors import ConfigError

T = 0.02
PARAMS = ImpedanceParams([2.0] * 6, [30.0] * 6, [400.0] * 6)


def _xv(t):
    """A virtual trajectory moving on every DOF: position, velocity, acceleration."""
    w = np.array([0.5, 0.7, 1.1, 0.3, 0.9, 1.3])
    return np.sin(w * t) * 0.1, np.cos(w * t) * 0.1 * w, -np.sin(w * t) * 0.1 * w * w


def test_reference_equals_virtual_trajectory_without_contact():
    tirt = Tirt(PARAMS, T)
    rng = np.random.default_rng(1)
    for n in range(1, 500):
        xv, vv, av = _xv(n * T)
        noise = rng.uniform(-4.0, 4.0, 6) * np.array([1, 1, 1, 0.1, 0.1, 0.1])  # below the entry thresholds
        r = tirt.step(xv, vv, av, noise)
        np.testing.assert_array_equal(r.position, xv)
        np.testing.assert_array_equal(r.velocity, vv)
        np.testing.assert_array_equal(r.acceleration, av)
        assert not r.in_contact.any()


def _rk4_reference(wrench_of_t, t_end, h=1e-4):
    """Integrate 4.10 directly (x_r, not the error form) with fine RK4 steps from x_r(0) = x_v(0)."""
    m, b, k = PARAMS.mass, PARAMS.damping, PARAMS.stiffness
    xv0, vv0, _ = _xv(0.0)
    x, v = xv0.copy(), vv0.copy()

    def deriv(t, x, v):
        xv, vv, av = _xv(t)
        return v, (w + m * av + b * vv + k * xv - b * v - k * x) / m

    t = 0.0
    for _ in range(round(t_end / h)):
        w = wrench_of_t(t)  # held over the RK4 step (its steps never straddle a sample)
        k1 = deriv(t, x, v)
        k2 = deriv(t + h / 2, x + h / 2 * k1[0], v + h / 2 * k1[1])
        k3 = deriv(t + h / 2, x + h / 2 * k2[0], v + h / 2 * k2[1])
        k4 = deriv(t + h, x + h * k3[0], v + h * k3[1])
        x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        t += h
    return x, v


def test_reference_satisfies_4_10_in_contact():
    # contact from t = 0.2 s: the wrench is held over each sample (what the sensor gives a 50 Hz loop)
    def wrench_at_sample(n):
        if n < 10:
            return np.zeros(6)
        return np.array([20.0, -30.0, 80.0, 2.0, -3.0, 5.0]) * (1.0 + 0.3 * math.sin(0.4 * n))

    def wrench_of_t(t):
        return wrench_at_sample(int(t / T + 1e-6))

    tirt = Tirt(PARAMS, T)
    n_end = 60
    for n in range(n_end):
        xv, vv, av = _xv((n + 1) * T)
        r = tirt.step(xv, vv, av, wrench_at_sample(n))
    assert r.in_contact.all()
    x_ref, v_ref = _rk4_reference(wrench_of_t, n_end * T)
    np.testing.assert_allclose(r.position, x_ref, atol=1e-9)
    np.testing.assert_allclose(r.velocity, v_ref, atol=1e-7)
    # and the residual of 4.10 at the sample, with the acceleration returned
    xv, vv, av = _xv(n_end * T)
    residual = (
        PARAMS.mass * r.acceleration
        + PARAMS.damping * r.velocity
        + PARAMS.stiffness * r.position
        - (wrench_at_sample(n_end - 1) + PARAMS.mass * av + PARAMS.damping * vv + PARAMS.stiffness * xv)
    )
    assert np.abs(residual).max() < 1e-9
    assert r.position[2] > xv[2]  # a push up from below puts the reference above x_v


def test_contact_end_returns_smoothly_to_the_virtual_trajectory():
    tirt = Tirt(PARAMS, T)
    zero, push = np.zeros(6), np.array([0.0, 0.0, 80.0, 0.0, 0.0, 0.0])
    errors = []
    for n in range(400):
        w = push if n < 100 else zero
        r = tirt.step(zero, zero, zero, w)
        errors.append(r.position[2])
    e = np.array(errors)
    assert e[99] == pytest.approx(80.0 / 400.0, rel=1e-3)
    steps = np.abs(np.diff(e))
    # no step at the end of the contact: the return is as gradual as the response to the contact itself,
    # and far from the 0.2 m a switch back to x_v would jump
    assert steps[100:].max() <= 1.001 * steps[:100].max()
    assert steps[100:].max() < 0.2 * e[99]
    assert e[-1] == 0.0  # back on x_v, the tail cleared
    assert not r.in_contact[2]


def test_detector_hysteresis_and_hold():
    d = ContactDetector([10.0] * 6, [5.0] * 6, period=T, exit_hold=0.1)
    w = np.zeros(6)
    seq = [0, 9, 11, 7, 6, 4, 4, 4, 4, 4, 7, 4, 4, 4, 4, 4, 4]
    flags = []
    for f in seq:
        w[2] = -f  # magnitudes: a pull counts the same as a push
        flags.append(bool(d.update(w)[2]))
    # enters above 10, stays between 5 and 10, leaves after more than 5 quiet samples (0.1 s), a 7 resets
    assert flags == [False, False] + [True] * 14 + [False]
    with pytest.raises(ConfigError, match="exit threshold of DOF Z"):
        ContactDetector([10, 10, 4, 1, 1, 1], [5, 5, 5, 0.5, 0.5, 0.5], period=T)
