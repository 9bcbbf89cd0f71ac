"""Garbage on vcan0 must never move the arm: can-utils' cangen floods the bus while the arm holds and moves.

`titan sim` and `titan driver` run as separate processes on real SocketCAN, in lockstep. (In real time the
emulated VM is too slow for the simulated arm: its station loses heartbeats with no flood at all, so the
real-time flood runs on the host's unix-socket CAN hub instead: tests/apps/test_flood_realtime.py. The
real-time variant runs here only where vcan0 is native, on a host, never inside the VM.) Each run floods
20 000 frames with random IDs, lengths and payloads, then 1 000 random payloads on each ID the driver
listens to (every feedback, heartbeat and EMCY ID of the three servo processors, and the JR3's data,
acknowledge and boot-up IDs): 39 000 frames. (The emulated VM's driver takes about 1.5 ms a frame: 100 000
random ones, as the host's real-time flood sends, cost 150 s of each run here and most of CI's time. Every
reason the accounting checks comes from the 1 000 per ID; the random part is unknown IDs and lengths.)
The driver's commands are captured by candump (a kernel filter on the command IDs) and decoded with the
project's DBC layouts and E2E check (tests/flood_common.py, shared with the real-time flood); the setpoints
must stay within 1 mrad of what was commanded: the hold position while holding, a smooth Cartesian rate
while moving (no setpoint step differs from its neighbour by 1 mrad or more). The driver's drop counters
must account for the flood frames that reached it, the loop and the telemetry must keep running.

Both tests share one station per timing (its start in the emulated guest is about a minute, 2 on a slow host,
as long as a flood): it starts in hold. Each test puts it in its mode on the control socket, as the console
does: the operator's release after the fault the other flood's random EMCY frames ended in, then the mode
command for cartesian; a freeze and a release from cartesian back to hold.

Each socket's receive buffer is raised inside the VM (net.core.rmem_default) so the kernel drops
nothing: the flood rate is cangen's fastest (-g 0, polling on ENOBUFS), and every frame sent is
delivered and counted.
"""

from __future__ import annotations

import contextlib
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

from tests.flood_common import (
    RATE,
    SETPOINT_TOLERANCE,
    TARGETS,
    FloodResult,
    check_accounting,
    commands,
    delta,
    flood_result,
    frames_received,
    largest_change_from_hold,
    largest_step_changes,
    operator_rate_stream,
    report_line,
    settle,
)
from tests.hil.helpers import SLOW, TITAN, ProcessGroup, events, read_json, wait_for
from tests.hil.vm import INSIDE_VM_ENV
from tests.station_fixture import free_port, put_until

pytestmark = pytest.mark.hil

RANDOM_FRAMES = 20_000
PER_ID = 1_000
# Lockstep everywhere; real time too where vcan0 is native (a host with vcan0), never in the emulated VM,
# whose simulated arm loses heartbeats in real time without any flood. Decided at collection, the same way
# outside the VM (no vcan0 here: the items go to the VM) and inside it (TITAN_HIL_INSIDE_VM=1).
NATIVE_VCAN = Path("/sys/class/net/vcan0").exists() and os.environ.get(INSIDE_VM_ENV) != "1"
TIMING = [True, False] if NATIVE_VCAN else [True]
TIMING_IDS = ["lockstep", "realtime"] if NATIVE_VCAN else ["lockstep"]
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
    started: float = field(default_factory=time.monotonic)
    timeline: dict[str, float] = field(default_factory=dict)
    """Wall seconds from the start of the station to each step of a test (where a flood test's time goes)."""

    def mark(self, step: str) -> None:
        self.timeline[step] = round(time.monotonic() - self.started, 1)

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
def flood_station(tmp: Path, *, lockstep: bool, start_mode: str = "hold") -> Iterator[FloodStation]:
    t0 = time.monotonic()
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
        station = FloodStation(group, lockstep, report, capture, sock, endpoint, driver.log_path, started=t0)
        telemetry = threading.Thread(target=_watch_status, args=(station,), daemon=True)
        try:
            wait_for(lambda: "titan driver: listening on" in driver.read_log(), what="the driver to open the bus")
            station.mark("bus open")
            group([*TITAN, "sim", "--bus", "socketcan:vcan0", *timing], name="sim")
            # In real time in the VM the station also faults on its own (issue 9): reaching the mode once is
            # the start condition; the setpoint checks hold in whatever mode the flood leaves it.
            # Holding: HOLD, or FROZEN after a recovery (every node and the JR3 were healthy; valves held).
            ready = {start_mode, "frozen"} if start_mode == "hold" else {start_mode}
            wait_for(
                lambda: any(e["kind"] == "mode" and e["new"] in ready for e in events(driver.read_log())),
                what=f"the driver in {' or '.join(sorted(ready))} mode",
            )
            station.mark(f"{start_mode} mode")
            telemetry.start()
            yield station
        finally:
            t_stop = time.monotonic()
            group.stop_all()
            print(f"flood station: timeline {station.timeline}; stopped in {time.monotonic() - t_stop:.1f} s")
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


def _cangen(*args: str) -> None:
    subprocess.run(["cangen", "vcan0", "-g", "0", "-p", "10", *args], check=True, timeout=300)


@contextlib.contextmanager
def _timed(seconds: dict[str, float], phase: str) -> Iterator[None]:
    """Adds the block's wall seconds to ``seconds[phase]``."""
    t0 = time.monotonic()
    try:
        yield
    finally:
        seconds[phase] += time.monotonic() - t0


def flood(station: FloodStation) -> FloodResult:
    seconds = {"send": 0.0, "drain": 0.0}
    before = settle(station.status)
    with _timed(seconds, "send"):
        _cangen("-I", "r", "-L", "r", "-D", "r", "-n", str(RANDOM_FRAMES))
    sent = RANDOM_FRAMES
    per_target: dict[str, int] = {}
    with _timed(seconds, "drain"):
        previous = settle(station.status)
    log_before = station.driver_log.read_text(errors="replace")
    for name, can_id, length in TARGETS:
        # Every frame on a target ID reaches the driver (its kernel filter passes the ID, the buffers are raised):
        # the settle waits until it has taken all of them, with its own traffic on top, off the bus.
        received = frames_received(station.status()) + PER_ID
        with _timed(seconds, "send"):
            _cangen("-I", f"{can_id:03X}", "-L", str(length), "-D", "r", "-n", str(PER_ID))
        sent += PER_ID
        with _timed(seconds, "drain"):
            now = settle(station.status, received=received)
        per_target[name] = delta(now, previous)
        previous = now
    new_events = events(station.driver_log.read_text(errors="replace")[len(log_before) :])
    result = flood_result(sent, before, previous, per_target, new_events)
    result.seconds = seconds
    return result


MOVED_BEFORE_FLOOD = 1e-3
"""rad: how far the first node's setpoints move under the operator's rate before the flood begins."""


def _moved_since(capture: Path, t_rate: float) -> float:
    """rad between the first node's first and last captured setpoints since ``t_rate`` (candump's clock)."""
    moved = [c[1] for c in commands(capture)[1] if c[0] >= t_rate]
    return math.dist(moved[0], moved[-1]) if moved else 0.0


def capture_lines(capture: Path) -> int:
    return len(capture.read_text(errors="replace").splitlines())


def flood_start(capture: Path, start_line: int) -> float:
    """candump's time stamp of the last command captured before the flood began."""
    assert start_line > 0, "no command captured before the flood"
    return float(capture.read_text(errors="replace").splitlines()[start_line - 1].split()[0].strip("()"))


def _report(case: str, station: FloodStation, result: FloodResult, figures: dict[str, object]) -> None:
    figures = {**figures, "mode_after": station.status().get("mode"), "timeline_s": station.timeline}
    report_line(case, station.lockstep, result, figures, station.report.parent)


def _check_alive(station: FloodStation, cycles_before: int) -> None:
    cycles = station.status()["loop"]["cycles"]
    wait_for(lambda: station.status()["loop"]["cycles"] > cycles + 25, what="the loop after the flood")
    assert cycles > cycles_before
    samples = len(station.statuses)
    wait_for(lambda: len(station.statuses) > samples + 2, what="telemetry status samples after the flood")


@pytest.fixture(scope="module", params=TIMING, ids=TIMING_IDS)
def station(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[FloodStation]:
    """One station per timing for both tests, started in hold."""
    with flood_station(tmp_path_factory.mktemp("flood"), lockstep=request.param) as started:
        yield started


def _mode(station: FloodStation) -> str | None:
    """The driver's mode by its last mode event (its report lags behind by up to a report period)."""
    modes = [e["new"] for e in events(station.driver_log.read_text(errors="replace")) if e["kind"] == "mode"]
    return modes[-1] if modes else None


def _put_until_mode(station: FloodStation, command: object, modes: set[str]) -> None:
    what = f"the driver in {' or '.join(sorted(modes))} mode after {type(command).__name__}"
    put_until(station.socket, command, lambda: _mode(station) in modes, timeout=SLOW, what=what)


def _release_if_stopped(station: FloodStation) -> None:
    """The operator's release after a fault or a freeze (a flood's random EMCY frames end in FAULT: fail-safe)."""
    from titan_driver.wire import ReleaseCommand

    if _mode(station) in ("fault", "frozen"):
        _put_until_mode(station, ReleaseCommand(), {"hold"})


def _enter_hold(station: FloodStation) -> None:
    """HOLD: from cartesian mode the operator's freeze, then (as after a fault) the operator's release."""
    from titan_driver.wire import FreezeCommand

    if _mode(station) not in ("hold", "fault", "frozen"):
        _put_until_mode(station, FreezeCommand("flood test: back to hold"), {"frozen"})
    _release_if_stopped(station)


def _enter_cartesian(station: FloodStation) -> None:
    """Cartesian mode by the operator's mode command, as the console gives it (released first if stopped)."""
    from titan_driver.wire import ModeCommand

    _release_if_stopped(station)
    _put_until_mode(station, ModeCommand("cartesian"), {"cartesian"})


def test_flood_while_holding_never_moves_a_setpoint(station: FloodStation) -> None:
    _enter_hold(station)
    time.sleep(2.0)  # some commands before the flood
    cycles = station.status()["loop"]["cycles"]
    start_line = capture_lines(station.capture)
    station.mark("holding: flood starts")
    result = flood(station)
    station.mark("holding: flood drained")
    _check_alive(station, cycles)
    station.mark("holding: alive after it")
    time.sleep(1.0)
    worst = largest_change_from_hold(commands(station.capture), flood_start(station.capture, start_line))
    _report("holding", station, result, {"largest_setpoint_change_rad": worst})
    check_accounting(result, PER_ID)
    assert worst < SETPOINT_TOLERANCE, f"a setpoint moved by {worst:.6f} rad during the flood"


def test_flood_while_moving_under_a_cartesian_rate_keeps_the_setpoints_smooth(station: FloodStation) -> None:
    _enter_cartesian(station)
    with operator_rate_stream(station.socket, RATE) as t_rate:
        time.sleep(2.0)
        # A lockstep station runs as fast as the emulated guest lets it: 2 wall seconds moved the arm 0.87 mrad
        # once (the VM beside the host's tests). Wait, by the captured setpoints, until it has moved.
        wait_for(lambda: _moved_since(station.capture, t_rate) > MOVED_BEFORE_FLOOD, what="the arm under the rate")
        cycles = station.status()["loop"]["cycles"]
        start_line = capture_lines(station.capture)
        station.mark("moving: flood starts")
        result = flood(station)
        station.mark("moving: flood drained")
        _check_alive(station, cycles)
        station.mark("moving: alive after it")
    cmds = commands(station.capture)
    t_flood = flood_start(station.capture, start_line)
    worst_step, worst_jerk = largest_step_changes(cmds, t_flood - 1.0)
    moved = [c[1] for c in cmds[1] if t_rate <= c[0] <= t_flood]  # under the rate, before the flood
    distance = math.dist(moved[0], moved[-1]) if moved else 0.0
    figures = {
        "largest_setpoint_step_change_rad": worst_jerk,
        "largest_setpoint_step_rad": worst_step,
        "moved_before_flood_rad": distance,
    }
    _report("moving", station, result, figures)
    assert distance > MOVED_BEFORE_FLOOD, "the arm did not move before the flood"
    check_accounting(result, PER_ID)
    assert worst_jerk < SETPOINT_TOLERANCE, f"a setpoint step changed by {worst_jerk:.6f} rad"
