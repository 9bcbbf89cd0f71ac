"""Per-cycle CPU work of the driver's full 6-DOF pipeline, both approaches, without the simulator thread.

1. Record: a lockstep run with the in-process simulator (the plate ``GAP`` below the ready tool point,
   as in ``titan experiment stability-sweep``) approaches and presses the plate in cartesian mode with
   a force target and the online stiffness estimate; the frames the driver receives in each of
   ``RECORD`` consecutive cycles of steady contact are recorded. Replayed in a loop, each pass gets
   its frames' 8-bit E2E counters (and CRCs) and the JR3's 16-bit frame counters moved on, as the
   devices would have counted, so every receive gate stays in order (the run checks: no drops).
2. Replay: the simulator is stopped and the driver's bus is replaced by :class:`ReplayBus`, a python-can
   bus with no peer: on each SYNC the driver sends it queues the next recorded cycle's frames for
   ``recv``, and every frame the driver sends is dropped. Each timed cycle is one real
   ``ArmDriver.cycle()``: SYNC, decode (``BusNetwork.dispatch`` into the servo and JR3 clients),
   watchdogs, kinematics, JR3 tare and base-frame wrench, FMA, force target, rate command, stiffness
   estimate, impedance control (position based + inverse kinematics, or torque based TIRT tracking),
   frame encoding and send. Nothing of the driver is stubbed; only the peer is missing.

3. Floor: the same replay through the same python-can bus with a trivially cheap cycle (:func:`floor_cycle`):
   the SYNC and the driver's command frames built as ``can.Message`` and sent, every recorded frame of the
   cycle received through ``BusABC.recv``, nothing decoded or computed. It is what python-can itself costs
   for this traffic, measured in the same run and the same way, so that each approach is also printed as a
   ratio to it. The two alternate cycle by cycle (a driver cycle, a floor cycle, ...): on these shared hosts
   the speed changes by up to 2x within a minute, and a floor measured in its own block before the approach
   gave ratios of 14.5x to 27.7x for the same code in two runs a minute apart.

Run: ``python -m benchmarks cycle_cost``. Targets (issue 10 section 4): at most 200 us median and 400 us
p99 per cycle, both approaches.
"""

from __future__ import annotations

import gc
import time
from collections import Counter, deque
from typing import Any

import can
import numpy as np

from titan_driver.apps.station import Station
from titan_driver.config import load_config
from titan_driver.protocol.ids import SYNC_ID, Jr3Op

RECORD = 160
"""Cycles recorded (replayed with their counters moved on)."""
CYCLES = 3000
"""Timed cycles per approach."""
WARMUP = 100
PAUSED = ((0.001, 300), (0.02, 100))
"""(pause s, timed cycles): the cycle again, each call after a sleep of that long, as in a loop at about 1 kHz
and at 50 Hz. Back to back the cycle runs with its code and data warm. On these virtual machines the same cycle
after a pause costs 2-5x, and so does the floor's; a busy-wait instead of the sleep (no system call, the vCPU
never idle) gave 1.8x at 1 ms and 3.8x at 20 ms. Most likely the host's other work takes the core's caches and
branch predictors meanwhile: nothing in this process runs during the pause."""
PRESS_TIME = 2.0
"""Seconds of approach and pressing before the recording starts."""


class ReplayBus(can.BusABC):
    """A bus without a peer: each SYNC sent queues the next recorded cycle of frames for ``recv``."""

    def __init__(self, cycles: list[list[can.Message]]) -> None:
        super().__init__(channel="replay")
        self._cycles = cycles
        self._next = 0
        self._queue: deque[can.Message] = deque()
        self.sent = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent += 1
        if msg.arbitration_id == SYNC_ID:
            self._queue.extend(self._cycles[self._next])
            self._next = (self._next + 1) % len(self._cycles)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def _apply_filters(self, filters: Any) -> None:
        pass


def _record(approach: str) -> tuple[Any, list[list[can.Message]], np.ndarray]:
    """The driver after a lockstep contact run, the frames of RECORD cycles, and the rate it pressed with."""
    from titan_driver.apps.experiments.contact import _start
    from titan_driver.apps.experiments.stability_sweep import sweep_config

    cfg, surface = sweep_config(load_config())
    cfg.control.approach = approach  # type: ignore[assignment]
    station = Station.create(cfg, in_process_sim=True, lockstep=True, zenoh=False)
    rates = np.zeros(6)
    rates[2] = -float(cfg.experiment.approach_speed)
    try:
        d = station.driver
        _start(d)
        d.enter_cartesian(approach)
        d.set_force_target("Z", surface, cfg.experiment.desired_force, estimate=True)
        for _ in range(round(PRESS_TIME * d.rate)):
            d.set_cartesian_rate(rates)
            d.cycle()
        cycles: list[list[can.Message]] = []
        net = d.network
        dispatch = net.dispatch

        def recording(msg: can.Message) -> None:
            cycles[-1].append(msg)
            dispatch(msg)

        net.dispatch = recording  # type: ignore[method-assign]
        for _ in range(RECORD):
            cycles.append([])
            d.set_cartesian_rate(rates)
            d.cycle()
        net.dispatch = dispatch  # type: ignore[method-assign]
        if d.mode.value != "cartesian":
            raise RuntimeError(f"the {approach} run left cartesian mode: {d.status()['mode']}")
    finally:
        station.close()
    return d, cycles, rates


def _restamped(d: Any, cycles: list[list[can.Message]], total: int) -> list[list[can.Message]]:
    """``total`` cycles: the recording repeated, counters and CRCs moved on per pass (done before timing)."""
    frames = {cid: n.frames for n in d.nodes for cid in n.frames.e2e}
    jr3_ids = {d.jr3.frames.id(op) for op in (Jr3Op.FORCES, Jr3Op.MOMENTS)}
    per_pass = Counter(m.arbitration_id for cycle in cycles for m in cycle)
    out = []
    for i in range(total):
        k, cycle = divmod(i, len(cycles))
        k += 1  # the recording itself was pass 0: the replay goes on from where it ended
        restamped = []
        for m in cycles[cycle]:
            data, cid = bytes(m.data), m.arbitration_id
            if cid in frames:
                f = frames[cid]
                data = f.restamp(cid, data, f.counter_of(cid, data) + k * per_pass[cid])
            elif cid in jr3_ids:
                counter = (int.from_bytes(data[6:8], "little") + k * per_pass[cid]) & 0xFFFF
                data = data[:6] + counter.to_bytes(2, "little")
            restamped.append(can.Message(arbitration_id=cid, data=data, is_extended_id=False))
        out.append(restamped)
    return out


def floor_cycle(bus: ReplayBus, commands: list[tuple[int, bytes]]) -> int:
    """One trivially cheap cycle on ``bus``: SYNC and ``commands`` sent, the cycle's frames received."""
    bus.send(can.Message(arbitration_id=SYNC_ID, data=b"", is_extended_id=False))
    for can_id, data in commands:
        bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
    n = 0
    while bus.recv(0.0) is not None:
        n += 1
    return n


Timing = tuple[np.ndarray, np.ndarray]
"""(thread CPU ns, wall ns) of each timed call."""


def _timed(steps: list[Any], cycles: int, before: Any = None, pause: float = 0.0, warmup: int = WARMUP) -> list[Timing]:
    """``cycles`` rounds after ``warmup`` untimed ones, each round one timed call of every step in turn: a
    :data:`Timing` per step. The collector is frozen and off inside the calls as in the loop's process;
    ``before()`` runs untimed before each round, and a sleep of ``pause`` s before each call."""
    out = [(np.empty(cycles), np.empty(cycles)) for _ in steps]
    # as in the loop's process (control.loop.apply_realtime): garbage collection frozen after start-up and
    # off inside cycles (the pacer runs young-generation passes between cycles, where there is slack)
    gc.collect()
    gc.freeze()
    gc.disable()
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    try:
        for i in range(warmup + cycles):
            if before is not None:
                before()
            for step, (cpu, wall) in zip(steps, out, strict=True):
                if pause:
                    time.sleep(pause)
                c0 = cpu_clock()
                t0 = clock()
                step()
                t1 = clock()
                c1 = cpu_clock()
                if i >= warmup:
                    wall[i - warmup] = t1 - t0
                    cpu[i - warmup] = c1 - c0
            if i % 10 == 9:
                gc.collect(0)  # between cycles, untimed
    finally:
        gc.enable()
        gc.unfreeze()
    return out


def _summary(cpu: np.ndarray, wall: np.ndarray) -> dict[str, float]:
    return {
        "cpu_median_us": float(np.median(cpu)) / 1e3,
        "cpu_p99_us": float(np.percentile(cpu, 99)) / 1e3,
        "wall_median_us": float(np.median(wall)) / 1e3,
        "wall_p99_us": float(np.percentile(wall, 99)) / 1e3,
    }


def measure(approach: str) -> dict[str, Any]:
    """Median and p99 (us) of ``ArmDriver.cycle()`` replaying recorded frames, of the floor (:func:`floor_cycle`
    on the same frames: python-can's own cost of one cycle's traffic) in alternation with it, and a few checks.

    ``cpu_*``: the thread's CPU time (the driver's own work; on a shared machine the wall clock also
    counts the time other processes hold the core); ``wall_*``: ``perf_counter``.
    """
    d, cycles, rates = _record(approach)
    total = WARMUP + CYCLES + sum(n for _, n in PAUSED) + 1
    floor_bus = ReplayBus(_restamped(d, cycles, total))
    commands = [(0x201 + k, bytes(8)) for k in range(len(d.nodes))]
    floor_received = 0

    def floor_step() -> None:
        nonlocal floor_received
        floor_received += floor_cycle(floor_bus, commands)

    bus = ReplayBus(_restamped(d, cycles, total))
    d.network.bus = bus
    d.lockstep = True
    received0 = d.network.frames_received
    drops0 = sum(d.network.drops.as_dict().values())
    # the operator's rate arrives between cycles (untimed), each cycle is timed
    (cpu, wall), (floor_cpu, floor_wall) = _timed(
        [d.cycle, floor_step], CYCLES, before=lambda: d.set_cartesian_rate(rates)
    )
    counted = WARMUP + CYCLES  # the checks below count over these
    checks = {
        "frames_in_per_cycle": (d.network.frames_received - received0) / counted,
        "frames_out_per_cycle": bus.sent / counted,
    }
    floor = {**_summary(floor_cpu, floor_wall), "frames_in_per_cycle": floor_received / counted}
    paused = {}
    for pause, n in PAUSED:
        (p_cpu, p_wall), (pf_cpu, pf_wall) = _timed(
            [d.cycle, floor_step], n, before=lambda: d.set_cartesian_rate(rates), pause=pause, warmup=0
        )
        paused[f"{pause * 1e3:g} ms"] = {**_summary(p_cpu, p_wall), "floor": _summary(pf_cpu, pf_wall)}
    if d.mode.value != "cartesian":
        raise RuntimeError(f"the {approach} replay left cartesian mode: {d.status()['mode']}")
    bus.shutdown()
    floor_bus.shutdown()
    checks["drops"] = sum(d.network.drops.as_dict().values()) - drops0
    checks["missed_replies"] = d.missed_replies
    r = {**_summary(cpu, wall), **checks, "floor": floor, "paused": paused}
    r["ratio_median"] = r["cpu_median_us"] / floor["cpu_median_us"]
    r["ratio_p99"] = r["cpu_p99_us"] / floor["cpu_p99_us"]
    return r


def main() -> None:
    print(f"cycle_cost: ArmDriver.cycle() in cartesian mode, 6 DOF, replaying recorded frames ({CYCLES} cycles)")
    print("  (cpu: the thread's CPU time per cycle; wall: perf_counter, includes preemption by other processes;")
    print("   gc frozen after start-up and off inside cycles, as in the loop's process)")
    print("  (floor: the same recorded frames through the same python-can bus, SYNC and commands sent, nothing")
    print("   decoded or computed, timed in alternation with the driver's cycles; ratio = approach / floor, cpu)")
    for approach in ("position", "torque"):
        r = measure(approach)
        f = r["floor"]
        print(
            f"  {approach:8} based: cpu median {r['cpu_median_us']:6.1f} us, p99 {r['cpu_p99_us']:6.1f} us; "
            f"wall median {r['wall_median_us']:6.1f} us, p99 {r['wall_p99_us']:7.1f} us "
            f"(target <= 200 us median, <= 400 us p99); "
            f"frames in/out per cycle {r['frames_in_per_cycle']:.2f}/{r['frames_out_per_cycle']:.2f}, "
            f"drops {r['drops']}, missed replies {r['missed_replies']}"
        )
        print(
            f"  {'':8} floor: cpu median {f['cpu_median_us']:6.1f} us, p99 {f['cpu_p99_us']:6.1f} us "
            f"({f['frames_in_per_cycle']:.2f} frames in per cycle); "
            f"ratio to the floor: median {r['ratio_median']:.1f}x, p99 {r['ratio_p99']:.1f}x"
        )
        for pause, p in r["paused"].items():
            pf = p["floor"]
            print(
                f"  {'':8} after a {pause} pause: "
                f"cpu median {p['cpu_median_us']:6.1f} us, p99 {p['cpu_p99_us']:6.1f} us "
                f"({p['cpu_median_us'] / r['cpu_median_us']:.1f}x back to back); "
                f"floor {pf['cpu_median_us']:.1f} us ({pf['cpu_median_us'] / f['cpu_median_us']:.1f}x)"
            )


if __name__ == "__main__":
    main()
