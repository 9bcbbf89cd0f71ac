"""Publishes snapshots and events on one or more zenoh sessions, from its own thread.

The control loop only calls :meth:`TelemetryPublisher.submit` (stores a reference, no I/O, no
encoding) and :meth:`TelemetryPublisher.event` (appends to a deque): the JSON encoding and the zenoh
puts happen on the publisher thread at the telemetry rate, so telemetry cannot stall the loop.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import zenoh

from titan_driver.wire import payloads
from titan_driver.wire.keys import FAST_TOPICS, ArmKeys
from titan_driver.wire.snapshot import StationSnapshot

log = logging.getLogger(__name__)


@dataclass
class PublishStats:
    """Cost of publishing, measured on the publisher thread (s)."""

    fast_cycles: int = 0
    status_cycles: int = 0
    events: int = 0
    fast_cost_total: float = 0.0
    fast_cost_max: float = 0.0

    @property
    def fast_cost_mean(self) -> float:
        return self.fast_cost_total / self.fast_cycles if self.fast_cycles else 0.0


class TelemetryPublisher:
    """Encodes a :class:`StationSnapshot` into the ``titan/<arm>/*`` topics and puts them."""

    def __init__(
        self,
        sessions: Sequence[zenoh.Session],
        keys: ArmKeys,
        telemetry_rate_hz: float = 50.0,
        status_rate_hz: float = 10.0,
    ) -> None:
        if not 0.0 < telemetry_rate_hz <= 1000.0:
            raise ValueError(f"telemetry rate {telemetry_rate_hz} Hz must be in (0, 1000]")
        if not 0.0 < status_rate_hz <= telemetry_rate_hz:
            raise ValueError(f"status rate {status_rate_hz} Hz must be in (0, telemetry rate]")
        self.keys = keys
        self.fast_period = 1.0 / telemetry_rate_hz
        self.status_period = 1.0 / status_rate_hz
        self.stats = PublishStats()
        self._publishers: dict[str, list[zenoh.Publisher]] = {
            topic: [
                s.declare_publisher(
                    keys.topic(topic),
                    encoding=zenoh.Encoding.APPLICATION_JSON,
                    express=True,
                    congestion_control=zenoh.CongestionControl.DROP
                    if topic not in ("events", "commands")
                    else zenoh.CongestionControl.BLOCK,
                )
                for s in sessions
            ]
            for topic in (*FAST_TOPICS, "status", "events", "commands")
        }
        self._latest: StationSnapshot | None = None
        self._published: StationSnapshot | None = None
        self._events: collections.deque[dict[str, Any]] = collections.deque(maxlen=1000)
        self._commands: collections.deque[dict[str, Any]] = collections.deque(maxlen=1000)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- called by the control loop (any thread) -------------------------------------------------

    def submit(self, snapshot: StationSnapshot) -> None:
        """Hand over the latest snapshot; it must not be mutated afterwards. O(1), never blocks."""
        self._latest = snapshot

    def event(self, kind: str, stamp: float | None = None, **fields: Any) -> None:
        """Queue an event for prompt publication on ``events``; never blocks."""
        self._events.append(payloads.event_payload(time.time() if stamp is None else stamp, kind, **fields))
        self._wake.set()

    def command(self, stamp: float, **fields: Any) -> None:
        """Queue an operator command (accepted or rejected, with its source) for ``commands``; never blocks.

        Every command, rate commands included, for recorders: the events topic lists only the rare ones."""
        self._commands.append(payloads.event_payload(stamp, "command", **fields))
        self._wake.set()

    @property
    def latest(self) -> StationSnapshot | None:
        return self._latest

    # --- synchronous publishing (the thread, tests, benchmarks) ---------------------------------

    def _put(self, topic: str, data: bytes) -> None:
        for pub in self._publishers[topic]:
            pub.put(data)

    def put_encoded(self, topic: str, data: bytes) -> None:
        """One topic's payload, already encoded, on every session (the joints, sent ahead of the snapshot)."""
        self._put(topic, data)

    def publish_fast(self, snapshot: StationSnapshot, skip: tuple[str, ...] = ()) -> None:
        """joints, wrench, pose, fma (those not in ``skip``: already put with :meth:`put_encoded`)."""
        t0 = time.perf_counter()
        for topic, build in payloads.FAST_BUILDERS.items():
            if topic not in skip:
                self._put(topic, payloads.encode(build(snapshot)))
        cost = time.perf_counter() - t0
        st = self.stats
        st.fast_cycles += 1
        st.fast_cost_total += cost
        st.fast_cost_max = max(st.fast_cost_max, cost)

    def publish_status(self, snapshot: StationSnapshot) -> None:
        self._put("status", payloads.encode(payloads.status_payload(snapshot)))
        self.stats.status_cycles += 1

    def flush_events(self) -> None:
        while self._commands:
            body = self._commands.popleft()
            try:
                self._put("commands", payloads.encode(body))
            except (TypeError, ValueError) as exc:
                log.warning("command note not JSON-able: %s", exc)
        while self._events:
            body = self._events.popleft()
            try:
                data = payloads.encode(body)
            except (TypeError, ValueError) as exc:
                log.warning("event %r not JSON-able: %s", body.get("kind"), exc)
                continue
            self._put("events", data)
            self.stats.events += 1

    # --- the publisher thread ---------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="titan-telemetry", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        next_fast = next_status = time.monotonic()
        while not self._stop.is_set():
            self._wake.wait(max(0.0, min(next_fast, next_status) - time.monotonic()))
            self._wake.clear()
            try:
                self.flush_events()
                now = time.monotonic()
                snap = self._latest
                if now >= next_fast:
                    next_fast = max(next_fast + self.fast_period, now)
                    if snap is not None and snap is not self._published:
                        self.publish_fast(snap)
                        self._published = snap
                if now >= next_status:
                    next_status = max(next_status + self.status_period, now)
                    if snap is not None:
                        self.publish_status(snap)
            except Exception:  # a zenoh hiccup must not end telemetry for good
                log.exception("telemetry publishing failed")

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        try:
            self.flush_events()
        except Exception:
            log.debug("events not flushed at close", exc_info=True)
        for pubs in self._publishers.values():
            for pub in pubs:
                try:
                    pub.undeclare()
                except Exception:
                    log.debug("publisher undeclare failed", exc_info=True)
