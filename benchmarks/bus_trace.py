"""Where a cycle's time goes: the station's bus messages traced in every process, each cycle cut into its parts.

Runs ``titan driver --sim --rate RATE --start-mode cartesian --duration S`` on a unix hub with
``TITAN_BUS_TRACE`` set (``titan_driver.transport.trace``: the driver, the simulator and the hub stamp each
message on CLOCK_MONOTONIC), then follows each SYNC through the processes:

    driver sends SYNC -> hub takes it in -> hub has handed it on -> simulator takes it in -> simulator sends
    its answer -> driver takes the answer in -> driver sends its commands

and prints each part's p50 / p90 / p99 / p99.9 (us) over the cycles of the second half of the run (the first
is start-up), with how often the simulator was already waiting in ``select`` when the hub took the SYNC in, how
often it was computing a physics chunk when the hub handed the SYNC on (the SYNC waits for it), and how many
SYNCs are left out because their answer or the commands came only after the next SYNC. The answers that reached the
driver late (:data:`LATE_ANSWER`), the left-out cycles' among them, are counted against the part of their path
that took longest.

Run: ``python -m benchmarks bus_trace [--rate HZ] [--duration S] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from titan_driver.protocol.ids import SYNC_ID
from titan_driver.transport.trace import ENV, load

QUANTILES = (50, 90, 99, 99.9)
PARTS = (
    ("driver -> hub", "the SYNC sent until the hub took it in (the hub shares the loop's CPU below it)"),
    ("hub relay", "the hub took the SYNC in until it had handed it to every other client"),
    ("hub -> simulator", "handed on until the simulator took it in"),
    ("simulator's answer", "the SYNC taken in until the answer went out"),
    ("answer -> driver", "the answer sent until the driver took it in (through the hub)"),
    ("driver's work", "the answer taken in until the commands went out (decoding included)"),
    ("SYNC -> commands", "the whole cycle's path: SYNC sent until the commands went out"),
)


def _role(argv: list[str], events: list[tuple[Any, ...]]) -> str:
    if any(e[1] == "relay" for e in events):
        return "hub"
    args = [os.path.basename(a) for a in argv[:3]]
    if "sim" in args:
        return "sim"
    if "driver" in args:
        return "driver"
    return "other"


LATE_ANSWER = 0.45
"""Fraction of a period after its SYNC past which the answer's arrival in the driver counts as late (its reply
timeout is 0.6 of a period, and the driver's own work needs most of the rest)."""
ANSWER_PARTS = PARTS[:5]
"""The parts of the path from the SYNC sent to its answer taken in by the driver (a late answer is blamed on the
largest)."""


def cycle_parts(traces: list[dict[str, Any]], skip_fraction: float = 0.5) -> dict[str, Any]:
    """Each traced cycle's parts (s), from the traces of the driver, the simulator and the hub (see PARTS).

    Also the late answers (:data:`LATE_ANSWER`), those of cycles left out included, each counted against the largest
    of its parts (:data:`ANSWER_PARTS`): ``late``, ``late_by_part``, and ``late_in_chunk`` (of them, SYNCs that
    reached the simulator while it computed a physics chunk)."""
    by_role: dict[str, list[tuple[Any, ...]]] = {}
    for t in traces:
        by_role.setdefault(_role(t["argv"], t["events"]), []).extend(t["events"])
    for role in ("driver", "sim", "hub"):
        if role not in by_role:
            raise ValueError(f"no trace of the {role} (traces of: {', '.join(sorted(by_role)) or 'nobody'})")
    driver = sorted(by_role["driver"])
    sim = sorted(by_role["sim"])
    relays = sorted(e for e in by_role["hub"] if e[2] == SYNC_ID)
    syncs = [e[0] for e in driver if e[1] == "send" and e[2] == SYNC_ID]
    commands = [e[0] for e in driver if e[1] == "send" and e[2] != SYNC_ID]
    driver_in = [e[0] for e in driver if e[1] == "recv"]
    sim_syncs = [e[0] for e in sim if e[1] == "recv" and e[2] == SYNC_ID]
    sim_sends = [e[0] for e in sim if e[1] == "send"]
    sim_times = [e[0] for e in sim]
    relay_in = [e[0] for e in relays]
    chunks = sorted((e[0], e[4]) for e in sim if e[1] == "chunk")
    chunk_starts = [c[0] for c in chunks]
    period = float(np.median(np.diff(syncs))) if len(syncs) > 1 else math.inf
    rows, waiting, in_chunk, left_out = [], 0, 0, 0
    late_by_part = {name: 0 for name, _ in ANSWER_PARTS}
    late_in_chunk = 0
    start = int(len(syncs) * skip_fraction)
    for t0, t_next in zip(syncs[start:], syncs[start + 1 :], strict=False):
        r = bisect.bisect_left(relay_in, t0)
        s_in = bisect.bisect_left(sim_syncs, t0)
        if r >= len(relays) or s_in >= len(sim_syncs) or sim_syncs[s_in] > t_next:
            left_out += 1
            continue  # the SYNC did not reach the simulator within its period
        taken, handed = relays[r][0], relays[r][4]
        got = sim_syncs[s_in]
        j = bisect.bisect_right(chunk_starts, handed) - 1
        during_chunk = j >= 0 and chunks[j][1] > handed
        k = bisect.bisect_left(sim_sends, got)
        m = bisect.bisect_left(driver_in, sim_sends[k]) if k < len(sim_sends) else len(driver_in)
        if m < len(driver_in) and driver_in[m] - t0 > LATE_ANSWER * period:
            answer = (taken - t0, handed - taken, got - handed, sim_sends[k] - got, driver_in[m] - sim_sends[k])
            late_by_part[ANSWER_PARTS[answer.index(max(answer))][0]] += 1
            late_in_chunk += during_chunk
        if k >= len(sim_sends) or sim_sends[k] > t_next:
            left_out += 1
            continue  # no answer within the period
        answered = sim_sends[k]
        c = bisect.bisect_left(commands, driver_in[m]) if m < len(driver_in) else len(commands)
        if m >= len(driver_in) or c >= len(commands) or commands[c] > t_next:
            left_out += 1
            continue  # the answer or the commands only after the next SYNC (a missed reply)
        last = bisect.bisect_right(sim_times, taken) - 1
        waiting += last >= 0 and sim[last][1] == "wait"
        in_chunk += during_chunk
        took_answer, sent = driver_in[m], commands[c]
        rows.append((taken - t0, handed - taken, got - handed, answered - got, took_answer - answered,
                     sent - took_answer, sent - t0))  # fmt: skip
    parts = np.array(rows) if rows else np.zeros((0, len(PARTS)))
    share = (lambda n: n / len(rows)) if rows else (lambda n: float("nan"))
    return {"cycles": len(rows), "parts": parts, "sim_waiting": share(waiting), "sim_in_chunk": share(in_chunk),
            "chunks_traced": len(chunks), "left_out": left_out, "late": sum(late_by_part.values()),
            "late_by_part": late_by_part, "late_in_chunk": late_in_chunk}  # fmt: skip


def summary(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """p50 / p90 / p99 / p99.9 of each part, us."""
    parts = result["parts"]
    out = {}
    for i, (name, _) in enumerate(PARTS):
        column = parts[:, i] * 1e6
        out[name] = {f"p{q:g}": float(np.percentile(column, q)) if len(column) else math.nan for q in QUANTILES}
    return out


def run(rate: float, duration: float, directory: Path) -> dict[str, Any]:
    report = directory / "report.json"
    env = {**os.environ, ENV: str(directory / "trace")}
    cmd = [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--bus", "unix",
           "--rate", f"{rate:g}", "--start-mode", "cartesian", "--duration", f"{duration:g}",
           "--report", str(report)]  # fmt: skip
    quiet = subprocess.DEVNULL
    subprocess.run(cmd, env=env, check=True, stdout=quiet, stderr=quiet, timeout=duration + 120)
    result = cycle_parts(load(directory / "trace"))
    timing = json.loads(report.read_text())["loop_timing"]
    result["missed_periods"], result["driver_cycles"] = timing["missed_periods"], timing["cycles"]
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks bus_trace", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz (default 1000)")
    parser.add_argument("--duration", type=float, default=10.0, help="s of driver time (default 10)")
    parser.add_argument("--keep", type=Path, metavar="DIR", help="keep the traces and the report in DIR")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="titan-bus-trace-") as tmp:
        directory = args.keep or Path(tmp)
        directory.mkdir(parents=True, exist_ok=True)
        result = run(args.rate, args.duration, directory)
    print(
        f"bus_trace: titan driver --sim at {args.rate:g} Hz, cartesian mode, {args.duration:g} s on a unix hub; "
        f"{result['cycles']} cycles of the second half traced; missed periods {result['missed_periods']} of "
        f"{result['driver_cycles']}; the simulator was waiting when the hub took the SYNC in: "
        f"{result['sim_waiting']:.1%}; computing a physics chunk when it was handed the SYNC: "
        f"{result['sim_in_chunk']:.1%} ({result['chunks_traced']} chunks traced); SYNCs left out (answer or "
        f"commands after the next SYNC): {result['left_out']}"
    )
    for (name, meaning), q in zip(PARTS, summary(result).values(), strict=True):
        figures = "  ".join(f"{k} {v:7.1f}" for k, v in q.items())
        print(f"  {name:20} {figures} us  ({meaning})")
    blamed = ", ".join(f"{name} {n}" for name, n in result["late_by_part"].items())
    print(
        f"  answers later than {LATE_ANSWER:.0%} of a period after their SYNC: {result['late']}, each against its "
        f"largest part: {blamed}; of them {result['late_in_chunk']} came while the simulator computed a chunk"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
