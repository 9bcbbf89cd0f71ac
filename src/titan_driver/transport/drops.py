"""Counting what the receive path drops, with the reason, so nothing raises out of it.

The E2E receive gate's reasons (``devices/servo.py``): CRC (length or CRC wrong), COUNTER (repeated or
out of sequence), IMPLAUSIBLE (out of range, or faster than the joint can move), SUSPICIOUS (a frame
that another sender's would explain: a counter conflict, a contradicted boot-up or heartbeat state).
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
from enum import Enum


class DropReason(Enum):
    UNKNOWN_ID = "unknown ID"
    WRONG_LENGTH = "wrong length"
    CRC = "E2E CRC or length wrong"
    COUNTER = "counter out of sequence"
    COUNTER_JUMP = "counter out of sequence"  # the same reason (an alias): the name the driver's status uses
    IMPLAUSIBLE = "value implausible"
    SUSPICIOUS = "suspicious frame"
    OUT_OF_RANGE = "value out of range"
    REMOTE_FRAME = "remote frame"
    EXTENDED_ID = "extended ID"
    HANDLER_ERROR = "handler error"
    STALE_NODE = "frame from a node not in service"


@dataclass(frozen=True)
class DroppedFrame:
    can_id: int
    reason: DropReason
    detail: str


class DropCounter:
    """Per-reason counts plus the last few drops, for the console and the status topic."""

    def __init__(self, keep: int = 32) -> None:
        self.counts: Counter[DropReason] = Counter()
        self.recent: deque[DroppedFrame] = deque(maxlen=keep)

    def drop(self, can_id: int, reason: DropReason, detail: str = "") -> None:
        self.counts[reason] += 1
        self.recent.append(DroppedFrame(can_id, reason, detail))

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, int]:
        return {reason.value: n for reason, n in self.counts.items()}
