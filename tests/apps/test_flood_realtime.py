"""Garbage on the bus must never move the arm, in real time: a flood on the CAN hub while the arm holds and moves.

`titan sim` and `titan driver` run as separate processes in real time (not lockstep) with the shipped
watchdog settings, on the unix-socket CAN hub as `titan demo` runs them (the emulated HIL VM is too slow
for the simulated arm in real time; its lockstep flood on vcan0 is tests/hil/test_flood_hil.py). The test
process joins the hub as a third client and floods like cangen: 100 000 frames with random IDs, lengths
and payloads, then 1 000 random payloads on each ID the driver listens to (every feedback, heartbeat and
EMCY ID of the three servo processors, the JR3's data, acknowledge and boot-up IDs): 119 000 frames, in
bursts with short pauses so that no client of the hub falls behind and the test ends by itself. (A client
that is behind loses frames at the hub, as a full SocketCAN receive queue loses them: on a loaded machine
the driver does now and then. The hub counts what it dropped for the driver's process, and the accounting
takes those as never received: at most half of a target's frames, or the flood tested too little. The
count is of hub messages, a feedback frame of the simulator's among them, so it errs on the generous side
by the few the simulator sent in that time.) A fourth client captures the driver's
position commands in candump's format; they are decoded with the project's DBC layouts and E2E check.
The setpoints must stay within 1 mrad of the hold position while holding, and no setpoint step may
differ from its neighbour by 1 mrad or more while moving under a Cartesian rate (20 Hz, as the console
sends it). The driver must stay up, its loop and its zenoh telemetry running, and its drop counters
must account for the flood frames per reason. A driver that faults or freezes because of the flood is
fail-safe and allowed, as long as the setpoints obey the bounds: the mode after is printed.
"""

from __future__ import annotations

import contextlib
import math
import random
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tests.flood_common import (
    RATE,
    SETPOINT_TOLERANCE,
    TARGETS,
    FloodResult,
    check_accounting,
    commands,
    delta,
    flood_result,
    largest_change_from_hold,
    largest_step_changes,
    operator_rate_stream,
    report_line,
    settle,
)
from tests.hil.helpers import TITAN, ProcessGroup, events, read_json, wait_for
from tests.station_fixture import free_port
from titan_driver.transport.hub import hub_stats, spawn_hub
from titan_driver.transport.unixbus import FRAME

RANDOM_FRAMES = 100_000
PER_ID = 1_000
BURST = 100  # frames sent back to back
PAUSE = 0.012  # s between bursts: ~7 000 frames/s, what the hub's clients drain without loss on 2 cores
SEED = 9

CAPTURE = """
import socket, struct, sys, time
frame = struct.Struct("<IB3x8s")
s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
s.connect(sys.argv[1])
with open(sys.argv[2], "w", buffering=1) as out:
    print("up", flush=True)
    while data := s.recv(1024):  # one hub message: one or more frames (a cycle's commands come together)
        now = time.time()
        for can_id, dlc, payload in frame.iter_unpack(data):
            if can_id & 0x7FC == 0x200:  # candump's filter 200:7FC: the position commands
                out.write(f"({now:.6f}) hub {can_id:03X}#{payload[: min(dlc, 8)].hex().upper()}\\n")
"""


@dataclass
class RealtimeStation:
    group: ProcessGroup
    hub_path: str
    report: Path
    capture: Path
    socket: Path
    endpoint: str
    driver_log: Path
    driver: subprocess.Popen[bytes]
    statuses: list[float] = field(default_factory=list)  # wall times of zenoh status samples

    def status(self) -> dict:
        return read_json(self.report) or {}


@contextlib.contextmanager
def realtime_station(tmp: Path, *, start_mode: str) -> Iterator[RealtimeStation]:
    from titan_driver.wire import ArmKeys
    from titan_driver.wire.endpoints import open_session

    hub, bus = spawn_hub()
    hub_path = bus.split(":", 1)[1]
    group = ProcessGroup(tmp)
    report, capture, sock = tmp / "driver.json", tmp / "commands.log", tmp / "run" / "titan-arm0.sock"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = None
    try:
        dump = group([sys.executable, "-c", CAPTURE, hub_path, str(capture)], name="capture")
        wait_for(lambda: "up" in dump.read_log(), timeout=20, what="the capture client on the hub")
        driver = group(
            [*TITAN, "driver", "--bus", bus, "--events", "--report", str(report), "--listen", endpoint,
             "--control-socket", str(sock), "--start-mode", start_mode, "--duration", "3600"],
            name="driver",
        )  # fmt: skip
        group([*TITAN, "sim", "--bus", bus, "--report", str(tmp / "sim.json")], name="sim")
        station = RealtimeStation(group, hub_path, report, capture, sock, endpoint, driver.log_path, driver.popen)
        wait_for(
            lambda: any(e["kind"] == "mode" and e["new"] == start_mode for e in events(driver.read_log())),
            timeout=60,
            what=f"the driver in {start_mode} mode",
        )
        session = open_session(connect=[endpoint])
        session.declare_subscriber(ArmKeys("arm0").status, lambda _s: station.statuses.append(time.monotonic()))
        wait_for(lambda: station.statuses, timeout=20, what="zenoh status samples")
        yield station
    finally:
        if session is not None:
            session.close()
        group.stop_all()
        hub.terminate()
        hub.wait(timeout=10)
        print(group.logs()[-6000:])


class Flooder:
    """A client of the hub that sends like cangen: every frame gets out (it waits while the hub is behind)."""

    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.sock.connect(path)
        self.rng = random.Random(SEED)
        self.sent = 0

    def frame(self, can_id: int | None, length: int | str) -> bytes:
        cid = self.rng.randrange(0x800) if can_id is None else can_id
        n = self.rng.randrange(9) if length == "r" else int(length)
        return FRAME.pack(cid, n, self.rng.randbytes(n).ljust(8, b"\0"))

    def send(self, count: int, can_id: int | None = None, length: int | str = "r") -> None:
        for start in range(0, count, BURST):
            for _ in range(min(BURST, count - start)):
                data = self.frame(can_id, length)
                while True:
                    try:
                        self.sock.send(data, socket.MSG_DONTWAIT)
                        break
                    except BlockingIOError:
                        time.sleep(0.001)
                self.sent += 1
            time.sleep(PAUSE)

    def close(self) -> None:
        self.sock.close()


def lost_to(station: RealtimeStation) -> int:
    """Messages the hub has dropped so far for the driver's process (its receive queue was full)."""
    return int(hub_stats(station.hub_path)["dropped_to"].get(station.driver.pid, 0))


def flood(station: RealtimeStation) -> FloodResult:
    flooder = Flooder(station.hub_path)
    try:
        before = settle(station.status)
        log_before = station.driver_log.read_text(errors="replace")
        flooder.send(RANDOM_FRAMES)
        previous = settle(station.status)
        lost_before = lost_to(station)
        per_target: dict[str, int] = {}
        lost_on_bus: dict[str, int] = {}
        for name, can_id, length in TARGETS:
            flooder.send(PER_ID, can_id, length)
            now = settle(station.status)
            per_target[name] = delta(now, previous)
            previous = now
            lost_now = lost_to(station)
            lost_on_bus[name], lost_before = lost_now - lost_before, lost_now
        new_events = events(station.driver_log.read_text(errors="replace")[len(log_before) :])
        result = flood_result(flooder.sent, before, previous, per_target, new_events)
        result.lost_on_bus = lost_on_bus
        return result
    finally:
        flooder.close()


def last_capture_stamp(capture: Path) -> float:
    lines = capture.read_text(errors="replace").splitlines()
    assert lines, "no command captured before the flood"
    return float(lines[-1].split()[0].strip("()"))


def check_alive(station: RealtimeStation, cycles_before: int) -> None:
    assert station.driver.poll() is None, "the driver process died in the flood"
    cycles = station.status()["loop"]["cycles"]
    assert cycles > cycles_before
    wait_for(lambda: station.status()["loop"]["cycles"] > cycles + 25, timeout=20, what="the loop after the flood")
    samples = len(station.statuses)
    wait_for(lambda: len(station.statuses) > samples + 2, timeout=20, what="zenoh status samples after the flood")


def test_realtime_flood_while_holding_never_moves_a_setpoint(tmp_path: Path) -> None:
    with realtime_station(tmp_path, start_mode="hold") as station:
        time.sleep(1.0)  # some commands before the flood
        cycles = station.status()["loop"]["cycles"]
        t_flood = last_capture_stamp(station.capture)
        result = flood(station)
        check_alive(station, cycles)
        mode_after = station.status().get("mode")
        worst = largest_change_from_hold(commands(station.capture), t_flood)
        report_line(
            "holding", False, result, {"largest_setpoint_change_rad": worst, "mode_after": mode_after}, tmp_path
        )
        check_accounting(result, PER_ID)
        assert result.sent >= 100_000
        assert worst < SETPOINT_TOLERANCE, f"a setpoint moved by {worst:.6f} rad during the flood"


def test_realtime_flood_while_moving_under_a_cartesian_rate_keeps_the_setpoints_smooth(tmp_path: Path) -> None:
    with realtime_station(tmp_path, start_mode="cartesian") as station:
        with operator_rate_stream(station.socket, RATE) as t_rate:
            time.sleep(2.0)
            cycles = station.status()["loop"]["cycles"]
            t_flood = last_capture_stamp(station.capture)
            result = flood(station)
            check_alive(station, cycles)
        mode_after = station.status().get("mode")
        cmds = commands(station.capture)
        worst_step, worst_jerk = largest_step_changes(cmds, t_flood - 1.0)
        moved = [c[1] for c in cmds[1] if t_rate <= c[0] <= t_flood]  # under the rate, before the flood
        distance = math.dist(moved[0], moved[-1]) if moved else 0.0
        figures = {
            "largest_setpoint_step_change_rad": worst_jerk,
            "largest_setpoint_step_rad": worst_step,
            "moved_before_flood_rad": distance,
            "mode_after": mode_after,
        }
        report_line("moving", False, result, figures, tmp_path)
        assert distance > 1e-3, f"the arm did not move before the flood (node 1's setpoints moved {distance} rad)"
        check_accounting(result, PER_ID)
        assert result.sent >= 100_000
        assert worst_jerk < SETPOINT_TOLERANCE, f"a setpoint step changed by {worst_jerk:.6f} rad"
