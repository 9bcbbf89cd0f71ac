import json
import math

import pytest
from telemetry_source import demo_snapshot

from titan_driver.wire import payloads
from titan_driver.wire.snapshot import DOF_NAMES, JOINT_NAMES


def test_header_splits_stamp_into_sec_and_nanosec():
    hdr = payloads.header(1_700_000_000.25, "tool")
    assert hdr == {"stamp": {"sec": 1_700_000_000, "nanosec": 250_000_000}, "frame_id": "tool"}
    assert payloads.stamp_seconds(hdr) == pytest.approx(1_700_000_000.25, abs=1e-9)


def test_joints_is_a_joint_state_in_joint_order():
    snap = demo_snapshot()
    p = payloads.joints_payload(snap)
    assert p["name"] == list(JOINT_NAMES)
    assert p["position"] == snap.joint_position
    assert p["velocity"] == snap.joint_velocity
    assert p["effort"] == snap.joint_effort
    assert p["header"]["stamp"]["sec"] == 1_700_000_000


def test_wrench_is_in_the_tool_frame():
    p = payloads.wrench_payload(demo_snapshot())
    assert p["header"]["frame_id"] == "tool"
    assert p["wrench"]["force"] == {"x": 1.5, "y": -0.8, "z": -40.0}
    assert p["wrench"]["torque"]["x"] == 0.2


def test_pose_is_in_the_base_frame_with_quaternion_and_rpy():
    p = payloads.pose_payload(demo_snapshot())
    assert p["header"]["frame_id"] == "base"
    assert p["pose"]["position"] == {"x": 1.2, "y": 0.1, "z": 0.35}
    q = p["pose"]["orientation"]
    assert math.hypot(q["x"], q["y"], q["z"], q["w"]) == pytest.approx(1.0, abs=1e-6)
    assert p["rpy"]["yaw"] == 0.1


def test_fma_has_one_entry_per_dof():
    snap = demo_snapshot()
    snap.fma_tripped[2] = True
    snap.fma_action[2] = "accommodate"
    p = payloads.fma_payload(snap)
    assert [d["dof"] for d in p["dofs"]] == list(DOF_NAMES)
    z = p["dofs"][2]
    assert z == {"dof": "z", "threshold": 88.96, "value": -40.0, "tripped": True, "action": "accommodate"}


def test_status_carries_loop_statistics_and_limits():
    p = payloads.status_payload(demo_snapshot())
    assert p["mode"] == "position_impedance"
    assert p["loop"] == {"rate_hz": 500.0, "deadline_misses": 3, "worst_cycle_s": 0.0012}
    assert p["bus_load"] == 0.31
    assert p["joint_limits"]["upper"][1] == 1.745
    assert p["nodes"]["jr3"] == "operational"
    assert p["rejected"] == {"crc": 12, "counter": 3, "implausible": 1, "suspicious": 0}
    assert p["valves_held"] is False


def test_non_finite_values_become_null_not_an_encoding_error():
    snap = demo_snapshot()
    snap.force[0] = float("nan")
    snap.joint_position[3] = float("inf")
    data = payloads.encode(payloads.wrench_payload(snap))
    assert json.loads(data)["wrench"]["force"]["x"] is None
    assert payloads.joints_payload(snap)["position"][3] is None


def test_encoding_is_compact_json():
    data = payloads.encode({"a": [1, 2], "b": {"c": 1.5}})
    assert data == b'{"a":[1,2],"b":{"c":1.5}}'


def test_event_payload_has_stamp_and_kind():
    p = payloads.event_payload(10.5, "fma_trip", dof="z", value=95.0)
    assert p == {"stamp": {"sec": 10, "nanosec": 500_000_000}, "kind": "fma_trip", "dof": "z", "value": 95.0}
