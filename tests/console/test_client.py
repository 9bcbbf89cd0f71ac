"""The console's zenoh client: telemetry received at the receive priority, in a process of its own."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

from tests.station_fixture import fifo_permitted, free_port
from titan_driver.wire.endpoints import open_session
from titan_driver.wire.keys import ArmKeys

# A monitor's client in a process of its own: zenoh starts its threads with a process's first session.
# Its sink (called on the callbacks' thread) notes who ran it; after ten samples it reports.
MONITOR = textwrap.dedent(
    """
    import json, os, sys, threading
    from console.client import monitor_client_factory
    seen, enough = [], threading.Event()
    def sink(message):
        tid = threading.get_native_id()
        seen.append([type(message).__name__, os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority])
        if sum(m[0] == "TelemetryArrived" for m in seen) >= 10:
            enough.set()
        client.take_latest()  # as the UI would: the next sample posts again
    client = monitor_client_factory("arm0", [sys.argv[1]], int(sys.argv[2]))(sink)
    client.start()
    print("up", flush=True)
    enough.wait(20)
    caller = [os.sched_getscheduler(0), os.sched_getparam(0).sched_priority]
    print(json.dumps({"seen": seen, "caller": caller, "scheduling": client.receive_scheduling}), flush=True)
    os._exit(0)  # zenoh's threads would keep a plain exit waiting
    """
)


def run_monitor(priority: int) -> dict:
    """What a monitor client opened at ``priority`` reports, fed joints samples from here."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    driver = open_session(listen=[endpoint])
    argv = [sys.executable, "-c", MONITOR, endpoint, str(priority)]
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "up"
        deadline = time.monotonic() + 20
        while child.poll() is None and time.monotonic() < deadline:
            driver.put(ArmKeys("arm0").joints, b'{"name": []}')
            time.sleep(0.05)
        return json.loads(child.stdout.read())
    finally:
        if child.poll() is None:
            child.kill()
        driver.close()


@pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO is not permitted here")
def test_a_client_with_a_receive_priority_takes_telemetry_in_at_it_and_leaves_its_caller_as_it_was() -> None:
    report = run_monitor(3)
    telemetry = [(policy, level) for kind, policy, level in report["seen"] if kind == "TelemetryArrived"]
    assert len(telemetry) >= 10, report
    assert set(telemetry) == {(os.SCHED_FIFO, 3)}, report
    assert report["scheduling"] == "SCHED_FIFO 3"
    assert report["caller"] == [os.SCHED_OTHER, 0], "the UI's thread keeps its own scheduling"


def test_a_client_without_one_is_an_ordinary_process() -> None:
    report = run_monitor(0)
    telemetry = {(policy, level) for kind, policy, level in report["seen"] if kind == "TelemetryArrived"}
    assert telemetry == {(os.SCHED_OTHER, 0)}, report
    assert report["scheduling"] == "SCHED_OTHER"
