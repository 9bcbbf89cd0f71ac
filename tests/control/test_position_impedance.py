"""Tests of position-based impedance control: the filter's response, the sign convention, and a closed
loop against a stiff plate at 50 Hz reproducing the thesis's F_d / (1 + alpha)."""

import math

import numpy as np
import pytest

from titan_driver.control.force_target import ForceTarget
from titan_driver.control.impedance import ImpedanceParams, discretise_dof
from titan_driver.control.position_impedance import PositionImpedanceController
from titan_driver.control.rate_command import RateCommand
from titan_driver.control.stiffness_estimator import EstimatorState, StiffnessEstimator
from titan_driver.units import INCH, LBF

T = 0.02  # the thesis's 50 Hz
K_E = 1.96e4 * LBF / INCH  # the plate, 3.43e6 N/m
ALPHA = 0.02
K_Z = ALPHA * K_E
F_D = 20.0 * LBF
Z_PARAMS = ImpedanceParams(
    [100.0, 100.0, 100.0, 5.0, 5.0, 5.0], [8e4, 8e4, 8e4, 500.0, 500.0, 500.0], [K_Z] * 3 + [500.0] * 3
)


class ServoOnPlate:
    """Test plant: one Cartesian DOF (Z) of a 50 kg arm under a stiff joint position servo (hydraulic,
    100x the plate's stiffness, damping ratio 0.7), above a plate at z = 0 with stiffness K_E and a little
    damping. Integrated exactly in 1 ms sub-steps (the servo processors' rate), contact switched per sub-step.
    """

    def __init__(self, z0=0.05, m=50.0, k_servo=100 * K_E, c_plate=2e3, substeps=20):
        self.m, self.ks, self.cp, self.n = m, k_servo, c_plate, substeps
        self.bs = 2 * 0.7 * math.sqrt(k_servo * m)
        self.z, self.v = z0, 0.0
        h = T / substeps
        self._free = discretise_dof(m, self.bs, k_servo, h)
        self._contact = discretise_dof(m, self.bs + c_plate, k_servo + K_E, h)

    def force(self):
        """Force of the plate on the tool along +Z (N): positive when pressed."""
        return max(0.0, -K_E * self.z - self.cp * self.v) if self.z < 0.0 else 0.0

    def step(self, z_command):
        for _ in range(self.n):
            a11, a12, a21, a22, b1, b2, *_ = self._contact if self.z < 0.0 else self._free
            u = self.ks * z_command
            self.z, self.v = a11 * self.z + a12 * self.v + b1 * u, a21 * self.z + a22 * self.v + b2 * u


def test_step_response_static_gain_and_sign():
    c = PositionImpedanceController(ImpedanceParams(2.0, 8.0, 200.0), T)
    x_o = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0])
    wrench = np.array([0.0, 0.0, 50.0, 0.0, 0.0, -4.0])  # the plate pushes the tool up (+Z)
    wn, z = 10.0, 0.2
    wd = wn * math.sqrt(1 - z * z)
    for n in range(1, 300):
        x_c = c.step(x_o, wrench)
        t = n * T
        shape = 1 - math.exp(-z * wn * t) * (math.cos(wd * t) + z / math.sqrt(1 - z * z) * math.sin(wd * t))
        assert x_c[2] == pytest.approx(0.3 + 50.0 / 200.0 * shape, abs=1e-12)
        assert x_c[5] == pytest.approx(-4.0 / 200.0 * shape, abs=1e-12)
    assert x_c[2] - 0.3 == pytest.approx(50.0 / 200.0, rel=1e-4)  # static gain 1/K, away from the plate
    assert x_c[0] == 0.1 and x_c[1] == 0.2  # no force, no adjustment
    with pytest.raises(ValueError):
        x_c[0] = 1.0  # the returned command is read-only
    c.reset()
    assert np.all(c.x_a == 0.0)


def _approach_and_press(steps=700, noise=0.0, seed=0, estimate=False):
    plant = ServoOnPlate()
    ctrl = PositionImpedanceController(Z_PARAMS, T)
    rate = RateCommand([0.1, 0.1, 0.1, 0.1, 0.1, 0.1], T, initial_position=[0, 0, plant.z, 0, 0, 0])
    target = ForceTarget("Z", 0.0, F_D, K_Z, T, press_direction=-1)
    est = StiffnessEstimator(K_Z, T)
    rng = np.random.default_rng(seed)
    down = np.array([0.0, 0.0, -0.5 * INCH, 0.0, 0.0, 0.0])  # the thesis's 0.5 in/s toward the plate
    wrench = np.zeros(6)
    forces = []
    for n in range(steps):
        t = n * T
        wrench[2] = plant.force() + noise * rng.standard_normal()
        if estimate:
            rep = est.update(target.nominal_force, target.pressing_force(wrench))
            if rep.state is EstimatorState.ESTIMATED:
                target.set_k_e(rep.k_e)
        rate.command(t, down)
        target.step()
        rate.set_bounds("Z", *target.bounds())
        xv = rate.step(t)
        x_c = ctrl.step(xv.position, wrench)
        plant.step(x_c[2])
        forces.append(plant.force())
    return np.array(forces), target


def test_closed_loop_steady_force_is_fd_over_one_plus_alpha():
    forces, target = _approach_and_press()
    contact = int(np.argmax(forces > 0.0))
    assert 3.0 < contact * T < 6.0  # free motion first, then contact
    steady = forces[-50:].mean() / LBF
    # thesis 4.4.1: 20 lbf / 1.02 = 19.608 lbf (measured 19.599); the servo adds 1 % compliance in series
    assert steady == pytest.approx(20.0 / (1 + ALPHA), abs=0.05)
    assert forces[-50:].std() / LBF < 0.01
    assert target.setpoint == pytest.approx(-F_D / K_Z)
    # an impact peak at contact, then settling within 1.5 s to 5 %
    assert forces.max() > 2 * F_D
    settled = np.flatnonzero(np.abs(forces - forces[-1]) > 0.05 * forces[-1])
    assert (settled[-1] - contact) * T < 1.5


def test_closed_loop_with_the_estimate_gives_fd():
    forces, target = _approach_and_press(steps=1200, noise=0.3, estimate=True)
    # the arm's servo (100 K_E) is in series with the plate: the estimator sees both, 1 % softer
    assert target.k_e == pytest.approx(K_E, rel=0.05)
    assert forces[-50:].mean() / LBF == pytest.approx(20.0, abs=0.7)  # thesis: 20.02 lbf
