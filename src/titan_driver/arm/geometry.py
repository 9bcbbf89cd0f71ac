"""Titan II link lengths, joint limits and the named configurations.

Conventions (shared by the whole arm layer):

- Base frame (REP 103): origin on the waist axis at the base mounting plane, z up, x forward
  (the arm's direction at waist_yaw = 0), y to the left.
- Joint order everywhere: ``JOINT_NAMES``. Angles in rad; 0 is every link horizontal along base +x.
- Positive waist_yaw turns the arm from +x toward +y (about base +z). Positive shoulder, elbow and
  wrist pitch raise the distal link (rotation about the arm plane's -y axis). Positive wrist_yaw
  turns the approach axis toward the arm plane's +y. Positive wrist_rotate is right-handed about
  the approach axis.
- Lengths in metres, measured between joint axes (see ``ArmGeometry``).

The numbers follow the thesis appendix A (reach 76.3 in = 1.94 m, ranges 270/120/270/180/180/270
deg); the split of the reach into links is our estimate, not a manufacturer's drawing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from titan_driver.errors import ConfigError, KinematicsError

JOINT_NAMES: tuple[str, ...] = (
    "waist_yaw",
    "shoulder_pitch",
    "elbow_pitch",
    "wrist_pitch",
    "wrist_yaw",
    "wrist_rotate",
)
"""Joint order used in every joint-space array."""

CARTESIAN_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
"""Cartesian DOF order used in every task-space array (base frame)."""

N_JOINTS = 6


@dataclass(frozen=True)
class ArmGeometry:
    """Distances between joint axes, in metres.

    At q = 0 the chain is a horizontal line along base +x at height ``base_height``:
    waist axis --shoulder_offset-- shoulder --upper_arm-- elbow --forearm-- wrist pitch
    --wrist_link-- wrist-yaw centre --tool_length-- tool point (JR3 sensing point / roller).
    """

    base_height: float = 0.35
    """Height of the shoulder axis above the base origin."""
    shoulder_offset: float = 0.15
    """Horizontal distance from the waist axis to the shoulder axis."""
    upper_arm: float = 0.75
    """Shoulder axis to elbow axis."""
    forearm: float = 0.70
    """Elbow axis to wrist pitch axis."""
    wrist_link: float = 0.12
    """Wrist pitch axis to the wrist-yaw centre (where the wrist yaw and rotate axes cross)."""
    tool_length: float = 0.22
    """Wrist-yaw centre to the tool point, along the approach axis."""

    def __post_init__(self) -> None:
        for name in ("base_height", "shoulder_offset", "upper_arm", "forearm", "wrist_link", "tool_length"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(f'arm geometry "{name}" must be a finite number of metres, got {value!r}')
            positive = name in ("upper_arm", "forearm")
            if value < 0.0 or (positive and value == 0.0):
                need = "> 0" if positive else ">= 0"
                raise ConfigError(f'arm geometry "{name}" must be {need} m, got {value!r}')

    @property
    def reach(self) -> float:
        """Horizontal reach of the tool point from the waist axis at full extension (m)."""
        return self.shoulder_offset + self.upper_arm + self.forearm + self.wrist_link + self.tool_length


def _default_lower() -> np.ndarray:
    return np.radians([-135.0, -20.0, -135.0, -90.0, -90.0, -135.0])


def _default_upper() -> np.ndarray:
    return np.radians([135.0, 100.0, 135.0, 90.0, 90.0, 135.0])


@dataclass
class JointLimits:
    """Joint position limits in rad, in ``JOINT_NAMES`` order (thesis appendix A ranges)."""

    lower: np.ndarray = field(default_factory=_default_lower)
    upper: np.ndarray = field(default_factory=_default_upper)

    def __post_init__(self) -> None:
        self.lower = np.array(self.lower, dtype=float)
        self.upper = np.array(self.upper, dtype=float)
        for label, arr in (("lower", self.lower), ("upper", self.upper)):
            if arr.shape != (N_JOINTS,) or not np.all(np.isfinite(arr)):
                raise ConfigError(f"joint limits {label!r} must be {N_JOINTS} finite angles in rad, got {arr!r}")
        bad = [JOINT_NAMES[i] for i in range(N_JOINTS) if not self.lower[i] < self.upper[i]]
        if bad:
            raise ConfigError(f"joint limits: lower must be below upper for {', '.join(bad)}")

    def contains(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True when every joint of ``q`` lies within [lower - tol, upper + tol]."""
        q = as_joint_vector(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` with each joint clipped into its range (a new array)."""
        return np.clip(as_joint_vector(q), self.lower, self.upper)

    def violations(self, q: np.ndarray, tol: float = 0.0) -> list[str]:
        """One readable line per joint of ``q`` outside its range (empty when within limits)."""
        q = as_joint_vector(q)
        out = []
        for i, name in enumerate(JOINT_NAMES):
            if q[i] < self.lower[i] - tol or q[i] > self.upper[i] + tol:
                out.append(
                    f"{name} = {math.degrees(q[i]):.2f} deg, beyond its limit "
                    f"[{math.degrees(self.lower[i]):.1f}, {math.degrees(self.upper[i]):.1f}] deg"
                )
        return out


def as_joint_vector(q: object) -> np.ndarray:
    """``q`` as a float array of 6 finite joint angles, or KinematicsError naming the problem."""
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise KinematicsError(f"joint vector must be {N_JOINTS} numbers, got {q!r}") from exc
    if arr.shape != (N_JOINTS,):
        raise KinematicsError(f"joint vector must have shape ({N_JOINTS},) {JOINT_NAMES}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise KinematicsError(f"joint vector has a non-finite angle: {arr!r}")
    return arr


READY_Q: np.ndarray = np.radians([0.0, 60.0, -75.0, -75.0, 0.0, 0.0])
"""The "ready" configuration the contact experiment starts from.

Tool pointing straight down (pitches sum to -90 deg), tool point at about (1.201, 0, 0.478) m,
elbow up. Far from every singularity: wrist-yaw centre 1.2 m from the waist axis, elbow bent
75 deg, wrist yaw 0. Treat as read-only (copy before changing).
"""
READY_Q.setflags(write=False)


def from_arm_config(arm: object) -> tuple[ArmGeometry, JointLimits]:
    """Geometry and joint limits from a validated ``titan_driver.config.ArmConfig``.

    One place for the mapping, so that the driver's model and the simulator's arm come from the
    configuration the same way.
    """
    g = arm.geometry  # type: ignore[attr-defined]
    joints = arm.joints  # type: ignore[attr-defined]
    geometry = ArmGeometry(g.base_height, g.shoulder_offset, g.upper_arm, g.forearm, g.wrist_link, g.tool_length)
    limits = JointLimits(np.array([j.lower for j in joints]), np.array([j.upper for j in joints]))
    return geometry, limits
