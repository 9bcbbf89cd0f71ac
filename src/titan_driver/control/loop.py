"""The fixed-rate loop's bookkeeping: cycle work time, worst cycle, deadline misses.

The loop is paced by the SYNC the driver sends. On wall time a cycle misses its deadline when it
ends more than ``slack`` of a period late; in lockstep there is no wall deadline, so a miss is a
cycle whose own work took longer than a period (what would have missed on a real-time clock).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field


@dataclass
class LoopStats:
    period: float
    slack: float = 0.1
    cycles: int = 0
    deadline_misses: int = 0
    worst_work: float = 0.0
    worst_cycle: float = 0.0
    recent_work: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    _last_start: float | None = None
    _rate_window: deque[float] = field(default_factory=lambda: deque(maxlen=100))

    def record(self, start: float, work: float, end: float, *, lockstep: bool) -> None:
        """One cycle: it began at ``start`` (wall), its own work took ``work`` s, it ended at ``end``."""
        self.cycles += 1
        self.recent_work.append(work)
        self.worst_work = max(self.worst_work, work)
        if self._last_start is not None:
            interval = start - self._last_start
            self.worst_cycle = max(self.worst_cycle, interval)
            self._rate_window.append(interval)
        self._last_start = start
        limit = self.period * (1.0 + self.slack)
        late = work > self.period if lockstep else (end - start) > limit
        if late:
            self.deadline_misses += 1

    @property
    def rate(self) -> float:
        """Measured cycle rate over the last 100 cycles (Hz)."""
        if not self._rate_window:
            return 0.0
        mean = sum(self._rate_window) / len(self._rate_window)
        return 1.0 / mean if mean > 0 else 0.0

    def work_percentiles(self) -> dict[str, float]:
        data = sorted(self.recent_work)
        if not data:
            return {"median": 0.0, "p99": 0.0}
        return {"median": data[len(data) // 2], "p99": data[min(len(data) - 1, int(len(data) * 0.99))]}


def sleep_until(deadline: float) -> None:
    """Sleep until ``deadline`` (monotonic s), finishing with a short spin for accuracy."""
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return
        time.sleep(remaining - 0.0005 if remaining > 0.001 else 0)
