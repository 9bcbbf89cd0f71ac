"""A whole station for tests, one process per role: driver, simulator, telemetry side (and a CAN hub).

Real zenoh sessions (tcp/127.0.0.1:<free port>, scouting off) and the control endpoint on a unix
socket in the test's temporary directory; the shipped watchdog settings (issue 10).
"""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from titan_driver.wire import ArmKeys
from titan_driver.wire.commands import command_payload
from titan_driver.wire.endpoints import open_control_client


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fifo_permitted() -> bool:
    """May a child process take SCHED_FIFO here (root or CAP_SYS_NICE, and an RT budget)?"""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def wait_for(predicate: Callable[[], Any], timeout: float = 20.0, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@dataclass
class RunningStation:
    """``titan driver --sim`` and its children (sim, telemetry side, CAN hub), each its own process."""

    proc: subprocess.Popen[bytes]
    endpoint: str
    socket: Path
    directory: Path

    def report(self) -> dict[str, Any]:
        """The driver's status (``--report``), refreshed every 0.25 s by the driver."""
        return _read_json(self.directory / "driver.json")

    def sim_report(self) -> dict[str, Any]:
        """The simulated arm's true state (``titan sim --report``)."""
        return _read_json(self.directory / "sim.json")

    @property
    def log(self) -> str:
        return (self.directory / "driver.log").read_text(errors="replace")

    def pids(self) -> dict[str, int]:
        return {k: v for k, v in wait_for(lambda: self.report().get("pids"), what="the pids").items() if v}


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@contextlib.contextmanager
def station_process(
    tmp_path: Path, *, start_mode: str = "cartesian", extra: tuple[str, ...] = ()
) -> Iterator[RunningStation]:
    """``titan driver --sim`` (real time, shipped watchdogs): the simulator, the telemetry side and, without
    vcan0, a CAN hub are its children; a Textual app in the test's process cannot starve any of them."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sock = tmp_path / "run" / "titan-arm0.sock"
    log = (tmp_path / "driver.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--listen", endpoint,
         "--control-socket", str(sock), "--start-mode", start_mode, "--events",
         "--report", str(tmp_path / "driver.json"), "--sim-report", str(tmp_path / "sim.json"),
         "--sim-log", str(tmp_path / "sim.log"), *extra],
        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    station = RunningStation(proc, endpoint, sock, tmp_path)
    try:
        wait_for(lambda: sock.exists() and f'"new": "{start_mode}"' in station.log,
                 timeout=60, what=f"the driver in {start_mode} mode")  # fmt: skip
        yield station
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def put_until(
    sock: Path, command: Any, done: Callable[[], Any], timeout: float = 20.0, what: str = "the command taken"
) -> None:
    """Put ``command`` on the control socket again each second until ``done()``: a put on a session opened a
    moment ago is lost while the telemetry side's subscription has not reached it (seen in the emulated VM on a
    loaded host: the only put of a run lost twice)."""
    client = open_control_client(sock)
    kind, body = command_payload(command)
    deadline = time.monotonic() + timeout
    try:
        while True:
            client.put(ArmKeys("arm0").cmd(kind), body)
            next_put = time.monotonic() + 1.0
            while time.monotonic() < next_put:
                if done():
                    return
                if time.monotonic() > deadline:
                    raise AssertionError(f"timed out waiting for {what}")
                time.sleep(0.05)
    finally:
        client.close()
