"""The bus budget: worst-case bits per frame, the cyclic frames of a period, and the load at 500 Hz."""

from __future__ import annotations

import pytest

from titan_driver.protocol.budget import BUDGET_FRACTION, bus_budget, cyclic_frames
from titan_driver.transport.network import frame_bits_worst

DEFAULT_NODES = [(1, 3), (2, 3)]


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
        ("POSITION[1]", 0x181, 8, 1),
        ("STATUS[1]", 0x381, 8, 0.1),
        ("POSITION_CMD_A[1]", 0x201, 8, 1),
        ("POSITION_CMD_B[1]", 0x301, 5, 1),
        ("POSITION[2]", 0x182, 8, 1),
        ("STATUS[2]", 0x382, 8, 0.1),
        ("POSITION_CMD_A[2]", 0x202, 8, 1),
        ("POSITION_CMD_B[2]", 0x302, 5, 1),
        ("JR3_FORCES[8]", 0x608, 8, 1),
        ("JR3_MOMENTS[8]", 0x688, 8, 1),
    ]


def test_torque_approach_frames_and_two_joint_node() -> None:
    frames = cyclic_frames([(3, 2)], 9, "torque")
    assert [(f.name, f.can_id, f.dlc) for f in frames] == [
        ("SYNC", 0x080, 0),
        ("POSITION[3]", 0x183, 8),
        ("STATUS[3]", 0x383, 8),
        ("VELOCITY[3]", 0x283, 7),
        ("TORQUE_CMD[3]", 0x403, 7),
        ("JR3_FORCES[9]", 0x609, 8),
        ("JR3_MOMENTS[9]", 0x689, 8),
    ]
    two = cyclic_frames([(3, 2)], 9, "position")
    assert "POSITION_CMD_B[3]" not in [f.name for f in two]


@pytest.mark.parametrize("approach", ["position", "torque"])
def test_500_hz_at_1_mbit_fits_the_budget(approach: str) -> None:
    budget = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, approach)
    bits = sum(f.per_cycle * worst_bits(f.dlc) for f in budget.frames)
    assert budget.bits_per_cycle_worst == pytest.approx(bits)
    assert budget.bus_load == pytest.approx(bits * 500 / 1_000_000)
    assert budget.bus_load <= 0.60
    assert budget.within_budget
    assert BUDGET_FRACTION == 0.60


def test_load_scales_with_rate_and_bitrate() -> None:
    slow = bus_budget(50, 1_000_000, DEFAULT_NODES, 8)
    fast = bus_budget(500, 1_000_000, DEFAULT_NODES, 8)
    half = bus_budget(500, 500_000, DEFAULT_NODES, 8)
    assert fast.bus_load == pytest.approx(10 * slow.bus_load)
    assert half.bus_load == pytest.approx(2 * fast.bus_load)
    assert not half.within_budget  # 500 Hz does not fit 500 kbit/s


def test_frames_per_cycle() -> None:
    budget = bus_budget(500, 1_000_000, DEFAULT_NODES, 8, "position")
    assert budget.frames_per_cycle == pytest.approx(1 + 2 * (1 + 0.1 + 1 + 1) + 2)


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
