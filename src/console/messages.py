"""App-wide messages. Zenoh threads only post these; they never touch a widget."""

from __future__ import annotations

from typing import Any

from textual.message import Message


class TelemetryArrived(Message):
    """New telemetry is waiting in the client; consecutive ones coalesce (the UI reads the latest)."""

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, TelemetryArrived)


class EventArrived(Message):
    """One event from ``titan/<arm>/events`` (never coalesced)."""

    def __init__(self, event: dict[str, Any]) -> None:
        super().__init__()
        self.event = event


class DriverLiveliness(Message):
    """The driver's liveliness token appeared or vanished."""

    def __init__(self, alive: bool) -> None:
        super().__init__()
        self.alive = alive
