"""The bus trace's cycle cutter: each SYNC followed through the driver, the hub and the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.bus_trace import PARTS, cycle_parts, summary
from titan_driver.protocol.ids import SYNC_ID

US = 1e-6
PERIOD = 1000 * US


def _traces(
    cycles: int,
    answer_us: float = 60.0,
    sim_waits: bool = True,
    answered=lambda k: True,
    chunk_at=lambda k: 400.0,
    answer_of=None,
) -> list[dict]:
    """Synthetic traces of ``cycles`` periods: SYNC at 0, hub in at 50 and out at 60 us, simulator in at 90,
    answer out at 90 + ``answer_us`` (or ``answer_of(k)``), driver in 50 us later, commands 300 us after that
    (relayed too); a physics chunk of 200 us in the simulator from ``chunk_at(k)`` us."""
    driver, sim, hub = [], [], []
    for k in range(cycles):
        t = k * PERIOD
        sim.append((t + chunk_at(k) * US, "chunk", 0, 0, t + (chunk_at(k) + 200) * US))
        driver.append((t, "send", SYNC_ID, 1, 0.0))
        hub.append((t + 50 * US, "relay", SYNC_ID, 1, t + 60 * US))
        if sim_waits:
            sim.append((t + 20 * US, "wait", 0, 0, 0.0))
        sim.append((t + 90 * US, "recv", SYNC_ID, 1, 0.0))
        if not answered(k):
            continue
        out = t + (90 + (answer_us if answer_of is None else answer_of(k))) * US
        sim.append((out, "send", 0x181, 5, 0.0))
        hub.append((out + 10 * US, "relay", 0x181, 5, out + 20 * US))
        driver.append((out + 50 * US, "recv", 0x181, 5, 0.0))
        driver.append((out + 350 * US, "send", 0x201, 3, 0.0))
        sim.append((out + 370 * US, "recv", 0x201, 3, 0.0))
    return [
        {"pid": 1, "argv": ["/venv/bin/titan", "driver", "--sim"], "events": driver},
        {"pid": 2, "argv": ["/src/titan_driver/apps/cli/main.py", "sim", "--bus"], "events": sim},
        {"pid": 3, "argv": ["/src/titan_driver/transport/hub.py", "--unix"], "events": hub},
    ]


def test_each_cycle_is_cut_into_the_parts_of_its_path() -> None:
    result = cycle_parts(_traces(20), skip_fraction=0.0)
    assert result["cycles"] == 19  # the last SYNC has no next one to bound it
    expected = [50, 10, 30, 60, 50, 300, 500]  # us, in the order of PARTS; the whole path is their sum
    assert len(expected) == len(PARTS)
    assert np.allclose(result["parts"] / US, expected)
    assert result["sim_waiting"] == 1.0
    assert result["sim_in_chunk"] == 0.0 and result["chunks_traced"] == 20 and result["left_out"] == 0
    assert summary(result)["SYNC -> commands"]["p99"] == pytest.approx(500.0)


def test_the_first_part_of_a_run_is_left_out_and_unanswered_syncs_are_not_cycles() -> None:
    result = cycle_parts(_traces(40, answered=lambda k: k % 4 != 0, sim_waits=False), skip_fraction=0.5)
    assert result["cycles"] == 14  # SYNCs 20..38 (each bounded by the next), less the five unanswered
    assert result["left_out"] == 5
    assert result["sim_waiting"] == 0.0
    slow = cycle_parts(_traces(10, answer_us=400.0), skip_fraction=0.0)
    assert np.allclose(slow["parts"][:, 3] / US, 400.0)  # a slow answer lengthens that part, and the whole
    assert np.allclose(slow["parts"][:, 6] / US, 840.0)


def test_a_missing_process_is_named() -> None:
    traces = _traces(5)[:2]
    with pytest.raises(ValueError, match="no trace of the hub"):
        cycle_parts(traces)


def test_a_sync_handed_on_during_a_physics_chunk_is_counted() -> None:
    # every fourth chunk starts 10 us before the hub hands the SYNC on (at 60 us) and lasts past it
    result = cycle_parts(_traces(40, chunk_at=lambda k: 50.0 if k % 4 == 0 else 400.0), skip_fraction=0.0)
    assert result["cycles"] == 39
    assert result["sim_in_chunk"] == pytest.approx(10 / 39)


def test_late_answers_are_blamed_on_their_largest_part_even_when_their_cycle_is_left_out() -> None:
    # the simulator's answer takes 400 us in every fifth cycle (SYNC -> driver 540 us: late, the cycle still traced)
    # and 900 us in every tenth (the commands after the next SYNC: left out of the parts, still a late answer), when
    # the SYNC came during a physics chunk
    traces = _traces(
        40,
        answer_of=lambda k: 900.0 if k % 10 == 5 else 400.0 if k % 5 == 0 else 60.0,
        chunk_at=lambda k: 50.0 if k % 10 == 5 else 400.0,
    )
    result = cycle_parts(traces, skip_fraction=0.0)
    assert result["left_out"] == 4  # k = 5, 15, 25, 35: the commands 1.39 ms after their SYNC
    assert result["cycles"] == 35
    assert result["late"] == 8  # k = 0, 10, 20, 30 (400 us) and the four left out (900 us)
    assert result["late_by_part"] == {name: 8 if name == "simulator's answer" else 0 for name, _ in PARTS[:5]}
    assert result["late_in_chunk"] == 4
    on_time = cycle_parts(_traces(20), skip_fraction=0.0)
    assert on_time["late"] == 0  # SYNC -> driver 200 us of a 1 ms period
