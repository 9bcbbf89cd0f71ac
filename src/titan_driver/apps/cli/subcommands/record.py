"""``titan record``: the flight recorder as its own process: raw CAN (candump .log) + telemetry (MCAP), black box."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from titan_driver.apps.cli.common import add_bus_arguments, add_config_argument, config_from_args
from titan_driver.stop import StopFlag


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "record", help="record CAN and telemetry to disk; keep the black box", description=__doc__
    )
    add_bus_arguments(parser)
    add_config_argument(parser)
    parser.add_argument("--dir", type=Path, metavar="DIR", help="where sessions go (default: record.directory)")
    parser.add_argument(
        "--black-box-only", action="store_true", help="write nothing but incident files (the last 30 s in memory)"
    )
    parser.add_argument("--no-can", action="store_true", help="do not join the CAN bus (telemetry only)")
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT", help="the driver's zenoh endpoint (default: telemetry.listen)"
    )
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument(
        "--with-parent",
        action="store_true",
        help="stop (files closed) when the parent process dies: how a driver starts it",
    )
    parser.add_argument(
        "--ready", type=Path, metavar="FILE",
        help="create FILE once the bus is joined, so a parent starts the station's talkers only after it",
    )  # fmt: skip
    parser.add_argument(
        "--repair", type=Path, metavar="FILE.mcap",
        help="do not record: rewrite a truncated MCAP (after a kill) whole, summary and index included, "
        "as FILE.repaired.mcap",
    )  # fmt: skip
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.repair:
        from titan_driver.apps.recorder.reading import repair_mcap

        target, rec = repair_mcap(args.repair)
        state = rec.warning or f"{rec.path}: complete already"
        print(f"titan record: {state}\nwrote {target} ({len(rec.messages)} messages)", file=sys.stderr)
        return 0
    from titan_driver.apps.recorder.process import RecorderProcess
    from titan_driver.transport.bus import resolve_bus

    if args.with_parent:
        from titan_driver.stop import die_with_parent

        die_with_parent()  # SIGTERM when the parent dies: the handler below closes the files as on any stop
    config = config_from_args(args)
    directory = None if args.black_box_only else (args.dir or Path(config.record.directory))
    bus = None if args.no_can else resolve_bus(args.bus, config.bus)
    connect = args.connect or list(config.telemetry.listen)
    # a signal handler must not take a lock
    stop = StopFlag().on_signals((signal.SIGTERM, signal.SIGINT, signal.SIGHUP))
    proc = RecorderProcess(config, directory=directory, bus=bus, connect=connect).start()
    if args.ready:
        args.ready.touch()
    where = f"into {directory}" if directory else "black box only"
    print(
        f"titan record: {where}; CAN {bus or 'off'}; zenoh {', '.join(connect)}; incidents in "
        f"{config.record.incident_directory}",
        file=sys.stderr,
        flush=True,
    )
    t_end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.wait(0.2):
            if t_end is not None and time.monotonic() >= t_end:
                break
            if proc.recorder.error is not None:
                print(f"error: recording failed: {proc.recorder.error}", file=sys.stderr)
                return 1
    finally:
        proc.close()
        r = proc.recorder
        total = r.session.total_bytes if r.session else 0
        print(
            f"titan record: {r.frames} CAN frames, {r.messages} telemetry messages, {total} B written, "
            f"{len(r.incidents)} incident file(s)",
            file=sys.stderr,
            flush=True,
        )
    return 0
