"""Reduced rigid-body dynamics of the Titan II (the thesis's model, section 4.4).

"The mass of each link is a point mass located at the mid-point of the links" (thesis 4.4.1), plus
a constant reflected actuator (rotor) inertia per joint that also stands in for the links' own
rotational inertias, which point masses lack. The equation of motion is

    H(q) q'' = tau + J(q)^T f_ext - G(q)

with tau the actuator torques, f_ext the wrench [F; M] (N, N m) the environment applies at the
tool point in the base frame, and G = ``gravity_torque(q)`` = dV/dq the torque that holds the arm
still against gravity (g = 9.80665 m/s^2 along base -z). Coriolis and centrifugal terms are
neglected: hydraulic joints move slowly (tenths of rad/s), where they are orders of magnitude
below gravity and the inertial terms. Joint friction belongs to the actuator model, not here.

Point masses (``LINK_NAMES`` order) and where they sit (rows of ``TitanKinematics.joint_origins``):

    shoulder_assembly  waist turret and shoulder housing   mid-point of rows 1-2, moved by joint 1
    upper_arm          shoulder to elbow                    mid-point of rows 2-3, joints 1-2
    forearm            elbow to wrist pitch                 mid-point of rows 3-4, joints 1-3
    wrist              wrist pitch to wrist-yaw centre      mid-point of rows 4-5, joints 1-4
    tool               wrist yaw/rotate, JR3, roller        mid-point of rows 5-6, joints 1-5
    payload            held at the tool point               row 6, joints 1-6

The default masses sum to 79.38 kg (the arm's 175 lb, appendix A); their split is our estimate.
"""

from __future__ import annotations

import math

import numpy as np

from titan_driver.arm.kinematics import TitanKinematics, matrix_6x6
from titan_driver.errors import ConfigError, KinematicsError

GRAVITY = 9.80665
"""Standard gravity (m/s^2), acting along base -z."""

LINK_NAMES: tuple[str, ...] = ("shoulder_assembly", "upper_arm", "forearm", "wrist", "tool")

DEFAULT_LINK_MASSES: tuple[float, ...] = (23.0, 23.0, 18.0, 9.0, 6.38)
"""kg, in ``LINK_NAMES`` order; sum 79.38 kg = 175 lb."""

DEFAULT_ROTOR_INERTIA: tuple[float, ...] = (1.0, 1.0, 0.5, 0.1, 0.05, 0.02)
"""kg m^2 per joint: reflected actuator inertia plus the links' own inertia about the joint axis."""

# Point i (links, then payload): the two joint_origins rows it is the mid-point of, and how many
# joints (from the waist) move it.
_ENDS_A = np.array([1, 2, 3, 4, 5, 6])
_ENDS_B = np.array([2, 3, 4, 5, 6, 6])
_MOVED_BY = np.array([1, 2, 3, 4, 5, 6])
_MASK = (np.arange(6)[None, :] < _MOVED_BY[:, None]).astype(float)  # (point, joint)
_AXIS_ROWS = np.array([1, 2, 3, 4, 5, 5])


def _vector(name: str, values: object, n: int, positive: bool) -> np.ndarray:
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'"{name}" must be {n} numbers, got {values!r}') from exc
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f'"{name}" must be {n} finite numbers, got {values!r}')
    if positive and not np.all(arr > 0.0):
        raise ConfigError(f'"{name}" must all be > 0 (they keep the mass matrix positive definite), got {values!r}')
    if not np.all(arr >= 0.0):
        raise ConfigError(f'"{name}" must all be >= 0, got {values!r}')
    return arr


class TitanDynamics:
    """Mass matrix and gravity torque of the point-mass Titan II model."""

    def __init__(
        self,
        kinematics: TitanKinematics | None = None,
        link_masses: object = DEFAULT_LINK_MASSES,
        payload_mass: float = 0.0,
        rotor_inertia: object = DEFAULT_ROTOR_INERTIA,
    ) -> None:
        self.kinematics = kinematics if kinematics is not None else TitanKinematics()
        self.link_masses = _vector("link_masses", link_masses, len(LINK_NAMES), positive=False)
        self.rotor_inertia = _vector("rotor_inertia", rotor_inertia, 6, positive=True)
        self._rotor_t = self.rotor_inertia.tolist()
        self.payload_mass = payload_mass

    @property
    def payload_mass(self) -> float:
        """Mass held at the tool point (kg); may be changed between calls."""
        return self._payload

    @payload_mass.setter
    def payload_mass(self, value: float) -> None:
        if not isinstance(value, int | float) or not math.isfinite(value) or value < 0.0:
            raise ConfigError(f'"payload_mass" must be a finite number of kg >= 0, got {value!r}')
        self._payload = float(value)
        self._masses = np.append(self.link_masses, self._payload)
        self._masses_t = self._masses.tolist()

    @property
    def total_mass(self) -> float:
        """Links plus payload (kg)."""
        return float(np.sum(self._masses))

    def point_masses(self, q: object) -> tuple[np.ndarray, np.ndarray]:
        """``(positions (6, 3), masses (6,))`` of the link mid-points and the payload, base frame."""
        pts = self.kinematics.joint_origins(q)
        return 0.5 * (pts[_ENDS_A] + pts[_ENDS_B]), self._masses.copy()

    def _terms(self, q: object) -> tuple[np.ndarray, np.ndarray]:
        """H(q) and G(q) in closed form from suffix sums over the point masses.

        Both are independent of the waist angle, so they are built in arm-plane coordinates
        (r radial, y normal to the plane, z up). The point Jacobian columns there are: waist
        (-y, r, 0); pitch joint a at (r_a, z_a): (-(z - z_a), 0, r - r_a); wrist yaw, for a point t
        beyond the wrist-yaw centre on the approach axis: t (-s5 c234, c5, -s5 s234); wrist rotate 0.
        Pitch-pitch entries sum m (p - P_a).(p - P_b) over the points both joints move, which is
        S2 - (P_a + P_b).S1 + S0 P_a.P_b with suffix sums S0 = sum m, S1 = sum m p, S2 = sum m |p|^2.
        """
        _, _, c234, s234, c5, s5, _, _, r2, z2, r3, z3, r4, z4, r5, z5, r6, y6, z6 = self.kinematics._chain(q)
        m0, m1, m2, m3, m4, m5 = self._masses_t
        l4 = self.kinematics.geometry.tool_length
        # Written out term by term (plain floats, the per-cycle call), in the order of the sums above.
        # In-plane points (r, z) of upper arm, forearm, wrist, tool mid-point and payload.
        pr0, pr1, pr2, pr3, pr4 = 0.5 * (r2 + r3), 0.5 * (r3 + r4), 0.5 * (r4 + r5), 0.5 * (r5 + r6), r6
        pz0, pz1, pz2, pz3, pz4 = 0.5 * (z2 + z3), 0.5 * (z3 + z4), 0.5 * (z4 + z5), 0.5 * (z5 + z6), z6
        # Suffix sums over points k..4 for k = 2 (wrist on), 1 (forearm on), 0 (upper arm on). The products m pr
        # are kept: h00 below is a sum of (m pr) pr, the same products (a common subexpression, bit for bit).
        mpr0, mpr1, mpr2, mpr3, mpr4 = m1 * pr0, m2 * pr1, m3 * pr2, m4 * pr3, m5 * pr4
        a0 = m5
        a_r = mpr4
        a_z = m5 * pz4
        a2 = m5 * (pr4 * pr4 + pz4 * pz4)
        a0 += m4
        a_r += mpr3
        a_z += m4 * pz3
        a2 += m4 * (pr3 * pr3 + pz3 * pz3)
        s0_2 = a0 = a0 + m3
        sr_2 = a_r = a_r + mpr2
        sz_2 = a_z = a_z + m3 * pz2
        s2_2 = a2 = a2 + m3 * (pr2 * pr2 + pz2 * pz2)
        s0_1 = a0 = a0 + m2
        sr_1 = a_r = a_r + mpr1
        sz_1 = a_z = a_z + m2 * pz1
        s2_1 = a2 = a2 + m2 * (pr1 * pr1 + pz1 * pz1)
        s0_0 = a0 + m1
        sr_0 = a_r + mpr0
        sz_0 = a_z + m1 * pz0
        s2_0 = a2 + m1 * (pr0 * pr0 + pz0 * pz0)
        # Pitch-pitch block (joints a, b = 1..3 at (r2, z2), (r3, z3), (r4, z4)); sums over points >= b.
        h11 = s2_0 - (r2 + r2) * sr_0 - (z2 + z2) * sz_0 + s0_0 * (r2 * r2 + z2 * z2)
        h12 = s2_1 - (r2 + r3) * sr_1 - (z2 + z3) * sz_1 + s0_1 * (r2 * r3 + z2 * z3)
        h13 = s2_2 - (r2 + r4) * sr_2 - (z2 + z4) * sz_2 + s0_2 * (r2 * r4 + z2 * z4)
        h22 = s2_1 - (r3 + r3) * sr_1 - (z3 + z3) * sz_1 + s0_1 * (r3 * r3 + z3 * z3)
        h23 = s2_2 - (r3 + r4) * sr_2 - (z3 + z4) * sz_2 + s0_2 * (r3 * r4 + z3 * z4)
        h33 = s2_2 - (r4 + r4) * sr_2 - (z4 + z4) * sz_2 + s0_2 * (r4 * r4 + z4 * z4)
        # Out-of-plane points (tool mid-point at t = l4/2, payload at t = l4): waist and wrist yaw terms.
        y4, y5, t4, t5 = 0.5 * y6, y6, 0.5 * l4, l4
        m4y4, m5y5, m4t4, m5t5 = m4 * y4, m5 * y5, m4 * t4, m5 * t5
        h00 = m0 * (0.5 * r2) ** 2
        h00 += mpr0 * pr0
        h00 += mpr1 * pr1
        h00 += mpr2 * pr2
        h00 += mpr3 * pr3
        h00 += mpr4 * pr4
        h00 += m4y4 * y4 + m5y5 * y5
        # heights of the tool mid-point (3) and the payload (4) above the pitch axes 1..3, each used twice
        dz32, dz42, dz33, dz43, dz34, dz44 = pz3 - z2, pz4 - z2, pz3 - z3, pz4 - z3, pz3 - z4, pz4 - z4
        h01 = m4y4 * dz32 + m5y5 * dz42
        h02 = m4y4 * dz33 + m5y5 * dz43
        h03 = m4y4 * dz34 + m5y5 * dz44
        h14 = s5 * (m4t4 * (dz32 * c234 - (pr3 - r2) * s234) + m5t5 * (dz42 * c234 - (pr4 - r2) * s234))
        h24 = s5 * (m4t4 * (dz33 * c234 - (pr3 - r3) * s234) + m5t5 * (dz43 * c234 - (pr4 - r3) * s234))
        h34 = s5 * (m4t4 * (dz34 * c234 - (pr3 - r4) * s234) + m5t5 * (dz44 * c234 - (pr4 - r4) * s234))
        h04 = m4t4 * (y4 * s5 * c234 + pr3 * c5) + m5t5 * (y5 * s5 * c234 + pr4 * c5)
        h44 = m4t4 * t4 + m5t5 * t5
        i0, i1, i2, i3, i4, i5 = self._rotor_t
        H = matrix_6x6(
            *(h00 + i0, h01, h02, h03, h04, 0.0),
            *(h01, h11 + i1, h12, h13, h14, 0.0),
            *(h02, h12, h22 + i2, h23, h24, 0.0),
            *(h03, h13, h23, h33 + i3, h34, 0.0),
            *(h04, h14, h24, h34, h44 + i4, 0.0),
            *(0.0, 0.0, 0.0, 0.0, 0.0, i5),
        )
        g = GRAVITY
        G = np.array(
            [
                0.0,
                g * (sr_0 - s0_0 * r2),
                g * (sr_1 - s0_1 * r3),
                g * (sr_2 - s0_2 * r4),
                -g * s5 * s234 * (m4t4 + m5t5),
                0.0,
            ]
        )
        return H, G

    def point_jacobians(self, q: object) -> np.ndarray:
        """(6, 3, 6) linear Jacobians of the point masses (``point_masses`` order), base frame."""
        kin = self.kinematics
        pts = kin.joint_origins(q)
        axes = kin.joint_axes(q)
        mids = 0.5 * (pts[_ENDS_A] + pts[_ENDS_B])
        d = mids[:, None, :] - pts[_AXIS_ROWS][None, :, :]  # (point, joint, 3)
        cross = np.cross(np.broadcast_to(axes, d.shape), d) * _MASK[:, :, None]
        return cross.transpose(0, 2, 1)

    def mass_matrix(self, q: object) -> np.ndarray:
        """(6, 6) joint-space inertia H(q) = sum m_i Jv_i^T Jv_i + diag(rotor_inertia); symmetric PD."""
        return self._terms(q)[0]

    def gravity_torque(self, q: object) -> np.ndarray:
        """(6,) joint torques (N m) that hold the arm and payload still: dV/dq."""
        return self._terms(q)[1]

    def mass_and_gravity(self, q: object) -> tuple[np.ndarray, np.ndarray]:
        """``(mass_matrix(q), gravity_torque(q))`` from one evaluation (the simulator's per-step call)."""
        return self._terms(q)

    def potential_energy(self, q: object) -> float:
        """Gravitational potential energy (J) relative to the base origin's height."""
        mids, m = self.point_masses(q)
        return GRAVITY * float(m @ mids[:, 2])

    def acceleration(self, q: object, tau: object, wrench: object | None = None) -> np.ndarray:
        """Joint accelerations (rad/s^2) under actuator torques ``tau`` and an external tool wrench."""
        H, G = self.mass_and_gravity(q)
        rhs = np.asarray(tau, dtype=float) - G
        if wrench is not None:
            rhs = rhs + self.kinematics.jacobian(q).T @ np.asarray(wrench, dtype=float)
        return np.linalg.solve(H, rhs)

    def inverse_dynamics(self, q: object, qdd: object, wrench: object | None = None) -> np.ndarray:
        """Actuator torques (N m) that give accelerations ``qdd`` under an external tool wrench."""
        H, G = self.mass_and_gravity(q)
        tau = H @ np.asarray(qdd, dtype=float) + G
        if wrench is not None:
            tau = tau - self.kinematics.jacobian(q).T @ np.asarray(wrench, dtype=float)
        return tau

    def cartesian_mass(self, q: object, singularity_threshold: float = 0.02) -> np.ndarray:
        """(6, 6) task-space inertia Lambda = J^-T H J^-1 at the tool point (base frame, [v; w]).

        Units mix: kg in the force block, kg m^2 in the moment block. Raises KinematicsError
        within ``singularity_threshold`` of a singularity, where Lambda is ill-conditioned.
        """
        kin = self.kinematics
        near = kin.near_singularity(q, singularity_threshold)
        if near:
            raise KinematicsError(f"cartesian mass undefined near a singularity: {near}")
        j_inv = np.linalg.inv(kin.jacobian(q))
        lam = j_inv.T @ self._terms(q)[0] @ j_inv
        return 0.5 * (lam + lam.T)


__all__ = [
    "DEFAULT_LINK_MASSES",
    "DEFAULT_ROTOR_INERTIA",
    "GRAVITY",
    "LINK_NAMES",
    "TitanDynamics",
]
