"""Shared pieces of the HIL scenarios: commands for the two processes, and reading their reports."""

from __future__ import annotations

import contextlib
import json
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
