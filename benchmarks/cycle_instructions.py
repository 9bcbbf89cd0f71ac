"""Instructions per driver cycle, counted by valgrind: the per-cycle work as a figure the host's load does not move.

``cycle_cost``'s times move by up to 2x from one hour to the next on this shared machine, and so does its ratio to
the floor by 10 % or so: too much to see a change of a few per cent. This counts instead. The same replay as
``cycle_cost`` (a recorded contact, then ``ArmDriver.cycle()`` on the recorded frames), each approach run twice
under ``valgrind --tool=callgrind``: with :data:`REPLAYED` cycles after a warm-up, and with none. The difference
over :data:`REPLAYED` is one cycle's instructions, the interpreter's included. For the same code, inputs and
environment it moves by at most about 0.5 % from run to run (``PYTHONHASHSEED`` fixed; 2026-12-25: 846 706 and
842 607 position based), whatever else the machine does. Needs valgrind (Debian's
package); about two minutes per approach, the two runs side by side.

Run: ``python -m benchmarks cycle_instructions``.
"""

from __future__ import annotations

import gc
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPLAYED = 1000
WARMUP = 200


def _child(approach: str, cycles: int) -> None:
    """Record, warm up, replay ``cycles`` cycles (what the two valgrind runs differ by)."""
    from benchmarks import cycle_cost

    d, recorded, rates = cycle_cost._record(approach)
    d.network.bus = cycle_cost.ReplayBus(cycle_cost._restamped(d, recorded, WARMUP + REPLAYED + 1))
    d.lockstep = True
    gc.collect()
    gc.freeze()
    gc.disable()  # as in the loop's process
    for _ in range(WARMUP + cycles):
        d.set_cartesian_rate(rates)
        d.cycle()
    if d.mode.value != "cartesian":
        raise RuntimeError(f"the {approach} replay left cartesian mode")


def _counted(approach: str, cycles: int, directory: Path) -> subprocess.Popen[str]:
    out = directory / f"{approach}-{cycles}"
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}.out",
           sys.executable, "-m", "benchmarks.cycle_instructions", "--child", approach, str(cycles)]  # fmt: skip
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def instructions(proc: subprocess.Popen[str]) -> int:
    _, err = proc.communicate()
    found = re.search(r"Collected : (\d+)", err)
    if proc.returncode != 0 or found is None:
        raise RuntimeError(f"valgrind failed ({proc.returncode}): {err[-400:]}")
    return int(found.group(1))


def per_cycle(approach: str) -> int:
    """One cycle's instructions, ``approach`` ``position`` or ``torque``."""
    with tempfile.TemporaryDirectory(prefix="titan-callgrind-") as tmp:
        runs = [_counted(approach, n, Path(tmp)) for n in (0, REPLAYED)]
        none, replayed = (instructions(p) for p in runs)
    return round((replayed - none) / REPLAYED)


def main() -> None:
    if shutil.which("valgrind") is None:
        print("cycle_instructions: valgrind is not installed (Debian: apt-get install valgrind); nothing counted")
        return
    print(f"cycle_instructions: ArmDriver.cycle() in cartesian mode, 6 DOF, {REPLAYED} recorded cycles replayed under")
    print("  valgrind --tool=callgrind, less a run that replays none: instructions per cycle (the interpreter's too)")
    for approach in ("position", "torque"):
        print(f"  {approach:8} based: {per_cycle(approach):,} instructions per cycle".replace(",", " "), flush=True)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        _child(sys.argv[2], int(sys.argv[3]))
    else:
        main()
