"""The simulated device and the driver as two processes on real SocketCAN vcan0, in lockstep.

One station serves the whole module, as an operator's session would go: start-up, a joint move,
pressing on the plate, garbage on the bus, and last the simulator killed and restarted. Starting
Python processes is what costs most inside the VM, so the scenario shares them; the tests run in
file order and each says what it relies on. Every assertion is on lockstep (simulated) time or on
counts; the wall-clock bounds are safety nets for a slow VM.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tests.hil.helpers import (
    Process,
    ProcessGroup,
    driver_argv,
    events,
    read_json,
    sim_argv,
    wait_for,
    write_overlay,
)
from titan_driver.arm import JOINT_NAMES, READY_Q, TitanKinematics

pytestmark = pytest.mark.hil

HEARTBEAT_TIMEOUT = 0.3  # config/arm.yaml
JR3_RESOLUTION = 11.8 / 16 * 4.4482216152605  # 11.8 oz in N
FIRST_TARGET = {"shoulder_pitch": 65.0, "elbow_pitch": -70.0}  # lifts the tool 0.16 m, clear of the plate


@dataclass
class HilStation:
    spawn: ProcessGroup
    channel: str
    overlay: Path
    sim: Process
    driver: Process
    sim_report: Path
    driver_report: Path
    press_q: np.ndarray

    def status(self) -> dict:
        return read_json(self.driver_report) or {}

    def events(self) -> list[dict]:
        return events(self.driver.read_log())


def _moves(targets: dict[str, float]) -> str:
    return ",".join(f"{name}={deg:.9f}" for name, deg in targets.items())


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[HilStation]:
    tmp = tmp_path_factory.mktemp("hil-station")
    spawn_module = ProcessGroup(tmp)
    kin = TitanKinematics()
    ready = kin.forward(READY_Q)
    plate_z = float(ready.position[2] - 0.002)  # 2 mm below the ready tool point
    overlay = write_overlay(tmp / "plate.yaml", {"sim": {"plate": {"point": [1.2, 0.0, plate_z]}}})
    press = kin.forward(READY_Q)
    press.position[2] = plate_z - 0.00005  # 50 um into the plate: about 100 N on the stiff plate
    press_q = kin.inverse(press, READY_Q)
    sim_report, driver_report = tmp / "sim.json", tmp / "driver.json"
    first = _moves(FIRST_TARGET)
    back = _moves({name: math.degrees(v) for name, v in zip(JOINT_NAMES, READY_Q, strict=True)})
    # From the ready pose, 2 mm above the plate, a short move presses the tool in gently.
    press_move = _moves({name: math.degrees(v) for name, v in zip(JOINT_NAMES, press_q, strict=True)})
    driver = spawn_module(
        driver_argv("vcan0", "--config", str(overlay), "--duration", "3600", "--pause", "1.0",
                    "--move", first, "--move", back, "--move", press_move, "--report", str(driver_report)),
        name="driver",
    )  # fmt: skip
    # The sim powers on after the driver is on the bus, so that the driver sees the boot-up messages.
    wait_for(lambda: "titan driver: listening on" in driver.read_log(), what="the driver to open the bus")
    sim = spawn_module(sim_argv("vcan0", "--config", str(overlay), "--report", str(sim_report)), name="sim")
    try:
        yield HilStation(spawn_module, "vcan0", overlay, sim, driver, sim_report, driver_report, press_q)
    finally:
        spawn_module.stop_all()
        print(spawn_module.logs())  # shown with the failing test's output (junit system-out)


def test_start_up_boot_nmt_operational(station: HilStation) -> None:
    wait_for(lambda: station.status().get("mode") in ("hold", "joint"), what="the driver to be ready")
    log = station.events()
    assert sum(1 for e in log if e["kind"] == "node_boot") == 3
    assert {e["node"] for e in log if e["kind"] == "node_state" and e["state"] == "operational"} == {1, 2, 3}
    assert any(e["kind"] == "jr3_ready" for e in log)
    ready = next(e for e in log if e["kind"] == "mode" and e["new"] == "hold")
    boot = next(e for e in log if e["kind"] == "node_boot")
    assert ready["stamp"] - boot["stamp"] < 0.5, "start-up took more than 0.5 s of bus time after boot-up"


def test_joint_move_reaches_its_target(station: HilStation) -> None:
    settled = wait_for(lambda: [e for e in station.events() if e["kind"] == "move_settled"], what="the first move")
    assert settled[0]["within_tolerance"], settled[0]
    assert settled[0]["error_max"] < 1e-3
    assert settled[0]["settle_time"] < 1.0
    accepted = [e for e in station.events() if e["kind"] == "command_accepted" and e["command"] == "move_joints"]
    target = np.array(READY_Q)
    target[1], target[2] = math.radians(FIRST_TARGET["shoulder_pitch"]), math.radians(FIRST_TARGET["elbow_pitch"])
    assert np.allclose(accepted[0]["target"], target, atol=1e-6)
    drops = station.status()["bus"]["drops"]
    assert drops.get("counter out of sequence", 0) == 0 and drops.get("E2E CRC or length wrong", 0) == 0


def test_jr3_reads_the_plate_force_within_its_resolution(station: HilStation) -> None:
    """The readings in light contact (30..500 N), matched by JR3 frame counter with the sim's true force.

    Pressing harder, the JR3's cross-coupling (up to 1 % of full scale per full scale) grows beyond the
    resolution; the valve-controlled joints keep building force against the plate, so the light-contact
    readings come first.
    """

    def light_contact() -> list[dict]:
        recent = station.status().get("recent_wrench", [])
        return [r for r in recent if 30.0 < abs(r["force"][2]) < 500.0]

    readings = wait_for(lambda: len(found := light_contact()) >= 5 and found, what="5 readings in light contact")
    last = readings[-1]["counter"]
    truth = wait_for(
        lambda: (t := read_json(station.sim_report)) and any(h["jr3_counter"] == last for h in t["history"]) and t,
        what="the simulator's record of the same SYNC",
    )
    true_by_counter = {h["jr3_counter"]: h["wrench_tool"] for h in truth["history"] if h["jr3_counter"] is not None}
    matched = [(r, true_by_counter[r["counter"]]) for r in readings if r["counter"] in true_by_counter]
    assert len(matched) >= 3, "the simulator's history does not cover the readings"
    for reading, true in matched:
        measured, true_force = np.array(reading["force"]), np.array(true[:3])
        assert np.all(np.abs(measured - true_force) <= JR3_RESOLUTION), (reading["counter"], measured, true_force)


def send_garbage(channel: str, rounds: int) -> None:
    """Garbage from a third process (this test's own): unknown IDs, wrong lengths, a bad state, odd frames."""
    import can

    frames = [can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False) for i in (0x123, 0x555, 0x7FF, 0x6A1)]
    frames += [can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False)]  # wrong length: E2E
    frames += [can.Message(arbitration_id=0x608, data=b"\x01\x02", is_extended_id=False)]  # wrong length
    frames += [can.Message(arbitration_id=0x701, data=b"\x42", is_extended_id=False)]  # no such NMT state
    frames += [can.Message(arbitration_id=0x1ABCDEF, data=bytes(4), is_extended_id=True)]  # extended ID
    frames += [can.Message(arbitration_id=0x182, is_remote_frame=True, dlc=8, is_extended_id=False)]
    with can.Bus(interface="socketcan", channel=channel) as bus:
        for _ in range(rounds):
            for frame in frames:
                bus.send(frame)
                time.sleep(0.002)


def test_garbage_frames_are_counted_and_dropped_while_the_loop_goes_on(station: HilStation) -> None:
    before = station.status()
    send_garbage(station.channel, 20)
    cycles = station.status()["loop"]["cycles"]
    after = wait_for(lambda: (s := station.status()) and s["loop"]["cycles"] > cycles + 20 and s, what="the loop")
    drops, old = after["bus"]["drops"], before["bus"]["drops"]

    def new(reason: str) -> int:
        return drops.get(reason, 0) - old.get(reason, 0)

    # socketcan's kernel filters pass only the IDs the driver subscribed to: unknown and extended IDs
    # never reach it; what does reach it malformed is counted and dropped.
    assert new("unknown ID") == 0
    assert new("extended ID") == 0
    assert new("wrong length") >= 20  # the JR3's
    assert new("E2E CRC or length wrong") >= 20  # the servo processor's: length and CRC checked together
    assert new("suspicious frame") >= 20  # the heartbeat with no such state
    assert new("remote frame") >= 20
    assert after["mode"] in ("hold", "joint"), after
    moved = np.abs(np.array(after["joints"]["position"]) - np.array(before["joints"]["position"]))
    assert moved.max() < 1e-4, f"the arm moved by {moved} rad"


def test_sim_killed_heartbeat_loss_detected_then_driver_reinitialises(station: HilStation) -> None:
    station.sim.popen.kill()  # the simulated arm dies without a word
    station.sim.wait(10)
    wait_for(lambda: station.status().get("mode") == "fault", what="the fault")
    lost = [e for e in station.events() if e["kind"] == "heartbeat_lost"]
    assert lost, "no heartbeat_lost event"
    assert all(e["silent_for"] <= 3 * HEARTBEAT_TIMEOUT for e in lost), lost
    station.spawn(sim_argv(station.channel, "--config", str(station.overlay)), name="sim-restarted")
    wait_for(lambda: station.status().get("mode") == "frozen", what="re-initialisation")
    log = station.events()
    assert [e for e in log if e["kind"] == "node_boot" and e["boots"] == 2]
    assert [e for e in log if e["kind"] == "jr3_ready" and e["initialisations"] == 2]
    assert any(e["kind"] == "recovered" for e in log)
