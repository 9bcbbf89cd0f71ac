"""``titan sim``: the simulated Titan II (servo processors, hydraulics, plate, JR3) on the bus."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from titan_driver.apps.cli.common import add_bus_arguments, add_config_argument, bus_spec_from_args, config_from_args


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sim", help="run the simulated arm and JR3 on the CAN bus",
                                   description=__doc__)
    add_bus_arguments(parser)
    add_config_argument(parser)
    parser.add_argument("--lockstep", action="store_true",
                        help="advance exactly one control period per SYNC (deterministic; tests and experiments)")
    parser.add_argument("--rate", type=float, metavar="HZ", help="control rate for lockstep (default: configured)")
    parser.add_argument("--seed", type=int, help="random seed (default: configured)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from sim_device.station import SimulatedStation
    from titan_driver.transport.bus import open_bus

    config = config_from_args(args)
    spec = bus_spec_from_args(args, config)
    bus = open_bus(spec)
    station = SimulatedStation(config, bus, lockstep=args.lockstep, rate=args.rate, seed=args.seed)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    clock = "lockstep" if args.lockstep else "real time"
    print(f"titan sim: on {spec} ({spec.source}), {clock}, {1 / station.period:g} Hz, seed "
          f"{args.seed if args.seed is not None else config.sim.seed}", file=sys.stderr, flush=True)
    try:
        stats = station.run(args.duration, stop)
    except KeyboardInterrupt:
        stats = station.stats
    finally:
        bus.shutdown()
    print(json.dumps({"sim_time_s": round(stats.sim_time, 6), "wall_time_s": round(stats.wall_time, 3),
                      "syncs": stats.syncs, "speed": round(stats.speed, 3)}), flush=True)
    return 0
