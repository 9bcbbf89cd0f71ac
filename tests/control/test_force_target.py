"""Tests of the virtual-trajectory placement for a desired contact force."""

import math

import numpy as np
import pytest

from titan_driver.control.force_target import ForceTarget
from titan_driver.errors import ConfigError

T = 0.02
K, K_E, F_D = 6.86e4, 3.43e6, 88.96


def test_plate_below_the_tool_signs():
    ft = ForceTarget("Z", 0.30, F_D, K, T, press_direction=-1)
    # without the estimate: F_d / K below the surface
    assert ft.setpoint == pytest.approx(0.30 - F_D / K)
    assert ft.nominal_force == pytest.approx(F_D)
    lower, upper = ft.bounds()
    assert lower == ft.setpoint and upper == math.inf
    # the plate pushes the tool up: +Z wrench is a positive pressing force
    assert ft.pressing_force(np.array([0.0, 0.0, 87.0, 0.0, 0.0, 0.0])) == 87.0
    # pressing up against a ceiling mirrors all of it
    up = ForceTarget(2, 1.0, F_D, K, T, press_direction=1)
    assert up.setpoint == pytest.approx(1.0 + F_D / K)
    assert up.bounds() == (-math.inf, up.setpoint)


def test_estimate_deepens_the_placement_along_a_ramp():
    ft = ForceTarget("Z", 0.0, F_D, K, T, ramp_time=1.0)
    start = ft.setpoint
    assert ft.set_k_e(K_E)
    assert ft.setpoint == start  # nothing moves until stepped
    path = [ft.step() for _ in range(60)]
    final = -F_D * (1 / K + 1 / K_E)
    assert path[-1] == pytest.approx(final)
    assert ft.nominal_force == pytest.approx(K * F_D * (1 / K + 1 / K_E))
    steps = np.abs(np.diff([start, *path]))
    assert steps.max() <= math.pi / 2 * abs(final - start) * T / 1.0 + 1e-15  # a cosine ramp, no step
    assert steps[0] < 0.01 * abs(final - start)
    # a refinement within the tolerance does not restart the ramp; a real change does
    assert not ft.set_k_e(K_E * 1.005)
    assert ft.set_k_e(K_E * 1.2)
    assert ft.ramping
    # forgetting the estimate returns to F_d / K
    ft.set_k_e(None, ramp_time=0.0)
    assert ft.setpoint == pytest.approx(-F_D / K)


def test_validation():
    with pytest.raises(ConfigError, match="desired force must be a positive"):
        ForceTarget("Z", 0.0, -1.0, K, T)
    with pytest.raises(ConfigError, match="press direction"):
        ForceTarget("Z", 0.0, F_D, K, T, press_direction=0)
    with pytest.raises(ValueError, match="Cartesian DOF"):
        ForceTarget("Q", 0.0, F_D, K, T)
    ft = ForceTarget("Z", 0.0, F_D, K, T)
    with pytest.raises(ConfigError, match="environment stiffness"):
        ft.set_k_e(0.0)
