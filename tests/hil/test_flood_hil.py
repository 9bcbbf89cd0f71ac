"""Garbage on vcan0 must never move the arm: can-utils' cangen floods the bus while the arm holds and moves.

`titan sim` and `titan driver` run as separate processes on real SocketCAN, in lockstep. (In real time
the emulated VM is too slow for the simulated arm: its station loses heartbeats with no flood at all, so
the real-time flood runs on the host's cross-process bus instead: tests/apps/test_flood_realtime.py. The
real-time path is kept here for a host with vcan0.) Each run floods 100 000 frames with random IDs, lengths and payloads, then 2 000 random payloads
on each ID the driver listens to (every feedback, heartbeat and EMCY ID of the three servo processors,
and the JR3's data, acknowledge and boot-up IDs): 119 000 frames. The driver's commands are captured
by candump (a kernel filter on the command IDs) and decoded with the project's DBC layouts and E2E
check; the setpoints must stay within 1 mrad of what was commanded: the hold position while holding,
a smooth Cartesian rate while moving (no setpoint step differs from its neighbour by 1 mrad or more).
The driver's drop counters must account for the flood frames that reached it, the loop and the
telemetry must keep running.

Each socket's receive buffer is raised inside the VM (net.core.rmem_default) so the kernel drops
nothing: the flood rate is cangen's fastest (-g 0, polling on ENOBUFS), and every frame sent is
delivered and counted.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.hil.helpers import TITAN, ProcessGroup, events, read_json, wait_for
from tests.station_fixture import free_port
from titan_driver.protocol.servo_frames import ServoFrames

pytestmark = pytest.mark.hil

RANDOM_FRAMES = 100_000
PER_ID = 1_000
NODES = (1, 2, 3)
JR3 = 8
# (name, CAN ID, length: an int, or "r" for random lengths 0..8)
TARGETS: list[tuple[str, int, int | str]] = [
    *[(f"position[{n}]", 0x180 + n, 7) for n in NODES],
    *[(f"velocity[{n}]", 0x280 + n, 6) for n in NODES],
    *[(f"status[{n}]", 0x380 + n, 7) for n in NODES],
    *[(f"heartbeat[{n}]", 0x700 + n, 1) for n in NODES],
    *[(f"emcy[{n}]", 0x080 + n, 8) for n in NODES],
    ("jr3_forces", 0x600 + JR3, 8),
    ("jr3_moments", 0x680 + JR3, 8),
    ("jr3_ack", 0x100 + JR3, "r"),
    ("jr3_bootup", 0x700 + JR3, "r"),
]
GATE_REASONS = ("E2E CRC or length wrong", "counter out of sequence", "value implausible", "suspicious frame")
SETPOINT_TOLERANCE = 1e-3  # rad
RATE = (0.005, 0.0, 0.0, 0.0, 0.0, 0.0)  # m/s along X: a few tenths of a mrad per joint and cycle at 50 Hz
RMEM = 32 * 1024 * 1024  # bytes: ~40 000 CAN frames per socket


@dataclass
class FloodStation:
    group: ProcessGroup
    lockstep: bool
    report: Path
    capture: Path
    socket: Path
    endpoint: str
    driver_log: Path
    statuses: list[float] = field(default_factory=list)  # wall times of telemetry status samples

    def status(self) -> dict:
        return read_json(self.report) or {}

    def drops(self) -> dict[str, int]:
        return dict(self.status().get("bus", {}).get("drops", {}))


@contextlib.contextmanager
def _rmem(size: int) -> Iterator[None]:
    """Bigger default socket receive buffers (root inside the VM); restored afterwards."""
    path = Path("/proc/sys/net/core/rmem_default")
    old = path.read_text().strip()
    try:
        path.write_text(str(size))
    except OSError as exc:
        pytest.fail(f"cannot raise {path} to {size} ({exc}): the flood would overrun the sockets' buffers")
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            path.write_text(old)


@contextlib.contextmanager
def flood_station(tmp: Path, *, lockstep: bool, start_mode: str) -> Iterator[FloodStation]:
    group = ProcessGroup(tmp)
    report, capture = tmp / "driver.json", tmp / "commands.log"
    # The VM's pytest directory is a 9p share, which cannot hold a Unix socket: the control socket goes to /tmp.
    sock = Path(tempfile.mkdtemp(prefix="titan-flood-")) / "run" / "titan-arm0.sock"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    timing = ["--lockstep"] if lockstep else []
    # The VM boots without a network; zenoh's public endpoint and the test's telemetry client use loopback.
    subprocess.run(["ip", "link", "set", "lo", "up"], check=False, capture_output=True)
    with _rmem(RMEM):
        with capture.open("wb") as out:
            dump = subprocess.Popen(["candump", "-L", "vcan0,200:7FC"], stdout=out, stderr=subprocess.STDOUT)
        driver = group(
            [*TITAN, "driver", "--bus", "socketcan:vcan0", *timing, "--events", "--report", str(report),
             "--listen", endpoint, "--control-socket", str(sock), "--start-mode", start_mode, "--duration", "3600"],
            name="driver",
        )  # fmt: skip
        station = FloodStation(group, lockstep, report, capture, sock, endpoint, driver.log_path)
        telemetry = threading.Thread(target=_watch_status, args=(station,), daemon=True)
        try:
            wait_for(lambda: "titan driver: on" in driver.read_log(), what="the driver to open the bus")
            group([*TITAN, "sim", "--bus", "socketcan:vcan0", *timing], name="sim")
            # In real time in the VM the station also faults on its own (issue 9): reaching the mode once is
            # the start condition; the setpoint checks hold in whatever mode the flood leaves it.
            # Holding: HOLD, or FROZEN after a recovery (every node and the JR3 were healthy; valves held).
            ready = {start_mode, "frozen"} if start_mode == "hold" else {start_mode}
            wait_for(
                lambda: any(e["kind"] == "mode" and e["new"] in ready for e in events(driver.read_log())),
                what=f"the driver in {' or '.join(sorted(ready))} mode",
            )
            telemetry.start()
            yield station
        finally:
            group.stop_all()
            dump.terminate()
            dump.wait(timeout=10)
            print(group.logs()[-6000:])


def _watch_status(station: FloodStation) -> None:
    """A telemetry client on the public endpoint, as a monitor would be: stamps every status sample."""
    from titan_driver.apps.telemetry import ArmKeys
    from titan_driver.wire.endpoints import open_session

    session = open_session(connect=[station.endpoint])
    session.declare_subscriber(ArmKeys("arm0").status, lambda sample: station.statuses.append(time.monotonic()))
    while True:
        time.sleep(1.0)


def _settle(station: FloodStation, timeout: float = 120.0) -> dict[str, int]:
    """Wait until the driver has worked through what is queued: its drop counts stay the same while the
    loop goes on for 2 more cycles (a cycle drains the whole queue before its report is written)."""
    last, cycles_at_change = None, -1
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(0.25)
        status = station.status()
        drops, cycles = dict(status.get("bus", {}).get("drops", {})), status.get("loop", {}).get("cycles", 0)
        if drops != last:
            last, cycles_at_change = drops, cycles
        elif cycles >= cycles_at_change + 2:
            return drops
    raise AssertionError("the driver's drop counts never settled")


def _cangen(*args: str) -> None:
    subprocess.run(["cangen", "vcan0", "-g", "0", "-p", "10", *args], check=True, timeout=300)


@dataclass
class FloodResult:
    sent: int
    rejected: dict[str, int]
    per_target: dict[str, int]
    emcy_events: int
    jr3_reboots: int


def flood(station: FloodStation) -> FloodResult:
    before = _settle(station)
    _cangen("-I", "r", "-L", "r", "-D", "r", "-n", str(RANDOM_FRAMES))
    sent = RANDOM_FRAMES
    per_target: dict[str, int] = {}
    previous = _settle(station)
    log_before = station.driver_log.read_text(errors="replace")
    for name, can_id, length in TARGETS:
        _cangen("-I", f"{can_id:03X}", "-L", str(length), "-D", "r", "-n", str(PER_ID))
        sent += PER_ID
        now = _settle(station)
        per_target[name] = sum(now.get(k, 0) - previous.get(k, 0) for k in now)
        previous = now
    new_events = events(station.driver_log.read_text(errors="replace")[len(log_before) :])
    rejected = {k: previous.get(k, 0) - before.get(k, 0) for k in previous if previous.get(k, 0) != before.get(k, 0)}
    return FloodResult(
        sent,
        rejected,
        per_target,
        sum(1 for e in new_events if e["kind"] == "emcy"),
        sum(1 for e in new_events if e["kind"] == "jr3_reboot"),
    )


def commands(capture: Path) -> dict[int, list[tuple[float, tuple[float, ...], bool]]]:
    """The driver's position commands per node from candump's log: E2E-valid and in the driver's sequence."""
    frames = {n: ServoFrames(n, 2) for n in NODES}
    out: dict[int, list[tuple[float, tuple[float, ...], bool]]] = {n: [] for n in NODES}
    last_counter: dict[int, int] = {}
    for line in capture.read_text(errors="replace").splitlines():
        parts = line.split()
        if len(parts) != 3 or "#" not in parts[2]:
            continue
        can_id_hex, data_hex = parts[2].split("#", 1)
        node = int(can_id_hex, 16) - 0x200
        data = bytes.fromhex(data_hex)
        if node not in frames or not frames[node].crc_ok(0x200 + node, data):
            continue  # a flood frame on a command ID (random ID phase): the servo processor drops it too
        setpoints, enable, counter = frames[node].parse_position_command(data)
        if node in last_counter and counter != (last_counter[node] + 1) % 256:
            continue  # CRC-valid by chance but not the driver's next frame
        last_counter[node] = counter
        out[node].append((float(parts[0].strip("()")), setpoints, enable))
    return out


def capture_lines(capture: Path) -> int:
    return len(capture.read_text(errors="replace").splitlines())


def flood_start(capture: Path, start_line: int) -> float:
    """candump's time stamp of the last command captured before the flood began."""
    assert start_line > 0, "no command captured before the flood"
    return float(capture.read_text(errors="replace").splitlines()[start_line - 1].split()[0].strip("()"))


def _report(name: str, station: FloodStation, result: FloodResult, largest: float, what: str) -> None:
    line = {
        "case": name,
        "lockstep": station.lockstep,
        "frames_sent": result.sent,
        "rejected_by_reason": result.rejected,
        "rejected_per_target": result.per_target,
        "emcy_events": result.emcy_events,
        "jr3_reboots": result.jr3_reboots,
        what: largest,
        "mode_after": station.status().get("mode"),
    }
    print("FLOOD " + json.dumps(line))
    (station.report.parent / "flood.json").write_text(json.dumps(line, indent=1))  # kept with the test's logs
    record = os.environ.get("TITAN_FLOOD_RECORD")
    if record:
        with open(record, "a") as f:
            f.write(json.dumps(line) + "\n")


def _check_accounting(result: FloodResult) -> None:
    """Every flood frame that reached the driver is accounted for: dropped by reason, or handled as the frame
    it claims to be (an EMCY is an EMCY; a 0-byte JR3 boot-up is a boot-up). The few CRC-valid flood frames
    (1 in 256) that only counted towards re-arming a gate are the slack."""
    slack = 0.02
    for name, _can_id, _length in TARGETS:
        got = result.per_target[name]
        if name.startswith(("position", "velocity", "status", "jr3_forces", "jr3_moments")):
            assert got >= (1 - slack) * PER_ID, (name, got)
        elif name.startswith("heartbeat"):
            assert got >= (1 - slack - 4 / 256) * PER_ID, (name, got)  # 4 in 256 random bytes are real states
        elif name == "jr3_bootup":
            assert got + result.jr3_reboots >= (1 - slack) * PER_ID, (name, got, result.jr3_reboots)
        elif name == "jr3_ack":
            assert got >= (1 - slack - 2 * 2 / 9 / 128) * PER_ID, (name, got)
    assert result.emcy_events >= len(NODES) * PER_ID  # every random EMCY (8 bytes) is one, and reported
    for reason in GATE_REASONS:
        assert result.rejected.get(reason, 0) > 0, (reason, result.rejected)


def _check_alive(station: FloodStation, cycles_before: int) -> None:
    cycles = station.status()["loop"]["cycles"]
    wait_for(lambda: station.status()["loop"]["cycles"] > cycles + 25, what="the loop after the flood")
    assert cycles > cycles_before
    samples = len(station.statuses)
    wait_for(lambda: len(station.statuses) > samples + 2, what="telemetry status samples after the flood")


@pytest.mark.parametrize("lockstep", [True], ids=["lockstep"])
def test_flood_while_holding_never_moves_a_setpoint(tmp_path: Path, lockstep: bool) -> None:
    with flood_station(tmp_path, lockstep=lockstep, start_mode="hold") as station:
        time.sleep(2.0)  # some commands before the flood
        cycles = station.status()["loop"]["cycles"]
        start_line = capture_lines(station.capture)
        result = flood(station)
        _check_alive(station, cycles)
        time.sleep(1.0)
        cmds = commands(station.capture)
        worst = 0.0
        t_flood = flood_start(station.capture, start_line)
        for n in NODES:
            before = [c for c in cmds[n] if c[0] <= t_flood]
            after = [c for c in cmds[n] if c[0] > t_flood]
            assert before and len(after) > 50, (n, len(before), len(after))
            reference = before[-1][1]
            for _stamp, setpoints, _enable in after:
                worst = max(worst, *(abs(a - b) for a, b in zip(setpoints, reference, strict=True)))
        _report("holding", station, result, worst, "largest_setpoint_change_rad")
        _check_accounting(result)
        assert worst < SETPOINT_TOLERANCE, f"a setpoint moved by {worst:.6f} rad during the flood"


@pytest.mark.parametrize("lockstep", [True], ids=["lockstep"])
def test_flood_while_moving_under_a_cartesian_rate_keeps_the_setpoints_smooth(tmp_path: Path, lockstep: bool) -> None:
    from titan_driver.apps.telemetry import ArmKeys, RateCommand
    from titan_driver.wire.commands import command_payload
    from titan_driver.wire.endpoints import open_control_client

    with flood_station(tmp_path, lockstep=lockstep, start_mode="cartesian") as station:
        client = open_control_client(station.socket)
        stop = threading.Event()

        def operator() -> None:  # the console's rate stream: 20 Hz while the stick is held
            seq = 0
            while not stop.is_set():
                seq += 1
                kind, body = command_payload(RateCommand("cartesian", RATE, sent=time.time(), seq=seq))
                client.put(ArmKeys("arm0").cmd(kind), body)
                time.sleep(0.05)

        sender = threading.Thread(target=operator, daemon=True)
        sender.start()
        try:
            time.sleep(2.0)
            cycles = station.status()["loop"]["cycles"]
            start_line = capture_lines(station.capture)
            result = flood(station)
            _check_alive(station, cycles)
        finally:
            stop.set()
            sender.join(timeout=5)
            client.close()
        cmds = commands(station.capture)
        t_flood = flood_start(station.capture, start_line)
        worst_step, worst_jerk = 0.0, 0.0
        for n in NODES:
            seq = [c[1] for c in cmds[n] if c[0] > t_flood - 1.0]
            assert len(seq) > 50, (n, len(seq))
            steps = [[b - a for a, b in zip(p, q, strict=True)] for p, q in itertools.pairwise(seq)]
            worst_step = max(worst_step, *(abs(x) for s in steps for x in s))
            for s0, s1 in itertools.pairwise(steps):
                worst_jerk = max(worst_jerk, *(abs(b - a) for a, b in zip(s0, s1, strict=True)))
        moved = [c[1] for c in cmds[1] if c[0] <= t_flood]
        distance = math.dist(moved[0], moved[-1]) if moved else 0.0
        _report("moving", station, result, worst_jerk, "largest_setpoint_step_change_rad")
        print(f"FLOOD setpoints of node 1 moved {distance:.6f} rad before the flood")
        if lockstep:  # in real time the VM's station may have faulted on its own before the flood
            assert distance > 1e-3, "the arm did not move before the flood"
        print(f"FLOOD largest setpoint step per cycle {worst_step:.6f} rad")
        _check_accounting(result)
        assert worst_jerk < SETPOINT_TOLERANCE, f"a setpoint step changed by {worst_jerk:.6f} rad"
