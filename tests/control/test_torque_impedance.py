"""Tests of torque-based impedance control: the torque law's terms, and closed loops of both laws against
a force-driven mass on the thesis's stiff plate at 50 Hz."""

import math

import numpy as np
import pytest

from titan_driver.control.force_target import ForceTarget
from titan_driver.control.impedance import ImpedanceParams, discretise_dof
from titan_driver.control.rate_command import RateCommand
from titan_driver.control.stiffness_estimator import EstimatorState, StiffnessEstimator
from titan_driver.control.torque_impedance import ContactGains, TorqueImpedanceController, TrackingGains
from titan_driver.errors import ConfigError, KinematicsError
from titan_driver.units import INCH, LBF

T = 0.02
K_E = 1.96e4 * LBF / INCH  # 3.43e6 N/m
ALPHA = 0.02
K_Z = ALPHA * K_E
F_D = 20.0 * LBF
G = 9.81
ARM_MASS = 50.0
LIMITS = [5e3] * 6


def _params(m_z, b_z):
    return ImpedanceParams(
        [m_z, m_z, m_z, 5.0, 5.0, 5.0], [b_z, b_z, b_z, 500.0, 500.0, 500.0], [K_Z] * 3 + [500.0] * 3
    )


class PointMassDynamics:
    """The model of a Cartesian point-mass 'arm' (J = I): H = m I, gravity on Z."""

    def __init__(self, m=ARM_MASS):
        self.h = np.eye(6) * m
        self.g = np.array([0.0, 0.0, m * G, 0.0, 0.0, 0.0])

    def mass_matrix(self, q):
        return self.h

    def gravity_torque(self, q):
        return self.g


class ForceDrivenMassOnPlate:
    """Test plant: a 50 kg mass driven by the commanded force along Z, under gravity, above a plate at z = 0
    (stiffness K_E, damping 2e3 N s/m). Exact integration in 1 ms sub-steps, contact switched per sub-step."""

    def __init__(self, z0=0.05, m=ARM_MASS, c_plate=2e3, substeps=20):
        self.m, self.cp, self.n = m, c_plate, substeps
        self.z, self.v = z0, 0.0
        h = T / substeps
        self._free = discretise_dof(m, 0.0, 0.0, h)
        self._contact = discretise_dof(m, c_plate, K_E, h)

    def force(self):
        return max(0.0, -K_E * self.z - self.cp * self.v) if self.z < 0.0 else 0.0

    def step(self, f_z):
        u = f_z - self.m * G
        for _ in range(self.n):
            a11, a12, a21, a22, b1, b2, *_ = self._contact if self.z < 0.0 else self._free
            self.z, self.v = a11 * self.z + a12 * self.v + b1 * u, a21 * self.z + a22 * self.v + b2 * u


def _press(ctrl, steps=700, estimate=False, disturbance=0.0):
    plant = ForceDrivenMassOnPlate()
    rate = RateCommand([0.1] * 6, T, initial_position=[0, 0, plant.z, 0, 0, 0])
    target = ForceTarget("Z", 0.0, F_D, K_Z, T, press_direction=-1)
    est = StiffnessEstimator(K_Z, T)
    down = np.array([0.0, 0.0, -0.5 * INCH, 0.0, 0.0, 0.0])
    q, jac = np.zeros(6), np.eye(6)
    x, xd, wrench = np.zeros(6), np.zeros(6), np.zeros(6)
    forces, setpoints = [], []
    for n in range(steps):
        t = n * T
        x[2], xd[2] = plant.z, plant.v
        wrench[2] = plant.force()
        if estimate:
            rep = est.update(target.nominal_force, target.pressing_force(wrench))
            if rep.state is EstimatorState.ESTIMATED:
                target.set_k_e(rep.k_e)
        rate.command(t, down)
        target.step()
        rate.set_bounds("Z", *target.bounds())
        xv = rate.step(t)
        cmd = ctrl.step(q, x, xd, jac, xv.position, xv.velocity, xv.acceleration, wrench)
        plant.step(cmd.torque[2] + disturbance)
        forces.append(plant.force())
        setpoints.append(target.setpoint)
        if not math.isfinite(plant.z) or abs(plant.z) > 1.0:
            break
    return np.array(forces), np.array(setpoints), est, target


def _controller(law="tirt_tracking", m_z=100.0, b_z=8e4):
    return TorqueImpedanceController(_params(m_z, b_z), T, PointMassDynamics(), LIMITS, law=law)


def test_gravity_compensation_and_wrench_feedforward():
    c = _controller()
    z = np.zeros(6)
    cmd = c.step(z, z, z, np.eye(6), z, z, z, z)
    np.testing.assert_allclose(cmd.torque, [0, 0, ARM_MASS * G, 0, 0, 0], atol=1e-12)  # at rest: tau = g
    # the tracking law does not cancel the measured wrench (beta = 0): below the contact thresholds it is ignored
    w = np.array([3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    cmd = c.step(z, z, z, np.eye(6), z, z, z, w)
    assert c.wrench_feedforward == 0.0 and cmd.torque[0] == pytest.approx(0.0, abs=1e-12)
    # with beta = 1 (4.6's J^T f_ext) it cancels it; with a non-trivial Jacobian the feedforward is J^T wrench
    c = TorqueImpedanceController(_params(100.0, 8e4), T, PointMassDynamics(), LIMITS, wrench_feedforward=1.0)
    cmd = c.step(z, z, z, np.eye(6), z, z, z, w)
    assert cmd.torque[0] == pytest.approx(-3.0)
    jac = np.array([[1.0, 2.0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0], [0, 0, 1.0, 0, 0, 0], *np.eye(6)[3:]])
    c.reset()
    cmd = c.step(z, z, z, jac, z, z, z, w)
    np.testing.assert_allclose(cmd.torque[:2], -(jac.T @ w)[:2], atol=1e-12)
    # the computed-torque law keeps the full feedforward by default
    assert _controller("computed_torque", m_z=1000.0).wrench_feedforward == 1.0
    with pytest.raises(ConfigError, match="wrench feedforward must be in"):
        TorqueImpedanceController(_params(1.0, 1.0), T, PointMassDynamics(), LIMITS, wrench_feedforward=2.0)


def test_tracking_law_follows_the_reference():
    c = TorqueImpedanceController(
        _params(100.0, 8e4), T, PointMassDynamics(), LIMITS, gains=TrackingGains.from_bandwidth(20.0, 1.0, 0.0)
    )
    z = np.zeros(6)
    x = np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.0])  # 1 cm off the reference along Y
    cmd = c.step(z, x, z, np.eye(6), z, z, z, z)
    assert cmd.acceleration[1] == pytest.approx(-400.0 * 0.01)  # kp (x_r - x)
    assert cmd.torque[1] == pytest.approx(ARM_MASS * -4.0)


def test_tracking_integral_places_a_third_pole_and_integrates_a_persistent_error():
    g = TrackingGains.from_bandwidth(20.0, 0.5, 4.0)
    # (s + 4)(s^2 + 20 s + 400) = s^3 + 24 s^2 + 480 s + 1600
    assert g.kd[0] == pytest.approx(24.0) and g.kp[0] == pytest.approx(480.0) and g.ki[0] == pytest.approx(1600.0)
    c = TorqueImpedanceController(_params(100.0, 8e4), T, PointMassDynamics(), LIMITS, gains=g)
    z = np.zeros(6)
    x = np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.0])
    a = [c.step(z, x, z, np.eye(6), z, z, z, z).acceleration[1] for _ in range(3)]
    # a* = -kp e - ki (n T e): grows by ki T e per period
    np.testing.assert_allclose(np.diff(a), -1600.0 * T * 0.01, rtol=1e-9)
    assert a[0] == pytest.approx(-480.0 * 0.01 - 1600.0 * T * 0.01)
    c.reset()
    assert c.step(z, z, z, np.eye(6), z, z, z, z).acceleration[1] == 0.0


def test_saturation_singularity_and_configuration_errors():
    c = _controller()
    z = np.zeros(6)
    far = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    cmd = c.step(z, z, z, np.eye(6), far, z, z, z)
    assert cmd.torque[2] == 5e3 and cmd.saturated[2] and not cmd.saturated[0]
    with pytest.raises(KinematicsError, match="Jacobian is singular"):
        c.step(z, z, z, np.zeros((6, 6)), z, z, z, z)
    with pytest.raises(ConfigError, match="target mass > 0 on every DOF; DOF X"):
        _controller("computed_torque", m_z=0.0)
    with pytest.raises(ConfigError, match="joint torque limit of elbow_pitch"):
        TorqueImpedanceController(_params(1.0, 1.0), T, PointMassDynamics(), [1, 1, 0, 1, 1, 1])
    with pytest.raises(ConfigError, match="law must be one of"):
        _controller("magic")


def test_tirt_tracking_on_the_plate_gives_fd_over_one_plus_alpha():
    forces, *_ = _press(_controller())
    assert len(forces) == 700
    contact = int(np.argmax(forces > 0.0))
    assert 3.0 < contact * T < 6.0
    assert forces[-50:].mean() / LBF == pytest.approx(20.0 / (1 + ALPHA), abs=0.05)  # thesis: 19.6 lbf
    assert forces[-50:].std() / LBF < 0.05


def test_tirt_tracking_with_the_estimate_gives_fd():
    forces, setpoints, est, target = _press(_controller(), steps=1200, estimate=True)
    assert est.k_e == pytest.approx(K_E, rel=0.05)
    assert forces[-50:].mean() / LBF == pytest.approx(20.0, abs=0.7)  # thesis: 20.02 lbf
    assert target.k_e is not None
    # the setpoint moved to the deeper placement along a ramp: no step
    assert target.setpoint == pytest.approx(-F_D * (1 / K_Z + 1 / target.k_e))
    assert np.abs(np.diff(setpoints[-900:])).max() < 0.05 * F_D / K_E


def test_contact_loop_holds_the_impedance_force_against_a_disturbance():
    # 10 N pushing down (friction, a torque-loop error): the contact integral still gives F_d / (1 + alpha)
    forces, *_ = _press(_controller(), steps=900, disturbance=-10.0)
    assert forces[-50:].mean() / LBF == pytest.approx(20.0 / (1 + ALPHA), abs=0.05)
    # a PD tracker with the wrench fed forward (no contact loop) is off by K / (Lambda Kp) = 2.2 times it
    pd = TorqueImpedanceController(
        _params(100.0, 8e4),
        T,
        PointMassDynamics(),
        LIMITS,
        gains=TrackingGains.from_bandwidth(25.0, 0.9, 0.0),
        contact=ContactGains.uniform(0.0, 0.0),
        wrench_feedforward=1.0,
    )
    forces, *_ = _press(pd, steps=900, disturbance=-10.0)
    expected = F_D / (1 + ALPHA) + 10.0 * K_Z / (ARM_MASS * 625.0) / (1 + ALPHA)
    assert forces[-50:].mean() == pytest.approx(expected, rel=0.02)


@pytest.mark.parametrize(("m_z", "b_z"), [(0.0, 2e4), (0.0, 1e5), (10.0, 5e4), (100.0, 8e4), (100.0, 2e5)])
def test_tirt_tracking_is_stable_over_a_range_of_targets(m_z, b_z):
    forces, *_ = _press(_controller(m_z=m_z, b_z=b_z), steps=900)
    assert forces[-50:].mean() / LBF == pytest.approx(20.0 / (1 + ALPHA), abs=0.1)


def test_computed_torque_needs_a_large_target_mass_on_the_plate():
    forces, *_ = _press(_controller("computed_torque", m_z=1000.0, b_z=2e4))
    assert forces[-50:].mean() / LBF == pytest.approx(20.0 / (1 + ALPHA), abs=0.1)
    # with the 100 kg target that TIRT tracking handles, the computed-torque loop diverges at 50 Hz
    forces, *_ = _press(_controller("computed_torque", m_z=100.0, b_z=8e4))
    assert len(forces) < 700 or forces[-50:].std() > 100.0


def test_after_the_contact_ends_the_contact_force_loop_gives_exactly_nothing():
    """Once every contact weight has ramped down to 0 the contact loop's output is zero, not its last value.

    It used to keep the f_c of the last cycle with a weight above 0 in the torque of every free-space cycle
    until the next contact: with a release time of 12.5 periods that weight is 0.04, 4 % of the loop's force."""
    contact = ContactGains.uniform(1.5, 20.0, release_time=12.5 * T)
    c = TorqueImpedanceController(_params(100.0, 8e4), T, PointMassDynamics(), LIMITS, contact=contact)
    forces, *_ = _press(c, steps=700)
    assert forces[-1] > 0.0 and abs(c.contact_force[2]) > 1.0  # N: pressing, the contact loop works
    z = np.zeros(6)
    for _ in range(2 * round(contact.release_time / T)):  # lifted off: no wrench, at the reference
        c.step(z, z, z, np.eye(6), z, z, z, z)
    np.testing.assert_array_equal(c.contact_force, np.zeros(6))  # what enters the torque as J^T (beta w - f_c)


def test_the_torque_limits_and_contact_thresholds_are_fixed_for_the_controllers_life():
    """The per-cycle law clips with float copies of them: a later write into the arrays fails loudly."""
    c = _controller()
    with pytest.raises(ValueError, match="read-only"):
        c.torque_limits[2] = 1e9
    with pytest.raises(ValueError, match="read-only"):
        c._tirt.detector.enter[2] = 0.0
    z = np.zeros(6)
    cmd = c.step(z, np.array([0, 0, 1.0, 0, 0, 0]), z, np.eye(6), z, z, z, z)  # 1 m off: far over the limit
    assert abs(cmd.torque[2]) == LIMITS[2] and cmd.saturated[2]
