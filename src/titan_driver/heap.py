"""The garbage collector in the station's real-time helpers: the start-up heap frozen, so no pass scans it.

A full (oldest-generation) collection scans every object the process holds, and nearly all of them are
what its imports made: modules, functions, classes, numpy's and zenoh's tables. In the simulator that was
48 000 objects and a pass of 15-35 ms, every 12-15 s at 1 kHz; at SCHED_FIFO 40 it held the simulator's
answer to the SYNCs (the loop missed a cycle a millisecond, "waiting for feedback") and the telemetry side
beneath it on that CPU. The telemetry side's own passes took 19-24 ms, and every message in its pipe waited
for them. After ``gc.freeze()`` the simulator's passes scan the 2 000 objects made since: 0.6 ms.

Collection stays automatic: what these processes make while they run (a cycle's arrays, a message's
objects) is still collected, so a reference cycle made at run time cannot grow the heap for good. The
control loop's process goes further (:func:`titan_driver.control.loop.apply_realtime`: the collector off
inside cycles).
"""

from __future__ import annotations

import gc


def freeze_startup_heap() -> str:
    """Collect once, then move every object alive into the permanent generation; say what was frozen.

    Call it when the process has made what it keeps for its life (imports, sessions, models), just before
    it starts to serve."""
    gc.collect()
    gc.freeze()
    return f"gc: {gc.get_freeze_count()} objects of start-up frozen (never scanned again), collection automatic"
