"""How long ``titan driver`` takes to start, against what any Python process that uses python-can takes.

Each run starts ``titan driver --lockstep`` on the embedded default bus (the telemetry side starts too, as in
a station) and times, from the exec, its two start-up lines on stderr: ``listening on`` (its bus is open: a
device that powers on from now is heard) and ``on`` (the telemetry side is up and the loop starts). The floors
are measured in the same runs, interleaved: an empty interpreter (``python -c pass``) and one that imports
python-can (``python -c "import can"``), the least a driver on python-can can cost.

The emulated HIL VM runs every start-up about a hundred times slower than this machine, so what is cut here
is cut there a hundredfold (tests/hil/vm.py).

Run: ``python -m benchmarks startup``.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

RUNS = 7


def _time_to_lines(argv: list[str], prefixes: tuple[str, ...], timeout: float = 60.0) -> list[float]:
    """Seconds from the exec to the first stderr line starting with each prefix (the process is then stopped)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    seen: dict[str, float] = {}
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            for prefix in prefixes:
                if prefix not in seen and line.startswith(prefix):
                    seen[prefix] = time.perf_counter() - t0
            if len(seen) == len(prefixes) or time.perf_counter() - t0 > timeout:
                break
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    missing = [p for p in prefixes if p not in seen]
    if missing:
        raise RuntimeError(f"{argv[:4]}: no line starting with {missing} on stderr")
    return [seen[p] for p in prefixes]


def _time_process(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdin=subprocess.DEVNULL, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    driver = [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--lockstep", "--duration", "30"]
    listening, on, empty, with_can = [], [], [], []
    for _ in range(RUNS):
        empty.append(_time_process([sys.executable, "-c", "pass"]))
        with_can.append(_time_process([sys.executable, "-c", "import can"]))
        a, b = _time_to_lines(driver, ("titan driver: listening on", "titan driver: on "))
        listening.append(a)
        on.append(b)
    m = statistics.median

    def row(label: str, values: list[float]) -> str:
        return f"  {label:36} median {m(values):5.2f} s (min {min(values):.2f}, max {max(values):.2f})"

    print(f"startup: `titan driver --lockstep` on the embedded default bus, {RUNS} runs interleaved with the floors")
    print(row("bus open ('listening on'):", listening))
    print(row("telemetry side up, loop on ('on'):", on))
    print(row("floor: python -c pass", empty))
    print(row("floor: python -c 'import can'", with_can))
    print(f"  ratio to 'import can': 'on' {m(on) / m(with_can):.1f}x, 'listening on' {m(listening) / m(with_can):.1f}x")


if __name__ == "__main__":
    main()
