"""What the two bus floods of issue 9 share: the targets, the command decoding, settling, the checks, the report.

The lockstep flood runs on vcan0 with cangen (tests/hil/test_flood_hil.py); the real-time one on the
host's unix-socket CAN hub (tests/apps/test_flood_realtime.py). Both capture the driver's position
commands in candump's ``-L`` format (``(stamp) iface ID#DATA``) and judge them the same way.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from titan_driver.protocol.servo_frames import ServoFrames

NODES = (1, 2, 3)
JR3 = 8
COMMAND_IDS = tuple(0x200 + n for n in NODES)  # POSITION_CMD of each servo processor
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
COUNTER_WINDOW = 4  # a capture that missed a frame or three still follows the driver's sequence

Command = tuple[float, tuple[float, ...], bool]  # (capture stamp, setpoints in rad, enable)


def commands(capture: Path) -> dict[int, list[Command]]:
    """The driver's position commands per node from a candump ``-L`` log: E2E-valid and in the driver's sequence.

    A flood frame on a command ID (random-ID phase) fails the CRC (the servo processor drops it too); one
    CRC-valid by chance is not the driver's next counter.
    """
    frames = {n: ServoFrames(n, 2) for n in NODES}
    out: dict[int, list[Command]] = {n: [] for n in NODES}
    last_counter: dict[int, int] = {}
    for line in capture.read_text(errors="replace").splitlines():
        parts = line.split()
        if len(parts) != 3 or "#" not in parts[2]:
            continue
        can_id_hex, data_hex = parts[2].split("#", 1)
        node = int(can_id_hex, 16) - 0x200
        try:
            data = bytes.fromhex(data_hex)
        except ValueError:
            continue
        if node not in frames or not frames[node].crc_ok(0x200 + node, data):
            continue
        setpoints, enable, counter = frames[node].parse_position_command(data)
        if node in last_counter and not 1 <= (counter - last_counter[node]) % 256 <= COUNTER_WINDOW:
            continue
        last_counter[node] = counter
        out[node].append((float(parts[0].strip("()")), setpoints, enable))
    return out


def largest_change_from_hold(cmds: dict[int, list[Command]], t_flood: float) -> float:
    """Holding: the largest distance of any setpoint after ``t_flood`` from the last one before it (rad)."""
    worst = 0.0
    for n in NODES:
        before = [c for c in cmds[n] if c[0] <= t_flood]
        after = [c for c in cmds[n] if c[0] > t_flood]
        assert before and len(after) > 50, (n, len(before), len(after))
        reference = before[-1][1]
        for _stamp, setpoints, _enable in after:
            worst = max(worst, *(abs(a - b) for a, b in zip(setpoints, reference, strict=True)))
    return worst


def largest_step_changes(cmds: dict[int, list[Command]], since: float) -> tuple[float, float]:
    """Moving: (largest setpoint step per command, largest change of that step between commands), rad."""
    worst_step, worst_jerk = 0.0, 0.0
    for n in NODES:
        seq = [c[1] for c in cmds[n] if c[0] > since]
        assert len(seq) > 50, (n, len(seq))
        steps = [[b - a for a, b in zip(p, q, strict=True)] for p, q in itertools.pairwise(seq)]
        worst_step = max(worst_step, *(abs(x) for s in steps for x in s))
        for s0, s1 in itertools.pairwise(steps):
            worst_jerk = max(worst_jerk, *(abs(b - a) for a, b in zip(s0, s1, strict=True)))
    return worst_step, worst_jerk


def frames_received(report: dict[str, Any]) -> int:
    """The frames the driver has taken off its bus (its report's ``bus.frames_received``)."""
    return int(report.get("bus", {}).get("frames_received", 0))


def settle(status: Callable[[], dict[str, Any]], timeout: float = 120.0, received: int = 0) -> dict[str, int]:
    """Wait until the driver has worked through what is queued: it has taken at least ``received`` frames off
    its bus (where the test knows how many reach it), and its drop counts stay the same while the loop goes on
    for 2 more cycles (a cycle drains the whole queue before its report is written)."""
    last, cycles_at_change, taken = None, -1, 0
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(0.25)
        report = status()
        taken = frames_received(report)
        if taken < received:
            continue
        drops, cycles = dict(report.get("bus", {}).get("drops", {})), report.get("loop", {}).get("cycles", 0)
        if drops != last:
            last, cycles_at_change = drops, cycles
        elif cycles >= cycles_at_change + 2:
            return drops
    if taken < received:
        raise AssertionError(f"the driver took {taken} frames off its bus in {timeout:.0f} s, {received} expected")
    raise AssertionError("the driver's drop counts never settled")


@dataclass
class FloodResult:
    sent: int
    rejected: dict[str, int]
    per_target: dict[str, int]
    emcy_events: int
    jr3_reboots: int
    lost_on_bus: dict[str, int] = field(default_factory=dict)
    """Per target, messages the bus itself dropped before they reached the driver (the unix hub's count for
    the driver's process, whose receive queue was full); none on vcan0 with the VM's raised receive buffers."""
    seconds: dict[str, float] = field(default_factory=dict)
    """Wall seconds spent sending the flood and waiting for the driver to work through it ("send", "drain"):
    where a flood test's time goes."""


def flood_result(
    sent: int,
    before: dict[str, int],
    after: dict[str, int],
    per_target: dict[str, int],
    new_events: Iterable[dict[str, Any]],
) -> FloodResult:
    evs = list(new_events)
    rejected = {k: after.get(k, 0) - before.get(k, 0) for k in after if after.get(k, 0) != before.get(k, 0)}
    return FloodResult(
        sent,
        rejected,
        per_target,
        sum(1 for e in evs if e["kind"] == "emcy"),
        sum(1 for e in evs if e["kind"] == "jr3_reboot"),
    )


def delta(now: dict[str, int], previous: dict[str, int]) -> int:
    return sum(now.get(k, 0) - previous.get(k, 0) for k in now)


def check_accounting(result: FloodResult, per_id: int) -> None:
    """Every flood frame that reached the driver is accounted for: dropped by reason, or handled as the frame
    it claims to be (an EMCY is an EMCY; a 0-byte JR3 boot-up is a boot-up). The few CRC-valid flood frames
    (1 in 256) that only counted towards re-arming a gate are the slack."""
    slack = 0.02
    for name, _can_id, _length in TARGETS:
        lost = result.lost_on_bus.get(name, 0)
        assert lost <= per_id // 2, f"the bus dropped {lost} of the {per_id} frames on {name}: the flood tested little"
        got = result.per_target[name] + lost
        if name.startswith(("position", "velocity", "status", "jr3_forces", "jr3_moments")):
            assert got >= (1 - slack) * per_id, (name, got)
        elif name.startswith("heartbeat"):
            assert got >= (1 - slack - 4 / 256) * per_id, (name, got)  # 4 in 256 random bytes are real states
        elif name == "jr3_bootup":
            assert got + result.jr3_reboots >= (1 - slack) * per_id, (name, got, result.jr3_reboots)
        elif name == "jr3_ack":
            assert got >= (1 - slack - 2 * 2 / 9 / 128) * per_id, (name, got)
    emcy_lost = sum(result.lost_on_bus.get(f"emcy[{n}]", 0) for n in NODES)
    # every random EMCY (8 bytes) that reached the driver is one, and reported
    assert result.emcy_events + emcy_lost >= len(NODES) * per_id, (result.emcy_events, emcy_lost)
    for reason in GATE_REASONS:
        assert result.rejected.get(reason, 0) > 0, (reason, result.rejected)


def report_line(case: str, lockstep: bool, result: FloodResult, figures: dict[str, Any], directory: Path) -> dict:
    """Print the FLOOD json line, keep it with the test's logs (and in $TITAN_FLOOD_RECORD when set)."""
    line = {
        "case": case,
        "lockstep": lockstep,
        "frames_sent": result.sent,
        "rejected_by_reason": result.rejected,
        "rejected_per_target": result.per_target,
        "emcy_events": result.emcy_events,
        "jr3_reboots": result.jr3_reboots,
        "lost_on_bus_per_target": result.lost_on_bus,
        "seconds": {k: round(v, 1) for k, v in result.seconds.items()},
        **figures,
    }
    print("FLOOD " + json.dumps(line))
    (directory / "flood.json").write_text(json.dumps(line, indent=1))
    record = os.environ.get("TITAN_FLOOD_RECORD")
    if record:
        with open(record, "a") as f:
            f.write(json.dumps(line) + "\n")
    return line


@contextlib.contextmanager
def operator_rate_stream(socket: Path, rate: tuple[float, ...]) -> Iterator[float]:
    """The console's rate stream on the control socket (20 Hz while the stick is held) while the block runs.

    Yields the wall time the stream started (the capture's stamps are wall-clock time too)."""
    from titan_driver.wire import ArmKeys, RateCommand
    from titan_driver.wire.commands import command_payload
    from titan_driver.wire.endpoints import open_control_client

    client = open_control_client(socket)
    stop = threading.Event()

    def operator() -> None:
        seq = 0
        while not stop.is_set():
            seq += 1
            kind, body = command_payload(RateCommand("cartesian", rate, sent=time.time(), seq=seq))
            client.put(ArmKeys("arm0").cmd(kind), body)
            time.sleep(0.05)

    sender = threading.Thread(target=operator, daemon=True)
    started = time.time()
    sender.start()
    try:
        yield started
    finally:
        stop.set()
        sender.join(timeout=5)
        client.close()
