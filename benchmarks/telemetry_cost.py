"""Telemetry must not disturb the loop: deadline misses at 500 Hz with and without a console attached.

Runs the whole station in real time (simulator in-process on the virtual bus, driver at 500 Hz, zenoh
service), first with nobody listening, then with a console-like subscriber in another process on the
control socket. Prints deadline misses, worst cycle, the publishing cost per telemetry cycle, and the
latency from the driver's publish to the subscriber's receipt (same host clock).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from titan_driver.apps.station import Station
from titan_driver.config import load_config

SUBSCRIBER = r"""
import json, sys, time
from titan_driver.wire.endpoints import open_control_client
from titan_driver.wire.keys import ArmKeys
keys = ArmKeys("arm0")
session = open_control_client(sys.argv[1])
lat = []
def on_joints(sample):
    body = json.loads(sample.payload.to_bytes())
    st = body["header"]["stamp"]
    lat.append(time.time() - (st["sec"] + st["nanosec"] * 1e-9))
subs = [session.declare_subscriber(keys.joints, on_joints),
        session.declare_subscriber(keys.telemetry_all, lambda s: None)]
token = session.liveliness().declare_token(keys.console_alive)
time.sleep(float(sys.argv[2]))
lat.sort()
n = len(lat)
print(json.dumps({"samples": n, "median_ms": 1e3 * lat[n // 2] if n else None,
                  "p99_ms": 1e3 * lat[min(n - 1, int(0.99 * n))] if n else None}), flush=True)
import os
os._exit(0)
"""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(seconds: float, with_console: bool, rate: float = 500.0) -> dict[str, object]:
    sock = Path(tempfile.mkdtemp(prefix="titan-bench-")) / "titan-arm0.sock"
    station = Station.create(
        load_config(), in_process_sim=True, rate=rate, listen=[f"tcp/127.0.0.1:{free_port()}"],
        control_socket=str(sock),
    )  # fmt: skip
    stop = threading.Event()
    thread = threading.Thread(target=station.run, args=(None, stop), daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while station.driver.mode.value != "hold" and time.monotonic() < deadline:
        time.sleep(0.05)
    console = None
    if with_console:
        console = subprocess.Popen(
            [sys.executable, "-c", SUBSCRIBER, str(sock), str(seconds)], stdout=subprocess.PIPE, text=True
        )
        time.sleep(1.0)
    misses0 = station.driver.stats.deadline_misses
    cycles0 = station.driver.stats.cycles
    station.driver.stats.worst_cycle = 0.0
    costs = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        time.sleep(0.02)
        if station.service is not None:
            costs.append(station.service.publish_cost)
    result: dict[str, object] = {
        "console": with_console,
        "rate_hz": rate,
        "cycles": station.driver.stats.cycles - cycles0,
        "deadline_misses": station.driver.stats.deadline_misses - misses0,
        "worst_cycle_ms": round(1e3 * station.driver.stats.worst_cycle, 3),
        "snapshot_cost_us": round(1e6 * sorted(costs)[len(costs) // 2], 1) if costs else None,
    }
    if console is not None:
        out, _ = console.communicate(timeout=seconds + 30)
        result["latency"] = json.loads(out.strip().splitlines()[-1])
    publisher = station.service.telemetry.publisher if station.service else None
    if publisher is not None:
        result["publish_fast_mean_us"] = round(1e6 * publisher.stats.fast_cost_mean, 1)
    stop.set()
    thread.join(timeout=5)
    station.close()
    return result


def main() -> None:
    seconds = 10.0
    print("telemetry_cost: whole station in real time, driver at 500 Hz, telemetry 50 Hz")
    for with_console in (False, True):
        r = run(seconds, with_console)
        print("  " + json.dumps(r))


if __name__ == "__main__":
    main()
