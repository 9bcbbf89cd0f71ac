"""Round trip between two processes on the cross-process CAN bus, and its CPU per frame.

A hub (``python -m titan_driver.transport.hub``) and an echo process (answers each frame with ID + 1) are
started; this process sends ``FRAMES`` frames one at a time and times each answer. CPU per frame: the
echo's and the hub's CPU time (from /proc) over the frames relayed (each round trip relays 2 frames).
Also: how a party's death shows (the hub killed: the client's ``recv`` raises at once).
Where vcan0 exists the same is measured on socketcan for comparison.

Run: ``python -m benchmarks bus_rtt``.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time

import can
import numpy as np

from titan_driver.transport.bus import vcan_available
from titan_driver.transport.hub import spawn_hub

FRAMES = 3000

ECHO = """
import sys, can
bus = can.Bus(interface=sys.argv[1], channel=sys.argv[2])
print("ready", flush=True)
while True:
    m = bus.recv(5)
    if m is None:
        break
    bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=m.data, is_extended_id=False))
"""


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(interface: str, channel: str, hub_pid: int | None) -> dict[str, float]:
    echo = subprocess.Popen(
        [sys.executable, "-c", ECHO, interface, channel], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL
    )
    assert echo.stdout is not None
    echo.stdout.readline()
    bus = can.Bus(interface=interface, channel=channel)
    rtt = np.empty(FRAMES)
    try:
        for _ in range(50):  # warm-up
            bus.send(can.Message(arbitration_id=0x100, data=b"\0" * 8, is_extended_id=False))
            bus.recv(1)
        cpu0 = cpu_seconds(echo.pid), cpu_seconds(hub_pid) if hub_pid else 0.0
        own0 = time.process_time()
        for i in range(FRAMES):
            t0 = time.perf_counter()
            bus.send(can.Message(arbitration_id=0x100, data=i.to_bytes(8, "little"), is_extended_id=False))
            while True:
                m = bus.recv(1)
                if m is None:
                    raise RuntimeError("no echo within 1 s")
                if m.arbitration_id == 0x101:
                    break
            rtt[i] = time.perf_counter() - t0
        own = time.process_time() - own0
        cpu1 = cpu_seconds(echo.pid), cpu_seconds(hub_pid) if hub_pid else 0.0
    finally:
        with contextlib.suppress(Exception):
            bus.shutdown()
        echo.kill()
        echo.wait()
    relayed = 2 * FRAMES
    return {
        "rtt_median_us": float(np.median(rtt)) * 1e6,
        "rtt_p99_us": float(np.percentile(rtt, 99)) * 1e6,
        "rtt_max_us": float(rtt.max()) * 1e6,
        # each party sends one and receives one frame per round trip
        "client_cpu_per_frame_us": (own + cpu1[0] - cpu0[0]) / (2 * relayed) * 1e6,
        "hub_cpu_per_frame_us": (cpu1[1] - cpu0[1]) / relayed * 1e6,
    }


def hub_death(kind: str) -> dict[str, float | str]:
    """Kill the hub under a waiting client: how long until its recv says so, and with what."""
    hub, arg = spawn_hub(kind)
    interface, channel = arg.split(":", 1)
    bus = can.Bus(interface=interface, channel=channel)
    t0 = time.monotonic()
    hub.kill()
    hub.wait()
    try:
        while time.monotonic() - t0 < 5:
            bus.recv(0.5)
        outcome = "recv kept returning None for 5 s"
    except Exception as exc:
        outcome = f"recv raised {type(exc).__name__}: {exc}"
    try:
        bus.shutdown()
    except Exception:  # python-can-remote's shutdown raises on a socket the hub's death closed (OSError 107)
        can.BusABC.shutdown(bus)  # marked shut all the same, so python-can's __del__ does not try again
    return {"seconds_to_notice": round(time.monotonic() - t0, 4), "outcome": outcome}


def main() -> None:
    print(f"bus_rtt: {FRAMES} round trips between two processes (load: {os.getloadavg()[0]:.2f})")
    for kind, label in (("unix", "unix-socket hub"), ("remote", "python-can-remote hub on 127.0.0.1")):
        hub, arg = spawn_hub(kind)
        interface, channel = arg.split(":", 1)
        try:
            r = measure(interface, channel, hub.pid)
        finally:
            hub.terminate()
            hub.wait()
        print(
            f"  {label}: RTT median {r['rtt_median_us']:.0f} us, p99 {r['rtt_p99_us']:.0f} us, "
            f"max {r['rtt_max_us']:.0f} us; CPU per frame: client {r['client_cpu_per_frame_us']:.1f} us, "
            f"hub {r['hub_cpu_per_frame_us']:.1f} us"
        )
        d = hub_death(kind)
        print(f"    hub killed under a client: noticed after {d['seconds_to_notice']} s ({d['outcome']})")
    if vcan_available():
        v = measure("socketcan", "vcan0", None)
        print(f"  socketcan vcan0: RTT median {v['rtt_median_us']:.0f} us, p99 {v['rtt_p99_us']:.0f} us")


if __name__ == "__main__":
    main()
