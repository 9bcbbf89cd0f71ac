"""``titan driver``: owns the bus and the control loop; publishes on zenoh; takes the local console's commands."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from titan_driver.apps.cli.common import (
    add_bus_arguments,
    add_config_argument,
    config_from_args,
)
from titan_driver.apps.cli.subcommands.bus_budget import budget_summary
from titan_driver.apps.telemetry import link
from titan_driver.apps.telemetry.link import write_report_file
from titan_driver.arm import JOINT_NAMES
from titan_driver.control.loop import (
    MISS_CAUSES,
    RealtimeSettings,
    apply_realtime,
    place_helpers,
)
from titan_driver.errors import CommandRejected, TitanError
from titan_driver.stop import StopFlag
from titan_driver.transport.bus import BusSpec

if TYPE_CHECKING:
    from titan_driver.apps.recorder.spawn import RecorderChild

START_MODE_DELAY = 0.6  # s in hold before --start-mode
REPORT_SLACK = 0.3
"""Fraction of a period that must be left in a cycle for a part of the ``--report`` to be built in it."""
REPORT_EVERY = 0.25
"""s between two ``--report`` files."""


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "driver", help="run the driver: bus, control loop, zenoh service", description=__doc__
    )
    add_bus_arguments(parser)
    add_config_argument(parser)
    parser.add_argument(
        "--sim",
        action="store_true",
        help="start the simulated arm (`titan sim`) as a child process, on vcan0 if it exists, else on a CAN hub "
        "on 127.0.0.1 (python-can's remote interface); it stops with the driver",
    )
    parser.add_argument(
        "--with-parent", action="store_true", help="exit when the parent process dies (how `titan demo` starts it)"
    )
    parser.add_argument("--sim-report", type=Path, metavar="FILE", help="with --sim: the simulator's --report FILE")
    parser.add_argument("--sim-log", type=Path, metavar="FILE", help="with --sim: the simulator's output to FILE")
    rt = parser.add_argument_group("real-time hygiene of the loop's process (reported at start-up)")
    rt.add_argument(
        "--fifo-priority", type=int, default=50, metavar="N",
        help="SCHED_FIFO priority where permitted (default 50; 0: leave the scheduler alone)",
    )  # fmt: skip
    rt.add_argument("--cpu", type=int, metavar="N", help="pin the loop to CPU N (default: the last allowed CPU)")
    rt.add_argument("--no-pin", action="store_true", help="do not pin the loop to a CPU")
    rt.add_argument("--gc-in-cycles", action="store_true", help="leave the garbage collector automatic")
    rt.add_argument(
        "--cpu-dma-latency", type=int, default=0, metavar="US",
        help="hold a PM QoS wake-up latency request of US microseconds (/dev/cpu_dma_latency) while the loop "
        "runs (default 0: idle CPUs poll; -1: leave the idle states alone)",
    )  # fmt: skip
    rt.add_argument("--no-realtime", action="store_true", help="none of the above: a plain Python process")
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

    if args.with_parent:
        from titan_driver.stop import die_with_parent

        die_with_parent()
    config = config_from_args(args)
    moves = _parse_moves(args.move)
    recorder: list[RecorderChild] = []

    def on_bus(spec: BusSpec) -> None:
        """The recorder joins the bus before the driver and the simulator do: every frame is in its log."""
        if args.record or args.black_box:
            from titan_driver.apps.recorder.spawn import spawn_recorder

            recorder.append(
                spawn_recorder(
                    config_files=args.config,
                    directory=args.record,
                    bus=None if spec.is_virtual else str(spec),
                    connect=list(args.listen or config.telemetry.listen),
                )
            )

    try:
        station = Station.create(
            config,
            bus_argument=args.bus,
            sim_process=args.sim,
            sim_log=args.sim_log,
            sim_report=args.sim_report,
            realtime_priority=_fifo_priority(args),
            lockstep=args.lockstep,
            rate=args.rate,
            zenoh=not args.no_zenoh,
            listen=args.listen,
            connect=args.connect,
            control_socket=args.control_socket,
            report=str(args.report) if args.report else None,
            on_bus=on_bus,
            on_open=lambda spec: print(f"titan driver: listening on {spec}", file=sys.stderr, flush=True),
        )
    except BaseException:
        for child in recorder:
            child.stop()
        raise
    driver = station.driver
    if args.events:
        driver.event_listeners.append(lambda e: print(json.dumps(e.as_dict()), flush=True))
    stop = StopFlag().on_signals((signal.SIGTERM, signal.SIGHUP))  # a signal handler must not take a lock
    pending = list(moves)
    recent_wrench: deque[bytes] = deque(maxlen=link.WRENCH_KEPT)  # link.pack_wrench: a reading costs ~1 us
    last_wrench_stamp = [float("nan")]
    next_move_at = [0.0]
    last_report = [0.0]
    building: list[Iterator[dict[str, object] | None] | None] = [None]
    """The report being built, a part per cycle (:func:`report_parts`); None between reports."""

    started = [args.start_mode == "hold"]
    ready_since: list[float | None] = [None]

    reset = [False]
    # SIGUSR1: forget the loop statistics so far (a benchmark measures the steady state after start-up)
    signal.signal(signal.SIGUSR1, lambda *_: reset.__setitem__(0, True))

    def on_cycle(d: object) -> None:
        if reset[0]:
            reset[0] = False
            driver.stats.reset()
            if getattr(driver, "pacer", None) is not None:
                driver.pacer.reset()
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
        if not args.report:
            return
        w = driver.jr3.wrench
        if w is not None and w.stamp != last_wrench_stamp[0]:
            last_wrench_stamp[0] = w.stamp
            entry = link.pack_wrench(w.stamp, w.counter, w.force, w.torque)
            recent_wrench.append(entry)
            new_wrench.append(entry)
        # Every 0.25 s a report, built in parts (the status, the loop's timing, the hand-over to the side), each in
        # a cycle with enough of its period left: whole, it cost about 0.6 ms at 1 kHz (cold caches), more than
        # a cycle that waits for its own SYNC's answer has left there, so no cycle qualified and no report came.
        if building[0] is None and time.monotonic() - last_report[0] > REPORT_EVERY:
            last_report[0] = time.monotonic()
            building[0] = report_parts(with_wrench=False)
        if building[0] is not None and (driver.lockstep or driver.stats.time_left() > REPORT_SLACK * driver.period):
            status = next(building[0])
            if status is not None:  # the last part: the hand-over alone
                building[0] = None
                service = station.service
                # With a telemetry side the JSON is encoded and written there (1.4 ms of json.dumps per report
                # would cost the loop its period at 500 Hz); without one, here.
                if service is None or not service.send_report(status, new_wrench):
                    write_report_file(args.report, report())
                new_wrench.clear()

    new_wrench: deque[bytes] = deque(maxlen=link.WRENCH_KEPT)  # since the last report: the side keeps as many

    def report(with_wrench: bool = True, final: bool = False) -> dict[str, object]:
        """The status file's content, built at once; ``final`` (at exit) adds the missed cycles' times and the mode
        changes (monotonic s, to line up with other processes), which cost the loop too much to list in every
        report."""
        for status in report_parts(with_wrench, final):
            if status is not None:
                return status
        raise AssertionError("report_parts ended without a report")

    def report_parts(with_wrench: bool = True, final: bool = False) -> Iterator[dict[str, object] | None]:
        """:func:`report` in parts: None after each of the costly ones, then the report alone (its hand-over
        to the telemetry side is a part too). A part a cycle keeps each cycle's share within what it has left of
        its period."""
        service = station.service
        pacer = getattr(driver, "pacer", None)
        out: dict[str, object] = dict(driver.status())
        yield None
        spans = [[round(a, 6), round(b, 6)] for a, b in getattr(pacer, "miss_spans", ())] if final else None
        stats = driver.stats
        out["loop_timing"] = {
            "missed_periods": getattr(pacer, "missed_periods", 0),
            "miss_causes": getattr(pacer, "miss_causes", {}),
            "recent_misses_s": recent_misses(pacer),
            "gc_passes_between_cycles": getattr(pacer, "collections", 0),
            "worst_gc_pass_s": getattr(pacer, "worst_collection", 0.0),
            "cycles": stats.cycles,
            "missed_replies": driver.missed_replies,
            "late_replies": driver.late_replies,
            "deadline_misses": stats.deadline_misses,
            "worst_cycle_s": stats.worst_cycle,
            "wakeup_lateness_s": stats.lateness_percentiles(),
            "wakeup_lateness_bins": stats.lateness.bins(),
            **({"miss_spans_s": spans} if final else {}),
        }
        yield None
        out["loop_timing"]["feedback_wait_s"] = stats.feedback_wait_percentiles()  # type: ignore[index]
        out["loop_timing"]["work_s"] = stats.work_percentiles()  # type: ignore[index]
        if with_wrench:
            out["recent_wrench"] = link.wrench_readings(b"".join(recent_wrench))
        if final:
            out["mode_changes"] = [e.as_dict() for e in driver.events if e.kind == "mode"]
        out.update(
            {
                "telemetry_side": service.status() if service is not None else None,
                "realtime": rt_lines,
                "pids": station.pids,
                "frames_sent": driver.network.frames_sent,
                "frames_received": driver.network.frames_received,
                "bus_spec": str(station.bus_spec),
            }
        )
        yield None
        yield out

    recent_misses_kept: list[object] = [None, []]

    def recent_misses(pacer: object) -> list[dict[str, float]]:
        """The parts of the last missed periods, rebuilt only when another period was missed (70 us at 1 kHz)."""
        recent = getattr(pacer, "recent_misses", ())
        key = (getattr(pacer, "missed_periods", 0), recent[-1] if recent else None)
        if recent_misses_kept[0] != key:
            recent_misses_kept[:] = [
                key,
                [dict(zip(MISS_CAUSES, (round(v, 6) for v in parts), strict=True)) for parts in recent],
            ]
        return recent_misses_kept[1]  # type: ignore[return-value]

    print(
        f"titan driver: on {station.bus_spec} ({station.bus_spec.source}), "
        f"{'lockstep' if args.lockstep else 'real time'}, {driver.rate:g} Hz; processes "
        + ", ".join(f"{k} {v}" for k, v in station.pids.items() if v is not None),
        file=sys.stderr,
        flush=True,
    )
    print(f"titan driver: {budget_summary(config, driver.rate, station.bus_spec.bitrate)}", file=sys.stderr, flush=True)
    realtime = _realtime_settings(args)
    allowed = set(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else set()
    rt_lines = apply_realtime(realtime)
    if args.lockstep and not args.no_realtime:
        rt_lines.append("lockstep: no SCHED_FIFO for the station and no wake-up latency request (no deadline)")
    if realtime.pin and hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) == 1:
        pids = station.pids
        beside, away = {"hub": pids["hub"]}, {"sim": pids["sim"], "telemetry side": pids["telemetry"]}
        away.update({f"recorder {i + 1}": child.process.pid for i, child in enumerate(recorder)})
        rt_lines.append(place_helpers(next(iter(os.sched_getaffinity(0))), allowed, beside, away))
    for line in rt_lines:
        print(f"titan driver: real time: {line}", file=sys.stderr, flush=True)
    try:
        station.run(args.duration, stop, on_cycle, realtime)
    except KeyboardInterrupt:
        pass
    finally:
        if args.report:
            if station.service is not None:  # its side writes reports too (after a cycle, or when idle):
                station.service.close()  # stopped first, so that this final one is not overwritten
            write_report_file(args.report, report(final=True))
        station.close()
        for child in recorder:  # after the station: the last frames on the bus are in the log
            child.stop()
    return 0


def _fifo_priority(args: argparse.Namespace) -> int | None:
    """The loop's SCHED_FIFO priority (the station's other processes take theirs below it); None: none.

    None in lockstep too: a lockstep loop has no deadline and never sleeps, it runs as fast as the simulator
    answers, so under SCHED_FIFO the loop, the hub and the simulator took every CPU from everything else (in the
    test VM the kernel's RT throttling cut in during a flood test)."""
    if args.no_realtime or args.lockstep:
        return None
    return args.fifo_priority or None


def _realtime_settings(args: argparse.Namespace) -> RealtimeSettings:
    if args.no_realtime:
        return RealtimeSettings.off()
    return RealtimeSettings(
        fifo_priority=_fifo_priority(args),
        cpu=args.cpu,
        pin=not args.no_pin,
        gc_in_cycles=args.gc_in_cycles,
        # in lockstep there is no wall-clock deadline: idle CPUs that poll would only slow the simulator
        # (in the test VM's emulation, much)
        cpu_dma_latency=None if args.cpu_dma_latency < 0 or args.lockstep else args.cpu_dma_latency,
    )
