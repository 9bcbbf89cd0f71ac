"""The console's and monitor's zenoh client: one session, telemetry in, commands out.

Zenoh callbacks run on zenoh threads: they store the latest payload per topic under a lock and post a
coalescing :class:`TelemetryArrived`; the UI takes the latest with :meth:`ConsoleClient.take_latest`.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh
from textual.message import Message

from console.messages import DriverLiveliness, EventArrived, TelemetryArrived
from titan_driver.wire.commands import Command, command_payload
from titan_driver.wire.endpoints import threads_started_at
from titan_driver.wire.keys import COMMAND_KINDS, ArmKeys

log = logging.getLogger(__name__)


class ConsoleClient:
    """Subscribes to an arm's telemetry; with ``commanding`` also declares the console token and sends.

    With ``receive_priority`` the session is opened and the subscribers declared at that SCHED_FIFO level, so
    zenoh's threads and the callbacks' run at it: a sample is taken in at once however busy the machine is
    with ordinary processes (``wire.endpoints.threads_started_at``). ``receive_scheduling`` says what it got.
    """

    def __init__(
        self,
        keys: ArmKeys,
        open_session: Callable[[], zenoh.Session],
        sink: Callable[[Message], object],
        commanding: bool = True,
        receive_priority: int | None = None,
    ) -> None:
        self.keys = keys
        self.commanding = commanding
        self.receive_priority = receive_priority
        self.receive_scheduling = ""
        self._open = open_session
        self._sink = sink
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[dict[str, Any], float]] = {}
        self.last_rx: float | None = None
        self._pending = False
        self.session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._cmd_pubs: dict[str, zenoh.Publisher] = {}
        self.sent: int = 0

    def start(self) -> ConsoleClient:
        k = self.keys
        with threads_started_at(self.receive_priority) as self.receive_scheduling:
            self.session = s = self._open()
            self._entities.append(s.declare_subscriber(k.telemetry_all, self._telemetry))
            self._entities.append(s.liveliness().declare_subscriber(k.alive, self._alive, history=True))
        if self.receive_priority:
            level = logging.INFO if self.receive_scheduling.startswith("SCHED_FIFO") else logging.WARNING
            log.log(level, "telemetry received at %s", self.receive_scheduling)
        if self.commanding:
            self._entities.append(s.liveliness().declare_token(k.console_alive))
            for kind in COMMAND_KINDS:
                self._cmd_pubs[kind] = s.declare_publisher(k.cmd(kind), encoding=zenoh.Encoding.APPLICATION_JSON)
        return self

    def close(self) -> None:
        for ent in [*self._cmd_pubs.values(), *reversed(self._entities)]:
            try:
                ent.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        self._cmd_pubs.clear()
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                log.debug("session close failed", exc_info=True)
            self.session = None

    # --- zenoh threads ---------------------------------------------------------------------------

    def _telemetry(self, sample: zenoh.Sample) -> None:
        topic = str(sample.key_expr).rsplit("/", 1)[-1]
        try:
            payload = json.loads(sample.payload.to_bytes())
        except ValueError:
            log.warning("undecodable payload on %s", sample.key_expr)
            return
        now = time.monotonic()
        if topic == "events":
            self._sink(EventArrived(payload))
            return
        with self._lock:
            self._latest[topic] = (payload, now)
            self.last_rx = now
            post = not self._pending
            self._pending = True
        if post:  # at most one TelemetryArrived in flight: the UI reads whatever is latest
            self._sink(TelemetryArrived())

    def _alive(self, sample: zenoh.Sample) -> None:
        self._sink(DriverLiveliness(sample.kind == zenoh.SampleKind.PUT))

    # --- UI thread -------------------------------------------------------------------------------

    def take_latest(self) -> dict[str, dict[str, Any]]:
        """The newest payload per topic received so far (a copy)."""
        with self._lock:
            self._pending = False
            return {topic: payload for topic, (payload, _) in self._latest.items()}

    def age(self, now: float | None = None) -> float | None:
        """Seconds since the last telemetry sample, or None before the first one."""
        last = self.last_rx
        return None if last is None else (time.monotonic() if now is None else now) - last

    def send(self, command: Command) -> bool:
        """Put one command; False if this client cannot command or zenoh refused."""
        if not self.commanding:
            return False
        kind, data = command_payload(command)
        pub = self._cmd_pubs.get(kind)
        if pub is None:
            return False
        try:
            pub.put(data)
        except zenoh.ZError as exc:
            log.warning("command %s not sent: %s", kind, exc)
            return False
        self.sent += 1
        return True

    def send_replay(self, body: dict[str, Any]) -> bool:
        """Pause, speed or seek a replay (``titan/<arm>/replay/control``); a live driver has no such key."""
        if self.session is None:
            return False
        try:
            self.session.put(self.keys.topic("replay/control"), json.dumps(body).encode())
        except zenoh.ZError as exc:
            log.warning("replay control not sent: %s", exc)
            return False
        return True


def control_client_factory(
    arm: str, socket_path: str | None = None, receive_priority: int | None = None
) -> Callable[[Callable[[Message], object]], ConsoleClient]:
    """The operator console: one session on the driver's local control socket, commanding.

    ``receive_priority``: the SCHED_FIFO level the telemetry is received at (:class:`ConsoleClient`).
    """
    from titan_driver.wire.endpoints import control_socket_path, open_control_client

    path = socket_path or control_socket_path(arm)
    keys = ArmKeys(arm)
    return lambda sink: ConsoleClient(
        keys, lambda: open_control_client(path), sink, commanding=True, receive_priority=receive_priority
    )


def monitor_client_factory(
    arm: str, connect: list[str], receive_priority: int | None = None
) -> Callable[[Callable[[Message], object]], ConsoleClient]:
    """The read-only monitor: a peer connected to the driver's public endpoint (or a router)."""
    from titan_driver.wire.endpoints import open_session

    keys = ArmKeys(arm)
    return lambda sink: ConsoleClient(
        keys, lambda: open_session(connect=connect), sink, commanding=False, receive_priority=receive_priority
    )
