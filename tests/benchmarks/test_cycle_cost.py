"""The per-cycle benchmark's timer: the driver's cycle and its floor in alternation, paused where asked."""

from __future__ import annotations

import gc
import time

import numpy as np

from benchmarks.cycle_cost import _timed


def test_the_steps_alternate_in_every_round_and_only_the_rounds_after_the_warmup_are_kept() -> None:
    calls: list[str] = []
    rounds: list[int] = []
    timings = _timed(
        [lambda: calls.append("cycle"), lambda: calls.append("floor")],
        5,
        before=lambda: rounds.append(len(calls)),
        warmup=3,
    )
    assert calls == ["cycle", "floor"] * 8, "one call of each step per round, in the order given"
    assert rounds == [0, 2, 4, 6, 8, 10, 12, 14], "before() runs once before each round"
    assert [len(cpu) for cpu, _ in timings] == [5, 5] and [len(wall) for _, wall in timings] == [5, 5]


def test_each_timing_is_its_own_steps_and_excludes_the_pause() -> None:
    def slow() -> None:
        end = time.perf_counter() + 0.005
        while time.perf_counter() < end:
            pass

    t0 = time.monotonic()
    (slow_cpu, slow_wall), (_, quick_wall) = _timed([slow, lambda: None], 4, pause=0.03, warmup=0)
    # Each of the 8 calls slept 30 ms before it: the pause took its time, and none of it was timed.
    assert time.monotonic() - t0 >= 8 * 0.03
    assert min(slow_wall) >= 5e6 and min(slow_cpu) > 0, "the 5-ms step's own time, ns"
    assert max(quick_wall) < 30e6, "the pause before a call is not in its time"
    assert float(np.median(quick_wall)) < 5e6, "the empty step is timed on its own, not with its neighbour"
    assert gc.isenabled(), "the collector is back on after the timing"
