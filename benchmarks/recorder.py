"""The flight recorder's figures: bytes per second recorded at 50 and 500 Hz, and what recording costs the loop.

1. Bytes/s: the lockstep contact experiment recorded (candump .log with every frame of both directions,
   MCAP with the telemetry at its configured rate), per second of driver time, at 50 and 500 Hz.
2. Overhead: ``titan driver --sim`` in real time for ``--duration`` s, three runs alternating without and
   with ``--record`` (the recorder its own process, on zenoh and on the station's CAN hub: every frame
   into the candump log): deadline misses each time, and the ratio with/without. A run-to-run spread
   larger than the difference means: no effect measurable above the noise.

The full station (console-like client, monitor) with and without recording, each as a ratio to the floor
of the same run: ``python -m benchmarks realtime --record``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]


def bytes_per_second(rate: float, slide_time: float = 2.0) -> dict[str, float]:
    from titan_driver.apps.experiments.contact import run_contact
    from titan_driver.config import load_config

    folder = Path(tempfile.mkdtemp(prefix="titan-bench-rec-"))
    result = run_contact(load_config(), rate=rate, slide_time=slide_time, record_dir=folder)
    seconds = result.cycles / rate
    log = sum(p.stat().st_size for p in folder.glob("*.log"))
    mcap = sum(p.stat().st_size for p in folder.glob("*.mcap"))
    return {
        "rate_hz": rate,
        "driver_seconds": seconds,
        "can_frames_per_s": (result.frames_sent_driver + result.frames_sent_device) / seconds,
        "log_bytes_per_s": log / seconds,
        "mcap_bytes_per_s": mcap / seconds,
        "total_bytes_per_s": (log + mcap) / seconds,
    }


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def recording_run(rate: float, duration: float, record: bool) -> dict[str, float]:
    """One real-time driver run (``titan driver --sim``), with or without ``--record``; its loop figures."""
    work = Path(tempfile.mkdtemp(prefix="titan-bench-rec-"))
    report = work / "status.json"
    argv = [*TITAN, "driver", "--sim", "--rate", str(rate), "--duration", str(duration), "--start-mode", "cartesian"]
    argv += ["--listen", f"tcp/127.0.0.1:{_free_port()}", "--control-socket", str(work / "s.sock")]
    argv += ["--report", str(report)]
    if record:
        argv += ["--record", str(work / "rec")]
    env = {**os.environ, "XDG_RUNTIME_DIR": str(work)}
    subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=duration + 120)
    status = json.loads(report.read_text())
    loop = status["loop"]
    recorded = sum(p.stat().st_size for p in (work / "rec").glob("*")) if record else 0
    return {
        "record": record,
        "cycles": loop["cycles"],
        "deadline_misses": loop["deadline_misses"],
        "miss_rate": loop["deadline_misses"] / max(1, loop["cycles"]),
        "recorded_bytes_per_s": recorded / duration,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks recorder")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per real-time run (default 20)")
    parser.add_argument("--rate", type=float, default=500.0, help="loop rate of the overhead runs (default 500 Hz)")
    parser.add_argument("--runs", type=int, default=3, help="pairs of runs (default 3)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv if argv is not None else [])
    out: dict[str, object] = {"bytes": [bytes_per_second(r) for r in (50.0, 500.0)]}
    runs = []
    for _ in range(args.runs):
        for record in (False, True):
            runs.append(recording_run(args.rate, args.duration, record))
    out["overhead"] = runs
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print("recorded (lockstep contact experiment, per second of driver time):")
    print(f"{'rate':>7} {'CAN frames/s':>13} {'.log B/s':>10} {'.mcap B/s':>10} {'total B/s':>10}")
    for b in out["bytes"]:  # type: ignore[union-attr]
        print(f"{b['rate_hz']:5.0f}Hz {b['can_frames_per_s']:13.0f} {b['log_bytes_per_s']:10.0f} "
              f"{b['mcap_bytes_per_s']:10.0f} {b['total_bytes_per_s']:10.0f}")  # fmt: skip
    print(f"\nreal time, titan driver --sim at {args.rate:g} Hz, {args.duration:g} s per run:")
    print(f"{'record':>7} {'cycles':>7} {'misses':>7} {'miss rate':>10} {'recorded B/s':>13}")
    for r in runs:
        print(f"{'yes' if r['record'] else 'no':>7} {r['cycles']:7d} {r['deadline_misses']:7d} "
              f"{r['miss_rate'] * 100:9.3f}% {r['recorded_bytes_per_s']:13.0f}")  # fmt: skip
    off = [r["miss_rate"] for r in runs if not r["record"]]
    on = [r["miss_rate"] for r in runs if r["record"]]
    mean_off, mean_on = sum(off) / len(off), sum(on) / len(on)
    spread = max(off) - min(off)
    ratio = mean_on / mean_off if mean_off else float("inf") if mean_on else 1.0
    print(
        f"miss rate with / without recording: {ratio:.2f} "
        f"(without: spread {spread * 100:.3f} points over {len(off)} runs)"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
