"""Probes shared by the recorder's process tests: a zenoh observer of the driver's joints and events."""

from __future__ import annotations

import json
import threading
import time

import zenoh

from titan_driver.wire.endpoints import open_session

MAX_LOSS = 0.100  # s: the bound


def _wait(pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class Observer:
    """A monitor in the test process: (receipt time, stamp) of every joints sample, and every event."""

    def __init__(self, endpoint: str) -> None:
        self.session = open_session(connect=[endpoint])
        self.joints: list[tuple[float, int]] = []
        self.events: list[dict] = []
        self._lock = threading.Lock()
        self._subs = [
            self.session.declare_subscriber("titan/arm0/joints", self._joints),
            self.session.declare_subscriber("titan/arm0/events", self._event),
        ]

    def _joints(self, sample: zenoh.Sample) -> None:
        stamp = json.loads(sample.payload.to_bytes())["header"]["stamp"]
        with self._lock:
            self.joints.append((time.time(), stamp["sec"] * 10**9 + stamp["nanosec"]))

    def _event(self, sample: zenoh.Sample) -> None:
        self.events.append(json.loads(sample.payload.to_bytes()))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()
