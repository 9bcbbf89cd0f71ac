"""Run the benchmarks: ``python -m benchmarks`` (all) or ``python -m benchmarks sim_speed cycle_cost``;
``python -m benchmarks realtime --duration 20 --json out.json`` takes options."""

from __future__ import annotations

import importlib
import sys

NAMES = ("sim_speed", "cycle_cost", "bus_rtt", "recorder", "call_cost", "receive_path", "startup")


def main(argv: list[str]) -> int:
    if argv and argv[0] == "realtime":  # the one with options: --duration, --rates, --json, ...
        from benchmarks import realtime

        realtime.main(argv[1:])
        return 0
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
