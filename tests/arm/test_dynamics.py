"""Point-mass dynamics: mass matrix, gravity torque, Cartesian mass, forward/inverse dynamics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from titan_driver.arm.dynamics import GRAVITY, LINK_NAMES, TitanDynamics
from titan_driver.arm.geometry import READY_Q
from titan_driver.arm.kinematics import TitanKinematics
from titan_driver.errors import ConfigError, KinematicsError

KIN = TitanKinematics()
G = KIN.geometry
DYN = TitanDynamics(KIN, payload_mass=12.0)
LB = 0.45359237


def random_configs(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(KIN.limits.lower, KIN.limits.upper) for _ in range(n)]


def fd_point_jacobians(dyn: TitanDynamics, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """(point, 3, joint) by central differences of the point-mass positions."""
    out = np.zeros((6, 3, 6))
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        out[:, :, j] = (dyn.point_masses(q + dq)[0] - dyn.point_masses(q - dq)[0]) / (2 * eps)
    return out


def test_default_masses_are_the_arms_175_lb() -> None:
    dyn = TitanDynamics(KIN)
    assert len(dyn.link_masses) == len(LINK_NAMES) == 5
    assert dyn.total_mass == pytest.approx(175.0 * LB, abs=0.05)
    assert DYN.total_mass == pytest.approx(dyn.total_mass + 12.0)


def test_point_masses_sit_at_link_midpoints() -> None:
    q = random_configs(1, seed=1)[0]
    pts = KIN.joint_origins(q)
    mids, m = DYN.point_masses(q)
    np.testing.assert_allclose(mids[1], 0.5 * (pts[2] + pts[3]))  # upper arm
    np.testing.assert_allclose(mids[4], 0.5 * (pts[5] + pts[6]))  # tool
    np.testing.assert_allclose(mids[5], pts[6])  # payload at the tool point
    assert m[5] == 12.0


def test_mass_matrix_matches_finite_difference_kinematics() -> None:
    for q in random_configs(30, seed=2):
        jv = fd_point_jacobians(DYN, q)
        _, m = DYN.point_masses(q)
        expected = np.einsum("p,pcj,pck->jk", m, jv, jv) + np.diag(DYN.rotor_inertia)
        H = DYN.mass_matrix(q)
        np.testing.assert_allclose(H, expected, atol=1e-6)
        np.testing.assert_allclose(DYN.point_jacobians(q), jv, atol=1e-7)


def test_mass_matrix_symmetric_positive_definite() -> None:
    for q in random_configs(100, seed=3):
        H = DYN.mass_matrix(q)
        np.testing.assert_array_equal(H, H.T)
        assert np.linalg.eigvalsh(H).min() >= DYN.rotor_inertia.min() * (1 - 1e-12)


def test_mass_matrix_independent_of_waist_angle() -> None:
    q = random_configs(1, seed=4)[0]
    q2 = q.copy()
    q2[0] += 1.0
    np.testing.assert_allclose(DYN.mass_matrix(q2), DYN.mass_matrix(q), atol=1e-12)


def test_gravity_torque_is_gradient_of_potential_energy() -> None:
    eps = 1e-6
    for q in random_configs(50, seed=5):
        grad = np.zeros(6)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            grad[j] = (DYN.potential_energy(q + dq) - DYN.potential_energy(q - dq)) / (2 * eps)
        np.testing.assert_allclose(DYN.gravity_torque(q), grad, atol=1e-6)


def test_gravity_torque_at_full_extension_by_hand() -> None:
    dyn = TitanDynamics(KIN, payload_mass=5.0)
    _, m_up, m_fo, m_wr, m_to = dyn.link_masses
    a = G.upper_arm
    b = a + G.forearm
    c = b + G.wrist_link
    d = c + G.tool_length
    # lever arms from the shoulder axis of each mid-point (and the payload at the tool point)
    shoulder = m_up * a / 2 + m_fo * (a + b) / 2 + m_wr * (b + c) / 2 + m_to * (c + d) / 2 + 5.0 * d
    elbow = m_fo * (b - a) / 2 + m_wr * ((b + c) / 2 - a) + m_to * ((c + d) / 2 - a) + 5.0 * (d - a)
    tau = dyn.gravity_torque(np.zeros(6))
    np.testing.assert_allclose(tau[1], GRAVITY * shoulder, rtol=1e-12)
    np.testing.assert_allclose(tau[2], GRAVITY * elbow, rtol=1e-12)
    assert tau[0] == 0.0 and tau[5] == 0.0
    # the payload adds m g times its lever at the shoulder
    tau_no = TitanDynamics(KIN).gravity_torque(np.zeros(6))
    assert tau[1] - tau_no[1] == pytest.approx(5.0 * GRAVITY * (G.reach - G.shoulder_offset), rel=1e-12)


def test_gravity_at_ready_pointing_down() -> None:
    tau = DYN.gravity_torque(READY_Q)
    # wrist link and tool hang straight down below the wrist pitch axis: no wrist pitch torque
    assert tau[3] == pytest.approx(0.0, abs=1e-12)
    assert tau[1] > 0 and tau[2] > 0  # the shoulder and elbow hold the arm up


def test_static_hold_and_external_wrench() -> None:
    for q in random_configs(10, seed=6):
        np.testing.assert_allclose(DYN.acceleration(q, DYN.gravity_torque(q)), 0.0, atol=1e-10)
        wrench = np.array([10.0, -20.0, 89.0, 1.0, 2.0, -3.0])  # pushing on the tool
        tau = DYN.gravity_torque(q) - KIN.jacobian(q).T @ wrench
        np.testing.assert_allclose(DYN.acceleration(q, tau, wrench), 0.0, atol=1e-9)


def test_inverse_dynamics_inverts_acceleration() -> None:
    rng = np.random.default_rng(7)
    for q in random_configs(10, seed=8):
        qdd = rng.normal(size=6)
        wrench = rng.normal(size=6) * 50
        tau = DYN.inverse_dynamics(q, qdd, wrench)
        np.testing.assert_allclose(DYN.acceleration(q, tau, wrench), qdd, atol=1e-9)


def test_cartesian_mass() -> None:
    q = READY_Q
    J = KIN.jacobian(q)
    H = DYN.mass_matrix(q)
    lam = DYN.cartesian_mass(q)
    np.testing.assert_allclose(lam, np.linalg.inv(J @ np.linalg.solve(H, J.T)), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(lam, lam.T)
    assert np.linalg.eigvalsh(lam).min() > 0
    # a force f at the tool gives the tool point acceleration Lambda^-1 f (no gravity, at rest)
    f = np.array([0.0, 0.0, 100.0, 0.0, 0.0, 0.0])
    qdd = DYN.acceleration(q, DYN.gravity_torque(q), f)
    np.testing.assert_allclose(J @ qdd, np.linalg.solve(lam, f), rtol=1e-9)


def test_cartesian_mass_raises_near_singularity() -> None:
    q = np.array([0.2, 0.3, 0.005, -0.4, 0.1, 0.5])
    with pytest.raises(KinematicsError, match=r"cartesian mass.*fully stretched"):
        DYN.cartesian_mass(q)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"link_masses": [1.0, 2.0]}, "link_masses"),
        ({"link_masses": [1.0, 2.0, -3.0, 4.0, 5.0]}, "link_masses"),
        ({"rotor_inertia": [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]}, "rotor_inertia"),
        ({"payload_mass": -1.0}, "payload_mass"),
        ({"payload_mass": math.nan}, "payload_mass"),
    ],
)
def test_bad_parameters_name_themselves(kwargs: dict, name: str) -> None:
    with pytest.raises(ConfigError, match=name):
        TitanDynamics(KIN, **kwargs)


def test_payload_can_change() -> None:
    dyn = TitanDynamics(KIN)
    before = dyn.mass_matrix(np.zeros(6))[0, 0]
    dyn.payload_mass = 10.0
    after = dyn.mass_matrix(np.zeros(6))[0, 0]
    assert after - before == pytest.approx(10.0 * G.reach**2, rel=1e-12)
