"""The counted benchmark's replay, without valgrind: what it counts must run, and stay in contact."""

from __future__ import annotations

import pytest

from benchmarks.cycle_instructions import _child


@pytest.mark.parametrize("approach", ["position", "torque"])
def test_the_counted_replay_runs_the_recorded_contact_in_cartesian_mode(approach: str) -> None:
    _child(approach, 3)  # raises if the replay left cartesian mode
