"""``titan sim``: the simulated Titan II (servo processors, hydraulics, plate, JR3) on the bus."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
from pathlib import Path

from titan_driver.apps.cli.common import (
    add_bus_arguments,
    add_config_argument,
    bus_spec_from_args,
    config_from_args,
)
from titan_driver.heap import freeze_startup_heap
from titan_driver.stop import StopFlag


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sim", help="run the simulated arm and JR3 on the CAN bus", description=__doc__)
    add_bus_arguments(parser)
    add_config_argument(parser)
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="advance exactly one control period per SYNC (deterministic; tests and experiments)",
    )
    parser.add_argument("--rate", type=float, metavar="HZ", help="control rate for lockstep (default: configured)")
    parser.add_argument("--seed", type=int, help="random seed (default: configured)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds")
    parser.add_argument(
        "--report",
        type=Path,
        metavar="FILE",
        help="keep FILE updated with the true state (joints, contact wrench) as JSON",
    )
    parser.add_argument(
        "--with-parent",
        action="store_true",
        help="exit when the parent process dies (how `titan driver --sim` and `titan demo` start it)",
    )
    parser.add_argument(
        "--fifo-priority", type=int, metavar="N",
        help="SCHED_FIFO priority where permitted (`titan driver --sim` and `titan demo` give the loop's - 10)",
    )  # fmt: skip
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from sim_device.station import SimulatedStation
    from titan_driver.transport.bus import open_bus

    if args.with_parent:
        from titan_driver.stop import die_with_parent

        die_with_parent()
    from titan_driver.control.loop import fifo

    scheduler = fifo(args.fifo_priority)
    config = config_from_args(args)
    spec = bus_spec_from_args(args, config)
    bus = open_bus(spec)
    station = SimulatedStation(config, bus, lockstep=args.lockstep, rate=args.rate, seed=args.seed)
    heap = freeze_startup_heap()  # a full pass over the imports' objects held the SYNC answers 15-35 ms
    stop = StopFlag().on_signals((signal.SIGTERM, signal.SIGHUP))  # a signal handler must not take a lock
    clock = "lockstep" if args.lockstep else "real time"
    print(
        f"titan sim: on {spec} ({spec.source}), {clock}, {1 / station.period:g} Hz, seed "
        f"{args.seed if args.seed is not None else config.sim.seed}, {scheduler}, {heap}",
        file=sys.stderr,
        flush=True,
    )
    if args.report:
        # From a thread, not from the SYNC handler: with no driver (no SYNC) the report still shows the
        # servo processors going to hold on their command timeout.
        def report() -> None:
            while not stop.wait(0.25):
                with contextlib.suppress(RuntimeError):  # the history changed under the copy: next time
                    _write(args.report, station.truth())

        threading.Thread(target=report, name="titan-sim-report", daemon=True).start()
    try:
        stats = station.run(args.duration, stop)
    except KeyboardInterrupt:
        stats = station.stats
    finally:
        stop.set()
        if args.report:
            _write(args.report, station.truth())
        bus.shutdown()
    print(
        json.dumps(
            {
                "sim_time_s": round(stats.sim_time, 6),
                "wall_time_s": round(stats.wall_time, 3),
                "syncs": stats.syncs,
                "answers_prepared": stats.answers_prepared,
                "speed": round(stats.speed, 3),
            }
        ),
        flush=True,
    )
    return 0


def _write(path: Path, data: dict[str, object]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(path)
