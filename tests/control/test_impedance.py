"""Tests of the target impedance parameters and the exact ZOH filter."""

import math

import numpy as np
import pytest
import scipy.linalg

from titan_driver.control.impedance import (
    ImpedanceFilter,
    ImpedanceParams,
    as_dof_vector,
    discretise_dof,
    dof_index,
)
from titan_driver.errors import ConfigError

T = 0.02


def _expm_reference(m, b, k, t):
    a = np.array([[0.0, 1.0], [-k / m, -b / m]])
    z = np.zeros((3, 3))
    z[:2, :2] = a
    z[:2, 2] = [0.0, 1.0 / m]
    e = scipy.linalg.expm(z * t)
    return e[:2, :2], e[:2, 2]


@pytest.mark.parametrize(
    ("m", "b", "k"),
    [
        (1.0, 2.0, 1.0),  # critically damped
        (1.0, 0.1, 100.0),  # lightly damped
        (1.0, 100.0, 1.0),  # overdamped
        (1e-3, 1e5, 1.0),  # extremely overdamped (no cosh overflow)
        (10.0, 3.0, 0.0),  # K = 0: mass-damper
        (10.0, 0.0, 0.0),  # free mass
        (2.0, 0.0, 50.0),  # undamped
        (100.0, 8e4, 6.86e4),  # the Z target used in the contact tests
        (1.0, 2.0, 1e-12),  # nearly zero K
    ],
)
def test_discretisation_matches_matrix_exponential(m, b, k):
    a11, a12, a21, a22, b1, b2, *_ = discretise_dof(m, b, k, T)
    ad, bd = _expm_reference(m, b, k, T)
    np.testing.assert_allclose([[a11, a12], [a21, a22]], ad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([b1, b2], bd, rtol=1e-6, atol=1e-300)


def test_second_order_step_response_matches_analytic():
    m, b, k = 2.0, 8.0, 200.0  # wn = 10 rad/s, zeta = 0.2
    f = ImpedanceFilter(ImpedanceParams(m, b, k), T)
    u = np.full(6, 50.0)
    wn, z = math.sqrt(k / m), b / (2 * math.sqrt(k * m))
    wd = wn * math.sqrt(1 - z * z)
    for n in range(1, 200):
        f.step(u)
        t = n * T
        x = 50.0 / k * (1 - math.exp(-z * wn * t) * (math.cos(wd * t) + z / math.sqrt(1 - z * z) * math.sin(wd * t)))
        assert f.e[0] == pytest.approx(x, abs=1e-12)
        # acceleration is that of the equation at the new state
        assert f.a[0] == pytest.approx((50.0 - b * f.v[0] - k * f.e[0]) / m, abs=1e-9)
    # static gain 1/K after settling (4 / (zeta wn) = 2 s; 4 s here)
    assert f.e[0] == pytest.approx(50.0 / k, rel=1e-3)


def test_settling_time_follows_b_over_m():
    # 2 % settling of an underdamped second order is about 4 / (zeta wn) = 8 M / B
    m, k = 1.0, 400.0
    for b in (4.0, 8.0):
        f = ImpedanceFilter(ImpedanceParams(m, b, k), 0.001)
        u = np.full(6, 1.0)
        last_outside = 0.0
        for n in range(1, 8000):
            f.step(u)
            if abs(f.e[0] * k - 1.0) > 0.02:
                last_outside = n * 0.001
        assert last_outside == pytest.approx(8 * m / b, rel=0.25)


def test_first_order_pure_spring_and_free_mass():
    params = ImpedanceParams(
        [0.0, 0.0, 3.0, 0.0, 1.0, 2.0], [5.0, 0.0, 0.0, 4.0, 1.0, 0.0], [10.0, 10.0, 0.0, 0.0, 0.0, 8.0]
    )
    f = ImpedanceFilter(params, T)
    u = np.full(6, 2.0)
    for n in range(1, 51):
        f.step(u)
        t = n * T
        assert f.e[0] == pytest.approx(0.2 * (1 - math.exp(-10.0 / 5.0 * t)), abs=1e-12)  # B e' + K e = u
        assert f.v[0] == pytest.approx((2.0 - 10.0 * f.e[0]) / 5.0, abs=1e-12)
        assert f.e[1] == pytest.approx(0.2, abs=1e-15)  # pure spring
        assert f.e[2] == pytest.approx(2.0 * t * t / (2 * 3.0), rel=1e-12)  # free mass
        assert f.e[3] == pytest.approx(2.0 * t / 4.0, rel=1e-12)  # pure damper


def test_unconditionally_stable_for_stiff_targets_at_50hz():
    # forward Euler diverges when wn T > 2; the exact discretisation cannot
    f = ImpedanceFilter(ImpedanceParams(1.0, 1.0, 3.43e6), T)
    u = np.full(6, 100.0)
    peak = 0.0
    for _ in range(5000):
        f.step(u)
        peak = max(peak, abs(f.e[0]))
    assert peak <= 2 * 100.0 / 3.43e6 + 1e-12


def test_parameter_change_keeps_state():
    f = ImpedanceFilter(ImpedanceParams(1.0, 20.0, 100.0), T)
    u = np.full(6, 10.0)
    for _ in range(100):
        f.step(u)
    before = f.e.copy()
    f.set_params(ImpedanceParams(1.0, 20.0, 50.0))
    np.testing.assert_array_equal(f.e, before)
    f.step(u)
    assert np.max(np.abs(f.e - before)) < 0.01 * 10.0 / 50.0
    assert f.params.stiffness[0] == 50.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mass": [1, 1, -1, 1, 1, 1], "damping": 1, "stiffness": 1}, "mass of DOF Z must be >= 0"),
        (
            {"mass": 1, "damping": [1, 1, 1, 1, float("nan"), 1], "stiffness": 1},
            "damping of DOF pitch must be finite",
        ),
        (
            {"mass": 1, "damping": 1, "stiffness": [1, 2]},
            "impedance stiffness: expected a number or 6 numbers",
        ),
        (
            {"mass": [0, 1, 1, 1, 1, 1], "damping": [0, 1, 1, 1, 1, 1], "stiffness": [0, 1, 1, 1, 1, 1]},
            "DOF X",
        ),
        ({"mass": 1, "damping": 1, "stiffness": "soft"}, "impedance stiffness"),
    ],
)
def test_params_validation_names_the_dof(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        ImpedanceParams(**kwargs)


def test_bad_period_and_dof_names():
    with pytest.raises(ConfigError, match="loop period"):
        ImpedanceFilter(ImpedanceParams(1, 1, 1), 0.0)
    assert dof_index("roll") == 3
    assert dof_index("z") == 2
    with pytest.raises(ValueError, match="Cartesian DOF must be one of X, Y, Z"):
        dof_index("W")
    with pytest.raises(ValueError, match="Cartesian DOF"):
        dof_index(6)
    assert as_dof_vector(2.0, "x").tolist() == [2.0] * 6
