"""Arm layer: Titan II kinematics (forward, inverse, Jacobian), joint/Cartesian conversion, dynamics.

Conventions are in the module docstrings of ``geometry`` (frames, joint signs), ``pose`` (RPY,
orientation error), ``kinematics`` (tool frame, singularities, IK solvability) and ``dynamics``.
"""

from titan_driver.arm.dynamics import (
    DEFAULT_LINK_MASSES,
    DEFAULT_ROTOR_INERTIA,
    GRAVITY,
    LINK_NAMES,
    TitanDynamics,
)
from titan_driver.arm.geometry import (
    CARTESIAN_NAMES,
    JOINT_NAMES,
    READY_Q,
    ArmGeometry,
    JointLimits,
    from_arm_config,
)
from titan_driver.arm.kinematics import JOINT_AXIS_ROWS, SINGULARITY_NAMES, TitanKinematics
from titan_driver.arm.pose import (
    Pose,
    orientation_error,
    rotation_from_vector,
    rotation_to_rpy,
    rotation_vector,
    rotation_vector_floats,
    rpy_to_rotation,
)

__all__ = [
    "CARTESIAN_NAMES",
    "DEFAULT_LINK_MASSES",
    "DEFAULT_ROTOR_INERTIA",
    "GRAVITY",
    "JOINT_AXIS_ROWS",
    "JOINT_NAMES",
    "LINK_NAMES",
    "READY_Q",
    "SINGULARITY_NAMES",
    "ArmGeometry",
    "JointLimits",
    "Pose",
    "TitanDynamics",
    "TitanKinematics",
    "from_arm_config",
    "orientation_error",
    "rotation_from_vector",
    "rotation_to_rpy",
    "rotation_vector",
    "rotation_vector_floats",
    "rpy_to_rotation",
]
