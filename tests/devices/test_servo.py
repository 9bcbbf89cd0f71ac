"""The servo processor client on a virtual bus: NMT, watchdog, boot-up, feedback gates, plausibility, EMCY."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

import can
import pytest

from titan_driver.clock import LockstepClock
from titan_driver.devices.servo import ServoProcessorClient
from titan_driver.protocol.nmt import NmtCommand, NodeState
from titan_driver.protocol.servo_frames import EmcyCode, ServoFrames, ServoMode
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

NODE = 2
LIMITS = [(-1.5, 1.5), (-0.35, 1.75), (-2.35, 2.35)]


@dataclass
class Rig:
    network: BusNetwork
    device: can.BusABC  # plays the servo processor
    client: ServoProcessorClient
    clock: LockstepClock
    frames: ServoFrames = field(default_factory=lambda: ServoFrames(NODE, 3))
    events: list[tuple[str, dict[str, object]]] = field(default_factory=list)

    def inject(self, can_id: int, data: bytes) -> None:
        """Send from the device's side and dispatch it on the driver's side."""
        self.device.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        before = self.network.frames_received
        assert self.network.poll_until(lambda: self.network.frames_received > before, timeout=2.0)

    def received(self) -> list[can.Message]:
        out = []
        while (msg := self.device.recv(0.05)) is not None:
            out.append(msg)
        return out


@pytest.fixture
def rig() -> Iterator[Rig]:
    channel = f"test-{uuid.uuid4().hex}"
    network = BusNetwork(can.Bus(interface="virtual", channel=channel))
    device = can.Bus(interface="virtual", channel=channel)
    clock = LockstepClock(0.01)
    events: list[tuple[str, dict[str, object]]] = []
    client = ServoProcessorClient(
        network,
        NODE,
        [3, 4, 5],
        heartbeat_timeout=0.3,
        clock=clock,
        position_limits=LIMITS,
        on_event=lambda kind, info: events.append((kind, info)),
    )
    yield Rig(network, device, client, clock, events=events)
    network.shutdown()
    device.shutdown()


def test_nmt_start_frame(rig: Rig) -> None:
    rig.client.start()
    rig.client.nmt(NmtCommand.RESET_NODE)
    start, reset = rig.received()
    assert (start.arbitration_id, bytes(start.data)) == (0x000, bytes([0x01, NODE]))
    assert (reset.arbitration_id, bytes(reset.data)) == (0x000, bytes([0x81, NODE]))


def test_position_commands_share_one_counter_per_cycle(rig: Rig) -> None:
    rig.client.send_positions([0.1, -0.2, 0.3])
    rig.client.send_positions([0.4, 0.5, -0.6], enable=False)
    a0, b0, a1, b1 = rig.received()
    assert [m.arbitration_id for m in (a0, b0, a1, b1)] == [0x202, 0x302, 0x202, 0x302]
    assert rig.frames.parse_command_a(bytes(a0.data)) == (pytest.approx(0.1), pytest.approx(-0.2), True, 0)
    assert rig.frames.parse_command_b(bytes(b0.data)) == (pytest.approx(0.3), True, 0)
    assert rig.frames.parse_command_a(bytes(a1.data))[2:] == (False, 1)
    assert rig.frames.parse_command_b(bytes(b1.data)) == (pytest.approx(-0.6), False, 1)
    rig.client.send_torques([10.0, -20.0, 30.5])
    (torque,) = rig.received()
    assert torque.arbitration_id == 0x402
    assert rig.frames.parse_torque_command(bytes(torque.data)) == ((10.0, -20.0, 30.5), True, 2)


def test_heartbeat_watchdog_on_lockstep_time(rig: Rig) -> None:
    assert not rig.client.operational  # nothing heard yet
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    assert rig.client.operational
    for _ in range(29):
        rig.clock.tick()
    assert rig.client.operational  # 0.29 s since the heartbeat
    for _ in range(2):
        rig.clock.tick()
    assert not rig.client.operational  # 0.31 s: lost
    assert rig.client.watchdog.losses == 1
    assert rig.client.watchdog.lost_at == pytest.approx(0.31)
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    assert rig.client.operational  # the next heartbeat restores it


def test_pre_operational_node_is_not_operational(rig: Rig) -> None:
    rig.inject(*rig.frames.heartbeat(NodeState.PRE_OPERATIONAL))
    assert rig.client.state == NodeState.PRE_OPERATIONAL
    assert not rig.client.operational


def test_boot_up_heartbeat_counts_and_emits_events(rig: Rig) -> None:
    rig.inject(*rig.frames.heartbeat(NodeState.BOOT_UP))
    rig.inject(*rig.frames.heartbeat(NodeState.PRE_OPERATIONAL))
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    assert rig.client.boot_count == 1
    assert rig.events == [
        ("node_boot", {"node": NODE, "boots": 1}),
        ("node_state", {"node": NODE, "state": "boot_up"}),
        ("node_state", {"node": NODE, "state": "pre_operational"}),
        ("node_state", {"node": NODE, "state": "operational"}),
    ]
    rig.inject(*rig.frames.heartbeat(NodeState.BOOT_UP))
    assert rig.client.boot_count == 2


def test_boot_up_resynchronises_the_feedback_gates(rig: Rig) -> None:
    rig.inject(*rig.frames.position_feedback([0.1, 0.2, 0.3], 5))
    rig.inject(*rig.frames.heartbeat(NodeState.BOOT_UP))
    rig.inject(*rig.frames.position_feedback([0.4, 0.5, 0.6], 0))  # the rebooted node starts over at 0
    assert rig.client.feedback.positions == pytest.approx([0.4, 0.5, 0.6], abs=8e-6)


def test_heartbeat_with_an_unknown_state_is_dropped(rig: Rig) -> None:
    rig.inject(rig.frames.heartbeat_id, b"\x42")
    assert rig.client.state is None
    (drop,) = rig.network.drops.recent
    assert drop.reason == DropReason.OUT_OF_RANGE
    assert drop.detail == f"heartbeat of node {NODE}: state 66 is out of range"


def test_position_feedback_only_in_sequence(rig: Rig) -> None:
    rig.clock.tick()
    rig.inject(*rig.frames.position_feedback([0.1, 0.2, 0.3], 14))
    rig.inject(*rig.frames.position_feedback([0.11, 0.21, 0.31], 15))
    assert rig.client.feedback.positions == pytest.approx([0.11, 0.21, 0.31], abs=8e-6)
    assert rig.client.feedback.position_stamp == pytest.approx(0.01)
    rig.inject(*rig.frames.position_feedback([1.0, 1.0, 1.0], 7))  # forged: counter out of sequence
    assert rig.client.feedback.positions == pytest.approx([0.11, 0.21, 0.31], abs=8e-6)
    (drop,) = rig.network.drops.recent
    assert (drop.can_id, drop.reason) == (0x182, DropReason.COUNTER_JUMP)
    assert drop.detail == f"node {NODE}: counter 7 out of sequence"
    rig.inject(*rig.frames.position_feedback([0.12, 0.22, 0.32], 0))  # the genuine sequence goes on
    assert rig.client.feedback.positions == pytest.approx([0.12, 0.22, 0.32], abs=8e-6)
    assert rig.client.cycles_fresh == 3


def test_implausible_positions_are_dropped(rig: Rig) -> None:
    rig.inject(*rig.frames.position_feedback([0.1, 0.2, 0.3], 0))
    rig.inject(*rig.frames.position_feedback([0.1, 1.75 + 0.25, 0.3], 1))  # beyond the limit by more than 0.2
    assert rig.client.feedback.positions == pytest.approx([0.1, 0.2, 0.3], abs=8e-6)
    (drop,) = rig.network.drops.recent
    assert drop.reason == DropReason.OUT_OF_RANGE
    assert drop.detail == f"node {NODE} joint 1: position 2.0000 rad is out of range"
    rig.inject(*rig.frames.position_feedback([0.1, 1.75 + 0.15, 0.3], 1))  # within the 0.2 rad margin
    assert rig.client.feedback.positions[1] == pytest.approx(1.9, abs=8e-6)


def test_feedback_of_the_wrong_length_is_dropped(rig: Rig) -> None:
    rig.inject(rig.frames.position_id, bytes(7))
    assert rig.network.drops.counts[DropReason.WRONG_LENGTH] == 1
    assert rig.client.feedback.position_stamp is None


def test_velocity_and_status_feedback(rig: Rig) -> None:
    rig.inject(*rig.frames.velocity_feedback([0.5, -0.25, 1.0], 3))
    assert rig.client.feedback.velocities == pytest.approx([0.5, -0.25, 1.0], abs=1e-4)
    assert rig.client.mode is None
    rig.inject(*rig.frames.status([100.0, -50.5, 7.0], ServoMode.TORQUE, False, False, 0b010, 0))
    assert rig.client.feedback.efforts == [100.0, -50.5, 7.0]
    assert rig.client.mode == ServoMode.TORQUE
    assert rig.client.feedback.status is not None and rig.client.feedback.status.at_limit == 2
    rig.inject(*rig.frames.status([0.0, 0.0, 0.0], ServoMode.HOLD, True, True, 0, 5))  # out of sequence
    assert rig.client.mode == ServoMode.TORQUE


def test_emcy_is_parsed_and_reported(rig: Rig) -> None:
    rig.inject(*rig.frames.emergency(EmcyCode.COMMAND_OUT_OF_RANGE, 0x20, 2, 2.5))
    (emcy,) = rig.client.feedback.emergencies
    assert (emcy.code, emcy.register, emcy.joint, emcy.value) == (0x8200, 0x20, 2, 2.5)
    assert rig.events == [
        (
            "emcy",
            {"node": NODE, "code": 0x8200, "joint": 2, "description": "command out of range on joint 2 (value 2.5)"},
        )
    ]


def test_only_the_last_16_emergencies_are_kept(rig: Rig) -> None:
    for i in range(20):
        rig.inject(*rig.frames.emergency(EmcyCode.COMMAND_TIMEOUT, 0x10, 0xFF, i / 8))
    assert [e.value for e in rig.client.feedback.emergencies] == [i / 8 for i in range(4, 20)]


def test_frames_of_another_node_are_not_ours(rig: Rig) -> None:
    other = ServoFrames(1, 3)
    rig.inject(*other.heartbeat(NodeState.OPERATIONAL))
    assert rig.client.state is None
    assert rig.network.drops.counts[DropReason.UNKNOWN_ID] == 1
