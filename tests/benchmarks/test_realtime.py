"""The realtime benchmark's stall witnesses (the instrument that tells the machine's misses from the station's),
and what a measurement leaves behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from benchmarks import realtime
from benchmarks.realtime import StallWitnesses, _fault_stalls, stall_summary
from tests.station_fixture import alive


def test_a_witness_that_does_not_run_for_80_ms_reports_a_stall_of_that_length() -> None:
    """SIGSTOP is a stand-in for the hypervisor taking the vCPU: the witness cannot run, as then."""
    cpu = sorted(os.sched_getaffinity(0))[0]
    witnesses = StallWitnesses([cpu])
    try:
        time.sleep(0.05)
        os.kill(witnesses.procs[0].pid, signal.SIGSTOP)
        t0 = time.monotonic()
        time.sleep(0.08)
        os.kill(witnesses.procs[0].pid, signal.SIGCONT)
        t1 = time.monotonic()
        time.sleep(0.05)
    except BaseException:
        witnesses.kill()
        raise
    stalls = witnesses.stop()
    longest = max(stalls[cpu], key=lambda g: g[1] - g[0])
    assert longest[1] - longest[0] == pytest.approx(t1 - t0, abs=0.02)
    assert longest[0] <= t0 + 0.002 and longest[1] >= t1 - 0.002


def test_misses_are_counted_in_a_stall_of_the_loops_cpu_only() -> None:
    stalls = {0: [(10.0, 10.05)], 1: [(10.01, 10.03), (20.0, 20.1)]}
    misses = [(10.04, 10.06), (20.0, 20.002), (30.0, 30.003)]  # in CPU 0's stall; in CPU 1's only; in none
    got = stall_summary(stalls, loop_cpu=0, misses=misses)
    assert got["misses_in_a_stall"] == 1 and got["misses_listed"] == 3
    assert got["machine_stalls"] == 1  # CPU 0's stall overlaps one of CPU 1's: every CPU stopped at once
    assert got["longest_stall_s"] == {0: pytest.approx(0.05), 1: pytest.approx(0.1)}


def test_a_fault_is_listed_with_each_cpus_longest_stall_in_the_300_ms_before_it() -> None:
    stalls = {0: [(9.8, 9.95), (9.0, 9.5)], 1: []}
    changes = [
        {"stamp": 10.0, "kind": "mode", "new": "fault", "reason": "node 2: command timeout"},
        {"stamp": 11.0, "kind": "mode", "new": "hold", "reason": ""},
        {"stamp": 99.0, "kind": "mode", "new": "fault", "reason": "after the measurement"},
    ]
    (fault,) = _fault_stalls(changes, stalls, t0=5.0, t1=20.0)
    assert fault["reason"] == "node 2: command timeout"
    assert fault["stall_before_s"] == {0: pytest.approx(0.15), 1: 0.0}


def test_the_cpu_hogs_die_with_a_benchmark_killed_outright() -> None:
    """SIGKILL runs no ``finally``: the hogs must not outlive the benchmark and load every later measurement."""
    parent = subprocess.Popen(
        [sys.executable, "-c", "import time; from benchmarks.realtime import _load; "
         "print(*[h.pid for h in _load(2)], flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert parent.stdout is not None
    hogs = [int(p) for p in parent.stdout.readline().split()]
    assert len(hogs) == 2
    time.sleep(0.5)  # the hogs are past their first line
    assert all(alive(h) for h in hogs)
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 5.0
    while any(alive(h) for h in hogs) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [h for h in hogs if alive(h)]
    for h in left:
        os.kill(h, signal.SIGKILL)
    assert not left, f"hogs {left} outlived the benchmark"


def _measured(cycles: int, missed: int, listed: int, in_a_stall: int) -> dict:
    """One side's combined measurement, as ``combine`` gives it (the fields the ratio reads)."""
    stalls = {"misses_listed": listed, "misses_in_a_stall": in_a_stall}
    return {"cycles": cycles, "missed_periods": missed, "stalls": stalls}


def test_the_ratio_outside_stalls_counts_only_the_misses_the_machine_did_not_cause() -> None:
    from benchmarks.realtime import miss_ratio_outside_stalls, outside_stalls

    floor = _measured(30_000, 0, 0, 0)
    station = _measured(30_000, 4, 4, 4)  # 500 Hz with two hogs, 20:28: every miss inside a stall of the loop's CPU
    assert outside_stalls(station) == 0
    assert miss_ratio_outside_stalls(floor, station) == 0.0
    station = _measured(60_000, 207, 211, 37)  # 1 kHz with two hogs: the station's own misses
    assert outside_stalls(station) == 174
    assert miss_ratio_outside_stalls(_measured(60_000, 7, 7, 7), station) == pytest.approx(174.0)  # floor 0 -> 1
    assert miss_ratio_outside_stalls(_measured(60_000, 20, 20, 10), station) == pytest.approx(17.4)


def test_a_side_with_more_misses_than_it_listed_gives_no_ratio_outside_stalls() -> None:
    from benchmarks.realtime import miss_ratio_outside_stalls, outside_stalls

    truncated = _measured(30_000, 1_003, 400, 400)  # the loop keeps only its last 200 misses per part
    assert outside_stalls(truncated) is None
    assert miss_ratio_outside_stalls(truncated, _measured(30_000, 3, 3, 0)) is None


def test_a_measurement_removes_its_logs_when_it_succeeded_and_keeps_them_when_it_failed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each measurement starts a station with its logs in a directory of its own: 18 of them a run, which used
    to stay in /tmp after every run. Kept only where they explain something: a run that failed."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    seen: list[Path] = []

    def measured(work: Path, *args: object) -> dict[str, int]:
        (work / "driver.log").write_text("up\n")
        seen.append(work)
        if len(seen) == 2:
            raise RuntimeError("the driver did not reach cartesian mode")
        return {"cycles": 1}

    monkeypatch.setattr(realtime, "_station", measured)
    assert realtime.station(500.0, 1.0) == {"cycles": 1}
    assert not seen[0].exists()
    with pytest.raises(RuntimeError):
        realtime.station(500.0, 1.0)
    assert (seen[1] / "driver.log").read_text() == "up\n"
    assert str(seen[1]) in capsys.readouterr().err
