"""The fixed-rate loop's bookkeeping: cycle work time, worst cycle, deadline misses.

The loop is paced by the SYNC the driver sends. On wall time a cycle misses its deadline when it
ends more than ``slack`` of a period late; in lockstep there is no wall deadline, so a miss is a
cycle whose own work took longer than a period (what would have missed on a real-time clock).
"""

from __future__ import annotations

import gc
import logging
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

LATENESS_SAMPLES = 1 << 16
"""Wake-up lateness kept (a ring, preallocated: nothing is allocated per cycle for it)."""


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
    lateness: list[float] = field(default_factory=lambda: [0.0] * LATENESS_SAMPLES)
    """Ring of wake-up lateness (s): when a paced cycle began after its due time; see :attr:`wakeups`."""
    wakeups: int = 0

    @property
    def last_start(self) -> float:
        """Monotonic time at which the last recorded cycle began (its SYNC went out right after)."""
        return self._last_start if self._last_start is not None else time.monotonic()

    def reset(self) -> None:
        """Forget what was counted (e.g. after start-up, to measure the steady state)."""
        self.cycles = self.deadline_misses = self.wakeups = 0
        self.worst_work = self.worst_cycle = 0.0
        self.recent_work.clear()
        self._rate_window.clear()
        self._last_start = None

    def record_wakeup(self, late: float) -> None:
        self.lateness[self.wakeups % LATENESS_SAMPLES] = late
        self.wakeups += 1

    def lateness_percentiles(self) -> dict[str, float]:
        """p50 / p99 / p99.9 / max of the wake-up lateness kept (s)."""
        data = sorted(self.lateness[: min(self.wakeups, LATENESS_SAMPLES)])
        if not data:
            return {"p50": 0.0, "p99": 0.0, "p999": 0.0, "max": 0.0}

        def pct(q: float) -> float:
            return data[min(len(data) - 1, int(len(data) * q))]

        return {"p50": pct(0.5), "p99": pct(0.99), "p999": pct(0.999), "max": data[-1]}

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


SPIN = 0.0002
"""s before a deadline that :func:`sleep_until` spends yielding instead of sleeping (timer slack)."""


def sleep_until(deadline: float, spin: float = SPIN) -> None:
    """Sleep until ``deadline`` (monotonic s), finishing with a short spin for accuracy."""
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return
        time.sleep(remaining - spin if remaining > 2 * spin else 0)


@dataclass(frozen=True)
class RealtimeSettings:
    """Real-time hygiene of the control loop's process (issue 10); each part can be turned off."""

    fifo_priority: int | None = 50
    """SCHED_FIFO priority (1..99) where permitted; None: leave the scheduler alone."""
    cpu: int | None = None
    """Pin the loop's process to this CPU where permitted; None: the last CPU of those allowed."""
    pin: bool = True
    gc_freeze: bool = True
    """gc.freeze() after start-up: the objects made so far are never scanned again."""
    gc_in_cycles: bool = False
    """False: the collector is off while the loop runs; a young-generation pass runs between cycles when
    at least :attr:`gc_slack` of a period is left before the next one."""
    gc_slack: float = 0.5
    switch_interval: float = 0.0005
    """sys.setswitchinterval while other threads exist in the process (s)."""
    spin: float = 0.0
    """s before each deadline spent yielding instead of sleeping. 0 with SCHED_FIFO and a 1 us timer slack
    (the kernel's timer wakes the loop on time); a spin of 0.2 ms cost 20 % of a core at 1 kHz here."""

    @classmethod
    def off(cls) -> RealtimeSettings:
        return cls(fifo_priority=None, pin=False, gc_freeze=False, gc_in_cycles=True, switch_interval=0.0, spin=SPIN)


def apply_realtime(settings: RealtimeSettings) -> list[str]:
    """Apply ``settings`` to this process; one line per part saying what it got (never raises)."""
    lines: list[str] = []
    if settings.fifo_priority is not None and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.fifo_priority))
            lines.append(f"scheduler: SCHED_FIFO priority {settings.fifo_priority}")
        except (PermissionError, OSError) as exc:
            lines.append(
                f"scheduler: SCHED_FIFO not permitted ({exc.strerror}; needs CAP_SYS_NICE or an rtprio limit): "
                "SCHED_OTHER"
            )
    else:
        lines.append("scheduler: left as is (SCHED_OTHER)")
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            pr_set_timerslack = 29
            ok = ctypes.CDLL(None).prctl(pr_set_timerslack, 1000, 0, 0, 0) == 0
        except (OSError, AttributeError):
            ok = False
        lines.append(
            f"timers: {'1 us slack' if ok else 'default slack'}; "
            + (f"spin {settings.spin * 1e6:.0f} us before each deadline" if settings.spin else "no spin")
        )
    if settings.pin and hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        cpu = settings.cpu if settings.cpu is not None else allowed[-1]
        try:
            os.sched_setaffinity(0, {cpu})
            lines.append(f"affinity: CPU {cpu} (of {allowed})")
        except (PermissionError, OSError) as exc:
            lines.append(f"affinity: CPU {cpu} not permitted ({exc.strerror}): CPUs {allowed}")
    else:
        lines.append("affinity: not pinned")
    if settings.gc_freeze:
        gc.collect()
        gc.freeze()
    if not settings.gc_in_cycles:
        gc.disable()
        lines.append(
            f"gc: {'frozen after start-up, ' if settings.gc_freeze else ''}off inside cycles; young-generation "
            f"passes only between cycles with >= {settings.gc_slack:.0%} of a period to spare"
        )
    else:
        lines.append(f"gc: {'frozen after start-up, ' if settings.gc_freeze else ''}automatic")
    if settings.switch_interval > 0 and threading.active_count() > 1:
        sys.setswitchinterval(settings.switch_interval)
        lines.append(
            f"threads: {threading.active_count()} in the process; switch interval {settings.switch_interval * 1e3:g} ms"
        )
    else:
        lines.append(
            f"threads: {threading.active_count()} in the process; switch interval left at "
            f"{sys.getswitchinterval() * 1e3:g} ms"
        )
    return lines


def fifo(priority: int | None) -> str:
    """SCHED_FIFO at ``priority`` for this process where permitted; says what it got (never raises).

    For the station's stand-ins for hardware (the simulator, the CAN hub), a little below the loop's
    priority: real servo processors and a real bus do not wait for the host's other processes either.
    """
    if not priority or not hasattr(os, "sched_setscheduler"):
        return "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return f"SCHED_OTHER (SCHED_FIFO not permitted: {exc.strerror})"
    return f"SCHED_FIFO priority {priority}"


class Pacer:
    """Paces a loop on wall time: the next start one period after the last, never a burst to catch up.

    Between cycles, with the collector off, it runs a young-generation pass when enough of the period
    is left (so garbage cannot pile up, and no pass ever lands inside a cycle).
    """

    def __init__(self, period: float, stats: LoopStats, settings: RealtimeSettings | None = None) -> None:
        self.period = period
        self.stats = stats
        self.settings = settings or RealtimeSettings.off()
        self.next_start = time.monotonic()
        self.collections = 0
        self.missed_periods = 0
        """Cycles that ended more than (1 + slack) periods after they were due: the same test for the
        driver and for an empty loop (the floor), so the two can be compared."""
        self._limit = period * (1.0 + stats.slack)

    def wait(self) -> None:
        period = self.period
        now = time.monotonic()
        if now - self.next_start > self._limit:
            self.missed_periods += 1
        self.next_start += period
        if now > self.next_start + period:
            self.next_start = now  # overran badly: do not try to catch up in a burst
        s = self.settings
        if not s.gc_in_cycles and self.next_start - now > s.gc_slack * period and gc.get_count()[0] > 200:
            gc.collect(0)
            self.collections += 1
        sleep_until(self.next_start, s.spin)
        self.stats.record_wakeup(time.monotonic() - self.next_start)

    def reset(self) -> None:
        self.missed_periods = self.collections = 0
