"""``titan demo``: a whole station in one command: simulated arm, driver, and the console in front.

Every role is its own process: ``titan sim``, ``titan driver`` (which starts its telemetry side), and
the console in this one. They meet on ``--bus`` if given, else on ``socketcan:vcan0`` where it exists,
else on a unix-socket CAN hub (this package's ``unix`` interface) that the demo starts; it prints which.
The console connects to the driver's local control socket; quitting it stops the station. A closed
terminal (SIGHUP), SIGTERM or Ctrl+C stop every process of the station within 3 s.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from titan_driver.apps.cli.common import (
    add_bus_arguments,
    add_config_argument,
    add_receive_priority_argument,
    config_from_args,
)

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]
LOOP_PRIORITY = 50
"""The driver's default SCHED_FIFO priority; the simulator and the hub run a little below it."""
STOP_GRACE = 1.5
"""s the station's processes get after SIGTERM before SIGKILL (all stopped within 3 s)."""
STOP_TOTAL = 2.8
"""s for all the stages of a stop together."""
TALKERS, RECORDER, HUB = 0, 1, 2
"""The stop stages of :class:`Children`."""


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="start a whole station: sim + driver + console", description=__doc__)
    add_bus_arguments(parser)
    add_config_argument(parser)
    parser.add_argument("--rate", type=float, metavar="HZ", help="control rate (default: configured)")
    parser.add_argument("--listen", metavar="ENDPOINT", help="zenoh endpoint for monitors (default: configured)")
    parser.add_argument("--imperial", action="store_true", help="start the console in lbf, in, in-lbf")
    parser.add_argument("--no-console", action="store_true", help="run sim and driver only (until Ctrl-C)")
    parser.add_argument(
        "--report-dir", type=Path, metavar="DIR",
        help="keep the driver's and the simulator's status in DIR/driver.json and DIR/sim.json",
    )  # fmt: skip
    parser.add_argument("--record", metavar="DIR", help="record the session into DIR (`titan record`, its own process)")
    add_receive_priority_argument(parser)
    parser.set_defaults(func=_run)


class Children:
    """The station's processes; stopped together, whatever ends the demo.

    They stop in stages: the talkers (driver, simulator) first, then the recorder (so that it logs their
    last frames), then the hub (so that it relays them); all within :data:`STOP_TOTAL`.
    """

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []
        self.stages: list[int] = []
        self._lock = threading.Lock()
        self.stopped = False

    def spawn(self, argv: list[str], log: Path, stage: int = TALKERS) -> subprocess.Popen[bytes]:
        with log.open("wb") as out:
            proc = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        self.add(proc, stage)
        return proc

    def add(self, proc: subprocess.Popen[bytes], stage: int = TALKERS) -> None:
        self.procs.append(proc)
        self.stages.append(stage)

    def stop(self, grace: float = STOP_GRACE) -> None:
        with self._lock:
            if self.stopped:
                return
            self.stopped = True
        end = time.monotonic() + STOP_TOTAL
        for stage in sorted(set(self.stages)):
            group = [p for p, s in zip(self.procs, self.stages, strict=True) if s == stage]
            for proc in reversed(group):
                _signal_group(proc, signal.SIGTERM)
            deadline = min(end, time.monotonic() + grace)
            for proc in group:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            for proc in group:
                if proc.poll() is None:
                    _signal_group(proc, signal.SIGKILL)
                    proc.wait()


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            proc.send_signal(sig)


def _run(args: argparse.Namespace) -> int:
    from titan_driver.apps.station import HUB_BELOW, SIM_BELOW, helper_priority, station_bus, write_resolved_config

    config = config_from_args(args)
    workdir = Path(tempfile.mkdtemp(prefix="titan-demo-"))
    socket = workdir / f"titan-{config.arm.name}.sock"
    children = Children()
    app: list[Any] = []

    def on_signal(signum: int, frame: object) -> None:
        # Stop the station first (never let a dead terminal keep it alive), then leave, whatever the UI does.
        threading.Thread(target=_leave, args=(children, 128 + signum), daemon=True).start()
        if app:
            with contextlib.suppress(Exception):
                app[0].exit()
        else:
            raise SystemExit(128 + signum)

    for sig in (signal.SIGHUP, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        spec, hub = station_bus(args.bus, config, helper_priority(LOOP_PRIORITY, HUB_BELOW))
        names: list[str] = []
        if hub is not None:
            children.add(hub, HUB)
            names.append("hub")
        print(f"titan demo: CAN bus {spec} ({spec.source})", file=sys.stderr, flush=True)
        common = ["--config", str(write_resolved_config(config, workdir))]
        sim_cmd = [*TITAN, "sim", "--bus", str(spec), "--with-parent", *common]
        sim_cmd += ["--fifo-priority", str(helper_priority(LOOP_PRIORITY, SIM_BELOW))]
        driver_cmd = [*TITAN, "driver", "--bus", str(spec), "--with-parent", *common]
        driver_cmd += ["--control-socket", str(socket), "--start-mode", "cartesian"]
        if args.rate:
            driver_cmd += ["--rate", str(args.rate)]
            sim_cmd += ["--rate", str(args.rate)]
        if args.listen:
            driver_cmd += ["--listen", args.listen]
        if args.report_dir:
            args.report_dir.mkdir(parents=True, exist_ok=True)
            driver_cmd += ["--report", str(args.report_dir / "driver.json")]
            sim_cmd += ["--report", str(args.report_dir / "sim.json")]
        if args.record:  # joined before anything talks on the bus: every frame of the session is in its log
            _start_recorder(children, spec, common, args.listen, Path(args.record), workdir)
            names.append("recorder")
        children.spawn(sim_cmd, workdir / "sim.log")
        children.spawn(driver_cmd, workdir / "driver.log")
        names += ["sim", "driver"]
        deadline = time.monotonic() + 60
        while not socket.exists():
            if any(c.poll() is not None for c in children.procs) or time.monotonic() > deadline:
                logs = "\n".join(p.read_text(errors="replace")[-2000:] for p in workdir.glob("*.log"))
                print(f"error: the station did not start; logs in {workdir}:\n{logs}", file=sys.stderr)
                return 1
            time.sleep(0.1)
        pids = ", ".join(f"{name} {p.pid}" for name, p in zip(names, children.procs, strict=True))
        print(f"titan demo: station up ({pids}; logs in {workdir}); control socket {socket}", file=sys.stderr)
        if args.report_dir:
            own = {"demo": os.getpid(), **{n: p.pid for n, p in zip(names, children.procs, strict=True)}}
            (args.report_dir / "demo.json").write_text(json.dumps(own))
        if args.no_console:
            waited = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
            signal.pthread_sigmask(signal.SIG_BLOCK, waited)
            signal.sigwait(waited)
            return 0
        from console.app import make_app
        from console.client import control_client_factory
        from console.settings import ConsoleSettings

        settings = ConsoleSettings(
            arm=config.arm.name, stale_timeout=float(config.telemetry.stale_timeout), imperial=args.imperial
        )
        app.append(make_app(settings, control_client_factory(settings.arm, str(socket), args.receive_priority)))
        app[0].run()
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        children.stop()


def _start_recorder(
    children: Children, spec: object, common: list[str], listen: str | None, directory: Path, workdir: Path
) -> None:
    from titan_driver.apps.recorder.spawn import JOIN_TIMEOUT, recorder_argv

    ready = workdir / "record.ready"
    argv = recorder_argv(
        config_files=common[1::2], directory=directory, bus=str(spec), connect=[listen] if listen else [], ready=ready
    )
    proc = children.spawn(argv, workdir / "record.log", RECORDER)
    deadline = time.monotonic() + JOIN_TIMEOUT
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"error: the recorder did not start; its log: {workdir / 'record.log'}")
        time.sleep(0.05)


def _leave(children: Children, status: int) -> None:
    """From a signal: stop the station, then end this process if the UI has not ended it by then."""
    children.stop()
    time.sleep(1.0)
    os._exit(status)
