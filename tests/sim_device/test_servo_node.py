"""The simulated servo processor: NMT life cycle, E2E checks of commands, timeout, protected TPDOs per SYNC."""

from __future__ import annotations

import math

import pytest

from sim_device.servo_node import SimServoNode
from titan_driver.errors import ProtocolError
from titan_driver.protocol.nmt import NmtCommand, NodeState
from titan_driver.protocol.servo_frames import STATUS_DIVISOR, EmcyCode, ServoFrames, ServoMode

LOWER = [math.radians(v) for v in (-135, -20, -135, -90, -90, -135)]
UPPER = [math.radians(v) for v in (135, 100, 135, 90, 90, 135)]
Q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
W = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]
E = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
NO_LIMIT = [False] * 6


class Node:
    """A SimServoNode for joints 3, 4 (node 2: wrist pitch and yaw, +-90 deg) and the frames it sent."""

    def __init__(self, n_joints: int = 2) -> None:
        self.sent: list[tuple[int, bytes]] = []
        self.node = SimServoNode(
            2,
            [3, 4][:n_joints],
            send=lambda can_id, data: self.sent.append((can_id, data)),
            heartbeat_period=0.1,
            command_timeout=0.1,
            lower=LOWER,
            upper=UPPER,
        )
        self.frames = ServoFrames(2, n_joints)

    def take(self) -> list[tuple[int, bytes]]:
        out, self.sent = self.sent, []
        return out

    def operational(self) -> SimServoNode:
        """Booted, started, and its command gate armed by one disabled command (counter 255)."""
        self.node.boot(0.0)
        self.node.on_nmt(bytes([NmtCommand.START, 2]), 0.0)
        self.node.on_command(self.frames.position_command([0.0] * self.frames.n_joints, 255, False)[1], 0.0)
        self.take()
        return self.node

    def command(self, setpoints: list[float], counter: int, now: float, enable: bool = True) -> None:
        self.node.on_command(self.frames.position_command(setpoints, counter, enable)[1], now)

    def sync(self) -> list[tuple[int, bytes]]:
        self.node.on_sync(Q, W, E, NO_LIMIT)
        return self.take()


def test_boot_up_heartbeat_then_pre_operational() -> None:
    n = Node()
    n.node.boot(0.0)
    assert n.take() == [(0x702, b"\x00")]
    assert n.node.state == NodeState.PRE_OPERATIONAL
    n.node.tick(0.1)
    assert n.take() == [(0x702, bytes([NodeState.PRE_OPERATIONAL]))]


def test_heartbeat_period() -> None:
    n = Node()
    n.node.boot(0.0)
    n.take()
    times = [round(k * 0.01, 2) for k in range(1, 51)]
    beats = []
    for t in times:
        n.node.tick(t)
        beats += [t for can_id, _ in n.take() if can_id == 0x702]
    assert beats == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])


def test_nmt_start_gives_an_operational_heartbeat() -> None:
    n = Node()
    n.node.boot(0.0)
    n.take()
    n.node.on_nmt(bytes([NmtCommand.START, 2]), 0.0)
    assert n.node.state == NodeState.OPERATIONAL
    assert n.take() == [(0x702, b"\x05")]


def test_nmt_for_another_node_is_ignored_and_broadcast_is_not() -> None:
    n = Node()
    n.node.boot(0.0)
    n.take()
    n.node.on_nmt(bytes([NmtCommand.START, 1]), 0.0)
    assert n.node.state == NodeState.PRE_OPERATIONAL and n.take() == []
    n.node.on_nmt(bytes([NmtCommand.START, 0]), 0.0)
    assert n.node.state == NodeState.OPERATIONAL


def test_nmt_stop_holds_and_reset_reboots() -> None:
    n = Node()
    node = n.operational()
    n.command([0.1, 0.2], 0, 0.0)
    assert node.mode == ServoMode.POSITION
    node.on_nmt(bytes([NmtCommand.STOP, 2]), 0.01)
    assert (node.state, node.mode) == (NodeState.STOPPED, ServoMode.HOLD)
    assert n.take() == [(0x702, b"\x04")]
    node.on_nmt(bytes([NmtCommand.RESET_NODE, 2]), 0.02)
    assert n.take() == [(0x702, b"\x00")]
    assert node.state == NodeState.PRE_OPERATIONAL


@pytest.mark.parametrize(("data", "message"), [(b"\x01", "NMT needs 2 bytes, got 1"), (b"\x33\x02", "0x33 is unknown")])
def test_bad_nmt(data: bytes, message: str) -> None:
    n = Node()
    with pytest.raises(ProtocolError, match=message):
        n.node.on_nmt(data, 0.0)


def test_commands_are_ignored_unless_operational() -> None:
    n = Node()
    n.node.boot(0.0)
    n.take()
    n.command([0.1, 0.2], 0, 0.0)
    n.command([0.1, 0.2], 1, 0.0)
    assert n.node.mode == ServoMode.HOLD
    assert n.node.setpoints == [0.0, 0.0]
    assert n.node.rejected_commands == 1
    _, data = n.frames.torque_command([5.0, 5.0], 2)
    n.node.on_torque(data, 0.0)
    _, data = n.frames.torque_command([5.0, 5.0], 3)
    n.node.on_torque(data, 0.0)
    assert n.node.mode == ServoMode.HOLD and n.node.rejected_commands == 2


def test_the_first_command_after_boot_only_arms_the_gate() -> None:
    n = Node()
    n.node.boot(0.0)
    n.node.on_nmt(bytes([NmtCommand.START, 2]), 0.0)
    n.command([0.1, -0.2], 7, 0.0)
    assert n.node.mode == ServoMode.HOLD
    n.command([0.1, -0.2], 8, 0.01)
    assert n.node.mode == ServoMode.POSITION and n.node.setpoints == pytest.approx([0.1, -0.2], abs=6e-7)
    assert n.node.bad_commands == {"crc": 0, "counter": 0}


def test_position_command() -> None:
    n = Node()
    node = n.operational()
    n.command([0.1, -0.2], 0, 0.0)
    assert node.mode == ServoMode.POSITION and node.enabled
    assert node.setpoints == pytest.approx([0.1, -0.2], abs=6e-7)
    n.command([0.2, -0.1], 1, 0.01, enable=False)
    assert node.mode == ServoMode.HOLD and not node.enabled


def test_a_command_with_a_bad_crc_or_counter_is_dropped_counted_and_the_timeout_holds() -> None:
    n = Node()
    node = n.operational()
    n.command([0.1, 0.1], 0, 0.0)
    _, good = n.frames.position_command([0.5, 0.5], 1)
    for bit in range(64):  # every single bit flip of a genuine command
        flipped = bytearray(good)
        flipped[bit // 8] ^= 1 << (bit % 8)
        node.on_command(bytes(flipped), 0.01)
    node.on_command(good[:7], 0.01)  # a wrong length, too
    assert node.bad_commands["crc"] == 65
    n.command([0.5, 0.5], 0, 0.02)  # a repeat of the last counter
    n.command([0.5, 0.5], 9, 0.02)  # too far ahead
    assert node.bad_commands["counter"] == 2
    assert node.setpoints == pytest.approx([0.1, 0.1], abs=6e-7)
    node.tick(0.12)
    assert node.mode == ServoMode.HOLD and node.timed_out


def test_one_joint_node() -> None:
    n = Node(n_joints=1)
    node = n.operational()
    n.command([0.25], 0, 0.0)
    assert node.mode == ServoMode.POSITION
    assert node.setpoints == pytest.approx([0.25], abs=6e-7)


def test_out_of_range_setpoint_is_rejected_with_emcy() -> None:
    n = Node()
    node = n.operational()
    n.command([0.1, 0.1], 0, 0.0)
    n.command([0.1, math.radians(95)], 1, 0.01)  # wrist_yaw range is +-90 deg
    assert node.setpoints == pytest.approx([0.1, 0.1], abs=6e-7)
    assert node.rejected_commands == 1
    ((can_id, data),) = n.take()
    assert can_id == 0x082
    emcy = n.frames.parse_emergency(data)
    assert (emcy.code, emcy.register, emcy.joint) == (EmcyCode.COMMAND_OUT_OF_RANGE, 0x20, 1)
    assert emcy.value == pytest.approx(math.radians(95), abs=1e-3)


def test_command_timeout_holds_and_sends_emcy() -> None:
    n = Node()
    node = n.operational()
    n.command([0.1, 0.1], 0, 0.0)
    node.tick(0.1)  # exactly the timeout: still fine
    assert node.mode == ServoMode.POSITION
    n.take()
    node.tick(0.12)
    assert node.mode == ServoMode.HOLD and node.timed_out
    emcys = [n.frames.parse_emergency(d) for can_id, d in n.take() if can_id == 0x082]
    assert [(e.code, e.register, e.joint) for e in emcys] == [(EmcyCode.COMMAND_TIMEOUT, 0x10, 0xFF)]
    assert emcys[0].value == pytest.approx(0.12, abs=1e-3)
    node.tick(0.15)
    assert not [1 for can_id, _ in n.take() if can_id == 0x082]  # one EMCY per timeout
    n.command([0.2, 0.2], 1, 0.16)  # after a command timeout the gate re-arms on two frames
    assert node.mode == ServoMode.HOLD
    n.command([0.2, 0.2], 2, 0.17)
    assert node.mode == ServoMode.POSITION and not node.timed_out


def test_out_of_sequence_command_is_ignored() -> None:
    n = Node()
    node = n.operational()
    n.command([0.1, 0.1], 0, 0.0)
    n.command([0.3, 0.3], 7, 0.01)  # counter jumps: dropped
    assert node.setpoints == pytest.approx([0.1, 0.1], abs=6e-7)
    n.command([0.2, 0.2], 1, 0.02)
    assert node.setpoints == pytest.approx([0.2, 0.2], abs=6e-7)


def test_no_tpdos_unless_operational() -> None:
    n = Node()
    n.node.boot(0.0)
    n.take()
    assert n.sync() == []


def test_position_feedback_every_sync_and_status_every_10th() -> None:
    n = Node()
    n.operational()
    per_sync = [n.sync() for _ in range(25)]
    for frames in per_sync:
        assert frames[0][0] == 0x182
        assert all(n.frames.crc_ok(can_id, data) for can_id, data in frames)
    positions = [n.frames.parse_position_feedback(f[0][1]) for f in per_sync]
    assert [c for _, c in positions] == list(range(25))
    assert positions[0][0] == pytest.approx(Q[3:5], abs=8e-6)
    status_syncs = [k for k, frames in enumerate(per_sync) if any(i == 0x382 for i, _ in frames)]
    assert status_syncs == list(range(0, 25, STATUS_DIVISOR))
    statuses = [n.frames.parse_status(d) for frames in per_sync for i, d in frames if i == 0x382]
    assert [s.counter for s in statuses] == [0, 1, 2]  # its own counter
    assert statuses[0].efforts == tuple(E[3:5]) and statuses[0].hold and statuses[0].mode == ServoMode.HOLD
    assert not any(i == 0x282 for frames in per_sync for i, _ in frames)  # no velocity outside torque mode


def test_velocity_frames_only_in_torque_mode() -> None:
    n = Node()
    node = n.operational()
    for counter in (0, 1):  # the torque frame has its own gate: two frames arm it
        node.on_torque(n.frames.torque_command([100.0, -50.0], counter)[1], 0.0)
    assert node.mode == ServoMode.TORQUE and node.setpoints == [100.0, -50.0]
    frames = n.sync()
    assert [i for i, _ in frames] == [0x182, 0x282, 0x382]
    velocities, counter = n.frames.parse_velocity_feedback(frames[1][1])
    assert velocities == pytest.approx(W[3:5], abs=1e-4) and counter == 0
    status = n.frames.parse_status(frames[2][1])
    assert status.mode == ServoMode.TORQUE and not status.hold


def test_at_limit_bits_are_the_nodes_own_joints() -> None:
    n = Node()
    n.operational()
    n.node.on_sync(Q, W, E, [True, False, False, False, True, True])
    status = next(n.frames.parse_status(d) for i, d in n.take() if i == 0x382)
    assert status.at_limit == 0b10


def test_counters_start_at_zero_after_a_reboot() -> None:
    n = Node()
    n.operational()
    for _ in range(5):
        n.sync()
    n.node.on_nmt(bytes([NmtCommand.RESET_NODE, 2]), 0.1)
    n.node.on_nmt(bytes([NmtCommand.START, 2]), 0.1)
    n.take()
    assert n.frames.parse_position_feedback(n.sync()[0][1])[1] == 0
