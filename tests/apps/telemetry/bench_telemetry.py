"""Benchmark (not a test): publishing cost per cycle and publish -> receive latency on loopback.

    .venv/bin/python tests/apps/telemetry/bench_telemetry.py [--cycles 1000]

The publisher runs in this process (TelemetryService: public tcp session + control unix socket); two
receiver processes subscribe to ``joints``, one through the control socket (like the console), one
through the public tcp endpoint (like a monitor), and report the latency from the publish call to
the subscriber callback (same host clock).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from telemetry_source import demo_snapshot, free_port

from titan_driver.apps.telemetry import ServiceSettings, TelemetryService
from titan_driver.wire import payloads
from titan_driver.wire.endpoints import control_locator, open_session


def receiver(endpoint: str, count: int) -> None:
    lat: list[float] = []

    def on(sample):
        body = json.loads(sample.payload.to_bytes())
        lat.append(time.time() - payloads.stamp_seconds(body["header"]))

    with open_session(connect=[endpoint]) as s:
        s.declare_subscriber("titan/arm0/joints", on)
        print("ready", flush=True)
        end = time.monotonic() + 60
        while len(lat) < count and time.monotonic() < end:
            time.sleep(0.01)
    lat.sort()
    p99 = lat[int(0.99 * (len(lat) - 1))]
    result = {
        "n": len(lat),
        "median_ms": 1e3 * statistics.median(lat),
        "p99_ms": 1e3 * p99,
        "max_ms": 1e3 * lat[-1],
    }
    print(json.dumps(result), flush=True)


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[int(q * (len(values) - 1))]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cycles", type=int, default=1000)
    parser.add_argument("--receiver", metavar="ENDPOINT")
    args = parser.parse_args()
    if args.receiver:
        receiver(args.receiver, args.cycles)
        return
    tmp = tempfile.mkdtemp(prefix="titan-bench-")
    settings = ServiceSettings(listen=(f"tcp/127.0.0.1:{free_port()}",), control_socket=f"{tmp}/titan-arm0.sock")
    snap = demo_snapshot()
    # encoding alone
    t0 = time.perf_counter()
    for _ in range(args.cycles):
        for build in payloads.FAST_BUILDERS.values():
            payloads.encode(build(snap))
    encode_us = (time.perf_counter() - t0) / args.cycles * 1e6
    with TelemetryService(settings) as svc:
        pub = svc.publisher
        pub.close()  # stop its thread: this benchmark drives publish_fast itself
        procs = [
            subprocess.Popen([sys.executable, __file__, "--receiver", ep, "--cycles", str(args.cycles)],
                             stdout=subprocess.PIPE, text=True)
            for ep in (control_locator(settings.control_path), settings.listen[0])
        ]  # fmt: skip
        for p in procs:
            assert p.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        from titan_driver.apps.telemetry.publisher import TelemetryPublisher

        pub = TelemetryPublisher((svc.public, svc.control), svc.keys)
        # submit() is what the control loop pays
        t0 = time.perf_counter()
        for _ in range(100_000):
            pub.submit(snap)
        submit_ns = (time.perf_counter() - t0) / 100_000 * 1e9
        costs = []
        for _ in range(args.cycles + 50):
            s = replace(snap, stamp=time.time())
            t = time.perf_counter()
            pub.publish_fast(s)
            costs.append(time.perf_counter() - t)
            time.sleep(0.02)  # 50 Hz
        results = [json.loads(p.stdout.readline()) for p in procs]
        for p in procs:
            p.wait(10)
        pub.close()
    print(f"submit() per cycle (control loop side): {submit_ns:.0f} ns")
    print(f"encoding 4 fast topics: {encode_us:.1f} us per telemetry cycle")
    med, p99, worst = (1e6 * statistics.median(costs), 1e6 * pct(costs, 0.99), 1e6 * max(costs))
    print(f"publish_fast (encode + put on 2 sessions, 2 subscribers): median {med:.1f} us, p99 {p99:.1f} us, "
          f"max {worst:.1f} us")  # fmt: skip
    for name, r in zip(("control unix socket (console)", "public tcp loopback (monitor)"), results, strict=True):
        print(f"latency {name}: n={r['n']} median {r['median_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, "
              f"max {r['max_ms']:.3f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
