"""``titan replay FILE``: a recording served on zenoh as a live driver would (read-only), or its CAN onto a bus."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from titan_driver.apps.cli.common import add_config_argument
from titan_driver.stop import StopFlag


def _speed(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed {text!r} is not a number") from None
    if not 0.25 <= value <= 10.0:
        raise argparse.ArgumentTypeError(f"--speed {text!r} must be within 0.25..10")
    return value


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay", help="serve a recording on zenoh (read-only), or its CAN on a bus", description=__doc__
    )
    add_config_argument(parser)
    parser.add_argument("file", type=Path, metavar="FILE", help="an .mcap recording (or a .log with --to-bus)")
    parser.add_argument("--speed", type=_speed, default=1.0, metavar="X", help="0.25 to 10 (default 1)")
    parser.add_argument("--start", type=float, default=0.0, metavar="S", help="start S seconds into the recording")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="zenoh endpoint (default: telemetry.listen)"
    )
    parser.add_argument(
        "--control-socket", metavar="PATH",
        help="where `titan console` finds it (default: $XDG_RUNTIME_DIR/titan/titan-<arm>.sock)",
    )  # fmt: skip
    parser.add_argument(
        "--to-bus", metavar="INTERFACE:CHANNEL",
        help="play the servo processors' and the JR3's raw CAN (the .log of the segment) onto this bus instead, "
        "with the recorded timing, so that a driver can run against recorded traffic",
    )  # fmt: skip
    parser.add_argument("--all-frames", action="store_true", help="with --to-bus: the driver's frames too")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from titan_driver.apps.recorder.reading import read_any, read_canlog

    if args.to_bus:
        from titan_driver.apps.recorder.replay import play_to_bus
        from titan_driver.transport.bus import open_bus, resolve_bus

        path = args.file if args.file.suffix == ".log" else args.file.with_suffix(".log")
        log = read_canlog(path)
        if log.warning:
            print(f"warning: {log.warning}", file=sys.stderr)
        frames = log.frames
        if not args.all_frames:
            from titan_driver.apps.recorder.regression import driver_ids

            ids = driver_ids()
            frames = [f for f in frames if f.arbitration_id not in ids]
        bus = open_bus(resolve_bus(args.to_bus))
        try:
            sent = play_to_bus(frames, bus, args.speed, args.start)
        finally:
            bus.shutdown()
        print(f"titan replay: {sent} frames of {path} onto {args.to_bus}", file=sys.stderr)
        return 0
    from titan_driver.apps.recorder.replay import ReplayServer
    from titan_driver.wire.endpoints import control_socket_path

    config = None
    rec = read_any(args.file)
    if rec.warning:
        print(f"warning: {rec.warning}", file=sys.stderr)
    listen = args.listen
    if not listen:
        from titan_driver.apps.cli.common import config_from_args

        config = config_from_args(args)
        listen = list(config.telemetry.listen)
    socket = Path(args.control_socket) if args.control_socket else control_socket_path(rec.arm)
    server = ReplayServer(rec, listen=listen, control_socket=socket, speed=args.speed, start=args.start, loop=args.loop)
    # a signal handler must not take a lock
    stop = StopFlag().on_signals((signal.SIGTERM, signal.SIGINT, signal.SIGHUP))
    server.start()
    print(
        f"titan replay: {rec.path.name} ({rec.duration:.1f} s, arm {rec.arm}) at {args.speed:g}x on "
        f"{', '.join(listen)} and {socket}; read-only",
        file=sys.stderr,
        flush=True,
    )
    try:
        while not stop.wait(0.2):
            if server.finished:
                break
    finally:
        server.close()
    print(f"titan replay: {server.published} messages served, {server.rejected} commands refused", file=sys.stderr)
    return 0
