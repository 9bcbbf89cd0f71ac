"""ArmGeometry, JointLimits, joint-vector checking and READY_Q."""

from __future__ import annotations

import math

import numpy as np
import pytest

from titan_driver.arm.geometry import JOINT_NAMES, READY_Q, ArmGeometry, JointLimits, as_joint_vector
from titan_driver.errors import ConfigError, KinematicsError

INCH = 0.0254


def test_default_reach_is_the_spec_reach() -> None:
    g = ArmGeometry()
    assert g.reach == pytest.approx(76.3 * INCH, abs=0.005)  # appendix A: 76.3 in


def test_custom_geometry_reach() -> None:
    g = ArmGeometry(shoulder_offset=0.1, upper_arm=1.0, forearm=0.9, wrist_link=0.0, tool_length=0.3)
    assert g.reach == pytest.approx(2.3, abs=1e-12)


@pytest.mark.parametrize(("field", "value"), [("upper_arm", 0.0), ("forearm", -0.1), ("tool_length", -1.0)])
def test_bad_geometry_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        ArmGeometry(**{field: value})


def test_nonfinite_geometry_is_rejected() -> None:
    with pytest.raises(ConfigError, match="base_height"):
        ArmGeometry(base_height=float("nan"))


def test_default_limits_match_appendix_a_ranges() -> None:
    lim = JointLimits()
    ranges = np.degrees(lim.upper - lim.lower)
    np.testing.assert_allclose(ranges, [270, 120, 270, 180, 180, 270], atol=1e-9)
    assert math.degrees(lim.lower[1]) == pytest.approx(-20.0)
    assert math.degrees(lim.upper[1]) == pytest.approx(100.0)


def test_contains_clip_and_violations() -> None:
    lim = JointLimits()
    inside = np.radians([10, 20, -30, 40, -50, 60])
    assert lim.contains(inside)
    assert lim.violations(inside) == []
    outside = np.radians([0, 110, 0, 0, -95, 0])
    assert not lim.contains(outside)
    clipped = lim.clip(outside)
    assert lim.contains(clipped)
    assert math.degrees(clipped[1]) == pytest.approx(100.0)
    assert math.degrees(clipped[4]) == pytest.approx(-90.0)
    assert clipped[0] == outside[0]
    viol = lim.violations(outside)
    assert len(viol) == 2
    assert "shoulder_pitch = 110.00 deg" in viol[0] and "[-20.0, 100.0]" in viol[0]
    assert "wrist_yaw = -95.00 deg" in viol[1]
    # tol widens the box
    just_over = lim.upper.copy()
    just_over[3] += 1e-10
    assert not lim.contains(just_over)
    assert lim.contains(just_over, tol=1e-9)


def test_bad_limits_name_the_joint() -> None:
    lower = np.radians([-135, -20, -135, -90, -90, -135])
    upper = lower.copy()
    upper[[0, 2, 3, 4, 5]] += 1.0
    with pytest.raises(ConfigError, match="shoulder_pitch"):
        JointLimits(lower, upper)
    with pytest.raises(ConfigError, match="6 finite angles"):
        JointLimits(lower[:5], upper[:5])


def test_as_joint_vector_rejects_bad_input() -> None:
    with pytest.raises(KinematicsError, match=r"shape \(6,\)"):
        as_joint_vector([0.0] * 5)
    with pytest.raises(KinematicsError, match="non-finite"):
        as_joint_vector([0.0, 0.0, math.nan, 0.0, 0.0, 0.0])
    with pytest.raises(KinematicsError, match="6 numbers"):
        as_joint_vector(["a"] * 6)
    np.testing.assert_array_equal(as_joint_vector((1, 2, 3, 4, 5, 6)), [1, 2, 3, 4, 5, 6])


def test_ready_q_is_read_only_and_within_limits() -> None:
    assert len(JOINT_NAMES) == READY_Q.shape[0] == 6
    assert JointLimits().contains(READY_Q)
    with pytest.raises(ValueError):
        READY_Q[0] = 1.0
    # tool pointing down: the three pitches sum to -90 deg, wrist yaw 0
    assert math.degrees(READY_Q[1] + READY_Q[2] + READY_Q[3]) == pytest.approx(-90.0)
    assert READY_Q[4] == 0.0
