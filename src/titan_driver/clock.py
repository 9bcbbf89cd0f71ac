"""Clocks: wall time for operators, or lockstep time that advances one control period per SYNC.

Watchdogs and timeouts read a Clock, so that a lockstep run gives the same result however slow the
machine is (DESIGN.md section 5).
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...


class WallClock:
    """Monotonic wall time (s)."""

    def now(self) -> float:
        return time.monotonic()


class LockstepClock:
    """Time that moves only when told: ``tick()`` advances one period."""

    def __init__(self, period: float, start: float = 0.0) -> None:
        self.period = period
        self._ticks = 0
        self._start = start

    def tick(self) -> None:
        self._ticks += 1

    @property
    def ticks(self) -> int:
        return self._ticks

    def now(self) -> float:
        return self._start + self._ticks * self.period
