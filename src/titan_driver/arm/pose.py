"""Poses and orientation arithmetic.

- ``Pose.rotation`` is base<-tool: its columns are the tool's x, y, z axes in the base frame.
- The 6-vector form is ``[x, y, z, roll, pitch, yaw]`` with fixed-axis XYZ angles:
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (roll about base X first, then pitch about base Y, then
  yaw about base Z), the same as ROS's RPY. Angles come back with roll, yaw in (-pi, pi] and pitch
  in [-pi/2, pi/2]; at pitch = +-pi/2 roll and yaw are not unique and roll is set to 0.
- A tool pointing straight down has roll = +-pi: angle differences wrap there, so controllers
  should use ``orientation_error`` (a rotation vector) rather than subtracting RPY angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from titan_driver.errors import KinematicsError


@dataclass(slots=True)
class Pose:
    """A tool pose in the base frame: ``position`` (3,) in m, ``rotation`` (3, 3) base<-tool."""

    position: np.ndarray
    rotation: np.ndarray

    def to_vector(self) -> np.ndarray:
        """``[x, y, z, roll, pitch, yaw]`` (m, rad), fixed-axis XYZ angles."""
        out = np.empty(6)
        out[:3] = self.position
        out[3:] = rotation_to_rpy(self.rotation)
        return out

    @classmethod
    def from_vector(cls, v: object) -> Pose:
        """The pose of a ``[x, y, z, roll, pitch, yaw]`` vector (m, rad)."""
        arr = np.asarray(v, dtype=float)
        if arr.shape != (6,) or not np.all(np.isfinite(arr)):
            raise KinematicsError(f"pose vector must be 6 finite numbers [x, y, z, roll, pitch, yaw], got {v!r}")
        return cls(arr[:3].copy(), rpy_to_rotation(arr[3:]))

    def as_matrix(self) -> np.ndarray:
        """The 4x4 homogeneous transform base<-tool."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    def validate(self, tol: float = 1e-6) -> None:
        """Raise KinematicsError unless position is 3 finite numbers and rotation a proper rotation."""
        self.validated(tol)

    def validated(self, tol: float = 1e-6) -> tuple[list[float], list[list[float]]]:
        """:meth:`validate`, returning the position and the rotation's rows as floats (for the callers that
        compute on floats: the inverse kinematics, every cycle; numpy costs more than it saves on a 3x3)."""
        p = np.asarray(self.position, dtype=float)
        R = np.asarray(self.rotation, dtype=float)
        if p.shape != (3,) or not all(map(math.isfinite, pv := p.tolist())):
            raise KinematicsError(f"pose position must be 3 finite numbers (m), got {self.position!r}")
        if R.shape != (3, 3) or not all(map(math.isfinite, R.ravel().tolist())):
            raise KinematicsError(f"pose rotation must be a finite 3x3 matrix, got {self.rotation!r}")
        rows = R.tolist()
        (a, b, c), (d, e, f), (g, h, i) = rows
        # |R^T R - I| element by element (columns' dot products), the largest magnitude
        err = max(
            abs(a * a + d * d + g * g - 1.0),
            abs(b * b + e * e + h * h - 1.0),
            abs(c * c + f * f + i * i - 1.0),
            abs(a * b + d * e + g * h),
            abs(a * c + d * f + g * i),
            abs(b * c + e * f + h * i),
        )
        det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
        if not (err <= tol) or det < 0.0:
            raise KinematicsError(
                f"pose rotation is not a proper rotation matrix (|R^T R - I| = {err:.2e}, det = {det:.3f})"
            )
        return pv, rows


def rpy_to_rotation(rpy: object) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` for ``rpy = [roll, pitch, yaw]`` (rad)."""
    r, p, y = (float(a) for a in rpy)  # type: ignore[union-attr]
    cr, sr = math.cos(r), math.sin(r)
    cp, sp = math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rotation_to_rpy(R: np.ndarray) -> np.ndarray:
    """``[roll, pitch, yaw]`` (rad) of a rotation, inverse of ``rpy_to_rotation``."""
    r00, r10, r20 = float(R[0, 0]), float(R[1, 0]), float(R[2, 0])
    cp = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cp)
    if cp > 1e-9:
        roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
        yaw = math.atan2(r10, r00)
    else:  # gimbal lock: only yaw - roll (pitch = +90) or yaw + roll (pitch = -90) is defined
        roll = 0.0
        yaw = math.atan2(-float(R[0, 1]), float(R[1, 1]))
    return np.array([roll, pitch, yaw])


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector (axis * angle, angle in [0, pi]) of a rotation matrix (matrix log)."""
    if not (isinstance(R, np.ndarray) and R.shape == (3, 3)):
        return _rotation_vector_array(np.asarray(R))
    return np.array(rotation_vector_floats(R))


def rotation_vector_floats(R: np.ndarray) -> list[float]:
    """:func:`rotation_vector` of a (3, 3) array as three Python floats (the per-cycle call, which writes them
    into a longer vector: no array of its own)."""
    # Plain floats: this runs every control cycle, where numpy's per-call overhead dominates a 3x3.
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    s0, s1, s2 = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    c = 0.5 * ((r00 + r11 + r22) - 1.0)
    sn = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    angle = math.atan2(sn, c)
    if angle < 1e-6:
        f = 1.0 + angle * angle / 6.0  # theta / sin(theta) to second order
    elif c > -0.9:
        f = angle / sn
    else:
        return _rotation_vector_array(R).tolist()
    return [s0 * f, s1 * f, s2 * f]


def _rotation_vector_array(R: np.ndarray) -> np.ndarray:
    """``rotation_vector`` in numpy (any input, and the branch near pi)."""
    s = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    c = 0.5 * (float(R[0, 0] + R[1, 1] + R[2, 2]) - 1.0)
    sn = float(np.linalg.norm(s))
    angle = math.atan2(sn, c)
    if angle < 1e-6:
        return s * (1.0 + angle * angle / 6.0)  # theta / sin(theta) to second order
    if c > -0.9:
        return s * (angle / sn)
    # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
    sym = 0.5 * (R + R.T) - c * np.eye(3)  # = (1 - c) * axis axis^T
    k = int(np.argmax(np.diag(sym)))
    axis = sym[:, k] / math.sqrt(max(sym[k, k], 1e-300))
    axis /= np.linalg.norm(axis)
    if float(axis @ s) < 0.0:
        axis = -axis
    return axis * angle


def rotation_from_vector(w: object) -> np.ndarray:
    """The rotation matrix of a rotation vector (axis * angle), Rodrigues' formula (matrix exp)."""
    w = np.asarray(w, dtype=float)
    if w.shape != (3,):
        return _rotation_from_vector_array(w)
    # Plain floats (the per-cycle call): R = I + a K + b K^2 with K = [w]x, K^2 = w w^T - |w|^2 I.
    x, y, z = w.tolist()
    xx, yy, zz = x * x, y * y, z * z
    angle = math.sqrt(xx + yy + zz)
    if angle < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    bxy, bxz, byz = b * (x * y), b * (x * z), b * (y * z)
    ax, ay, az = a * x, a * y, a * z
    return np.array(  # from a flat list, reshaped: cheaper than from nested lists
        [
            *(1.0 - b * (yy + zz), bxy - az, bxz + ay),
            *(bxy + az, 1.0 - b * (xx + zz), byz - ax),
            *(bxz - ay, byz + ax, 1.0 - b * (xx + yy)),
        ]
    ).reshape(3, 3)


def _rotation_from_vector_array(w: np.ndarray) -> np.ndarray:
    """``rotation_from_vector`` in numpy, for inputs that are not a plain 3-vector."""
    angle = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-8:
        return np.eye(3) + K + 0.5 * (K @ K)
    return np.eye(3) + (math.sin(angle) / angle) * K + ((1.0 - math.cos(angle)) / angle**2) * (K @ K)


def orientation_error(R_desired: np.ndarray, R_actual: np.ndarray) -> np.ndarray:
    """Rotation vector e (base frame, rad) with ``R_desired = exp([e]x) @ R_actual``.

    It is the angular displacement that takes the actual orientation to the desired one, so a
    proportional law ``w = k * e`` (base-frame angular velocity) closes the gap. Small errors
    match the RPY differences only where the RPY rates map to base angular velocity one to one.
    """
    return rotation_vector(np.asarray(R_desired) @ np.asarray(R_actual).T)
