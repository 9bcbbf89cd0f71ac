"""Servo processor frames: IDs, round trips at the DBC resolutions, padding, status, EMCY and heartbeat."""

from __future__ import annotations

import random

import pytest

from titan_driver.errors import ProtocolError
from titan_driver.protocol.ids import code_of, node_of
from titan_driver.protocol.nmt import NodeState
from titan_driver.protocol.servo_frames import EmcyCode, Emergency, ServoFrames, ServoMode

POSITION_STEP = 8e-6  # rad
SETPOINT_STEP = 1e-7  # rad


def test_ids_follow_canopen_function_codes() -> None:
    f = ServoFrames(5, 3)
    assert (f.position_id, f.velocity_id, f.status_id) == (0x185, 0x285, 0x385)
    assert (f.command_a_id, f.command_b_id, f.torque_id) == (0x205, 0x305, 0x405)
    assert (f.emcy_id, f.heartbeat_id) == (0x085, 0x705)
    assert node_of(f.torque_id) == 5 and code_of(f.torque_id) == 0x400


def test_positions_round_trip_at_8e6_rad() -> None:
    f = ServoFrames(1, 3)
    rng = random.Random(1)
    for _ in range(500):
        positions = [rng.uniform(-4.19, 4.19) for _ in range(3)]
        counter = rng.randrange(16)
        can_id, data = f.position_feedback(positions, counter)
        assert can_id == 0x181 and len(data) == 8
        back, c = f.parse_position_feedback(data)
        assert c == counter
        for p, q in zip(positions, back, strict=True):
            assert abs(p - q) <= POSITION_STEP / 2 + 1e-15


def test_position_step_is_resolved() -> None:
    f = ServoFrames(1, 3)
    a = f.parse_position_feedback(f.position_feedback([1.0, 1.0, 1.0], 0)[1])[0]
    b = f.parse_position_feedback(f.position_feedback([1.0 + POSITION_STEP, 1.0, 1.0], 0)[1])[0]
    assert b[0] - a[0] == pytest.approx(POSITION_STEP, rel=1e-6)


def test_setpoints_round_trip_at_1e7_rad_in_two_frames() -> None:
    f = ServoFrames(2, 3)
    rng = random.Random(2)
    for _ in range(500):
        setpoints = [rng.uniform(-13.4, 13.4) for _ in range(3)]
        counter = rng.randrange(16)
        (id_a, data_a), (id_b, data_b) = f.position_command(setpoints, counter, enable=True)
        assert (id_a, len(data_a), id_b, len(data_b)) == (0x202, 8, 0x302, 5)
        s0, s1, enable_a, ca = f.parse_command_a(data_a)
        s2, enable_b, cb = f.parse_command_b(data_b)
        assert enable_a and enable_b and ca == cb == counter
        for want, got in zip(setpoints, (s0, s1, s2), strict=True):
            assert abs(want - got) <= SETPOINT_STEP / 2 + 1e-15


def test_two_joint_node_sends_only_frame_a() -> None:
    f = ServoFrames(3, 2)
    frames = f.position_command([0.25, -0.5], 6, enable=False)
    assert [can_id for can_id, _ in frames] == [0x203]
    assert f.parse_command_a(frames[0][1]) == (pytest.approx(0.25), pytest.approx(-0.5), False, 6)
    positions, counter = f.parse_position_feedback(f.position_feedback([0.1, 0.2], 3)[1])
    assert counter == 3
    assert positions == pytest.approx((0.1, 0.2), abs=POSITION_STEP) and len(positions) == 2


def test_wrong_number_of_joint_values() -> None:
    f = ServoFrames(1, 3)
    with pytest.raises(ValueError, match=r"node 1 drives 3 joints, got 2 values"):
        f.position_command([0.0, 0.0], 0)
    with pytest.raises(ValueError, match=r"a servo node drives 1 to 3 joints, got 4"):
        ServoFrames(1, 4)


def test_setpoint_out_of_range_names_the_signal() -> None:
    f = ServoFrames(1, 3)
    with pytest.raises(ProtocolError, match=r'signal "Setpoint1" of "POSITION_CMD_A_SERVO1"'):
        f.position_command([0.0, 14.0, 0.0], 0)
    with pytest.raises(ProtocolError, match=r'signal "Counter"'):
        f.position_command([0.0, 0.0, 0.0], 16)


def test_torques_and_velocities_round_trip() -> None:
    f = ServoFrames(1, 3)
    can_id, data = f.torque_command([1000.0, -2500.5, 0.5], 11)
    assert can_id == 0x401 and len(data) == 7
    torques, enable, counter = f.parse_torque_command(data)
    assert torques == (1000.0, -2500.5, 0.5) and enable and counter == 11
    can_id, data = f.velocity_feedback([0.5236, -6.55, 0.0], 15)
    assert can_id == 0x281
    velocities, counter = f.parse_velocity_feedback(data)
    assert velocities == pytest.approx((0.5236, -6.55, 0.0), abs=1e-4) and counter == 15


def test_status_round_trip() -> None:
    f = ServoFrames(2, 3)
    can_id, data = f.status([120.5, -3000.0, 7.0], ServoMode.TORQUE, True, False, 0b101, 9)
    assert can_id == 0x382
    status = f.parse_status(data)
    assert status.efforts == (120.5, -3000.0, 7.0)
    assert (status.mode, status.fault, status.hold, status.at_limit, status.counter) == (
        ServoMode.TORQUE,
        True,
        False,
        5,
        9,
    )


def test_status_with_unknown_mode_reads_as_hold() -> None:
    f = ServoFrames(2, 3)
    data = bytearray(f.status([0, 0, 0], ServoMode.POSITION, False, False, 0, 1)[1])
    data[6] |= 0b11  # mode 3 is not defined
    assert f.parse_status(bytes(data)).mode == ServoMode.HOLD


def test_emergency_round_trip_and_description() -> None:
    f = ServoFrames(1, 3)
    can_id, data = f.emergency(EmcyCode.COMMAND_OUT_OF_RANGE, 0x20, 1, 2.5)
    assert can_id == 0x081
    emcy = f.parse_emergency(data)
    assert emcy == Emergency(0x8200, 0x20, 1, 2.5)
    assert emcy.description == "command out of range on joint 1 (value 2.5)"
    timeout = f.parse_emergency(f.emergency(EmcyCode.COMMAND_TIMEOUT, 0x10, 0xFF, 0.125)[1])
    assert timeout.description == "command timeout (value 0.125)"
    assert Emergency(0x1234, 0, 0xFF, 0.0).description == "error 0x1234 (value 0)"


def test_heartbeat() -> None:
    f = ServoFrames(2, 3)
    assert f.heartbeat(NodeState.OPERATIONAL) == (0x702, b"\x05")
    assert f.parse_heartbeat(b"\x7f") == NodeState.PRE_OPERATIONAL
    with pytest.raises(ProtocolError, match=r"needs 1 bytes, got 2"):
        f.parse_heartbeat(b"\x05\x00")
