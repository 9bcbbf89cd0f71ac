"""Shared pieces of the HIL scenarios: commands for the two processes, and reading their reports."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]
# Python in the VM runs ~10x slower than on the host; these bounds are wall-clock safety nets only:
# every assertion is on lockstep (simulated) time or on counts.
SLOW = 240.0


def sim_argv(channel: str, *extra: str) -> list[str]:
    return [*TITAN, "sim", "--bus", f"socketcan:{channel}", "--lockstep", *extra]


def driver_argv(channel: str, *extra: str) -> list[str]:
    return [*TITAN, "driver", "--bus", f"socketcan:{channel}", "--lockstep", "--no-zenoh", "--events", *extra]


def read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def events(log: str) -> list[dict[str, Any]]:
    out = []
    for line in log.splitlines():
        if line.startswith("{"):
            with contextlib.suppress(ValueError):
                out.append(json.loads(line))
    return out


def wait_for(predicate: Callable[[], Any], timeout: float = SLOW, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def write_overlay(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


class Process:
    """A process of the scenario: its Popen and its stdout+stderr in one log file."""

    def __init__(self, argv: list[str], log_path: Path) -> None:
        self.argv = argv
        self.log_path = log_path
        with log_path.open("wb") as log:
            self.popen = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
                start_new_session=True,
            )

    def read_log(self) -> str:
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout=timeout)

    def stop(self, grace: float = 5.0) -> None:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                return
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(timeout=grace)


class ProcessGroup:
    """Starts processes for a module-long scenario and stops them all at the end."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.processes: list[Process] = []

    def __call__(self, argv: list[str], name: str) -> Process:
        proc = Process(list(argv), self.directory / f"{name}.log")
        self.processes.append(proc)
        return proc

    def stop_all(self) -> None:
        for proc in reversed(self.processes):
            proc.stop()

    def logs(self) -> str:
        return "\n".join(f"--- {p.log_path.name} ---\n{p.read_log()[-3000:]}" for p in self.processes)
