"""Deterministic data and a recording client for the console tests (no zenoh)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parents[1] / "apps" / "telemetry"))

from telemetry_source import demo_snapshot

from titan_driver.wire import payloads


def demo_payloads() -> dict[str, dict[str, Any]]:
    snap = demo_snapshot()
    snap.fma_tripped[2] = False
    data = {topic: build(snap) for topic, build in payloads.FAST_BUILDERS.items()}
    data["status"] = payloads.status_payload(snap)
    return data


class StaticClient:
    """Deterministic telemetry, never stale; records the commands the UI sends."""

    def __init__(self, sink, commanding: bool = True, data=None) -> None:
        self.sink = sink
        self.commanding = commanding
        self.data = data if data is not None else demo_payloads()
        self.sent: list[Any] = []
        self.fixed_age: float | None = 0.0

    def start(self):
        return self

    def close(self) -> None:
        pass

    def take_latest(self):
        return dict(self.data)

    def age(self, now=None):
        return self.fixed_age

    def send(self, command) -> bool:
        if not self.commanding:
            return False
        self.sent.append(command)
        return True
