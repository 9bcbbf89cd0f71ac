"""The stop flag that signal handlers set: it takes no lock, so signals in quick succession cannot hang it."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from tests.station_fixture import alive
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


ORPHAN = """
import subprocess, sys
child = subprocess.Popen([sys.executable, "-c", '''
import sys, time
from titan_driver.stop import die_with_parent
print("set" if die_with_parent() else "not set", flush=True)
time.sleep(30)
'''], stdout=sys.stdout)
print(child.pid, flush=True)
__import__("time").sleep(30)
"""


def test_a_child_that_asked_to_die_with_its_parent_is_gone_soon_after_the_parent_is_killed() -> None:
    parent = subprocess.Popen([sys.executable, "-c", ORPHAN], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        lines = sorted(parent.stdout.readline().strip() for _ in range(2))  # the pid, and the child's "set"
        assert lines[1] == "set", f"PR_SET_PDEATHSIG was not set: {lines}"
        child_pid = int(lines[0])
        parent.kill()
        parent.wait(timeout=5)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and alive(child_pid):
            time.sleep(0.02)
        assert not alive(child_pid), "the child outlived its killed parent by 3 s"
    finally:
        parent.kill()


def test_the_telemetry_side_starts_without_python_can() -> None:
    """The side has no bus: importing python-can for it would cost each station start 10-20 s in the HIL VM."""
    code = "import sys, titan_driver.apps.telemetry.side; print(sorted({m.split('.')[0] for m in sys.modules}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert "'can'" not in out.stdout, out.stdout
