"""``titan monitor``: read-only view of an arm from anywhere, through a zenoh peer or router.

Without ``--plain`` it shows the console's panels without the commands; with ``--plain`` it prints a
text stream (one status line per interval, events as they happen).
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time

from titan_driver.apps.cli.common import add_config_argument, add_receive_priority_argument, config_from_args


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "monitor", help="read-only telemetry view (panels, or --plain text)", description=__doc__
    )
    add_config_argument(parser)
    parser.add_argument("--arm", help="arm name (default: configured, arm0)")
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="zenoh endpoint of the driver or a router (default tcp/127.0.0.1:7447)",
    )
    parser.add_argument("--plain", action="store_true", help="a plain text stream instead of the panels")
    parser.add_argument("--interval", type=float, default=0.5, metavar="S", help="--plain: seconds per line")
    parser.add_argument("--duration", type=float, metavar="S", help="--plain: stop after S seconds")
    parser.add_argument("--imperial", action="store_true", help="lbf, in, in-lbf")
    add_receive_priority_argument(parser)
    parser.set_defaults(func=_run)  # fmt: skip


def plain_line(data: dict, imperial: bool = False) -> str:
    """One text line summarising the latest payloads."""
    from console.display import Units

    u = Units(imperial)
    parts = []
    s = data.get("status")
    if s:
        loop = s["loop"]
        parts.append(f"mode={s['mode']} frozen={s['frozen']} loop={loop['rate_hz']:.1f}Hz "
                     f"misses={loop['deadline_misses']} bus={100 * s['bus_load']:.1f}%")  # fmt: skip
    p = data.get("pose")
    if p:
        pos = p["pose"]["position"]
        parts.append("pos=" + ",".join(f"{u.length(pos[k]):.3f}" for k in "xyz") + u.length_unit)
    w = data.get("wrench")
    if w:
        f = w["wrench"]["force"]
        parts.append("F=" + ",".join(f"{u.force(f[k]):.1f}" for k in "xyz") + u.force_unit)
    fma = data.get("fma")
    if fma:
        tripped = [d["dof"] for d in fma["dofs"] if d["tripped"]]
        parts.append(f"fma_tripped={','.join(tripped) or 'none'}")
    return " ".join(parts) or "waiting for telemetry"


def _run(args: argparse.Namespace) -> int:
    from console.client import monitor_client_factory

    config = config_from_args(args)
    arm = args.arm or config.arm.name
    connect = args.connect or list(config.telemetry.listen)
    if not args.plain:
        from console.app import make_app
        from console.settings import ConsoleSettings

        settings = ConsoleSettings(arm=arm, stale_timeout=float(config.telemetry.stale_timeout),
                                   imperial=args.imperial)  # fmt: skip
        make_app(settings, monitor_client_factory(arm, connect, args.receive_priority), read_only=True).run()
        return 0
    from console.messages import DriverLiveliness, EventArrived

    inbox: queue.SimpleQueue = queue.SimpleQueue()
    client = monitor_client_factory(arm, connect, args.receive_priority)(inbox.put).start()
    end = None if args.duration is None else time.monotonic() + args.duration
    next_line = time.monotonic()
    try:
        while end is None or time.monotonic() < end:
            try:
                msg = inbox.get(timeout=0.05)
            except queue.Empty:
                msg = None
            if isinstance(msg, EventArrived):
                print("event " + json.dumps(msg.event, separators=(",", ":")), flush=True)
            elif isinstance(msg, DriverLiveliness):
                print("driver " + ("alive" if msg.alive else "GONE"), flush=True)
            if time.monotonic() >= next_line:
                next_line += args.interval
                age = client.age()
                stale = "" if age is not None and age < 1.0 else " (stale)"
                print(plain_line(client.take_latest(), args.imperial) + stale, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        client.close()
        sys.stdout.flush()
    return 0
