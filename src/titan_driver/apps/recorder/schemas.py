"""One MCAP channel per telemetry topic, each with a JSON schema, so Foxglove and the mcap CLI open the file."""

from __future__ import annotations

import json
from typing import Any

_NUM = {"type": ["number", "null"]}
_NUMS = {"type": "array", "items": _NUM}
_STAMP = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}},
    "required": ["sec", "nanosec"],
}
_HEADER = {"type": "object", "properties": {"stamp": _STAMP, "frame_id": {"type": "string"}}}
_XYZ = {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM}}


def _obj(title: str, description: str, properties: dict[str, Any], required: list[str] | None = None) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required or [],
    }


SCHEMAS: dict[str, dict[str, Any]] = {
    "joints": _obj(
        "titan.JointState",
        "sensor_msgs/JointState: rad, rad/s, N m",
        {
            "header": _HEADER,
            "name": {"type": "array", "items": {"type": "string"}},
            "position": _NUMS,
            "velocity": _NUMS,
            "effort": _NUMS,
        },
        ["header", "position"],
    ),
    "wrench": _obj(
        "titan.WrenchStamped",
        "geometry_msgs/WrenchStamped in the tool frame: N, N m (raw and compensated when there is a compensation)",
        {
            "header": _HEADER,
            "wrench": {"type": "object", "properties": {"force": _XYZ, "torque": _XYZ}},
            "raw": {"type": "object"},
        },
        ["header", "wrench"],
    ),
    "pose": _obj(
        "titan.PoseStamped",
        "geometry_msgs/PoseStamped of the tool in the base frame: m, quaternion; rpy in rad",
        {"header": _HEADER, "pose": {"type": "object"}, "rpy": {"type": "object"}},
        ["header", "pose"],
    ),
    "fma": _obj(
        "titan.FmaState",
        "FMA supervisor per Cartesian DOF: threshold and value in N or N m, tripped, action",
        {"header": _HEADER, "dofs": {"type": "array", "items": {"type": "object"}}},
        ["header", "dofs"],
    ),
    "status": _obj(
        "titan.Status",
        "mode, nodes, JR3, faults, loop statistics (s), bus load (0..1), joint limits (rad)",
        {"header": _HEADER, "mode": {"type": "string"}, "loop": {"type": "object"}, "faults": {"type": "array"}},
        ["header", "mode"],
    ),
    "events": _obj(
        "titan.Event",
        "a driver event (FMA trip, fault, mode change, operator command accepted or rejected with its source, ...)",
        {"stamp": _STAMP, "kind": {"type": "string"}},
        ["kind"],
    ),
    "commands": _obj(
        "titan.OperatorCommand",
        "every operator command the driver's endpoints saw: source (console, remote), accepted, and the command",
        {
            "stamp": _STAMP,
            "source": {"type": "string"},
            "accepted": {"type": "boolean"},
            "command": {"type": "string"},
            "reason": {"type": "string"},
        },
        ["source", "accepted"],
    ),
    "config": _obj("titan.Config", "the driver's resolved configuration (SI units)", {}),
    "can": _obj(
        "titan.CanFrame",
        "a raw CAN frame as seen on the bus: timestamp (s), id, data as hex",
        {
            "timestamp": {"type": "number"},
            "id": {"type": "integer"},
            "extended": {"type": "boolean"},
            "dlc": {"type": "integer"},
            "data": {"type": "string"},
            "channel": {"type": "string"},
        },
        ["timestamp", "id", "data"],
    ),
    "recorder": _obj(
        "titan.RecorderEvent",
        "the recorder's own notes: incidents written, segments rotated, drops",
        {"kind": {"type": "string"}},
        ["kind"],
    ),
}

#: Topics recorded from zenoh (the last chunk of ``titan/<arm>/<topic>``).
TELEMETRY_TOPICS = ("joints", "wrench", "pose", "fma", "status", "events", "commands")


def schema_bytes(topic: str) -> bytes:
    return json.dumps(SCHEMAS[topic], separators=(",", ":")).encode()


def topic_of(channel_topic: str) -> str:
    """``titan/arm0/joints`` -> ``joints``."""
    return channel_topic.rsplit("/", 1)[-1]
