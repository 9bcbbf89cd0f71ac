"""The stop flag that signal handlers set: it takes no lock, so signals in quick succession cannot hang it."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from titan_driver.stop import StopFlag

CHILD = """
import os, signal, sys, time
from titan_driver.stop import StopFlag
stop = StopFlag().on_signals((signal.SIGTERM, signal.SIGHUP))
for _ in range(3):  # as a parent's SIGTERM and PR_SET_PDEATHSIG's land together, while waiting
    os.kill(os.getpid(), signal.SIGTERM)
    os.kill(os.getpid(), signal.SIGHUP)
print("set" if stop.wait(2.0) else "not set", flush=True)
"""


def test_signals_in_quick_succession_set_it_and_the_process_goes_on() -> None:
    for _ in range(20):
        out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=10)
        assert out.returncode == 0 and out.stdout.strip() == "set", out.stderr


def test_a_waiting_thread_wakes_when_it_is_set() -> None:
    stop = StopFlag()
    assert not stop.is_set() and stop.wait(0.01) is False
    woke: list[float] = []
    t0 = time.monotonic()
    waiter = threading.Thread(target=lambda: woke.append(time.monotonic()) if stop.wait(5.0) else None)
    waiter.start()
    time.sleep(0.1)
    stop.set()
    stop.set()  # idempotent
    waiter.join(timeout=2.0)
    assert woke and woke[0] - t0 < 1.0, "the waiter did not wake at the set"
    assert stop.is_set() and stop.wait(0.0)
