"""A whole station in this process for tests: simulator + driver + zenoh service on loopback.

Real zenoh sessions (tcp/127.0.0.1:<free port>, scouting off) and the control endpoint on a unix
socket in the test's temporary directory.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from titan_driver.apps.station import Station
from titan_driver.apps.telemetry import ArmKeys, ModeCommand
from titan_driver.config import load_config
from titan_driver.control.driver import ArmDriver
from titan_driver.wire.commands import command_payload
from titan_driver.wire.endpoints import open_control_client


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
    station: Station
    endpoint: str
    socket: Path

    @property
    def driver(self) -> ArmDriver:
        return self.station.driver


@contextlib.contextmanager
def running_station(tmp_path: Path, *, cartesian: bool = False) -> Iterator[RunningStation]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sock = tmp_path / "run" / "titan-arm0.sock"
    station = Station.create(load_config(), in_process_sim=True, listen=[endpoint], control_socket=str(sock))
    stop = threading.Event()
    thread = threading.Thread(target=station.run, args=(None, stop), daemon=True)
    thread.start()
    try:
        wait_for(lambda: station.driver.mode.value == "hold", what="the driver to be ready")
        if cartesian:  # as a console would: a mode command on the control socket, applied in the loop
            client = open_control_client(sock)
            try:
                time.sleep(0.3)
                kind, body = command_payload(ModeCommand("cartesian"))
                client.put(ArmKeys("arm0").cmd(kind), body)
                wait_for(lambda: station.driver.mode.value == "cartesian", what="cartesian mode")
            finally:
                client.close()
        yield RunningStation(station, endpoint, sock)
    finally:
        stop.set()
        thread.join(timeout=5)
        station.close()


@contextlib.contextmanager
def station_process(tmp_path: Path, *, start_mode: str = "cartesian") -> Iterator[RunningStation]:
    """``titan driver --sim`` in its own process (real time), so that a Textual app in the test's
    process cannot starve the simulator's or the driver's threads."""
    import subprocess
    import sys

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sock = tmp_path / "run" / "titan-arm0.sock"
    # On a loaded 2-core machine this test's Textual app and the station's threads share the cores;
    # wider watchdogs keep a late heartbeat from freezing the arm in the middle of a console test.
    overlay = tmp_path / "loaded-machine.yaml"
    overlay.write_text("arm: {heartbeat_timeout: 1.5 s}\njr3: {stale_timeout: 1 s}\n")
    log = (tmp_path / "driver.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--listen", endpoint,
         "--control-socket", str(sock), "--start-mode", start_mode, "--events", "--config", str(overlay)],
        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        wait_for(lambda: sock.exists() and f'"new": "{start_mode}"' in (tmp_path / "driver.log").read_text(),
                 timeout=60, what=f"the driver in {start_mode} mode")  # fmt: skip
        yield RunningStation(None, endpoint, sock)  # type: ignore[arg-type]
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
