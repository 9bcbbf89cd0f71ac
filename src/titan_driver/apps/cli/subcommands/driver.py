"""``titan driver``: owns the bus and the control loop; publishes on zenoh; takes the local console's commands."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from titan_driver.apps.cli.common import (
    add_bus_arguments,
    add_config_argument,
    config_from_args,
)
from titan_driver.arm import JOINT_NAMES
from titan_driver.errors import CommandRejected, TitanError

START_MODE_DELAY = 0.6  # s in hold before --start-mode


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "driver", help="run the driver: bus, control loop, zenoh service", description=__doc__
    )
    add_bus_arguments(parser)
    add_config_argument(parser)
    parser.add_argument(
        "--sim", action="store_true", help="run the simulated device in-process on the embedded virtual bus"
    )
    parser.add_argument("--lockstep", action="store_true", help="the simulator advances one period per SYNC")
    parser.add_argument("--rate", type=float, metavar="HZ", help="control rate (default: configured, 50 Hz)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of driver time")
    parser.add_argument(
        "--pause", type=float, default=0.5, metavar="S", help="driver time between --move steps (default 0.5 s)"
    )
    parser.add_argument(
        "--move",
        action="append",
        default=[],
        metavar="JOINT=DEG[,JOINT=DEG...]",
        help="once ready, a joint move to these angles (repeatable: the moves run in order, --pause apart)",
    )
    parser.add_argument("--events", action="store_true", help="print every event as a JSON line on stdout")
    parser.add_argument(
        "--report", type=Path, metavar="FILE",
        help="keep FILE updated with the status as JSON (with the last 200 JR3 readings)",
    )  # fmt: skip
    parser.add_argument("--no-zenoh", action="store_true", help="do not start the zenoh service")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh endpoint to listen on")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to connect to")
    parser.add_argument(
        "--control-socket",
        metavar="PATH",
        help="the local console's control socket (default: $XDG_RUNTIME_DIR/titan/titan-<arm>.sock)",
    )
    parser.add_argument(
        "--start-mode",
        choices=("hold", "joint", "cartesian"),
        default="hold",
        help="the mode to enter once every node is ready (default: hold)",
    )
    parser.add_argument(
        "--record", type=Path, metavar="DIR",
        help="start `titan record` as a separate process writing into DIR (CAN log + MCAP; black box on)",
    )  # fmt: skip
    parser.add_argument(
        "--black-box", action="store_true", help="start `titan record --black-box-only` (incident files only)"
    )
    parser.set_defaults(func=_run)


def _parse_moves(moves: list[str]) -> list[dict[int, float]]:
    """Each ``--move`` is one joint move: ``JOINT=DEG[,JOINT=DEG...]``."""
    parsed: list[dict[int, float]] = []
    for item in moves:
        targets: dict[int, float] = {}
        for part in item.split(","):
            name, sep, value = part.strip().partition("=")
            if not sep or name not in JOINT_NAMES:
                raise CommandRejected(
                    f"--move {item!r}: expected JOINT=DEG[,JOINT=DEG...] with JOINT one of {', '.join(JOINT_NAMES)}"
                )
            try:
                targets[JOINT_NAMES.index(name)] = float(np.radians(float(value)))
            except ValueError:
                raise CommandRejected(f"--move {item!r}: {value!r} is not a number of degrees") from None
        parsed.append(targets)
    return parsed


def _run(args: argparse.Namespace) -> int:
    from titan_driver.apps.station import Station

    config = config_from_args(args)
    moves = _parse_moves(args.move)
    station = Station.create(
        config,
        bus_argument=args.bus,
        in_process_sim=args.sim,
        lockstep=args.lockstep,
        rate=args.rate,
        zenoh=not args.no_zenoh,
        listen=args.listen,
        connect=args.connect,
        control_socket=args.control_socket,
    )
    driver = station.driver
    recorder = None
    if args.record or args.black_box:
        from titan_driver.apps.recorder.spawn import spawn_recorder

        recorder = spawn_recorder(
            config_files=args.config,
            directory=args.record,
            bus=None if args.sim else str(station.bus_spec),
            connect=list(args.listen or config.telemetry.listen),
        )
    if args.events:
        driver.event_listeners.append(lambda e: print(json.dumps(e.as_dict()), flush=True))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    pending = list(moves)
    recent_wrench: deque[dict[str, object]] = deque(maxlen=200)
    next_move_at = [0.0]
    last_report = [0.0]

    started = [args.start_mode == "hold"]
    ready_since: list[float | None] = [None]

    def on_cycle(d: object) -> None:
        # The start mode waits START_MODE_DELAY in hold: cartesian mode tares the JR3 with the mean of
        # the readings just before it, and right after start-up those still carry its filter's settling.
        if not started[0] and driver.mode.value == "hold":
            if ready_since[0] is None:
                ready_since[0] = driver.clock.now()
            elif driver.clock.now() - ready_since[0] >= START_MODE_DELAY:
                started[0] = True
                try:
                    driver.enter_cartesian() if args.start_mode == "cartesian" else driver.jog_joints(np.zeros(6))
                except TitanError as exc:
                    driver.emit("command_rejected", command="start_mode", reason=str(exc))
        if pending and driver.mode.value in ("hold", "joint") and driver.joint_move is None:
            if next_move_at[0] == 0.0:
                next_move_at[0] = driver.clock.now() + args.pause
            elif driver.clock.now() >= next_move_at[0]:
                next_move_at[0] = 0.0
                target = driver.q_command.copy()
                for i, v in pending.pop(0).items():
                    target[i] = v
                try:
                    driver.move_joints(target)
                except TitanError as exc:
                    driver.emit("command_rejected", command="move", reason=str(exc))
        w = driver.jr3.wrench
        if args.report and w is not None and (not recent_wrench or recent_wrench[-1]["stamp"] != w.stamp):
            recent_wrench.append(
                {"stamp": round(w.stamp, 6), "counter": w.counter, "force": list(w.force), "torque": list(w.torque)}
            )
        if args.report and time.monotonic() - last_report[0] > 0.25:
            last_report[0] = time.monotonic()
            _write_report(args.report, {**driver.status(), "recent_wrench": list(recent_wrench)})

    print(
        f"titan driver: on {station.bus_spec} ({station.bus_spec.source}), "
        f"{'lockstep' if args.lockstep else 'real time'}, {driver.rate:g} Hz",
        file=sys.stderr,
        flush=True,
    )
    try:
        station.run(args.duration, stop, on_cycle)
    except KeyboardInterrupt:
        pass
    finally:
        if args.report:
            _write_report(args.report, {**driver.status(), "recent_wrench": list(recent_wrench)})
        station.close()
        if recorder is not None:
            recorder.stop()
    return 0


def _write_report(path: Path, status: dict[str, object]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(status, indent=1))
    tmp.replace(path)
