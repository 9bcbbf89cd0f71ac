"""The driver's zenoh side in one object: public and control sessions, telemetry, commands, liveliness.

Thread model: :meth:`TelemetryService.submit`, :meth:`~TelemetryService.event` and
:meth:`~TelemetryService.drain_commands` are called from the control loop and never block. Zenoh
callbacks (zenoh's own threads) only parse, validate and put on a :class:`queue.SimpleQueue`; the
publisher has its own thread.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from titan_driver.apps.telemetry.publisher import TelemetryPublisher
from titan_driver.errors import CommandRejected
from titan_driver.wire import payloads
from titan_driver.wire.commands import (
    Command,
    CommandLimits,
    ConsoleLost,
    RateCommand,
    describe,
    parse_command,
)
from titan_driver.wire.endpoints import (
    DEFAULT_LISTEN,
    close_quietly,
    control_socket_path,
    open_control_listener,
    open_session,
)
from titan_driver.wire.keys import ArmKeys
from titan_driver.wire.snapshot import StationSnapshot

log = logging.getLogger(__name__)

INCIDENT_TOPIC = "recorder/incident"
"""Where the recorder says it wrote an incident file; the driver re-publishes it on ``events``."""

REMOTE_REJECT_REASON = "commands are taken only on the local control endpoint; this peer is read-only"


@dataclass(frozen=True)
class ServiceSettings:
    """Zenoh settings of the driver service."""

    arm: str = "arm0"
    listen: tuple[str, ...] = DEFAULT_LISTEN
    """Endpoints of the public (telemetry, read-only) session."""
    connect: tuple[str, ...] = ()
    """Peers or routers the public session connects to."""
    control_socket: str | None = None
    """Path of the control socket; default ``$XDG_RUNTIME_DIR/titan/titan-<arm>.sock``."""
    control_socket_mode: int = 0o600
    control_socket_group: str | None = None
    """Group that may also command (with mode 0660), e.g. for a second operator station."""
    telemetry_rate_hz: float = 50.0
    status_rate_hz: float = 10.0
    limits: CommandLimits = field(default_factory=CommandLimits)
    rejected_event_interval_s: float = 1.0
    """At most one ``command_rejected`` event per key and interval for remote puts (others counted)."""

    @property
    def keys(self) -> ArmKeys:
        return ArmKeys(self.arm)

    @classmethod
    def from_config(cls, config: Any, **overrides: Any) -> ServiceSettings:
        """From a ``TitanConfig`` (its ``arm.name`` and ``telemetry`` section); overrides win (CLI flags)."""
        t = config.telemetry
        values: dict[str, Any] = {
            "arm": config.arm.name,
            "listen": tuple(t.listen),
            "connect": tuple(t.connect),
            "telemetry_rate_hz": float(t.telemetry_rate),
            "status_rate_hz": float(t.status_rate),
            "limits": CommandLimits.from_config(config),
        }
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)

    @property
    def control_path(self) -> Path:
        return Path(self.control_socket) if self.control_socket else control_socket_path(self.arm)


class ConsoleWatch:
    """Watches the console's liveliness token; its disappearance means: freeze."""

    def __init__(self, session: zenoh.Session, keys: ArmKeys, on_change: Callable[[bool], None]) -> None:
        self.present = False
        self.ever_seen = False
        self.lost_at: float | None = None
        self._on_change = on_change
        self._sub = session.liveliness().declare_subscriber(keys.console_alive, self._sample, history=True)

    def _sample(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        if alive == self.present:
            return
        self.present = alive
        if alive:
            self.ever_seen = True
            self.lost_at = None
        else:
            self.lost_at = time.monotonic()
        self._on_change(alive)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:
            log.debug("console watch undeclare failed", exc_info=True)


class TelemetryService:
    """Opens both sessions and wires telemetry, the command endpoint and liveliness."""

    def __init__(
        self,
        settings: ServiceSettings | None = None,
        config_provider: Callable[[], dict[str, Any]] | None = None,
        on_command: Callable[[Command | ConsoleLost], None] | None = None,
        publisher_thread: bool = True,
    ) -> None:
        self.settings = settings or ServiceSettings()
        self.keys = self.settings.keys
        self.commands: queue.SimpleQueue[Command | ConsoleLost] = queue.SimpleQueue()
        self._config_provider = config_provider or dict
        self._on_command = on_command
        self._publisher_thread = publisher_thread
        """False: the owner calls ``publisher.publish_fast`` itself (the telemetry side, per cycle received)."""
        self._reject_log: dict[str, tuple[float, int]] = {}
        self._reject_lock = threading.Lock()
        self.public: zenoh.Session | None = None
        self.control: zenoh.Session | None = None
        self.publisher: TelemetryPublisher | None = None
        self.console: ConsoleWatch | None = None
        self._declared: list[Any] = []

    # --- life cycle ---------------------------------------------------------------------------

    def start(self) -> TelemetryService:
        s = self.settings
        try:
            self.public = open_session(listen=s.listen, connect=s.connect)
            self.control = open_control_listener(
                s.control_path, mode=s.control_socket_mode, group=s.control_socket_group
            )
            # The operator's console (the control session) gets each sample first: its put comes before the
            # public one (about 0.1 ms each here).
            sessions = (self.control, self.public)
            self.publisher = TelemetryPublisher(sessions, self.keys, s.telemetry_rate_hz, s.status_rate_hz)
            for session in sessions:
                self._declared.append(session.liveliness().declare_token(self.keys.alive))
                self._declared.append(session.declare_queryable(self.keys.config, self._answer_config))
            self._declared.append(self.control.declare_subscriber(self.keys.cmd_all, self._control_command))
            self._declared.append(self.public.declare_subscriber(self.keys.cmd_all, self._remote_command))
            self._declared.append(self.public.declare_subscriber(self.keys.topic(INCIDENT_TOPIC), self._incident))
            self.console = ConsoleWatch(self.control, self.keys, self._console_changed)
            if self._publisher_thread:
                self.publisher.start()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        if self.publisher is not None:
            self.publisher.close()
        if self.console is not None:
            self.console.close()
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._declared.clear()
        close_quietly(self.control)
        close_quietly(self.public)
        if self.control is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.settings.control_path)
        self.control = self.public = None
        self.publisher = None
        self.console = None

    def __enter__(self) -> TelemetryService:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the control loop's side ----------------------------------------------------------------

    def submit(self, snapshot: StationSnapshot) -> None:
        """The latest snapshot; published at the telemetry rate by the publisher thread."""
        if self.publisher is not None:
            self.publisher.submit(snapshot)

    def event(self, kind: str, **fields: Any) -> None:
        """Publish an event (FMA trip, fault, mode change, ...) on ``titan/<arm>/events``."""
        if self.publisher is not None:
            self.publisher.event(kind, **fields)

    def drain_commands(self) -> list[Command | ConsoleLost]:
        """Every command accepted since the last call, oldest first."""
        out: list[Command | ConsoleLost] = []
        while True:
            try:
                out.append(self.commands.get_nowait())
            except queue.Empty:
                return out

    def reject(self, command: Command, reason: str) -> None:
        """The driver refused an accepted-looking command (e.g. release while faulted): say so."""
        self.event("command_rejected", source="console", reason=reason, **describe(command))
        self._note_command(source="console", accepted=False, reason=reason, by="driver", **describe(command))

    def _note_command(self, **fields: Any) -> None:
        """Every operator command on ``commands`` (for the recorder), from any thread; never blocks."""
        if self.publisher is not None:
            self.publisher.command(time.time(), **fields)

    @property
    def console_present(self) -> bool:
        return bool(self.console and self.console.present)

    # --- zenoh callbacks (zenoh threads) ----------------------------------------------------------

    def _answer_config(self, query: zenoh.Query) -> None:
        try:
            data = payloads.encode(self._config_provider())
        except Exception as exc:
            query.reply_err(f"configuration not available: {exc}")
            return
        query.reply(self.keys.config, data, encoding=zenoh.Encoding.APPLICATION_JSON)

    def _deliver(self, item: Command | ConsoleLost) -> None:
        self.commands.put(item)
        if self._on_command is not None:
            try:
                self._on_command(item)
            except Exception:
                log.exception("on_command callback failed")

    def _control_command(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        kind = self.keys.command_kind(key)
        if kind is None:
            self.event("command_rejected", source="console", key=key, reason=f'unknown command key "{key}"')
            return
        try:
            command = parse_command(kind, sample.payload.to_bytes(), self.settings.limits)
        except CommandRejected as exc:
            self.event("command_rejected", source="console", key=key, reason=str(exc))
            self._note_command(source="console", accepted=False, key=key, reason=str(exc))
            return
        self._deliver(command)
        self._note_command(source="console", accepted=True, **describe(command))
        if not isinstance(command, RateCommand):
            self.event("command_accepted", source="console", **describe(command))

    def _remote_command(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        now = time.monotonic()
        with self._reject_lock:
            last, suppressed = self._reject_log.get(key, (-1e9, 0))
            if now - last < self.settings.rejected_event_interval_s:
                self._reject_log[key] = (last, suppressed + 1)
                return
            self._reject_log[key] = (now, 0)
        self.event("command_rejected", source="remote", key=key, reason=REMOTE_REJECT_REASON, suppressed=suppressed)
        self._note_command(source="remote", accepted=False, key=key, reason=REMOTE_REJECT_REASON)

    def _incident(self, sample: zenoh.Sample) -> None:
        """The recorder (its own process, a peer) wrote an incident file: list it among the driver's events."""
        try:
            body = payloads.decode(sample.payload.to_bytes())
            cause, file = str(body["cause"])[:64], str(body["file"])[:512]
        except (ValueError, KeyError, TypeError):
            log.warning("undecodable incident note on %s", sample.key_expr)
            return
        self.event("incident", source="recorder", cause=cause, file=file)

    def _console_changed(self, alive: bool) -> None:
        if alive:
            self.event("console_connected")
        else:
            self._deliver(ConsoleLost())
            self.event("console_lost", reason="console liveliness token gone: freezing")
