"""Forward, differential and inverse kinematics of the Titan II."""

from __future__ import annotations

import math

import numpy as np
import pytest

from titan_driver.arm.geometry import READY_Q, ArmGeometry, JointLimits
from titan_driver.arm.kinematics import JOINT_AXIS_ROWS, TitanKinematics
from titan_driver.arm.pose import Pose, orientation_error, rotation_from_vector
from titan_driver.errors import KinematicsError

KIN = TitanKinematics()
G = KIN.geometry
LIM = KIN.limits


def random_configs(n: int, seed: int, min_measure: float = 0.0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(LIM.lower, LIM.upper)
        if min(KIN.singularity_measures(q)) > min_measure:
            out.append(q)
    return out


def poe_forward(q: np.ndarray, g: ArmGeometry = G) -> tuple[np.ndarray, np.ndarray]:
    """An independent FK: product of exponentials from the axes and tool frame at q = 0."""
    h = g.base_height
    xs = np.cumsum([0.0, g.shoulder_offset, g.upper_arm, g.forearm, g.wrist_link])
    axes = [(0, 0, 1), (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, 0, 1), (1, 0, 0)]
    points = [(0, 0, 0), (xs[1], 0, h), (xs[2], 0, h), (xs[3], 0, h), (xs[4], 0, h), (xs[4], 0, h)]
    R = np.eye(3)
    p = np.zeros(3)
    for w, c, angle in zip(axes, points, q, strict=True):
        Ri = rotation_from_vector(np.array(w, float) * angle)
        pi = np.array(c, float) - Ri @ np.array(c, float)
        p = p + R @ pi
        R = R @ Ri
    R0 = np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0]], float)  # tool x = +z, y = -y, z = +x at q = 0
    p0 = np.array([g.reach, 0.0, h])
    return R @ p0 + p, R @ R0


# -- forward ---------------------------------------------------------------------------------------


def test_zero_configuration_is_full_horizontal_extension() -> None:
    pose = KIN.forward(np.zeros(6))
    np.testing.assert_allclose(pose.position, [G.reach, 0.0, G.base_height], atol=1e-15)
    np.testing.assert_allclose(pose.rotation[:, 2], [1, 0, 0], atol=1e-15)  # approach along +x
    np.testing.assert_allclose(pose.rotation[:, 0], [0, 0, 1], atol=1e-15)  # tool x up
    np.testing.assert_allclose(pose.rotation[:, 1], [0, -1, 0], atol=1e-15)


def test_waist_quarter_turn_points_the_arm_along_y() -> None:
    q = np.zeros(6)
    q[0] = math.pi / 2
    pose = KIN.forward(q)
    np.testing.assert_allclose(pose.position, [0.0, G.reach, G.base_height], atol=1e-15)
    np.testing.assert_allclose(pose.rotation[:, 2], [0, 1, 0], atol=1e-15)


def test_positive_pitch_raises_and_positive_wrist_yaw_turns_left() -> None:
    q = np.zeros(6)
    q[1] = 0.1
    assert KIN.forward(q).position[2] > G.base_height + 0.1
    q = np.zeros(6)
    q[4] = 0.2
    pose = KIN.forward(q)
    assert pose.position[1] == pytest.approx(G.tool_length * math.sin(0.2), abs=1e-15)
    assert pose.rotation[1, 2] == pytest.approx(math.sin(0.2), abs=1e-15)


def test_ready_pose_points_the_tool_straight_down() -> None:
    pose = KIN.forward(READY_Q)
    q2, q23 = READY_Q[1], READY_Q[1] + READY_Q[2]
    x = G.shoulder_offset + G.upper_arm * math.cos(q2) + G.forearm * math.cos(q23)
    z = G.base_height + G.upper_arm * math.sin(q2) + G.forearm * math.sin(q23) - G.wrist_link - G.tool_length
    np.testing.assert_allclose(pose.position, [x, 0.0, z], atol=1e-14)
    np.testing.assert_allclose(pose.rotation, np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    assert 1.1 < x < 1.3 and 0.4 < z < 0.6  # "about 1.2 m in front, about 0.5 m up"
    assert min(KIN.singularity_measures(READY_Q)) > 0.5


def test_forward_matches_product_of_exponentials() -> None:
    for q in random_configs(100, seed=1):
        p, R = poe_forward(q)
        pose = KIN.forward(q)
        np.testing.assert_allclose(pose.position, p, atol=1e-13)
        np.testing.assert_allclose(pose.rotation, R, atol=1e-13)


def test_forward_with_other_geometry() -> None:
    g = ArmGeometry(base_height=0.5, shoulder_offset=0.0, upper_arm=1.0, forearm=0.8, wrist_link=0.2, tool_length=0.0)
    kin = TitanKinematics(g)
    for q in random_configs(20, seed=2):
        p, R = poe_forward(q, g)
        np.testing.assert_allclose(kin.forward(q).position, p, atol=1e-13)
        np.testing.assert_allclose(kin.forward(q).rotation, R, atol=1e-13)


def test_forward_rejects_bad_joint_vectors() -> None:
    with pytest.raises(KinematicsError, match="shape"):
        KIN.forward(np.zeros(5))
    with pytest.raises(KinematicsError, match="non-finite"):
        KIN.jacobian(np.array([0, 0, 0, math.nan, 0, 0]))


def test_joint_origins_rows() -> None:
    for q in random_configs(20, seed=3):
        pts = KIN.joint_origins(q)
        assert pts.shape == (7, 3)
        np.testing.assert_array_equal(pts[0], [0, 0, 0])
        np.testing.assert_allclose(pts[1], [0, 0, G.base_height])
        lengths = np.linalg.norm(np.diff(pts[1:], axis=0), axis=1)
        expected = [G.shoulder_offset, G.upper_arm, G.forearm, G.wrist_link, G.tool_length]
        np.testing.assert_allclose(lengths, expected, atol=1e-13)
        np.testing.assert_allclose(pts[6], KIN.forward(q).position, atol=1e-15)


def test_joint_axes_pass_through_their_rows() -> None:
    """Turning joint i leaves every point on its axis fixed (checks JOINT_AXIS_ROWS and joint_axes)."""
    for q in random_configs(10, seed=4):
        pts, axes = KIN.joint_origins(q), KIN.joint_axes(q)
        for i, row in enumerate(JOINT_AXIS_ROWS):
            dq = np.zeros(6)
            dq[i] = 0.3
            p_after = KIN.joint_origins(q + dq)
            # the axis point of joint i and everything before it stays put
            np.testing.assert_allclose(p_after[: row + 1], pts[: row + 1], atol=1e-13)
            # the tool point turns about that axis: its distance along the axis is kept
            d0 = (pts[6] - pts[row]) @ axes[i]
            d1 = (p_after[6] - pts[row]) @ axes[i]
            assert d1 == pytest.approx(d0, abs=1e-12)


# -- Jacobian --------------------------------------------------------------------------------------


def numeric_jacobian(q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    J = np.zeros((6, 6))
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        a, b = KIN.forward(q + dq), KIN.forward(q - dq)
        J[:3, j] = (a.position - b.position) / (2 * eps)
        J[3:, j] = orientation_error(a.rotation, b.rotation) / (2 * eps)
    return J


def test_jacobian_matches_finite_differences() -> None:
    for q in random_configs(100, seed=5):
        np.testing.assert_allclose(KIN.jacobian(q), numeric_jacobian(q), atol=1e-6)


def test_forward_jacobian_matches_separate_calls() -> None:
    q = random_configs(1, seed=6)[0]
    pose, J = KIN.forward_jacobian(q)
    np.testing.assert_array_equal(J, KIN.jacobian(q))
    np.testing.assert_array_equal(pose.position, KIN.forward(q).position)
    np.testing.assert_array_equal(pose.rotation, KIN.forward(q).rotation)


def test_manipulability_closed_form_matches_det() -> None:
    for q in random_configs(50, seed=7):
        J = KIN.jacobian(q)
        assert KIN.manipulability(q) == pytest.approx(math.sqrt(np.linalg.det(J @ J.T)), rel=1e-9)


def config_with_centre_on_waist_axis() -> np.ndarray:
    q2, q3 = math.radians(95.0), math.radians(-5.0)  # forearm vertical
    r_needed = -(G.shoulder_offset + G.upper_arm * math.cos(q2))
    q4 = math.acos(r_needed / G.wrist_link) - (q2 + q3)
    return np.array([0.4, q2, q3, q4, 0.3, 0.2])


SINGULAR = [
    ("waist axis", config_with_centre_on_waist_axis()),
    ("fully stretched", np.array([0.2, 0.3, 0.0, -0.4, 0.1, 0.5])),
    ("wrist yaw at +-90", np.array([0.2, 0.6, -0.9, 0.1, math.pi / 2, 0.5])),
]


@pytest.mark.parametrize(("name", "q"), SINGULAR)
def test_singular_configurations_are_detected(name: str, q: np.ndarray) -> None:
    assert KIN.manipulability(q) < 1e-12
    assert abs(np.linalg.det(KIN.jacobian(q))) < 1e-12
    msg = KIN.near_singularity(q, 0.05)
    assert msg is not None and name in msg
    # a little away from it the measure grows and the helper stays quiet at a tiny threshold
    assert KIN.near_singularity(READY_Q, 0.05) is None


def test_singularity_measures_at_ready() -> None:
    m = KIN.singularity_measures(READY_Q)
    centre = KIN.joint_origins(READY_Q)[5]
    np.testing.assert_allclose(
        m, [math.hypot(centre[0], centre[1]) / G.reach, abs(math.sin(READY_Q[2])), math.cos(READY_Q[4])]
    )


# -- inverse ---------------------------------------------------------------------------------------


def test_inverse_round_trip_random() -> None:
    for q in random_configs(300, seed=8, min_measure=0.01):
        pose = KIN.forward(q)
        q_ik = KIN.inverse(pose, q_seed=q)
        assert LIM.contains(q_ik)
        back = KIN.forward(q_ik)
        assert np.linalg.norm(back.position - pose.position) < 1e-9
        assert np.linalg.norm(orientation_error(pose.rotation, back.rotation)) < 1e-9
        # seeded at q itself, the solver returns q (its branch)
        np.testing.assert_allclose(q_ik, q, atol=1e-9)


def test_inverse_branches_follow_the_seed() -> None:
    multi = 0
    for q in random_configs(200, seed=9, min_measure=0.01):
        pose = KIN.forward(q)
        sols = KIN.inverse_solutions(pose)
        assert any(np.allclose(s, q, atol=1e-9) for s in sols)
        for s in sols:
            back = KIN.forward(s)
            assert np.linalg.norm(back.position - pose.position) < 1e-9
            assert np.linalg.norm(orientation_error(pose.rotation, back.rotation)) < 1e-9
            np.testing.assert_allclose(KIN.inverse(pose, q_seed=s + 0.01), s, atol=1e-9)
        if len(sols) > 1:
            multi += 1
            elbows = {math.copysign(1.0, s[2]) for s in sols}
            assert len(elbows) == 2 or len({round(s[0], 6) for s in sols}) == 2
    assert multi > 20  # the branch choice was exercised


def test_inverse_default_seed_is_ready() -> None:
    np.testing.assert_allclose(KIN.inverse(KIN.forward(READY_Q)), READY_Q, atol=1e-12)


def test_inverse_of_a_pose_vector() -> None:
    target = Pose.from_vector([1.0, 0.4, 0.3, math.pi, 0.1, 0.2])
    q = KIN.inverse(target)
    back = KIN.forward(q)
    np.testing.assert_allclose(back.position, target.position, atol=1e-12)
    assert np.linalg.norm(orientation_error(target.rotation, back.rotation)) < 1e-12


def horizontal_pose(x: float) -> Pose:
    """Tool point at (x, 0, shoulder height), approach along +x, q = 0 orientation."""
    return Pose(np.array([x, 0.0, G.base_height]), KIN.forward(np.zeros(6)).rotation)


def test_error_out_of_reach_gives_distance_and_reach() -> None:
    x = 2.3
    wrist_pitch_dist = x - G.tool_length - G.wrist_link - G.shoulder_offset
    with pytest.raises(KinematicsError) as err:
        KIN.inverse(horizontal_pose(x))
    msg = str(err.value)
    assert "out of reach" in msg
    assert f"{wrist_pitch_dist:.3f} m from the shoulder axis" in msg
    assert f"{G.upper_arm + G.forearm:.3f} m" in msg
    assert f"full reach {G.reach:.3f} m" in msg
    assert f"tool point {x:.3f} m" in msg


def test_error_too_close_to_the_shoulder() -> None:
    x = G.shoulder_offset + 0.02 + G.wrist_link + G.tool_length  # wrist pitch axis 2 cm from the shoulder
    with pytest.raises(KinematicsError, match=r"out of reach.*0\.020 m from the shoulder axis, less than"):
        KIN.inverse(horizontal_pose(x))


def test_error_elbow_limit_names_joint_and_angle() -> None:
    d = 0.3  # wrist pitch axis 0.3 m from the shoulder: the elbow must fold past 135 deg
    elbow = math.degrees(math.acos((d * d - G.upper_arm**2 - G.forearm**2) / (2 * G.upper_arm * G.forearm)))
    assert elbow > 135.0
    x = G.shoulder_offset + d + G.wrist_link + G.tool_length
    with pytest.raises(KinematicsError) as err:
        KIN.inverse(horizontal_pose(x))
    msg = str(err.value)
    assert "elbow_pitch" in msg and f"{elbow:.2f} deg" in msg and "[-135.0, 135.0] deg" in msg


def test_error_wrist_rotate_limit() -> None:
    q = READY_Q.copy()
    q[5] = math.radians(150.0)
    with pytest.raises(KinematicsError) as err:
        KIN.inverse(KIN.forward(q))
    msg = str(err.value)
    assert "wrist_rotate = 150.00 deg, beyond its limit [-135.0, 135.0] deg" in msg
    # the same pose with a wider roll range is solved exactly
    wide = JointLimits(upper=np.append(LIM.upper[:5], math.radians(170.0)))
    np.testing.assert_allclose(TitanKinematics(limits=wide).inverse(KIN.forward(q)), q, atol=1e-12)


def test_error_singularity_wrist_yaw() -> None:
    centre = np.array([1.0, 0.0, 0.8])
    a = np.array([0.0, 1.0, 0.0])  # approach normal to the arm plane (the x-z plane)
    R = np.column_stack([[0.0, 0.0, 1.0], np.cross(a, [0.0, 0.0, 1.0]), a])
    with pytest.raises(KinematicsError, match=r"singularity: wrist yaw at \+90\.00 deg"):
        KIN.inverse(Pose(centre + G.tool_length * a, R))


def test_error_singularity_centre_on_waist_axis() -> None:
    q = config_with_centre_on_waist_axis()
    with pytest.raises(KinematicsError, match=r"singularity: the wrist-yaw centre is 0\.0000 m from the waist"):
        KIN.inverse(KIN.forward(q))


def test_error_singularity_fully_stretched() -> None:
    q = np.array([0.2, 0.3, 0.0, -0.4, 0.1, 0.5])
    with pytest.raises(KinematicsError, match="singularity: arm fully stretched"):
        KIN.inverse(KIN.forward(q))
    # just bent enough it solves, and the threshold is the caller's to set
    q[2] = -0.01
    np.testing.assert_allclose(KIN.inverse(KIN.forward(q), q_seed=q), q, atol=1e-9)
    with pytest.raises(KinematicsError, match="fully stretched"):
        KIN.inverse(KIN.forward(q), singularity_threshold=0.05)


def test_inverse_rejects_bad_pose_and_seed() -> None:
    with pytest.raises(KinematicsError, match="proper rotation"):
        KIN.inverse(Pose(np.array([1.0, 0.0, 0.5]), np.ones((3, 3))))
    with pytest.raises(KinematicsError, match="shape"):
        KIN.inverse(KIN.forward(READY_Q), q_seed=[0.0, 1.0])
