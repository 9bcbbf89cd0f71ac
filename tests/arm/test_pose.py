"""RPY conversion, rotation vectors, orientation error and Pose helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from titan_driver.arm.pose import (
    Pose,
    orientation_error,
    rotation_from_vector,
    rotation_to_rpy,
    rotation_vector,
    rpy_to_rotation,
)
from titan_driver.errors import KinematicsError

RNG = np.random.default_rng(20240601)


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def random_rotation() -> np.ndarray:
    q = RNG.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_rpy_is_fixed_axis_xyz() -> None:
    r, p, y = 0.3, -0.4, 1.1
    np.testing.assert_allclose(rpy_to_rotation([r, p, y]), rz(y) @ ry(p) @ rx(r), atol=1e-15)
    # roll of +90 deg carries base y onto base z
    np.testing.assert_allclose(rpy_to_rotation([math.pi / 2, 0, 0]) @ [0, 1, 0], [0, 0, 1], atol=1e-15)


def test_rpy_round_trip_random_and_ranges() -> None:
    for _ in range(200):
        R = random_rotation()
        rpy = rotation_to_rpy(R)
        assert -math.pi <= rpy[0] <= math.pi and -math.pi / 2 <= rpy[1] <= math.pi / 2
        np.testing.assert_allclose(rpy_to_rotation(rpy), R, atol=1e-12)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_rpy_at_gimbal_lock_still_reproduces_rotation(pitch: float) -> None:
    R = rpy_to_rotation([0.7, pitch, -0.2])
    rpy = rotation_to_rpy(R)
    assert rpy[0] == 0.0
    np.testing.assert_allclose(rpy_to_rotation(rpy), R, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, 2.0, math.pi - 1e-6, math.pi])
def test_rotation_vector_round_trip(angle: float) -> None:
    axis = np.array([0.36, -0.48, 0.8])
    w = axis * angle
    R = rotation_from_vector(w)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    # about its own axis the rotation is a plain rotation by angle
    np.testing.assert_allclose(R @ axis, axis, atol=1e-14)
    back = rotation_vector(R)
    np.testing.assert_allclose(np.linalg.norm(back), angle, atol=1e-8)
    np.testing.assert_allclose(rotation_from_vector(back), R, atol=1e-9)


def test_rotation_vector_random() -> None:
    for _ in range(200):
        R = random_rotation()
        w = rotation_vector(R)
        assert np.linalg.norm(w) <= math.pi + 1e-12
        np.testing.assert_allclose(rotation_from_vector(w), R, atol=1e-10)


def test_orientation_error_is_base_frame_displacement() -> None:
    Ra = random_rotation()
    e = np.array([0.01, -0.02, 0.03])
    Rd = rotation_from_vector(e) @ Ra
    np.testing.assert_allclose(orientation_error(Rd, Ra), e, atol=1e-14)
    np.testing.assert_allclose(orientation_error(Ra, Ra), 0.0, atol=1e-15)
    # a tool-down pose at roll +pi and at roll -pi is the same orientation: zero error, no wrap
    down_plus, down_minus = rpy_to_rotation([math.pi, 0, 0]), rpy_to_rotation([-math.pi, 0, 0])
    np.testing.assert_allclose(orientation_error(down_plus, down_minus), 0.0, atol=1e-15)


def test_pose_vector_round_trip_and_matrix() -> None:
    v = np.array([1.2, -0.3, 0.5, 0.2, -0.7, 2.5])
    pose = Pose.from_vector(v)
    np.testing.assert_allclose(pose.to_vector(), v, atol=1e-14)
    T = pose.as_matrix()
    np.testing.assert_allclose(T[:3, 3], v[:3])
    np.testing.assert_allclose(T[:3, :3], rpy_to_rotation(v[3:]))
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_pose_input_errors() -> None:
    with pytest.raises(KinematicsError, match="6 finite numbers"):
        Pose.from_vector([1, 2, 3])
    with pytest.raises(KinematicsError, match="proper rotation"):
        Pose(np.zeros(3), 2.0 * np.eye(3)).validate()
    with pytest.raises(KinematicsError, match="proper rotation"):
        Pose(np.zeros(3), -np.eye(3)).validate()  # a reflection
    with pytest.raises(KinematicsError, match="position"):
        Pose(np.array([0.0, math.inf, 0.0]), np.eye(3)).validate()
