"""The bus budget: the cyclic frames of one control period and the share of the bus they take.

Worst-case bit lengths for classic CAN with 11-bit IDs (DESIGN.md section 4): an 8-byte frame is
111 bits, 135 with worst-case stuffing; SYNC (no data) 55. The cyclic exchange must fit in 60 % of
the period at the target rate. Every servo frame carries its E2E counter and CRC (two bytes), which
is why a node drives at most two joints: one frame per direction per node and cycle.

Velocity feedback (torque based) is sent every ``velocity_divisor``-th SYNC (its CANopen transmission
type), or not at all (0): the driver then differences positions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from titan_driver.protocol.database import CanDatabase, load_database
from titan_driver.protocol.servo_frames import STATUS_DIVISOR
from titan_driver.transport.network import frame_bits_worst

BUDGET_FRACTION = 0.60


@dataclass(frozen=True)
class CyclicFrame:
    name: str
    can_id: int
    dlc: int
    per_cycle: float  # frames per control period (1/10 for every 10th SYNC)
    direction: str

    @property
    def bits_worst(self) -> int:
        return frame_bits_worst(self.dlc)


@dataclass(frozen=True)
class BusBudget:
    rate_hz: float
    bitrate: int
    approach: str
    frames: tuple[CyclicFrame, ...]

    @property
    def frames_per_cycle(self) -> float:
        return sum(f.per_cycle for f in self.frames)

    @property
    def bits_per_cycle_worst(self) -> float:
        return sum(f.per_cycle * f.bits_worst for f in self.frames)

    @property
    def bus_load(self) -> float:
        return self.bits_per_cycle_worst * self.rate_hz / self.bitrate

    @property
    def within_budget(self) -> bool:
        return self.bus_load <= BUDGET_FRACTION

    def as_dict(self) -> dict[str, object]:
        return {
            "rate_hz": self.rate_hz,
            "bitrate": self.bitrate,
            "approach": self.approach,
            "frames_per_cycle": round(self.frames_per_cycle, 3),
            "bits_per_cycle_worst": round(self.bits_per_cycle_worst, 1),
            "bus_load": round(self.bus_load, 4),
            "budget": BUDGET_FRACTION,
            "within_budget": self.within_budget,
            "frames": [
                {
                    "name": f.name,
                    "id": f"0x{f.can_id:03X}",
                    "dlc": f.dlc,
                    "per_cycle": f.per_cycle,
                    "bits_worst": f.bits_worst,
                    "direction": f.direction,
                }
                for f in self.frames
            ],
        }


def cyclic_frames(
    nodes: Sequence[tuple[int, int]],
    jr3_node: int,
    approach: str,
    db: CanDatabase | None = None,
    velocity_divisor: int = 1,
) -> list[CyclicFrame]:
    """The frames of one period; ``nodes`` is (node ID, number of joints) per servo processor."""
    db = db or load_database()

    def frame(function: str, node: int, per_cycle: float, direction: str) -> CyclicFrame:
        layout = db.layout(function)
        return CyclicFrame(
            f"{function}[{node}]" if node else function,
            layout.frame_id(node),
            layout.codec.length,
            per_cycle,
            direction,
        )

    frames = [frame("SYNC", 0, 1, "driver -> all")]
    for node, n_joints in nodes:
        if not 1 <= n_joints <= 2:
            raise ValueError(f"node {node}: a servo processor drives 1 or 2 joints (one frame each way): {n_joints}")
        frames.append(frame("POSITION", node, 1, "servo -> driver"))
        frames.append(frame("STATUS", node, 1 / STATUS_DIVISOR, "servo -> driver"))
        if approach == "torque":
            if velocity_divisor:
                frames.append(frame("VELOCITY", node, 1 / velocity_divisor, "servo -> driver"))
            frames.append(frame("TORQUE_CMD", node, 1, "driver -> servo"))
        else:
            frames.append(frame("POSITION_CMD", node, 1, "driver -> servo"))
    frames.append(frame("JR3_FORCES", jr3_node, 1, "JR3 -> driver"))
    frames.append(frame("JR3_MOMENTS", jr3_node, 1, "JR3 -> driver"))
    return frames


def bus_budget(
    rate_hz: float,
    bitrate: int,
    nodes: Sequence[tuple[int, int]],
    jr3_node: int,
    approach: str = "position",
    velocity_divisor: int = 1,
) -> BusBudget:
    if approach not in ("position", "torque"):
        raise ValueError(f"approach must be 'position' or 'torque', got {approach!r}")
    if rate_hz <= 0 or bitrate <= 0:
        raise ValueError(f"rate ({rate_hz} Hz) and bitrate ({bitrate} bit/s) must be positive")
    if velocity_divisor < 0:
        raise ValueError(f"velocity divisor must be 0 (off) or positive, got {velocity_divisor}")
    frames = cyclic_frames(nodes, jr3_node, approach, velocity_divisor=velocity_divisor)
    return BusBudget(rate_hz, bitrate, approach, tuple(frames))
