"""The loop's bookkeeping: percentiles in constant memory, misses blamed on their largest part, PM QoS request."""

from __future__ import annotations

import random
import struct

import pytest

from titan_driver.control import loop
from titan_driver.control.loop import MISS_CAUSES, DurationHistogram, LoopStats, Pacer, request_wakeup_latency


def test_histogram_percentiles_are_within_its_resolution_of_the_exact_ones() -> None:
    rng = random.Random(7)
    samples = [rng.lognormvariate(-9.0, 1.2) for _ in range(20_000)]  # around 100 us, up to tens of ms
    h = DurationHistogram()
    for s in samples:
        h.add(s)
    ordered = sorted(samples)
    qs = (0.0, 0.1, 0.5, 0.9, 0.99, 0.999, 0.9999)
    for q, got in zip(qs, h.percentiles(qs), strict=True):  # several at once, as a report asks for them
        exact = ordered[int(len(ordered) * q)]
        assert exact <= got <= exact * 1.04, q  # the upper edge of a bin 1/32 of an octave wide
        assert h.percentile(q) == got
    assert h.max == max(samples) and h.n == len(samples)
    h.clear()
    assert h.n == 0 and h.percentile(0.5) == 0.0


def test_histogram_keeps_what_is_outside_its_range() -> None:
    h = DurationHistogram()
    h.add(0.0)
    h.add(5.0)  # beyond 2^20 us: the last bin, and the exact maximum
    assert h.percentile(0.0) == pytest.approx(1e-6)
    assert h.percentile(0.99) == 5.0 and h.max == 5.0


def test_histograms_of_runs_measured_apart_merge_into_the_histogram_of_all_their_samples() -> None:
    """The benchmark's rounds: floor and station alternate, their lateness merged from the reports' bins."""
    rng = random.Random(3)
    runs = [[rng.lognormvariate(-10.0 + k, 1.0) for _ in range(3_000)] for k in range(3)]
    together = DurationHistogram()
    merged = DurationHistogram()
    for run in runs:
        part = DurationHistogram()
        for s in run:
            part.add(s)
            together.add(s)
        merged.merge(part.bins(), part.max)
    assert merged.counts == together.counts and merged.n == 9_000 and merged.max == together.max
    for q in (0.5, 0.99, 0.999):
        assert merged.percentile(q) == together.percentile(q)
    assert all(count > 0 for _, count in merged.bins())  # sparse: only the bins that hold samples


def test_a_missed_period_is_blamed_on_its_largest_part(monkeypatch: pytest.MonkeyPatch) -> None:
    """Due at 1.000 s, period 2 ms: woke at 1.0001, SYNC replies took 2.0 ms, work 0.1 ms, hook 0.1 ms."""
    now = [1.0]
    monkeypatch.setattr(loop.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(loop, "sleep_until", lambda deadline, spin=0.0: now.__setitem__(0, max(now[0], deadline)))
    stats = LoopStats(period=0.002)
    pacer = Pacer(0.002, stats)
    pacer.next_start = 1.0
    start, work = 1.0001, 0.0001
    stats.record(start, work, start + 0.0020 + work, lockstep=False)
    now[0] = start + 0.0020 + work + 0.0001
    pacer.wait()
    assert pacer.missed_periods == 1
    assert pacer.miss_causes == {**dict.fromkeys(MISS_CAUSES, 0), "waiting_for_feedback": 1}
    late, feedback, own, after = pacer.recent_misses[-1]
    assert late == pytest.approx(1e-4) and feedback == pytest.approx(2e-3) and own == pytest.approx(1e-4)
    assert after == pytest.approx(1e-4)
    assert pacer.miss_spans[-1] == pytest.approx((1.0, start + 0.0020 + work + 0.0001))
    assert stats.feedback_wait_percentiles()["p50"] == pytest.approx(2e-3, rel=0.04)
    # the next cycle on time: no miss
    start = now[0]
    stats.record(start, work, start + 0.0003, lockstep=False)
    now[0] = start + 0.0004
    pacer.wait()
    assert pacer.missed_periods == 1 and len(pacer.miss_spans) == 1
    pacer.reset()
    assert pacer.missed_periods == 0 and not pacer.recent_misses and not pacer.miss_spans
    assert sum(pacer.miss_causes.values()) == 0


def test_the_wakeup_latency_request_writes_the_microseconds_and_says_where_it_cannot(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(loop, "_LATENCY_REQUEST", [])
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    cpuidle = tmp_path / "current_driver"
    cpuidle.write_text("acpi_idle\n")
    line = request_wakeup_latency(0, str(device), str(cpuidle))
    assert "at most 0 us requested" in line and "cpuidle acpi_idle: idle CPUs poll" in line
    assert struct.unpack("i", device.read_bytes()) == (0,)
    assert "already requested" in request_wakeup_latency(0, str(device))
    loop._LATENCY_REQUEST[0].close()
    monkeypatch.setattr(loop, "_LATENCY_REQUEST", [])
    line = request_wakeup_latency(0, str(tmp_path / "missing"))
    assert "not available" in line and "may halt" in line


def test_a_wakeup_latency_request_without_a_cpuidle_driver_says_it_does_nothing(tmp_path, monkeypatch) -> None:
    # Without a cpuidle driver the kernel idles with hlt whatever PM QoS asks: the start-up line must not claim
    # that idle CPUs poll (it did, on the firecracker VMs where every measurement of issue 10 was made).
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    for content in ("none\n", None):
        monkeypatch.setattr(loop, "_LATENCY_REQUEST", [])
        cpuidle = tmp_path / "current_driver"
        if content is None:
            cpuidle.unlink()
        else:
            cpuidle.write_text(content)
        line = request_wakeup_latency(0, str(device), str(cpuidle))
        assert "to no effect" in line and "no cpuidle driver" in line and "poll instead" not in line
        loop._LATENCY_REQUEST[0].close()


def test_helpers_are_placed_beside_and_away_from_the_loop_every_thread_of_them() -> None:
    import os
    import subprocess
    import sys
    import time

    from titan_driver.control.loop import place_helpers

    allowed = set(os.sched_getaffinity(0))
    threaded = "import threading, time; threading.Thread(target=time.sleep, args=(30,)).start(); time.sleep(30)"
    hub = subprocess.Popen([sys.executable, "-c", threaded])
    sim = subprocess.Popen([sys.executable, "-c", threaded])
    try:
        time.sleep(0.5)  # the threads exist
        loop_cpu = max(allowed)
        line = place_helpers(loop_cpu, allowed, {"hub": hub.pid}, {"sim": sim.pid, "gone": None})
        if len(allowed) == 1:
            assert "one CPU only" in line
            return
        others = allowed - {loop_cpu}
        for pid, expected in ((hub.pid, {loop_cpu}), (sim.pid, others)):
            tasks = os.listdir(f"/proc/{pid}/task")
            assert len(tasks) == 2
            assert all(os.sched_getaffinity(int(t)) == expected for t in tasks), pid
        assert f"hub on CPU {loop_cpu} with the loop" in line and f"sim on CPUs {sorted(others)}" in line
        assert "not pinned" in place_helpers(None, allowed, {"hub": hub.pid}, {})
    finally:
        for p in (hub, sim):
            p.kill()
            p.wait()


@pytest.mark.parametrize(
    ("version", "cmdline", "debugfs", "config", "model"),
    [
        ("#1 SMP PREEMPT_RT Tue", "", None, None, "rt"),
        ("#1 SMP PREEMPT_DYNAMIC", "quiet", "none voluntary (full) lazy\n", "CONFIG_PREEMPT_NONE=y", "full"),
        ("#1 SMP PREEMPT_DYNAMIC", "quiet preempt=voluntary", None, "CONFIG_PREEMPT_NONE=y", "voluntary"),
        ("#1 SMP PREEMPT_DYNAMIC", "quiet", None, "# x\nCONFIG_PREEMPT_NONE=y\nCONFIG_HZ=250", "none"),
        ("#1 SMP", "", None, "CONFIG_PREEMPT=y", "full"),
        ("#1 SMP", "", None, None, "unknown"),
    ],
)
def test_the_kernels_preemption_model_is_read_from_what_the_kernel_says_first(
    version: str, cmdline: str, debugfs: str | None, config: str | None, model: str
) -> None:
    """Start-up reports it: on preemption "none" (this machine's kernel) kernel code delays a SCHED_FIFO loop."""
    assert loop.preemption_model(version, cmdline, debugfs, config) == model


def test_the_start_up_report_says_when_kernel_code_is_not_preempted(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(loop, "preemption_model", lambda *args: "none")
    assert "kernel code is not preempted" in loop.preemption_line()
    monkeypatch.setattr(loop, "preemption_model", lambda *args: "full")
    assert loop.preemption_line() == "kernel preemption: full"
