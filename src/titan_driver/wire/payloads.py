"""Pure builders: snapshot -> dict in ROS 2 message shapes, and a fast JSON encoder.

Kept free of zenoh so every payload can be checked in a unit test.
"""

from __future__ import annotations

import json
import math
from typing import Any

from titan_driver.wire.snapshot import DOF_NAMES, JOINT_NAMES, StationSnapshot

_ENCODER = json.JSONEncoder(separators=(",", ":"), ensure_ascii=True, allow_nan=False)
_JOINT_NAMES = list(JOINT_NAMES)


def encode(payload: dict[str, Any]) -> bytes:
    """Compact JSON; NaN and infinity are refused (JSON has no such numbers) -> use :func:`finite`."""
    return _ENCODER.encode(payload).encode()


def decode(data: bytes | str) -> dict[str, Any]:
    return json.loads(data)


def finite(value: float) -> float | None:
    """A non-finite float becomes null, so one bad sensor value does not kill a topic."""
    return value if math.isfinite(value) else None


def _clean(values: list[float]) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in values]


def header(stamp: float, frame_id: str) -> dict[str, Any]:
    """ROS 2 std_msgs/Header: stamp split into sec and nanosec."""
    sec = math.floor(stamp)
    nanosec = min(round((stamp - sec) * 1e9), 999_999_999)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}


def stamp_seconds(hdr: dict[str, Any]) -> float:
    """Inverse of :func:`header` for the stamp."""
    return hdr["stamp"]["sec"] + hdr["stamp"]["nanosec"] * 1e-9


def xyz(v: list[float]) -> dict[str, float | None]:
    return {"x": finite(v[0]), "y": finite(v[1]), "z": finite(v[2])}


def joints_payload(s: StationSnapshot) -> dict[str, Any]:
    """sensor_msgs/JointState."""
    return joint_state_payload(s.stamp, s.joint_position, s.joint_velocity, s.joint_effort)


def joint_state_payload(
    stamp: float, position: list[float], velocity: list[float], effort: list[float]
) -> dict[str, Any]:
    """sensor_msgs/JointState from the numbers themselves: the telemetry side sends it before it builds the
    rest of the snapshot (the joints' stamp -> receipt is what an operator feels)."""
    return {
        "header": header(stamp, "base"),
        "name": _JOINT_NAMES,
        "position": _clean(position),
        "velocity": _clean(velocity),
        "effort": _clean(effort),
    }


def wrench_payload(s: StationSnapshot) -> dict[str, Any]:
    """geometry_msgs/WrenchStamped in the tool frame (tool weight removed), plus the raw JR3 reading."""
    return {
        "header": header(s.stamp, "tool"),
        "wrench": {"force": xyz(s.force), "torque": xyz(s.torque)},
        "raw": {"force": xyz(s.raw_force), "torque": xyz(s.raw_torque)},
    }


def pose_payload(s: StationSnapshot) -> dict[str, Any]:
    """geometry_msgs/PoseStamped in the base frame, plus roll/pitch/yaw for people."""
    q = s.orientation
    return {
        "header": header(s.stamp, "base"),
        "pose": {
            "position": xyz(s.position),
            "orientation": {"x": finite(q[0]), "y": finite(q[1]), "z": finite(q[2]), "w": finite(q[3])},
        },
        "rpy": {"roll": finite(s.rpy[0]), "pitch": finite(s.rpy[1]), "yaw": finite(s.rpy[2])},
    }


def fma_payload(s: StationSnapshot) -> dict[str, Any]:
    """Per Cartesian DOF: threshold, present value (N or N m), tripped, the action taken."""
    return {
        "header": header(s.stamp, "base"),
        "dofs": [
            {
                "dof": DOF_NAMES[i],
                "threshold": finite(s.fma_threshold[i]),
                "value": finite(s.fma_value[i]),
                "tripped": bool(s.fma_tripped[i]),
                "action": s.fma_action[i],
            }
            for i in range(6)
        ],
    }


def status_payload(s: StationSnapshot) -> dict[str, Any]:
    """Mode, bus nodes, JR3, faults, loop statistics and bus load."""
    return {
        "header": header(s.stamp, "base"),
        "mode": s.mode,
        "modes": list(s.modes),
        "frozen": s.frozen,
        "nodes": dict(s.nodes),
        "jr3": s.jr3_state,
        "faults": list(s.faults),
        "loop": {
            "rate_hz": finite(s.loop_rate_hz),
            "deadline_misses": int(s.deadline_misses),
            "worst_cycle_s": finite(s.worst_cycle_s),
        },
        "bus_load": finite(s.bus_load),
        "rejected": {k: int(v) for k, v in s.frames_rejected.items()},
        "valves_held": s.valves_held,
        "limits": dict(s.operator_limits),
        "console_present": s.console_present,
        "joint_limits": {
            "name": _JOINT_NAMES,
            "lower": _clean(s.joint_lower),
            "upper": _clean(s.joint_upper),
        },
    }


def event_payload(stamp: float, kind: str, **fields: Any) -> dict[str, Any]:
    """An event: ``{"stamp": ..., "kind": ..., <fields>}``; fields must be JSON-able."""
    return {"stamp": header(stamp, "")["stamp"], "kind": kind, **fields}


FAST_BUILDERS = {
    "joints": joints_payload,
    "wrench": wrench_payload,
    "pose": pose_payload,
    "fma": fma_payload,
}
