"""``titan demo``: a whole station in one command: simulated arm, driver, and the console in front.

Without ``--bus`` (the embedded default) the simulated device runs inside the driver's process on
python-can's virtual bus; with ``--bus socketcan:vcan0`` it runs as a separate process on that bus.
The console connects to the driver's local control socket; quitting it stops the station.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from titan_driver.apps.cli.common import add_bus_arguments, add_config_argument, config_from_args

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="start a whole station: sim + driver + console", description=__doc__)
    add_bus_arguments(parser)
    add_config_argument(parser)
    parser.add_argument("--rate", type=float, metavar="HZ", help="control rate (default: configured)")
    parser.add_argument("--listen", metavar="ENDPOINT", help="zenoh endpoint for monitors (default: configured)")
    parser.add_argument("--imperial", action="store_true", help="start the console in lbf, in, in-lbf")
    parser.add_argument("--no-console", action="store_true", help="run sim and driver only (until Ctrl-C)")
    parser.add_argument("--record", metavar="DIR", help="record the session into DIR (`titan record`, its own process)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    workdir = Path(tempfile.mkdtemp(prefix="titan-demo-"))
    socket = workdir / f"titan-{config.arm.name}.sock"
    common = [a for path in args.config for a in ("--config", path)]
    children: list[subprocess.Popen[bytes]] = []
    driver_cmd = [*TITAN, "driver", *common, "--control-socket", str(socket), "--start-mode", "cartesian"]
    if args.rate:
        driver_cmd += ["--rate", str(args.rate)]
    if args.listen:
        driver_cmd += ["--listen", args.listen]
    if args.record:
        driver_cmd += ["--record", args.record]
    if args.bus:
        children.append(_spawn([*TITAN, "sim", "--bus", args.bus, *common], workdir / "sim.log"))
        driver_cmd += ["--bus", args.bus]
    else:
        driver_cmd += ["--sim"]
    children.append(_spawn(driver_cmd, workdir / "driver.log"))
    # A closed terminal (SIGHUP) or a kill (SIGTERM) must stop the station too, not orphan it.
    for sig in (signal.SIGHUP, signal.SIGTERM):
        signal.signal(sig, _exit_on_signal)
    try:
        deadline = time.monotonic() + 60
        while not socket.exists():
            if any(c.poll() is not None for c in children) or time.monotonic() > deadline:
                logs = "\n".join(p.read_text(errors="replace")[-2000:] for p in workdir.glob("*.log"))
                print(f"error: the station did not start; logs in {workdir}:\n{logs}", file=sys.stderr)
                return 1
            time.sleep(0.1)
        print(f"titan demo: station up (logs in {workdir}); control socket {socket}", file=sys.stderr)
        if args.no_console:
            signal.sigwait({signal.SIGINT, signal.SIGTERM})
            return 0
        from console.app import make_app
        from console.client import control_client_factory
        from console.settings import ConsoleSettings

        settings = ConsoleSettings(
            arm=config.arm.name, stale_timeout=float(config.telemetry.stale_timeout), imperial=args.imperial
        )
        make_app(settings, control_client_factory(settings.arm, str(socket))).run()
        return 0
    finally:
        for child in reversed(children):
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGTERM)
        for child in children:
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)


def _exit_on_signal(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def _spawn(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
