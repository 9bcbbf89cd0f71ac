"""CPU per cycle of the receive path's checks: E2E CRC, counter gate, plausibility (servo) and the JR3's.

One cycle of the default station's feedback (three POSITION frames, a tenth of three STATUS frames, the
JR3's forces and moments) is dispatched through ``BusNetwork.dispatch`` into the real clients
(``ServoProcessorClient``, ``Jr3Client``), and, as the floor measured in the same run, into handlers
that only decode the same frames and store the values (what a receive path without any check costs).
Printed: microseconds per cycle of both, their ratio, and the difference: the checks' added CPU.

Run: ``python -m benchmarks receive_path``.
"""

from __future__ import annotations

import gc
import math
import time

import can
import numpy as np

from jr3.client import Jr3Client, Jr3Phase
from jr3.protocol import Jr3Frames
from titan_driver.clock import LockstepClock
from titan_driver.config import load_config
from titan_driver.devices.servo import ServoProcessorClient
from titan_driver.protocol.ids import Jr3Op
from titan_driver.protocol.servo_frames import ServoFrames, ServoMode
from titan_driver.transport.network import BusNetwork

CYCLES = 20_000
REPEATS = 5
PERIOD = 0.02


class _NullBus(can.BusABC):
    def __init__(self) -> None:
        super().__init__(channel="null")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False

    def _apply_filters(self, filters: object) -> None:
        pass


def _traffic(cycles: int) -> list[list[can.Message]]:
    """Genuine feedback of ``cycles`` cycles: slow sinusoids, counters in sequence."""
    cfg = load_config()
    nodes = [(n.node_id, len(n.joints)) for n in cfg.arm.nodes]
    jr3 = Jr3Frames(cfg.jr3.node_id)
    out = []
    for k in range(cycles):
        frames = []
        for node_id, n in nodes:
            f = ServoFrames(node_id, n)
            q = [0.3 * math.sin(0.5 * k * PERIOD + j + node_id) for j in range(n)]
            frames.append(f.position_feedback(q, k % 256))
            if k % 10 == 0:
                frames.append(f.status([10.0] * n, ServoMode.POSITION, False, False, 0, (k // 10) % 256))
        forces = (round(100 * math.sin(0.3 * k * PERIOD)), 5, -200)
        frames.append(jr3.data(Jr3Op.FORCES, forces, k))
        frames.append(jr3.data(Jr3Op.MOMENTS, (3, -4, 5), k))
        out.append([can.Message(arbitration_id=i, data=d, is_extended_id=False) for i, d in frames])
    return out


def _checked_network() -> tuple[BusNetwork, LockstepClock]:
    cfg = load_config()
    clock = LockstepClock(PERIOD)
    net = BusNetwork(_NullBus())
    for n in cfg.arm.nodes:
        joints = [cfg.arm.joints[cfg.arm.joint_index(j)] for j in n.joints]
        ServoProcessorClient(
            net,
            n.node_id,
            [cfg.arm.joint_index(j) for j in n.joints],
            heartbeat_timeout=cfg.arm.heartbeat_timeout,
            clock=clock,
            position_limits=[(j.lower, j.upper) for j in joints],
            max_velocities=[j.max_velocity for j in joints],
            period=PERIOD,
        )
    jr3 = Jr3Client(
        net,
        node_id=cfg.jr3.node_id,
        clock=clock,
        filter_cutoff=cfg.jr3.filter_cutoff,
        zero_delay=cfg.jr3.zero_delay,
        stale_timeout=cfg.jr3.stale_timeout,
        force_full_scales=cfg.jr3.force_full_scale,
        moment_full_scales=cfg.jr3.moment_full_scale,
        period=PERIOD,
    )
    jr3.phase = Jr3Phase.RUNNING
    jr3.force_full_scales = (4448, 4448, 17793)
    jr3.moment_full_scales = (4519, 4519, 4519)
    return net, clock


def _bare_network() -> tuple[BusNetwork, LockstepClock]:
    """The floor: decode each frame with the same generated codecs and store the values, nothing else."""
    cfg = load_config()
    clock = LockstepClock(PERIOD)
    net = BusNetwork(_NullBus())
    store: dict[int, object] = {}
    for n in cfg.arm.nodes:
        f = ServoFrames(n.node_id, len(n.joints))
        net.subscribe(f.position_id, lambda m, f=f: store.__setitem__(0, f.parse_position_feedback(bytes(m.data))))
        net.subscribe(f.status_id, lambda m, f=f: store.__setitem__(1, f.parse_status(bytes(m.data))))
    jr3 = Jr3Frames(cfg.jr3.node_id)
    for op in (Jr3Op.FORCES, Jr3Op.MOMENTS):
        net.subscribe(jr3.id(op), lambda m: store.__setitem__(2, jr3.parse_data(bytes(m.data))))
    return net, clock


def _time(net: BusNetwork, clock: LockstepClock, traffic: list[list[can.Message]]) -> float:
    """CPU seconds per cycle (median of REPEATS passes)."""
    return float(np.median([_one_pass(net, clock, traffic) for _ in range(REPEATS)]))


def main() -> None:
    traffic = _traffic(CYCLES)
    frames = sum(len(c) for c in traffic) / len(traffic)
    bare = _time(*_bare_network(), traffic)
    # Each pass needs fresh clients: the traffic's counters and values start over.
    checked = []
    for _ in range(REPEATS):
        checked_net, clock = _checked_network()
        checked.append(_one_pass(checked_net, clock, traffic))
    drops = checked_net.drops.as_dict()
    checked_s = float(np.median(checked))
    print(f"receive_path: one cycle of the default station's feedback ({frames:.1f} frames), {CYCLES} cycles")
    print(f"  decode only (floor):            {bare * 1e6:6.1f} us per cycle")
    print(f"  with E2E CRC, gates, plausibility: {checked_s * 1e6:6.1f} us per cycle")
    print(
        f"  ratio {checked_s / bare:.2f} x the floor; the checks add {(checked_s - bare) * 1e6:.1f} us per cycle"
        f" ({(checked_s - bare) / frames * 1e6:.1f} us per frame); drops {drops or 0}"
    )


def _one_pass(net: BusNetwork, clock: LockstepClock, traffic: list[list[can.Message]]) -> float:
    dispatch = net.dispatch
    gc.collect()
    c0 = time.thread_time_ns()
    for cycle in traffic:
        clock.tick()
        for msg in cycle:
            dispatch(msg)
    return (time.thread_time_ns() - c0) / 1e9 / len(traffic)


if __name__ == "__main__":
    main()
