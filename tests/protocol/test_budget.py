"""The bus budget: worst-case bits per frame, the cyclic frames of a period, and the load at 500 Hz."""

from __future__ import annotations

import pytest

from titan_driver.protocol.budget import BUDGET_FRACTION, bus_budget, cyclic_frames
from titan_driver.transport.network import frame_bits_worst

DEFAULT_NODES = [(1, 2), (2, 2), (3, 2)]


def worst_bits(dlc: int) -> int:
    """SOF, 11-bit ID, RTR, IDE, r0, DLC, data, 15-bit CRC (stuffable: 34 + 8 n bits, one stuff bit per 4
    after the first), then CRC delimiter, ACK slot and delimiter, 7-bit EOF and 3-bit intermission."""
    stuffable = 1 + 11 + 1 + 1 + 1 + 4 + 8 * dlc + 15
    return stuffable + (stuffable - 1) // 4 + 1 + 1 + 1 + 7 + 3


@pytest.mark.parametrize("dlc", range(9))
def test_frame_bits(dlc: int) -> None:
    assert frame_bits_worst(dlc) == worst_bits(dlc)


def test_frame_bits_of_the_design() -> None:
    assert frame_bits_worst(8) == 135
    assert frame_bits_worst(0) == 55  # SYNC


def test_position_approach_frames() -> None:
    frames = cyclic_frames(DEFAULT_NODES, 8, "position")
    assert [(f.name, f.can_id, f.dlc, f.per_cycle) for f in frames] == [
        ("SYNC", 0x080, 0, 1),
        ("POSITION[1]", 0x181, 7, 1),
        ("STATUS[1]", 0x381, 7, 0.1),
        ("POSITION_CMD[1]", 0x201, 8, 1),
        ("POSITION[2]", 0x182, 7, 1),
        ("STATUS[2]", 0x382, 7, 0.1),
        ("POSITION_CMD[2]", 0x202, 8, 1),
        ("POSITION[3]", 0x183, 7, 1),
        ("STATUS[3]", 0x383, 7, 0.1),
        ("POSITION_CMD[3]", 0x203, 8, 1),
        ("JR3_FORCES[8]", 0x608, 8, 1),
        ("JR3_MOMENTS[8]", 0x688, 8, 1),
    ]


def test_torque_approach_frames() -> None:
    frames = cyclic_frames([(3, 2)], 9, "torque")
    assert [(f.name, f.can_id, f.dlc, f.per_cycle) for f in frames] == [
        ("SYNC", 0x080, 0, 1),
        ("POSITION[3]", 0x183, 7, 1),
        ("STATUS[3]", 0x383, 7, 0.1),
        ("VELOCITY[3]", 0x283, 6, 1),
        ("TORQUE_CMD[3]", 0x403, 7, 1),
        ("JR3_FORCES[9]", 0x609, 8, 1),
        ("JR3_MOMENTS[9]", 0x689, 8, 1),
    ]
    assert [f.per_cycle for f in cyclic_frames([(3, 2)], 9, "torque", velocity_divisor=5) if "VEL" in f.name] == [0.2]
    assert not [f for f in cyclic_frames([(3, 2)], 9, "torque", velocity_divisor=0) if "VEL" in f.name]


def test_500_hz_at_1_mbit_with_e2e() -> None:
    """Position based fits (57.1 %); torque based with velocity every SYNC does not (72.9 %), without it fits."""
    position = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, "position")
    bits = sum(f.per_cycle * worst_bits(f.dlc) for f in position.frames)
    assert position.bits_per_cycle_worst == pytest.approx(bits) == 55 + 3 * (125 + 12.5 + 135) + 2 * 135
    assert position.bus_load == pytest.approx(0.57125)
    assert position.within_budget and BUDGET_FRACTION == 0.60
    torque = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, "torque")
    assert torque.bits_per_cycle_worst == pytest.approx(55 + 3 * (125 + 12.5 + 115 + 125) + 2 * 135)
    assert torque.bus_load == pytest.approx(0.72875) and not torque.within_budget
    every_5th = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, "torque", velocity_divisor=5)
    assert every_5th.bus_load == pytest.approx(0.59075) and every_5th.within_budget
    differenced = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, "torque", velocity_divisor=0)
    assert differenced.bus_load == pytest.approx(0.55625) and differenced.within_budget


def test_load_scales_with_rate_and_bitrate() -> None:
    slow = bus_budget(50, 1_000_000, DEFAULT_NODES, 8)
    fast = bus_budget(500, 1_000_000, DEFAULT_NODES, 8)
    half = bus_budget(500, 500_000, DEFAULT_NODES, 8)
    assert fast.bus_load == pytest.approx(10 * slow.bus_load)
    assert half.bus_load == pytest.approx(2 * fast.bus_load)
    assert not half.within_budget  # 500 Hz does not fit 500 kbit/s


def test_frames_per_cycle() -> None:
    budget = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, "position")
    assert budget.frames_per_cycle == pytest.approx(1 + 3 * (1 + 0.1 + 1) + 2)


def test_as_dict() -> None:
    budget = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, "torque")
    data = budget.as_dict()
    assert {"rate_hz", "bitrate", "frames_per_cycle", "bits_per_cycle_worst", "bus_load"} <= set(data)
    assert data["rate_hz"] == 500 and data["bitrate"] == 1_000_000 and data["approach"] == "torque"
    assert data["bus_load"] == pytest.approx(budget.bus_load, abs=1e-4)
    assert data["bits_per_cycle_worst"] == pytest.approx(budget.bits_per_cycle_worst, abs=0.05)
    assert data["frames"][0] == {
        "name": "SYNC",
        "id": "0x080",
        "dlc": 0,
        "per_cycle": 1,
        "bits_worst": 55,
        "direction": "driver -> all",
    }


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((500, 1_000_000, DEFAULT_NODES, 8, "velocity"), "approach must be 'position' or 'torque', got 'velocity'"),
        ((0, 1_000_000, DEFAULT_NODES, 8), r"rate \(0 Hz\) and bitrate \(1000000 bit/s\) must be positive"),
        ((50, -1, DEFAULT_NODES, 8), r"must be positive"),
    ],
)
def test_bad_arguments(args: tuple[object, ...], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        bus_budget(*args)  # type: ignore[arg-type]
