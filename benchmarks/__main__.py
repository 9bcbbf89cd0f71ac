"""Run the benchmarks: ``python -m benchmarks`` (all) or ``python -m benchmarks sim_speed cycle_cost``;
``python -m benchmarks realtime --duration 20 --json out.json`` and ``python -m benchmarks bus_trace --rate 500``
take options (neither is in the default set: each runs a whole station)."""

from __future__ import annotations

import importlib
import sys

NAMES = ("sim_speed", "cycle_cost", "cycle_instructions", "bus_rtt", "recorder", "call_cost", "receive_path", "startup")


def main(argv: list[str]) -> int:
    if argv and argv[0] == "realtime":  # the ones with options: --duration, --rates, --json, ...
        from benchmarks import realtime

        realtime.main(argv[1:])
        return 0
    if argv and argv[0] == "bus_trace":
        from benchmarks import bus_trace

        bus_trace.main(argv[1:])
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
