"""The start-up heap of a station helper frozen: full passes skip it, and what is made later is still collected."""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = """
import gc, json, weakref
import numpy, zenoh  # what the simulator and the telemetry side import: most of their objects
from titan_driver.heap import freeze_startup_heap
kept = [[]]
line = freeze_startup_heap()
made = [[]]
scanned = {id(o) for o in gc.get_objects()}  # the permanent generation is not listed (nor scanned)

class Node:
    pass

# reference cycles made after the freeze, dropped, never collected by hand: the automatic passes must free them
refs = []
for _ in range(20000):
    a, b = Node(), Node()
    a.other, b.other = b, a
    refs.append(weakref.ref(a))
    del a, b
print(json.dumps({
    "line": line, "frozen": gc.get_freeze_count(), "enabled": gc.isenabled(), "scanned": len(scanned),
    "kept_scanned": id(kept[0]) in scanned, "made_scanned": id(made[0]) in scanned,
    "cycles_alive": sum(r() is not None for r in refs),
}))
"""


def test_a_frozen_start_up_heap_is_never_scanned_and_later_garbage_is_still_collected() -> None:
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["frozen"] > 10_000, r  # numpy's and zenoh's objects: a full pass over them took 15-35 ms
    assert r["line"].startswith(f"gc: {r['frozen']} objects of start-up frozen"), r
    assert not r["kept_scanned"] and r["made_scanned"], r
    assert r["scanned"] < r["frozen"] / 10, r
    assert r["enabled"], r
    assert r["cycles_alive"] < 2000, r  # the automatic passes freed most of the 20 000 dropped cycles
