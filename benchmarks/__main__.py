"""Run the benchmarks: ``python -m benchmarks`` (all) or ``python -m benchmarks sim_speed cycle``."""

from __future__ import annotations

import importlib
import sys

NAMES = ("sim_speed", "cycle_cost", "telemetry_cost", "recorder", "call_cost", "receive_path")


def main(argv: list[str]) -> int:
    names = argv or list(NAMES)
    for name in names:
        if name not in NAMES:
            print(f"error: unknown benchmark {name!r}; known: {', '.join(NAMES)}", file=sys.stderr)
            return 2
        module = importlib.import_module(f"benchmarks.{name}")
        module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
