"""Servo processor frames: IDs, round trips at the DBC resolutions, E2E CRC, padding, status, EMCY, heartbeat."""

from __future__ import annotations

import random

import pytest

from titan_driver.errors import ProtocolError
from titan_driver.protocol.e2e import crc8_j1850
from titan_driver.protocol.ids import code_of, node_of
from titan_driver.protocol.nmt import NodeState
from titan_driver.protocol.servo_frames import EmcyCode, Emergency, ServoFrames, ServoMode

POSITION_STEP = 8e-6  # rad
SETPOINT_STEP = 6e-7  # rad


def test_ids_follow_canopen_function_codes() -> None:
    f = ServoFrames(5, 2)
    assert (f.position_id, f.velocity_id, f.status_id) == (0x185, 0x285, 0x385)
    assert (f.command_id, f.torque_id) == (0x205, 0x405)
    assert (f.emcy_id, f.heartbeat_id) == (0x085, 0x705)
    assert node_of(f.torque_id) == 5 and code_of(f.torque_id) == 0x400


def test_positions_round_trip_at_8e6_rad_with_a_valid_crc() -> None:
    f = ServoFrames(1, 2)
    rng = random.Random(1)
    for _ in range(500):
        positions = [rng.uniform(-4.19, 4.19) for _ in range(2)]
        counter = rng.randrange(256)
        can_id, data = f.position_feedback(positions, counter)
        assert can_id == 0x181 and len(data) == 7
        assert f.crc_ok(can_id, data) and f.counter_of(can_id, data) == counter
        # the CRC byte is CRC-8 SAE J1850 over the data ID (low, high) and the other payload bytes
        assert data[6] == crc8_j1850(bytes([0x81, 0x01]) + data[:6])
        back, c = f.parse_position_feedback(data)
        assert c == counter
        for p, q in zip(positions, back, strict=True):
            assert abs(p - q) <= POSITION_STEP / 2 + 1e-15


def test_the_same_payload_on_another_node_fails_the_crc() -> None:
    one, two = ServoFrames(1, 2), ServoFrames(2, 2)
    _, data = one.position_feedback([0.1, 0.2], 7)
    assert one.crc_ok(one.position_id, data)
    assert not two.crc_ok(two.position_id, data)  # the data ID is folded in
    assert not one.crc_ok(one.velocity_id, data)  # and another function's ID too
    assert not one.crc_ok(one.position_id, data[:6])  # a wrong length never passes


def test_position_step_is_resolved() -> None:
    f = ServoFrames(1, 2)
    a = f.parse_position_feedback(f.position_feedback([1.0, 1.0], 0)[1])[0]
    b = f.parse_position_feedback(f.position_feedback([1.0 + POSITION_STEP, 1.0], 0)[1])[0]
    assert b[0] - a[0] == pytest.approx(POSITION_STEP, rel=1e-6)


def test_setpoints_round_trip_at_6e7_rad_in_one_frame() -> None:
    f = ServoFrames(2, 2)
    rng = random.Random(2)
    for _ in range(500):
        setpoints = [rng.uniform(-2.516, 2.516) for _ in range(2)]
        counter = rng.randrange(256)
        can_id, data = f.position_command(setpoints, counter, enable=True)
        assert (can_id, len(data)) == (0x202, 8) and f.crc_ok(can_id, data)
        back, enable, c = f.parse_position_command(data)
        assert enable and c == counter
        for want, got in zip(setpoints, back, strict=True):
            assert abs(want - got) <= SETPOINT_STEP / 2 + 1e-15


def test_one_joint_node_pads_its_frames() -> None:
    f = ServoFrames(3, 1)
    can_id, data = f.position_command([0.25], 6, enable=False)
    assert can_id == 0x203
    assert f.parse_position_command(data) == ((pytest.approx(0.25),), False, 6)
    positions, counter = f.parse_position_feedback(f.position_feedback([0.1], 3)[1])
    assert counter == 3 and positions == pytest.approx((0.1,), abs=POSITION_STEP)


def test_wrong_number_of_joint_values() -> None:
    f = ServoFrames(1, 2)
    with pytest.raises(ValueError, match=r"node 1 drives 2 joints, got 3 values"):
        f.position_command([0.0, 0.0, 0.0], 0)
    with pytest.raises(ValueError, match=r"a servo node drives 1 to 2 joints, got 3"):
        ServoFrames(1, 3)


def test_setpoint_out_of_range_names_the_signal() -> None:
    f = ServoFrames(1, 2)
    with pytest.raises(ProtocolError, match=r'signal "Setpoint1" of "POSITION_CMD_SERVO1"'):
        f.position_command([0.0, 2.6], 0)
    with pytest.raises(ProtocolError, match=r'signal "Counter"'):
        f.position_command([0.0, 0.0], 256)


def test_torques_and_velocities_round_trip() -> None:
    f = ServoFrames(1, 2)
    can_id, data = f.torque_command([1000.0, -2500.5], 11)
    assert can_id == 0x401 and len(data) == 7 and f.crc_ok(can_id, data)
    torques, enable, counter = f.parse_torque_command(data)
    assert torques == (1000.0, -2500.5) and enable and counter == 11
    can_id, data = f.velocity_feedback([0.5236, -6.55], 255)
    assert can_id == 0x281 and len(data) == 6 and f.crc_ok(can_id, data)
    velocities, counter = f.parse_velocity_feedback(data)
    assert velocities == pytest.approx((0.5236, -6.55), abs=1e-4) and counter == 255


def test_status_round_trip() -> None:
    f = ServoFrames(2, 2)
    can_id, data = f.status([120.5, -3000.0], ServoMode.TORQUE, True, False, 0b10, 9)
    assert can_id == 0x382 and len(data) == 7 and f.crc_ok(can_id, data)
    status = f.parse_status(data)
    assert status.efforts == (120.5, -3000.0)
    assert (status.mode, status.fault, status.hold, status.at_limit, status.counter) == (
        ServoMode.TORQUE,
        True,
        False,
        2,
        9,
    )


def test_status_with_unknown_mode_is_refused() -> None:
    f = ServoFrames(2, 2)
    data = bytearray(f.status([0, 0], ServoMode.POSITION, False, False, 0, 1)[1])
    data[4] |= 0b11  # mode 3 is not defined
    with pytest.raises(ProtocolError, match=r"mode 3 does not exist"):
        f.parse_status(bytes(data))


def test_emergency_round_trip_and_description() -> None:
    f = ServoFrames(1, 2)
    can_id, data = f.emergency(EmcyCode.COMMAND_OUT_OF_RANGE, 0x20, 1, 2.5)
    assert can_id == 0x081
    emcy = f.parse_emergency(data)
    assert emcy == Emergency(0x8200, 0x20, 1, 2.5)
    assert emcy.description == "command out of range on joint 1 (value 2.5)"
    timeout = f.parse_emergency(f.emergency(EmcyCode.COMMAND_TIMEOUT, 0x10, 0xFF, 0.125)[1])
    assert timeout.description == "command timeout (value 0.125)"
    assert Emergency(0x1234, 0, 0xFF, 0.0).description == "error 0x1234 (value 0)"


def test_heartbeat() -> None:
    f = ServoFrames(2, 2)
    assert f.heartbeat(NodeState.OPERATIONAL) == (0x702, b"\x05")
    assert f.parse_heartbeat(b"\x7f") == NodeState.PRE_OPERATIONAL
    with pytest.raises(ProtocolError, match=r"needs 1 bytes, got 2"):
        f.parse_heartbeat(b"\x05\x00")
