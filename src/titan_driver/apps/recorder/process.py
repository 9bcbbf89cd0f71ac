"""``titan record`` as a process: a listener on the CAN bus and a zenoh subscriber of the driver's telemetry.

It joins the bus like candump (every frame, both directions, with the bus's timestamps) and zenoh like
any monitor (read-only, on the driver's public endpoint), so it costs the control loop nothing and keeps
recording when the driver dies.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

import can
import zenoh

from titan_driver.apps.recorder.core import Recorder
from titan_driver.apps.recorder.files import describe_config
from titan_driver.apps.telemetry.service import INCIDENT_TOPIC
from titan_driver.transport.bus import BusSpec, open_bus
from titan_driver.wire.endpoints import close_quietly, open_session
from titan_driver.wire.keys import ArmKeys

log = logging.getLogger(__name__)


class RecorderProcess:
    """Wires a :class:`Recorder` to a CAN bus (optional) and a zenoh session."""

    def __init__(
        self,
        config: Any,
        *,
        directory: Path | None,
        bus: BusSpec | None,
        connect: list[str],
        black_box: bool = True,
    ) -> None:
        self.config = config
        self.keys = ArmKeys(config.arm.name)
        self.bus_spec = bus
        self.connect = connect
        self.recorder = Recorder(
            config.record,
            config.arm.name,
            directory=directory,
            can_channel=str(bus.channel) if bus is not None else "can0",
            metadata={**describe_config(config), "bus": str(bus) if bus else "none"},
            on_incident=self._incident,
            black_box=black_box,
        )
        self.bus: can.BusABC | None = None
        self.session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._stop = threading.Event()
        self._can_thread: threading.Thread | None = None
        self._config_seen = threading.Event()

    def start(self) -> RecorderProcess:
        self.recorder.start()
        if self.bus_spec is not None:
            self.bus = open_bus(self.bus_spec)
            self._can_thread = threading.Thread(target=self._read_can, name="titan-record-can", daemon=True)
            self._can_thread.start()
        self.session = s = open_session(connect=self.connect)
        k = self.keys
        self._entities.append(s.declare_subscriber(k.telemetry_all, self._sample))
        self._entities.append(s.liveliness().declare_subscriber(k.alive, self._alive, history=True))
        return self

    def close(self) -> None:
        self._stop.set()
        if self._can_thread is not None:
            self._can_thread.join(timeout=2)
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        if self.bus is not None:
            self._drain_can()  # what the bus delivered before the stop is recorded too
            self.bus.shutdown()
        self.recorder.close()  # a pending incident is written (and announced) before the session goes
        close_quietly(self.session)

    # --- threads -----------------------------------------------------------------------------------
    def _read_can(self) -> None:
        assert self.bus is not None
        frame = self.recorder.frame
        recv = self.bus.recv
        failing = False
        while not self._stop.is_set():
            try:
                msg = recv(0.1)
            except can.CanError as exc:
                if not failing:  # once per outage (a hub gone at the station's end), not ten times a second
                    log.warning("recorder: CAN receive failed: %s", exc)
                failing = True
                time.sleep(0.1)
                continue
            failing = False
            if msg is not None:
                frame(msg)

    def _drain_can(self) -> None:
        assert self.bus is not None
        for _ in range(100_000):  # bounded: a bus still busy cannot hold the stop forever
            try:
                msg = self.bus.recv(0.05)
            except can.CanError:
                return
            if msg is None:
                return
            self.recorder.frame(msg)

    def _sample(self, sample: zenoh.Sample) -> None:
        self.recorder.telemetry(str(sample.key_expr), sample.payload.to_bytes())

    def _alive(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        note = json.dumps({"kind": "driver_alive" if alive else "driver_gone", "stamp": _stamp()}).encode()
        self.recorder.telemetry(f"{self.keys.prefix}/recorder", note)
        if alive:
            threading.Thread(target=self._query_config, daemon=True).start()

    def _query_config(self) -> None:
        """The resolved configuration, on the ``config`` channel (repeated at the start of each segment)."""
        assert self.session is not None
        for _ in range(20):
            try:
                for reply in self.session.get(self.keys.config, timeout=1.0):
                    if reply.ok is not None:
                        self.recorder.telemetry(self.keys.config, reply.ok.payload.to_bytes())
                        self._config_seen.set()
                        return
            except zenoh.ZError as exc:
                log.debug("config query failed: %s", exc)
            if self._stop.wait(0.25):
                return

    def _incident(self, path: Path, cause: str) -> None:
        if self.session is None:
            return
        body = {"cause": cause, "file": str(path)}
        try:  # the driver lists it on its events topic (peers do not forward one another's puts)
            self.session.put(
                self.keys.topic(INCIDENT_TOPIC), json.dumps(body).encode(), encoding=zenoh.Encoding.APPLICATION_JSON
            )
        except zenoh.ZError as exc:
            log.warning("recorder: incident event not published: %s", exc)


def _stamp() -> dict[str, int]:
    ns = time.time_ns()
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
