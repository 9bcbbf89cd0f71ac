"""Which feedback a cycle acts on: the answer to its own SYNC, never an earlier one come late."""

from __future__ import annotations

from tests.control.driver_harness import rig


def test_an_answer_that_comes_after_its_cycle_never_passes_for_the_next_syncs() -> None:
    """A late answer (here: sent only after its cycle gave up on it) is served before the next SYNC goes out and
    counted as late; the next cycle still waits for the answer to its own SYNC. Before, the late frames were
    taken for the next SYNC's feedback, and from then on every answer was a period old (found on the unix hub)."""
    with rig() as r:
        d = r.driver
        answer = r.sim.on_sync  # the simulator's real answer, kept before the pause replaces it
        seen: list[int] = []
        r.pause_sim(on_sync=lambda: seen.append(1))  # the SYNC reaches the simulator, which does not answer
        missed, late = d.missed_replies, d.late_replies
        r.cycles(1)
        assert seen == [1] and d.missed_replies == missed + 1, "no answer: the cycle waited out its reply timeout"

        answer()  # the answer to that SYNC, after its cycle stopped waiting
        r.cycles(1)  # the simulator does not answer this cycle's SYNC either
        assert d.missed_replies == missed + 2, "the late answer was taken for this SYNC's own feedback"
        assert d.late_replies == late + 1, "the late answer was served before the SYNC and counted"
        assert seen == [1, 1]

        r.resume_sim()
        r.cycles(3)
        assert d.missed_replies == missed + 2 and d.late_replies == late + 1, "answered in time again: nothing late"
        assert d.mode.value == "hold"
