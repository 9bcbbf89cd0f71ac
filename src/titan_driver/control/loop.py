"""The fixed-rate loop's bookkeeping: cycle work time, worst cycle, deadline misses.

The loop is paced by the SYNC the driver sends. On wall time a cycle misses its deadline when it
ends more than ``slack`` of a period late; in lockstep there is no wall deadline, so a miss is a
cycle whose own work took longer than a period (what would have missed on a real-time clock).
"""

from __future__ import annotations

import bisect
import gc
import gzip
import itertools
import logging
import math
import os
import struct
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


class DurationHistogram:
    """Durations (s) in log-spaced bins of about 3 %: percentiles in constant time and memory.

    A sorted ring of the last 65 536 samples cost 3 ms to sort at 1 kHz, inside the cycle that asked
    for a report; the bins cost one ``frexp`` per sample, and a percentile is a walk of 800 counts.
    Resolution: 32 bins per octave from 1 us up to 2^20 us (about 1 s); below 1 us is one bin.
    """

    BINS_PER_OCTAVE = 32
    OCTAVES = 21

    def __init__(self) -> None:
        self.counts = [0] * (self.BINS_PER_OCTAVE * self.OCTAVES + 1)
        self.n = 0
        self.max = 0.0

    def clear(self) -> None:
        for i in range(len(self.counts)):
            self.counts[i] = 0
        self.n = 0
        self.max = 0.0

    def add(self, seconds: float) -> None:
        us = seconds * 1e6
        if us < 1.0:
            index = 0
        else:
            mantissa, exponent = math.frexp(us)  # us = mantissa * 2**exponent, 0.5 <= mantissa < 1
            per = self.BINS_PER_OCTAVE
            index = (exponent - 1) * per + int((mantissa - 0.5) * 2 * per) + 1
            top = len(self.counts) - 1
            if index > top:  # min(index, top), twice per cycle: no builtin call
                index = top
        self.counts[index] += 1
        self.n += 1
        if seconds > self.max:
            self.max = seconds

    def bins(self) -> list[list[int]]:
        """The non-empty bins as ``[index, count]`` pairs: what :meth:`merge` takes (e.g. from a ``--report``)."""
        counts = self.counts
        return [[i, counts[i]] for i in itertools.compress(range(len(counts)), counts)]  # C walks the empty ones

    def merge(self, bins: list[list[int]], maximum: float) -> None:
        """Add another histogram's :meth:`bins` and largest sample: runs measured apart, percentiles together."""
        for index, count in bins:
            self.counts[index] += count
            self.n += count
        self.max = max(self.max, maximum)

    def _upper_edge(self, index: int) -> float:
        if index == 0:
            return 1e-6
        octave, sub = divmod(index - 1, self.BINS_PER_OCTAVE)
        return (2.0**octave) * (1.0 + (sub + 1) / self.BINS_PER_OCTAVE) * 1e-6

    def percentile(self, q: float) -> float:
        """The upper edge of the bin holding the ``q`` quantile (s), at most the largest sample."""
        return self.percentiles((q,))[0]

    def percentiles(self, qs: tuple[float, ...]) -> list[float]:
        """:meth:`percentile` of each of ``qs`` from one cumulative sum (the report asks for three or four at a
        time, inside a cycle: a walk of the bins in Python per quantile cost about 20 us each at 1 kHz)."""
        if self.n == 0:
            return [0.0] * len(qs)
        cumulative = list(itertools.accumulate(self.counts))
        top = len(self.counts) - 1  # the overflow bin: no upper edge but the maximum
        out = []
        for q in qs:
            index = bisect.bisect_right(cumulative, min(self.n - 1, int(self.n * q)))
            out.append(self.max if index >= top else min(self._upper_edge(index), self.max))
        return out


@dataclass
class LoopStats:
    period: float
    slack: float = 0.1
    cycles: int = 0
    deadline_misses: int = 0
    worst_work: float = 0.0
    worst_cycle: float = 0.0
    work: DurationHistogram = field(default_factory=DurationHistogram)
    """Each cycle's own work (s), since the start or the last :meth:`reset`."""
    _last_start: float | None = None
    _rate_window: deque[float] = field(default_factory=lambda: deque(maxlen=100))
    lateness: DurationHistogram = field(default_factory=DurationHistogram)
    """Wake-up lateness (s): how long after its due time a paced cycle began."""
    feedback_wait: DurationHistogram = field(default_factory=DurationHistogram)
    """From the SYNC out to the last feedback of the cycle in (s): the nodes' round trip."""
    last_work: float = 0.0
    """The last cycle's own work (s): after its feedback was in, until its commands were sent."""
    last_end: float = 0.0
    """Monotonic time at which the last cycle's commands were sent."""

    @property
    def wakeups(self) -> int:
        return self.lateness.n

    @property
    def last_start(self) -> float:
        """Monotonic time at which the last recorded cycle began (its SYNC went out right after)."""
        return self._last_start if self._last_start is not None else time.monotonic()

    def time_left(self) -> float:
        """s until the next cycle is due (negative: it is late): what a hook may still spend in this one."""
        return self.last_start + self.period - time.monotonic()

    def reset(self) -> None:
        """Forget what was counted (e.g. after start-up, to measure the steady state)."""
        self.cycles = self.deadline_misses = 0
        self.lateness.clear()
        self.feedback_wait.clear()
        self.worst_work = self.worst_cycle = 0.0
        self.work.clear()
        self._rate_window.clear()
        self._last_start = None

    def record_wakeup(self, late: float) -> None:
        self.lateness.add(late)

    def lateness_percentiles(self) -> dict[str, float]:
        """p50 / p99 / p99.9 / max of the wake-up lateness (s), to the histogram's 3 %."""
        return _tail(self.lateness)

    def record(self, start: float, work: float, end: float, *, lockstep: bool) -> None:
        """One cycle: it began at ``start`` (wall), its own work took ``work`` s, it ended at ``end``."""
        self.cycles += 1
        self.last_work = work
        self.last_end = end
        self.work.add(work)
        self.feedback_wait.add(end - start - work)
        if work > self.worst_work:  # max(), as the builtin decides it (the per-cycle call: no builtin calls)
            self.worst_work = work
        if self._last_start is not None:
            interval = start - self._last_start
            if interval > self.worst_cycle:
                self.worst_cycle = interval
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

    def feedback_wait_percentiles(self) -> dict[str, float]:
        """p50 / p99 / p99.9 / max of the SYNC -> feedback time (s), to the histogram's 3 %."""
        return _tail(self.feedback_wait)

    def work_percentiles(self) -> dict[str, float]:
        """Median and p99 of the cycles' own work (s), to the histogram's 3 %."""
        median, p99 = self.work.percentiles((0.5, 0.99))
        return {"median": median, "p99": p99}


def _tail(h: DurationHistogram) -> dict[str, float]:
    p50, p99, p999 = h.percentiles((0.5, 0.99, 0.999))
    return {"p50": p50, "p99": p99, "p999": p999, "max": h.max}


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
    cpu_dma_latency: int | None = 0
    """us of wake-up latency the loop's process asks the kernel's PM QoS for, through /dev/cpu_dma_latency,
    while it runs (as cyclictest does); None: leave the idle states alone. With 0 an idle CPU polls instead of
    halting, where the kernel has a cpuidle driver to act on the request: a halted vCPU can take a few hundred
    us to wake for the nodes' replies. Without one (``/sys/devices/system/cpu/cpuidle/current_driver`` is
    ``none``, as on the firecracker VMs measured on 2026-12-25) idle CPUs halt whatever is asked, and the
    start-up line says so (:func:`request_wakeup_latency`)."""

    @classmethod
    def off(cls) -> RealtimeSettings:
        return cls(
            fifo_priority=None,
            pin=False,
            gc_freeze=False,
            gc_in_cycles=True,
            switch_interval=0.0,
            spin=SPIN,
            cpu_dma_latency=None,
        )


_LATENCY_REQUEST: list[Any] = []
"""The open /dev/cpu_dma_latency: the request holds while the file is open (for the process's life)."""


CPUIDLE_DRIVER = "/sys/devices/system/cpu/cpuidle/current_driver"


def cpuidle_driver(path: str = CPUIDLE_DRIVER) -> str | None:
    """The kernel's cpuidle driver (``intel_idle``, ``acpi_idle``, ``haltpoll``...), None where there is none: then
    an idle CPU runs the architecture's default idle (``hlt`` on x86), and no PM QoS request changes that."""
    try:
        name = Path(path).read_text().strip()
    except OSError:
        return None
    return None if name in ("", "none") else name


def request_wakeup_latency(
    microseconds: int, device: str = "/dev/cpu_dma_latency", cpuidle: str = CPUIDLE_DRIVER
) -> str:
    """Ask the kernel's PM QoS for at most ``microseconds`` of CPU wake-up latency; says what it got (and when the
    kernel has no cpuidle driver to act on it)."""
    if _LATENCY_REQUEST:
        return f"wake-up latency: {microseconds} us already requested"
    try:
        # held open on purpose: closing it ends the request (and never created: it is a device)
        f = os.fdopen(os.open(device, os.O_WRONLY), "wb", buffering=0)
    except OSError as exc:
        return f"wake-up latency: {device} not available ({exc.strerror}): CPUs may halt when idle"
    try:
        f.write(struct.pack("i", microseconds))
    except OSError as exc:
        f.close()
        return f"wake-up latency: request of {microseconds} us refused ({exc.strerror})"
    _LATENCY_REQUEST.append(f)
    driver = cpuidle_driver(cpuidle)
    if driver is None:
        return (
            f"wake-up latency: at most {microseconds} us requested ({device}), to no effect: this kernel has no "
            "cpuidle driver, so idle CPUs halt whatever is asked (idle=poll on its command line would keep them "
            "polling)"
        )
    return (
        f"wake-up latency: at most {microseconds} us requested ({device}; cpuidle {driver}: idle CPUs poll "
        "instead of halting)"
    )


def preemption_model(version: str, cmdline: str, debugfs: str | None, config: str | None) -> str:
    """The kernel's preemption model: "rt", "full", "lazy", "voluntary", "none" or "unknown".

    ``version``: ``uname -v``; ``cmdline``: /proc/cmdline; ``debugfs``: /sys/kernel/debug/sched/preempt
    (the current mode in parentheses) or None; ``config``: the kernel's config text (/proc/config.gz) or None.
    """
    if "PREEMPT_RT" in version:
        return "rt"
    if debugfs and "(" in debugfs:
        return debugfs.split("(", 1)[1].split(")", 1)[0].strip()
    for arg in cmdline.split():
        if arg.startswith("preempt="):
            return arg.split("=", 1)[1]
    for line in (config or "").splitlines():
        for option, mode in (("CONFIG_PREEMPT_NONE=y", "none"), ("CONFIG_PREEMPT_VOLUNTARY=y", "voluntary"),
                             ("CONFIG_PREEMPT=y", "full"), ("CONFIG_PREEMPT_LAZY=y", "lazy")):  # fmt: skip
            if line.strip() == option:
                return mode
    return "unknown"


def preemption_line() -> str:
    """One start-up line on the kernel's preemption model: SCHED_FIFO bounds the loop's wake-up against other
    tasks, not against kernel code that is not preempted (with "none" or "voluntary" a long path in the kernel,
    e.g. dropping caches, delays it). Seen here: preemption none, and the loop once woken 100 ms late."""

    def text(path: str, opener: Any = open) -> str | None:
        try:
            with opener(path, "rt") as f:
                return str(f.read())
        except (OSError, EOFError, ValueError):  # absent, unreadable, or not the gzip it claims to be
            return None

    version = os.uname().version if hasattr(os, "uname") else ""
    model = preemption_model(
        version,
        text("/proc/cmdline") or "",
        text("/sys/kernel/debug/sched/preempt"),
        text("/proc/config.gz", gzip.open),
    )
    if model in ("none", "voluntary"):
        return (
            f"kernel preemption: {model}: kernel code is not preempted, so SCHED_FIFO does not bound the loop's "
            "wake-up against it (a real arm wants preempt=full or a PREEMPT_RT kernel)"
        )
    return f"kernel preemption: {model}"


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
    if settings.cpu_dma_latency is not None and sys.platform.startswith("linux"):
        lines.append(request_wakeup_latency(settings.cpu_dma_latency))
    else:
        lines.append("wake-up latency: idle states left alone")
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
    if sys.platform.startswith("linux"):
        lines.append(preemption_line())
    return lines


def pin_process(pid: int, cpus: set[int]) -> None:
    """Pin every thread of process ``pid`` to ``cpus`` (``sched_setaffinity`` of a pid moves one thread only)."""
    try:
        tasks = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        tasks = [pid]
    for tid in tasks:
        try:
            os.sched_setaffinity(tid, cpus)
        except (ProcessLookupError, PermissionError, OSError):
            continue  # a thread that just ended, or not ours to move


# The telemetry side runs on the other CPUs, with the simulator, at every loop rate: it publishes a cycle's joints
# while the loop computes that cycle (the loop sends them as soon as it has read the feedback), just above the
# simulator, and does the rest of its work below it (apps.telemetry.side.Priorities). Beside the loop it had to
# wait for the loop's whole cycle and sleep first. Measured here (realtime benchmark, 20-s rows, two interleaved
# pairs, 2026-12-21): SYNC -> joints put median at 500 Hz 0.94-1.00 ms -> 0.47 ms; the clients' joints stamp ->
# receipt p50 in the quiet pair 2.01 / 2.18 -> 1.54 / 1.53 ms at 50 Hz and 1.83 / 1.90 -> 1.30 / 1.66 ms at
# 500 Hz; the loop's SYNC -> feedback median alike (0.17 / 0.15 ms at 500 Hz).


def place_helpers(
    loop_cpu: int | None, allowed: set[int], beside: dict[str, int | None], away: dict[str, int | None]
) -> str:
    """CPUs for the station's other processes, once the loop is pinned to ``loop_cpu``; says what it did.

    ``beside`` (the CAN hub) share the loop's CPU: the hub relays while the loop waits for the nodes, so a reply
    wakes the loop without a wake-up across CPUs. ``away`` (the simulator, the telemetry side, a
    recorder) get the other ``allowed`` CPUs. Measured at 1 kHz here:
    SYNC -> feedback median 0.39 ms -> 0.11 ms, missed periods 704 -> 13 in 15 s.
    """
    if loop_cpu is None or not hasattr(os, "sched_setaffinity"):
        return "placement: the loop is not pinned: the other processes left where the kernel puts them"
    others = set(allowed) - {loop_cpu}
    if not others:
        return f"placement: one CPU only: every process on CPU {loop_cpu}"
    placed = []
    for name, pid in beside.items():
        if pid:
            pin_process(pid, {loop_cpu})
            placed.append(f"{name} on CPU {loop_cpu} with the loop")
    for name, pid in away.items():
        if pid:
            pin_process(pid, others)
            placed.append(f"{name} on CPUs {sorted(others)}")
    return "placement: " + ("; ".join(placed) if placed else "no other process of the station here")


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


MISS_CAUSES = ("late_wakeup", "waiting_for_feedback", "own_work", "after_cycle")
"""What a missed period is blamed on: its largest part (woke up late, the SYNC's feedback, the driver's
work, or what ran after the cycle before the next wait)."""


MISS_SPANS_KEPT = 200
"""Missed cycles whose (due, ended) times a :class:`Pacer` keeps."""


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
        self.worst_collection = 0.0
        """The longest young-generation pass between cycles (s)."""
        self.missed_periods = 0
        """Cycles that ended more than (1 + slack) periods after they were due: the same test for the
        driver and for an empty loop (the floor), so the two can be compared."""
        self.miss_causes = dict.fromkeys(MISS_CAUSES, 0)
        """Each missed period, by the largest part of it: see :data:`MISS_CAUSES`."""
        self.recent_misses: deque[tuple[float, ...]] = deque(maxlen=20)
        """The parts (s) of the last 20 missed periods, in the order of :data:`MISS_CAUSES`."""
        self.miss_spans: deque[tuple[float, float]] = deque(maxlen=MISS_SPANS_KEPT)
        """(due, ended) monotonic s of the last missed cycles: to line them up with what another process saw at
        the same time (CLOCK_MONOTONIC is one clock for the whole machine), such as a stall of the CPU."""
        self._limit = period * (1.0 + stats.slack)

    def wait(self) -> None:
        period = self.period
        now = time.monotonic()
        if now - self.next_start > self._limit:
            self.missed_periods += 1
            self._blame(now)
            self.miss_spans.append((self.next_start, now))
        self.next_start += period
        if now > self.next_start + period:
            self.next_start = now  # overran badly: do not try to catch up in a burst
        s = self.settings
        if not s.gc_in_cycles and self.next_start - now > s.gc_slack * period and gc.get_count()[0] > 200:
            t0 = time.monotonic()
            gc.collect(0)
            self.collections += 1
            self.worst_collection = max(self.worst_collection, time.monotonic() - t0)
        sleep_until(self.next_start, s.spin)
        self.stats.record_wakeup(time.monotonic() - self.next_start)

    def _blame(self, now: float) -> None:
        """Count a missed period against the largest of its parts (the cycle's stats are the last recorded)."""
        stats = self.stats
        start = stats.last_start
        work = stats.last_work
        parts = (
            start - self.next_start,  # woke up late
            max(0.0, stats.last_end - start - work),  # SYNC out, waiting for the nodes' feedback
            work,  # the driver's own work
            now - stats.last_end,  # after the cycle: the hook (telemetry snapshot, commands, report)
        )
        self.miss_causes[MISS_CAUSES[parts.index(max(parts))]] += 1
        self.recent_misses.append(parts)

    def reset(self) -> None:
        self.missed_periods = self.collections = 0
        self.worst_collection = 0.0
        self.miss_causes = dict.fromkeys(MISS_CAUSES, 0)
        self.recent_misses.clear()
        self.miss_spans.clear()
