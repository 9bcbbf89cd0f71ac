"""The simulated device and the driver as two processes on real SocketCAN vcan0, in lockstep."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.hil.helpers import SLOW, driver_argv, events, read_json, sim_argv, wait_for, write_overlay
from titan_driver.arm import READY_Q, TitanKinematics

pytestmark = pytest.mark.hil


def test_start_up_and_joint_move_reach_target(spawn, can_channel: str, tmp_path: Path) -> None:
    """Boot-up, NMT start, operational; a joint move ends within 1 mrad of its target."""
    report = tmp_path / "driver.json"
    spawn(sim_argv(can_channel), name="sim")
    driver = spawn(
        driver_argv(
            can_channel,
            "--duration",
            "3",
            "--move",
            "shoulder_pitch=50",
            "--move",
            "elbow_pitch=-70",
            "--report",
            str(report),
        ),
        name="driver",
    )
    assert driver.wait(SLOW) == 0, driver.read_log()
    log = events(driver.read_log())
    kinds = [e["kind"] for e in log]
    assert sum(1 for e in log if e["kind"] == "node_boot") == 2
    assert {e["node"] for e in log if e["kind"] == "node_state" and e["state"] == "operational"} == {1, 2}
    assert "jr3_ready" in kinds
    ready = next(e for e in log if e["kind"] == "mode" and e["new"] == "hold")
    assert ready["stamp"] < 0.5, "start-up took more than 0.5 s of bus time"
    assert "move_done" in kinds
    status = read_json(report)
    assert status is not None
    q = np.array(status["joints"]["position"])
    target = np.array(READY_Q)
    target[1], target[2] = math.radians(50), math.radians(-70)
    assert np.max(np.abs(q - target)) < 1e-3, f"joint error {np.degrees(q - target)} deg"
    assert status["loop"]["cycles"] == 150
    assert status["bus"]["drops"].get("counter jump", 0) == 0


def test_jr3_reads_the_plate_force_within_its_resolution(spawn, can_channel: str, tmp_path: Path) -> None:
    kin = TitanKinematics()
    ready = kin.forward(READY_Q)
    plate_z = float(ready.position[2] - 0.002)
    overlay = write_overlay(tmp_path / "plate.yaml", {"sim": {"plate": {"point": [1.2, 0.0, plate_z]}}})
    pose = kin.forward(READY_Q)
    pose.position[2] = plate_z - 0.00005  # command 50 um into the plate: about 100 N
    q = kin.inverse(pose, READY_Q)
    moves = [
        a
        for name, v in zip(("waist_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch"), q[:4], strict=True)
        for a in ("--move", f"{name}={math.degrees(v):.9f}")
    ]
    truth_path, report = tmp_path / "sim.json", tmp_path / "driver.json"
    sim = spawn(sim_argv(can_channel, "--config", str(overlay), "--report", str(truth_path)), name="sim")
    driver = spawn(
        driver_argv(
            can_channel, "--config", str(overlay), "--duration", "3", *moves, "--report", str(report)
        ),
        name="driver",
    )
    assert driver.wait(SLOW) == 0, driver.read_log()
    sim.stop()
    truth, status = read_json(truth_path), read_json(report)
    assert truth is not None and status is not None
    true_force = np.array(truth["contact_wrench_tool"][:3])
    measured = np.array(status["wrench"]["force"])
    assert abs(true_force[2]) > 30.0, f"the arm is not pressing on the plate: {true_force} N"
    resolution = 11.8 / 16 * 4.4482216152605  # 11.8 oz in N
    assert np.all(np.abs(measured - true_force) <= resolution), (measured, true_force)


def test_heartbeat_loss_detected_and_driver_reinitialises(spawn, can_channel: str, tmp_path: Path) -> None:
    report = tmp_path / "driver.json"
    sim = spawn(sim_argv(can_channel), name="sim")
    driver = spawn(driver_argv(can_channel, "--duration", "60", "--report", str(report)), name="driver")
    wait_for(lambda: (read_json(report) or {}).get("mode") == "hold", what="the driver to be ready")
    sim.popen.kill()  # the simulated arm dies without a word
    sim.wait(10)
    wait_for(lambda: (read_json(report) or {}).get("mode") == "fault", what="the fault")
    lost = [e for e in events(driver.read_log()) if e["kind"] == "heartbeat_lost"]
    assert lost, "no heartbeat_lost event"
    timeout = 0.3
    assert all(e["silent_for"] <= 3 * timeout for e in lost), lost
    spawn(sim_argv(can_channel), name="sim-restarted")
    wait_for(lambda: (read_json(report) or {}).get("mode") == "frozen", what="re-initialisation")
    log = events(driver.read_log())
    assert [e for e in log if e["kind"] == "node_boot" and e["boots"] == 2]
    assert [e for e in log if e["kind"] == "jr3_ready" and e["initialisations"] == 2]
    assert any(e["kind"] == "recovered" for e in log)
    driver.stop()


GARBAGE_SCRIPT = r"""
import can, sys, time
bus = can.Bus(interface="socketcan", channel=sys.argv[1])
frames = []
frames += [can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False) for i in (0x123, 0x555, 0x7FF, 0x6A1)]
frames += [can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False)]   # wrong length
frames += [can.Message(arbitration_id=0x608, data=b"\x01\x02", is_extended_id=False)]       # wrong length
frames += [can.Message(arbitration_id=0x701, data=b"\x42", is_extended_id=False)]           # bad NMT state
frames += [can.Message(arbitration_id=0x1ABCDEF, data=bytes(4), is_extended_id=True)]       # extended ID
frames += [can.Message(arbitration_id=0x182, is_remote_frame=True, dlc=8, is_extended_id=False)]
for _ in range(int(sys.argv[2])):
    for f in frames:
        bus.send(f)
        time.sleep(0.002)
bus.shutdown()
"""


def test_garbage_frames_are_counted_and_dropped_while_the_loop_goes_on(
    spawn, can_channel: str, tmp_path: Path
) -> None:
    report = tmp_path / "driver.json"
    spawn(sim_argv(can_channel), name="sim")
    driver = spawn(driver_argv(can_channel, "--duration", "60", "--report", str(report)), name="driver")
    before = wait_for(lambda: (s := read_json(report)) and s.get("mode") == "hold" and s, what="ready")
    garbage = spawn([sys.executable, "-c", GARBAGE_SCRIPT, can_channel, "20"], name="garbage")
    assert garbage.wait(SLOW) == 0, garbage.read_log()
    cycles_after_garbage = (read_json(report) or {})["loop"]["cycles"]
    after = wait_for(
        lambda: (s := read_json(report)) and s["loop"]["cycles"] > cycles_after_garbage + 20 and s,
        what="the loop to go on",
    )
    drops = after["bus"]["drops"]
    assert drops.get("unknown ID", 0) >= 4 * 20
    assert drops.get("wrong length", 0) >= 2 * 20
    assert drops.get("value out of range", 0) >= 20
    assert drops.get("extended ID", 0) >= 20
    assert drops.get("remote frame", 0) >= 20
    assert after["mode"] == "hold", after
    moved = np.abs(np.array(after["joints"]["position"]) - np.array(before["joints"]["position"]))
    assert moved.max() < 1e-4, f"the arm moved by {moved} rad"
    driver.stop()
