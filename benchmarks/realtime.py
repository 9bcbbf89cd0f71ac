"""Does the loop hold its period? The station against the machine's floor, each role its own process.

For each rate (50, 500, 1000 Hz) and each condition (idle; two CPU-bound processes competing):

* the floor: an empty loop in its own process, with the driver's pacing (``control.loop.Pacer``) and
  real-time settings (``apply_realtime``), for ``--duration`` s;
* the station: ``titan driver --sim`` (its children: the simulator, the telemetry side and, without
  vcan0, the CAN hub), a console-like client on the control socket (console token, a slow +-Z rate at
  20 Hz, telemetry in) and a remote monitor on the public endpoint, each its own process, for
  ``--duration`` s of steady state (the driver's statistics are reset once it is in cartesian mode).

Both are measured in ``--rounds`` alternating parts of ``--duration / --rounds`` s each (floor, station,
station, floor, ...) and added up: this machine's late wake-ups come in bursts of seconds to minutes, seen
by the floor and the station alike, and measured one after the other a burst decided the ratio (0.2 to 21
at 500 Hz in runs of the same code). Each part's missed periods are printed too, with the CPU time the
hypervisor took from this virtual machine's vCPUs during it (``steal`` in /proc/stat).

During each part a witness per CPU (:class:`StallWitnesses`: pinned, SCHED_FIFO 99, waking every 1 ms) records
the times its CPU ran nothing at all for more than 2 ms, and each missed cycle's (due, ended) times are lined up
with the stalls of the loop's CPU: a miss inside such a stall is the machine's (not even the top priority ran),
one outside is the station's own. A FAULT or FROZEN is printed with each CPU's longest stall in the 0.3 s before
it.

Figures: cycles, missed periods (a cycle that ends more than 1.1 periods after it was due; the same
test for both), the driver's own deadline misses, worst cycle (start to start), wake-up lateness
p50/p99/p99.9, telemetry joints stamp (the cycle's SYNC) -> receipt in the console-like client and in
the monitor p50/p99, CPU per process (% of one core), and the miss-rate ratio to the floor of the same
condition (a floor of 0 misses counts as 1 miss, so the ratio stays finite and conservative). Beside it, the
same ratio of the misses outside a stall of the loop's CPU only (``miss_ratio_outside_stalls``): the station's
own against the floor's own, where the issue's target counts the machine's stalls too. Each station row also
gives its SYNC -> feedback p50/p99/p99.9 (the worst of its parts) and the answers missed (not in within the
driver's reply timeout) and late (come after their cycle, served before the next SYNC).

With ``--record`` each station runs a second time with ``titan driver --sim --record DIR`` (the recorder its
own process on the same hub and zenoh: every CAN frame into the candump log, telemetry into MCAP): its misses
next to those without, both as ratios to the same floor (issue 7: recording adds no misses beyond the noise),
the recorder's CPU and the bytes it wrote per second.

Run: ``python -m benchmarks realtime [--duration S] [--rounds N] [--rates 50,500,1000] [--no-load] [--record]
[--bus INTERFACE[:CHANNEL]] [--json FILE]``.
The machine may be shared: read the ratios, not the absolute figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.bus_rtt import cpu_seconds
from titan_driver.control.loop import DurationHistogram
from titan_driver.wire.endpoints import RECEIVE_PRIORITY

RATES = (50.0, 500.0, 1000.0)
WARMUP = 3.0
"""s in cartesian mode before the steady state is measured."""

DIE_WITH_PARENT = "from titan_driver.stop import die_with_parent; die_with_parent()\n"
"""First line of every helper process: a benchmark killed outright (SIGKILL, a closed terminal) takes them along;
two CPU hogs left behind had skewed every later measurement of a session."""

FLOOR = (
    DIE_WITH_PARENT
    + """
import json, os, sys, time
from titan_driver.control.loop import LoopStats, Pacer, RealtimeSettings, apply_realtime
rate, duration = float(sys.argv[1]), float(sys.argv[2])
settings = RealtimeSettings()
lines = apply_realtime(settings)
stats = LoopStats(1.0 / rate)
pacer = Pacer(1.0 / rate, stats, settings)
t_end = time.monotonic() + duration
c0 = time.process_time()
while time.monotonic() < t_end:
    start = time.monotonic()
    stats.record(start, 0.0, start, lockstep=False)
    pacer.wait()
print(json.dumps({"cycles": stats.cycles, "missed_periods": pacer.missed_periods, "worst_cycle_s": stats.worst_cycle,
                  "miss_spans": list(pacer.miss_spans), "cpu_used": os.sched_getaffinity(0).pop(),
                  "lateness": stats.lateness_percentiles(), "lateness_bins": stats.lateness.bins(),
                  "cpu": (time.process_time() - c0) / duration, "realtime": lines}))
"""
)

CLIENT = (
    DIE_WITH_PARENT
    + """
import json, math, sys, time, threading
from titan_driver.wire import ArmKeys, RateCommand, command_payload
from titan_driver.wire.endpoints import open_control_client, open_session, threads_started_at
from titan_driver.wire.payloads import stamp_seconds
mode, where, duration, priority = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
keys = ArmKeys("arm0")
lat, measuring = [], threading.Event()
def joints(sample):
    if measuring.is_set():
        lat.append(time.time() - stamp_seconds(json.loads(sample.payload.to_bytes())["header"]))
with threads_started_at(priority) as got:  # as the console's client does (--receive-priority)
    s = open_control_client(where) if mode == "console" else open_session(connect=[where])
    sub = s.declare_subscriber(keys.joints, joints)
    rest = s.declare_subscriber(keys.telemetry_all, lambda sample: json.loads(sample.payload.to_bytes()))
token = s.liveliness().declare_token(keys.console_alive) if mode == "console" else None
pub = s.declare_publisher(keys.cmd("rate")) if mode == "console" else None
print("up", got, flush=True)
sys.stdin.readline()  # the steady state begins
measuring.set()
t0 = time.monotonic()
while time.monotonic() - t0 < duration:
    if pub is not None:
        vz = 0.005 * math.sin(2 * math.pi * 0.5 * (time.monotonic() - t0))
        pub.put(command_payload(RateCommand("cartesian", (0.0, 0.0, vz, 0.0, 0.0, 0.0)))[1])
    time.sleep(0.05)
measuring.clear()
print(json.dumps(lat), flush=True)
"""
)


WITNESS = (
    DIE_WITH_PARENT
    + """
import json, os, select, sys, time
cpu, threshold = int(sys.argv[1]), float(sys.argv[2])
os.sched_setaffinity(0, {cpu})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
    policy = "SCHED_FIFO 99"
except OSError as exc:
    policy = f"SCHED_OTHER ({exc.strerror})"
gaps, last, cycles = [], time.monotonic(), 0
print("up", flush=True)
while not select.select([sys.stdin], [], [], 0.001)[0]:
    now = time.monotonic()
    if now - last > threshold:
        gaps.append((last, now))
    last, cycles = now, cycles + 1
print(json.dumps({"cpu": cpu, "policy": policy, "cycles": cycles, "gaps": gaps}), flush=True)
"""
)

STALL = 0.002
"""s between two wake-ups of a witness (which asks for 1 ms) that count as a stall of its CPU."""


class StallWitnesses:
    """One process per CPU, pinned there at the top SCHED_FIFO priority, waking every 1 ms: a gap of more than
    :data:`STALL` between two of its wake-ups is a time its CPU ran nothing of this machine's at all (the
    hypervisor had the vCPU, or the kernel did not let go of it). Lined up with the missed cycles' (due, ended)
    times, it tells the misses this machine caused from those the station did. It costs about 2 % of each CPU."""

    def __init__(self, cpus: list[int]) -> None:
        self.procs = [
            subprocess.Popen([sys.executable, "-c", WITNESS, str(c), str(STALL)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
            for c in cpus
        ]  # fmt: skip
        for w in self.procs:
            assert w.stdout is not None and w.stdout.readline().strip() == "up"

    def kill(self) -> None:
        for w in self.procs:
            w.kill()
            w.wait()

    def stop(self) -> dict[int, list[tuple[float, float]]]:
        """Each CPU's stalls, (start, end) monotonic s."""
        out = {}
        for w in self.procs:
            text, _ = w.communicate("stop\n", timeout=10)
            got = json.loads(text)
            out[got["cpu"]] = [tuple(g) for g in got["gaps"]]
        return out


def stall_summary(
    stalls: dict[int, list[tuple[float, float]]], loop_cpu: int, misses: list[tuple[float, float]]
) -> dict[str, Any]:
    """What the witnesses saw during one part: stalls per CPU (count, longest), stalls of every CPU at once
    (the whole machine stopped), and how many of the missed cycles (due, ended) overlap a stall of the loop's
    CPU."""

    def overlaps(span: tuple[float, float], gaps: list[tuple[float, float]]) -> bool:
        return any(a < span[1] and b > span[0] for a, b in gaps)

    own = stalls.get(loop_cpu, [])
    others = [g for c, g in stalls.items() if c != loop_cpu]
    everywhere = [g for g in own if others and all(overlaps(g, o) for o in others)]
    return {
        "loop_cpu": loop_cpu,
        "stalls": {c: len(g) for c, g in stalls.items()},
        "longest_stall_s": {c: max((b - a for a, b in g), default=0.0) for c, g in stalls.items()},
        "machine_stalls": len(everywhere),
        "misses_listed": len(misses),
        "misses_in_a_stall": sum(overlaps(m, own) for m in misses),
    }


def outside_stalls(m: dict[str, Any]) -> int | None:
    """Misses outside a stall of the loop's CPU (the process's own, not the machine's), or None where more were
    missed than listed (the loop keeps the spans of its last 200 misses)."""
    st = m["stalls"]
    if st["misses_listed"] < m["missed_periods"]:
        return None
    return st["misses_listed"] - st["misses_in_a_stall"]


def miss_ratio(station_missed: int, station: dict[str, Any], floor_missed: int, floor: dict[str, Any]) -> float:
    """The station's miss rate over the floor's, each per its own cycles; a floor of 0 misses counts as 1 (the
    ratio stays finite and conservative)."""
    return (station_missed / max(station["cycles"], 1)) / (max(floor_missed, 1) / max(floor["cycles"], 1))


def miss_ratio_outside_stalls(floor: dict[str, Any], station: dict[str, Any]) -> float | None:
    """The miss-rate ratio of the misses outside a stall of the loop's CPU, the station's to the floor's (a
    floor of 0 counts as 1, as in the main ratio); None where either side missed more than it listed."""
    f, s = outside_stalls(floor), outside_stalls(station)
    if f is None or s is None:
        return None
    return miss_ratio(s, station, f, floor)


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def steal_seconds() -> float:
    """CPU time the hypervisor ran something else while this machine's vCPUs were runnable (all CPUs, s):
    the ``steal`` column of /proc/stat; NaN where there is none."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def floor(rate: float, duration: float) -> dict[str, Any]:
    steal0 = steal_seconds()
    witnesses = StallWitnesses(sorted(os.sched_getaffinity(0)))
    try:
        out = subprocess.run(
            [sys.executable, "-c", FLOOR, str(rate), str(duration)], capture_output=True, text=True, check=True
        )
    finally:
        stalls = witnesses.stop()
    got = json.loads(out.stdout)
    stalled = stall_summary(stalls, got["cpu_used"], got["miss_spans"])
    return {**got, "steal_s": steal_seconds() - steal0, "stalls": stalled}


def _read(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _wait(pred: Any, timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.1)
    raise RuntimeError(f"timed out waiting for {what}")


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _recorder_pid(driver_pid: int) -> int | None:
    """The ``titan record`` child of the driver (``--record``)."""
    for pid in _children(driver_pid):
        try:
            if b"record" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0"):
                return pid
        except OSError:
            continue
    return None


def station(
    rate: float,
    duration: float,
    record: bool = False,
    client_priority: int = RECEIVE_PRIORITY,
    bus: str | None = None,
) -> dict[str, Any]:
    """One measurement of the station; its logs and report are removed after a run that succeeded, kept (and
    their place printed) after one that failed."""
    work = Path(tempfile.mkdtemp(prefix="titan-bench-rt-"))
    try:
        result = _station(work, rate, duration, record, client_priority, bus)
    except BaseException:
        print(f"realtime: the station's logs and report are kept in {work}", file=sys.stderr)
        raise
    shutil.rmtree(work, ignore_errors=True)
    return result


def _station(
    work: Path, rate: float, duration: float, record: bool, client_priority: int, bus: str | None = None
) -> dict[str, Any]:
    from titan_driver.transport.hub import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sock = work / "run" / "titan-arm0.sock"
    report = work / "driver.json"
    env = {**os.environ, "XDG_RUNTIME_DIR": str(work)}
    with (work / "driver.log").open("wb") as log:
        driver = subprocess.Popen(
            [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--rate", str(rate),
             "--listen", endpoint, "--control-socket", str(sock), "--start-mode", "cartesian",
             "--report", str(report), "--sim-log", str(work / "sim.log"),
             *(["--record", str(work / "rec")] if record else []), *(["--bus", bus] if bus else [])],
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    clients: dict[str, subprocess.Popen[str]] = {}
    witnesses: StallWitnesses | None = None
    try:
        _wait(lambda: _read(report).get("mode") == "cartesian", 90, f"the driver at {rate:g} Hz in cartesian mode")
        for name, where in (("console", str(sock)), ("monitor", endpoint)):
            clients[name] = subprocess.Popen(
                [sys.executable, "-c", CLIENT, name, where, str(duration), str(client_priority)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
            )  # fmt: skip
        client_scheduling = {}
        for name, c in clients.items():
            assert c.stdout is not None
            up, _, client_scheduling[name] = c.stdout.readline().strip().partition(" ")
            assert up == "up", up
        time.sleep(WARMUP)
        pids = {k: v for k, v in _read(report)["pids"].items() if v}
        pids.update({name: c.pid for name, c in clients.items()})
        recorder = _recorder_pid(driver.pid) if record else None
        if recorder is not None:
            pids["recorder"] = recorder
        bytes0 = _recorded_bytes(work / "rec")
        loop_cpus = os.sched_getaffinity(driver.pid)
        witnesses = StallWitnesses(sorted(os.sched_getaffinity(0)))
        t_reset = time.monotonic()
        driver.send_signal(signal.SIGUSR1)  # reset the loop statistics: steady state from here
        cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
        steal0 = steal_seconds()
        t0 = time.monotonic()
        for c in clients.values():
            assert c.stdin is not None
            c.stdin.write("go\n")
            c.stdin.flush()
        latencies = {}
        for name, c in clients.items():
            assert c.stdout is not None
            latencies[name] = json.loads(c.stdout.readline())
        elapsed = time.monotonic() - t0
        steal = steal_seconds() - steal0
        cpu = {k: (cpu_seconds(p) - cpu0[k]) / elapsed for k, p in pids.items()}
        recorded = (_recorded_bytes(work / "rec") - bytes0) / elapsed
        time.sleep(0.3)  # one more report
        r = _read(report)
        t_read = time.monotonic()  # the counts in r are of t_reset .. t_read: so are the stalls and the spans
        stalls = witnesses.stop()
        witnesses = None
    finally:
        if witnesses is not None:
            witnesses.kill()
        for c in clients.values():
            c.kill()
            c.wait()
        driver.terminate()
        try:
            driver.wait(timeout=10)
        except subprocess.TimeoutExpired:
            driver.kill()
            driver.wait()
    final = _read(report).get("loop_timing", {})  # written at exit: with the missed cycles' times
    spans = [tuple(m) for m in final.get("miss_spans_s", []) if t_reset <= m[0] <= t_read]
    loop_cpu = min(loop_cpus) if len(loop_cpus) == 1 else -1
    timing = r["loop_timing"]
    return {
        "cycles": timing["cycles"],
        "missed_periods": timing["missed_periods"],
        "miss_causes": timing.get("miss_causes", {}),
        "recent_misses": timing.get("recent_misses_s", []),
        "gc_passes": timing.get("gc_passes_between_cycles", 0),
        "worst_gc_pass_s": timing.get("worst_gc_pass_s", 0.0),
        "deadline_misses": timing["deadline_misses"],
        "missed_replies": timing.get("missed_replies", 0),
        "late_replies": timing.get("late_replies", 0),
        "worst_cycle_s": timing["worst_cycle_s"],
        "lateness": timing["wakeup_lateness_s"],
        "lateness_bins": timing.get("wakeup_lateness_bins", []),
        "feedback_wait": timing.get("feedback_wait_s", {}),
        "work_median_s": r["loop"]["work_median_s"],
        "work_p99_s": r["loop"]["work_p99_s"],
        "mode": r["mode"],
        "fault": r["fault"],
        "telemetry_side": r["telemetry_side"],
        **_telemetry(latencies),
        "cpu": cpu,
        "bus": r["bus_spec"],
        "realtime": r["realtime"],
        "clients_receive": client_scheduling,
        "record": record,
        "recorded_bytes_per_s": recorded if record else 0.0,
        "steal_s": steal,
        "stalls": {
            **stall_summary(stalls, loop_cpu, spans),
            "faults": _fault_stalls(_read(report).get("mode_changes", []), stalls, t_reset, t_read),
        },
    }


def _fault_stalls(
    changes: list[dict[str, Any]], stalls: dict[int, list[tuple[float, float]]], t0: float, t1: float
) -> list[dict[str, Any]]:
    """Each FAULT or FROZEN during the measurement, with each CPU's longest stall in the 0.3 s before it: a
    servo processor's 100 ms command timeout needs the commands to stop for that long."""
    out = []
    for c in changes:
        if c.get("new") in ("fault", "frozen") and t0 <= c["stamp"] <= t1:
            before = {
                cpu: max((min(b, c["stamp"]) - max(a, c["stamp"] - 0.3) for a, b in g
                          if a < c["stamp"] and b > c["stamp"] - 0.3), default=0.0)
                for cpu, g in stalls.items()
            }  # fmt: skip
            out.append({"stamp": c["stamp"], "mode": c["new"], "reason": c.get("reason", ""), "stall_before_s": before})
    return out


def _telemetry(latencies: dict[str, list[float]]) -> dict[str, Any]:
    """Joints stamp -> receipt in each client: the samples (for merging parts) and their p50 / p99 (s)."""
    return {
        "latencies": latencies,
        **{
            f"telemetry_{name}": {"n": len(values), "p50_s": _pct(values, 50), "p99_s": _pct(values, 99)}
            for name, values in latencies.items()
        },
    }


def _lateness(parts: list[dict[str, Any]]) -> dict[str, float]:
    """p50 / p99 / p99.9 / max wake-up lateness (s) of all the parts' cycles, from their histograms' bins."""
    h = DurationHistogram()
    for part in parts:
        h.merge(part["lateness_bins"], part["lateness"]["max"])
    return {"p50": h.percentile(0.5), "p99": h.percentile(0.99), "p999": h.percentile(0.999), "max": h.max}


def combine(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The parts of one measurement (floor or station) as one: counts added, worst of the worsts, lateness
    and telemetry percentiles of all samples, CPU the mean; ``parts_missed``: each part's missed periods."""
    first = parts[0]
    out: dict[str, Any] = {
        **first,
        "cycles": sum(p["cycles"] for p in parts),
        "missed_periods": sum(p["missed_periods"] for p in parts),
        "parts_missed": [p["missed_periods"] for p in parts],
        "parts_steal_s": [p.get("steal_s", float("nan")) for p in parts],
        "worst_cycle_s": max(p["worst_cycle_s"] for p in parts),
        "lateness": _lateness(parts),
        "stalls": _combine_stalls([p["stalls"] for p in parts]),
    }
    if isinstance(first["cpu"], dict):
        out["cpu"] = {k: sum(p["cpu"].get(k, 0.0) for p in parts) / len(parts) for k in first["cpu"]}
    else:
        out["cpu"] = sum(p["cpu"] for p in parts) / len(parts)
    if "deadline_misses" in first:  # a station
        out["deadline_misses"] = sum(p["deadline_misses"] for p in parts)
        out["missed_replies"] = sum(p["missed_replies"] for p in parts)
        out["late_replies"] = sum(p["late_replies"] for p in parts)
        waits = [p["feedback_wait"] for p in parts if p["feedback_wait"]]
        out["feedback_wait"] = {k: max(w[k] for w in waits) for k in waits[0]} if waits else {}
        out["miss_causes"] = {k: sum(p["miss_causes"].get(k, 0) for p in parts) for k in first["miss_causes"]}
        out["recent_misses"] = [m for p in parts for m in p["recent_misses"]]
        out["work_p99_s"] = max(p["work_p99_s"] for p in parts)
        faulted = [p for p in parts if p["fault"] or p["mode"] != "cartesian"]
        out["mode"], out["fault"] = (faulted[0]["mode"], faulted[0]["fault"]) if faulted else (first["mode"], None)
        out["recorded_bytes_per_s"] = sum(p["recorded_bytes_per_s"] for p in parts) / len(parts)
        out.update(_telemetry({k: [v for p in parts for v in p["latencies"][k]] for k in first["latencies"]}))
    return out


def _combine_stalls(parts: list[dict[str, Any]]) -> dict[str, Any]:
    cpus = sorted({c for p in parts for c in p["stalls"]})
    return {
        "loop_cpu": parts[0]["loop_cpu"],
        "stalls": {c: sum(p["stalls"].get(c, 0) for p in parts) for c in cpus},
        "longest_stall_s": {c: max(p["longest_stall_s"].get(c, 0.0) for p in parts) for c in cpus},
        **{k: sum(p[k] for p in parts) for k in ("machine_stalls", "misses_listed", "misses_in_a_stall")},
        "faults": [f for p in parts for f in p.get("faults", [])],
    }


def _recorded_bytes(directory: Path) -> int:
    return sum(p.stat().st_size for p in directory.glob("*.*") if p.suffix in (".log", ".mcap"))


HOG = DIE_WITH_PARENT + "while True: pass"


def _load(n: int) -> list[subprocess.Popen[bytes]]:
    """``n`` CPU-bound processes, ordinary ones (SCHED_OTHER, nice 0)."""
    return [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(n)]


def run(
    rates: tuple[float, ...],
    duration: float,
    loads: tuple[int, ...],
    record: bool = False,
    rounds: int = 3,
    client_priority: int = RECEIVE_PRIORITY,
    bus: str | None = None,
) -> list[dict[str, Any]]:
    results = []
    part = duration / rounds
    for load in loads:
        hogs = _load(load)
        try:
            for rate in rates:
                floors: list[dict[str, Any]] = []
                stations: list[dict[str, Any]] = []
                for k in range(rounds):  # floor, station; station, floor; ...: a burst falls on either alike
                    order = (floors, stations) if k % 2 == 0 else (stations, floors)
                    for parts in order:
                        if parts is floors:
                            parts.append(floor(rate, part))
                        else:
                            parts.append(station(rate, part, False, client_priority, bus))
                f, s = combine(floors), combine(stations)
                results.append(
                    {"rate_hz": rate, "load": load, "duration_s": duration, "rounds": rounds, "floor": f,
                     "station": s, "miss_ratio": miss_ratio(s["missed_periods"], s, f["missed_periods"], f),
                     "miss_ratio_outside_stalls": miss_ratio_outside_stalls(f, s)}
                )  # fmt: skip
                if record:
                    sr = combine([station(rate, part, True, client_priority, bus) for _ in range(rounds)])
                    results[-1]["station_record"] = sr
                    results[-1]["record_miss_ratio"] = miss_ratio(sr["missed_periods"], sr, f["missed_periods"], f)
                _print_row(results[-1])
        finally:
            for h in hogs:
                h.kill()
                h.wait()
    return results


def _ms(v: float) -> str:
    return f"{v * 1e3:.2f}"


HEADER = (
    "| load | rate | who | cycles | missed | own misses | worst cycle ms | late p50/p99/p99.9 ms | "
    "telemetry p50/p99 ms (console, monitor) | CPU % | miss ratio |"
)


def _print_row(row: dict[str, Any]) -> None:
    f, s = row["floor"], row["station"]
    lf = f["lateness"]
    load = f"{row['load']} hogs" if row["load"] else "idle"
    print(
        f"| {load} | {row['rate_hz']:g} Hz | floor | {f['cycles']} | {f['missed_periods']} | - | "
        f"{_ms(f['worst_cycle_s'])} | {_ms(lf['p50'])}/{_ms(lf['p99'])}/{_ms(lf['p999'])} | - | "
        f"{f['cpu'] * 100:.0f} | |",
        flush=True,
    )
    _print_station(load, row["rate_hz"], "station", s, row["miss_ratio"])
    print(
        f"|  |  | missed by part ({row['rounds']} x {row['duration_s'] / row['rounds']:g} s, alternating): floor "
        f"{'/'.join(map(str, f['parts_missed']))}, station {'/'.join(map(str, s['parts_missed']))}; "
        f"host steal ms by part: floor {_steal(f)}, station {_steal(s)} |",
        flush=True,
    )
    print(f"|  |  | {_stall_line('floor', f['stalls'])}; {_stall_line('station', s['stalls'])} |", flush=True)
    outside = row.get("miss_ratio_outside_stalls")
    print(
        f"|  |  | misses outside a stall of the loop's CPU (the process's own): floor {_count(outside_stalls(f))}, "
        f"station {_count(outside_stalls(s))}; ratio {'-' if outside is None else f'{outside:.2f}'} |",
        flush=True,
    )
    if "station_record" in row:
        sr = row["station_record"]
        who = f"station + record ({sr['recorded_bytes_per_s'] / 1e3:.0f} kB/s)"
        _print_station(load, row["rate_hz"], who, sr, row["record_miss_ratio"])


def _count(n: int | None) -> str:
    return "more than listed" if n is None else str(n)


def _stall_line(who: str, st: dict[str, Any]) -> str:
    """Stalls (no wake-up for > 2 ms at the top priority) per CPU and the misses that fell in one."""
    per_cpu = ", ".join(
        f"CPU {c}{' (loop)' if int(c) == st['loop_cpu'] else ''} {n} (longest {_ms(st['longest_stall_s'][c])} ms)"
        for c, n in st["stalls"].items()
    )
    line = (
        f"{who}: stalls {per_cpu}, {st['machine_stalls']} of every CPU at once; misses in a stall of the loop's "
        f"CPU {st['misses_in_a_stall']} of {st['misses_listed']} listed"
    )
    for fault in st.get("faults", []):
        before = ", ".join(f"CPU {c} {_ms(v)} ms" for c, v in fault["stall_before_s"].items())
        line += f"; {fault['mode'].upper()} ({fault['reason']}): longest stall in the 0.3 s before it {before}"
    return line


def _steal(m: dict[str, Any]) -> str:
    return "/".join(f"{v * 1e3:.0f}" for v in m["parts_steal_s"])


def _print_station(load: str, rate: float, who: str, s: dict[str, Any], ratio: float) -> None:
    ls = s["lateness"]
    cpu = ", ".join(f"{k} {v * 100:.0f}" for k, v in s["cpu"].items())
    tc, tm = s["telemetry_console"], s["telemetry_monitor"]
    print(
        f"| {load} | {rate:g} Hz | {who} | {s['cycles']} | {s['missed_periods']} | "
        f"{s['deadline_misses']} | "
        f"{_ms(s['worst_cycle_s'])} | {_ms(ls['p50'])}/{_ms(ls['p99'])}/{_ms(ls['p999'])} | "
        f"{_ms(tc['p50_s'])}/{_ms(tc['p99_s'])}, {_ms(tm['p50_s'])}/{_ms(tm['p99_s'])} | {cpu} | "
        f"{ratio:.2f} |",
        flush=True,
    )
    fb = s.get("feedback_wait") or {}
    if fb:
        print(
            f"|  |  | SYNC -> feedback p50/p99/p99.9 {_ms(fb['p50'])}/{_ms(fb['p99'])}/{_ms(fb['p999'])} ms "
            "(worst part); "
            f"answers missed {s['missed_replies']}, late {s['late_replies']} (come after their cycle) |",
            flush=True,
        )
    causes = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in s.get("miss_causes", {}).items() if v)
    if causes:
        print(f"|  |  | misses by cause: {causes} |", flush=True)
    if s.get("mode") != "cartesian" or s.get("fault"):
        print(f"|  |  | LEFT CARTESIAN MODE: mode {s.get('mode')}, fault {s.get('fault')} |", flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks realtime", description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="s per measurement (default 60)")
    parser.add_argument(
        "--rounds", type=int, default=3, help="alternating parts each measurement is made of (default 3)"
    )
    parser.add_argument("--rates", default="50,500,1000", help="loop rates, Hz (default 50,500,1000)")
    parser.add_argument("--no-load", action="store_true", help="skip the runs with two CPU-bound processes")
    parser.add_argument("--load-only", action="store_true", help="only the runs with two CPU-bound processes")
    parser.add_argument(
        "--record", action="store_true", help="each station a second time with --record: the recording's cost"
    )
    parser.add_argument(
        "--client-priority", type=int, default=RECEIVE_PRIORITY, metavar="N",
        help=f"SCHED_FIFO level of the clients' zenoh threads, as the console's --receive-priority "
        f"(default {RECEIVE_PRIORITY}; 0 = ordinary processes)",
    )  # fmt: skip
    parser.add_argument(
        "--bus", metavar="INTERFACE[:CHANNEL]",
        help="the station's bus, as `titan driver --sim --bus` (default: vcan0 where it exists, else a unix hub; "
        "`remote` for python-can-remote's hub)",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the results as JSON to FILE")
    args = parser.parse_args(argv if argv is not None else sys.argv[1:])
    for sig in (signal.SIGTERM, signal.SIGHUP):  # unwind: every ``finally`` stops the processes it started
        signal.signal(sig, lambda signum, frame: sys.exit(128 + signum))
    rates = tuple(float(r) for r in args.rates.split(","))
    loads = (2,) if args.load_only else ((0,) if args.no_load else (0, 2))
    print(
        f"realtime: floor vs station, {args.duration:g} s each in {args.rounds} alternating parts, "
        f"rates {', '.join(f'{r:g}' for r in rates)} Hz; "
        f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (a shared machine: read ratios)"
    )
    print(HEADER)
    print("|---" * (HEADER.count("|") - 1) + "|")
    if args.rounds < 1:
        parser.error("--rounds must be at least 1")
    results = run(rates, args.duration, loads, args.record, args.rounds, args.client_priority, args.bus)
    if results:
        s = results[0]["station"]
        receive = ", ".join(f"{k} {v}" for k, v in s.get("clients_receive", {}).items())
        print(f"  realtime settings: {'; '.join(s['realtime'])}; bus {s['bus']}; clients' zenoh threads: {receive}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
        print(f"  JSON in {args.json}")


if __name__ == "__main__":
    main()
