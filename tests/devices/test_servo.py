"""The servo processor client on a virtual bus: NMT, watchdog, boot-up, the E2E receive gate, plausibility, EMCY."""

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
LIMITS = [(-2.35, 2.35), (-1.57, 1.57)]
VMAX = [0.5236, 0.7854]  # rad/s: 30 and 45 deg/s
PERIOD = 0.01


@dataclass
class Rig:
    network: BusNetwork
    device: can.BusABC  # plays the servo processor
    client: ServoProcessorClient
    clock: LockstepClock
    frames: ServoFrames = field(default_factory=lambda: ServoFrames(NODE, 2))
    counter: int = 0
    events: list[tuple[str, dict[str, object]]] = field(default_factory=list)

    def inject(self, can_id: int, data: bytes) -> None:
        """Send from the device's side and dispatch it on the driver's side."""
        self.device.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        before = self.network.frames_received
        assert self.network.poll_until(lambda: self.network.frames_received > before, timeout=2.0)

    def feed(self, positions: list[float], *, tick: bool = True) -> None:
        """One genuine position frame per cycle, counters in sequence."""
        if tick:
            self.clock.tick()
        self.inject(*self.frames.position_feedback(positions, self.counter % 256))
        self.counter += 1

    def arm(self, positions: list[float]) -> None:
        for _ in range(3):
            self.feed(positions)
        assert self.client.feedback.positions == pytest.approx(positions, abs=8e-6)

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
    clock = LockstepClock(PERIOD)
    events: list[tuple[str, dict[str, object]]] = []
    client = ServoProcessorClient(
        network,
        NODE,
        [2, 3],
        heartbeat_timeout=0.3,
        clock=clock,
        position_limits=LIMITS,
        max_velocities=VMAX,
        period=PERIOD,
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


def test_position_and_torque_commands_carry_counter_and_crc(rig: Rig) -> None:
    rig.client.send_positions([0.1, -0.2])
    rig.client.send_positions([0.4, -0.6], enable=False)
    rig.client.send_torques([10.0, -20.0])
    a, b, t = rig.received()
    assert [m.arbitration_id for m in (a, b, t)] == [0x202, 0x202, 0x402]
    assert all(rig.frames.crc_ok(m.arbitration_id, bytes(m.data)) for m in (a, b, t))
    assert rig.frames.parse_position_command(bytes(a.data)) == (
        (pytest.approx(0.1, abs=3e-7), pytest.approx(-0.2, abs=3e-7)),
        True,
        0,
    )
    assert rig.frames.parse_position_command(bytes(b.data))[1:] == (False, 1)
    assert rig.frames.parse_torque_command(bytes(t.data)) == ((10.0, -20.0), True, 0)  # its own counter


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
    assert rig.client.suspicious == 0


def test_feedback_is_used_only_once_three_consecutive_frames_armed_the_gate(rig: Rig) -> None:
    rig.feed([0.1, 0.2])
    rig.feed([0.1, 0.2])
    assert rig.client.feedback.position_stamp is None  # two frames prove nothing yet
    assert rig.client.cycles_fresh == 2  # but they pace the loop
    rig.feed([0.1, 0.2])
    assert rig.client.feedback.positions == pytest.approx([0.1, 0.2], abs=8e-6)


def test_boot_up_disarms_the_gates_and_the_rebooted_node_rearms_from_zero(rig: Rig) -> None:
    rig.arm([0.1, 0.2])
    rig.inject(*rig.frames.heartbeat(NodeState.BOOT_UP))
    rig.counter = 0  # the rebooted node starts over at 0
    rig.feed([0.4, 0.5])
    rig.feed([0.4, 0.5])
    assert rig.client.feedback.positions == pytest.approx([0.1, 0.2], abs=8e-6)
    rig.feed([0.4, 0.5])
    assert rig.client.feedback.positions == pytest.approx([0.4, 0.5], abs=8e-6)
    assert rig.client.suspicious == 0


def test_forged_boot_up_while_the_feedback_goes_on_is_suspicious(rig: Rig) -> None:
    rig.arm([0.1, 0.2])
    rig.inject(*rig.frames.heartbeat(NodeState.BOOT_UP))  # forged: the node did not stop
    rig.feed([0.1, 0.2])
    assert rig.client.suspicious == 1
    assert rig.events[-1][0] == "suspicious_frame"
    assert rig.events[-1][1]["detail"] == "boot-up while its feedback continues in sequence"
    rig.inject(*rig.frames.position_feedback([1.0, 1.0], 0))  # a forger's "fresh start" gets nowhere
    rig.feed([0.1, 0.2])
    rig.feed([0.1, 0.21])
    assert rig.client.feedback.positions == pytest.approx([0.1, 0.21], abs=8e-6)  # genuine re-armed


def test_stopped_heartbeat_while_the_feedback_goes_on_without_a_gap_is_suspicious(rig: Rig) -> None:
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    rig.arm([0.1, 0.2])
    rig.inject(*rig.frames.heartbeat(NodeState.STOPPED))
    assert not rig.client.operational
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    rig.feed([0.1, 0.2])
    assert rig.client.suspicious == 1
    assert "stopped heartbeat while its feedback went on without a gap" in rig.network.drops.recent[-1].detail


def test_operational_heartbeats_while_the_feedback_is_silent_do_not_feed_the_watchdog(rig: Rig) -> None:
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    rig.arm([0.1, 0.2])
    for _ in range(40):
        rig.clock.tick()  # 0.4 s without feedback or heartbeat: lost
    assert not rig.client.operational
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))  # forged (the node is silent)
    assert not rig.client.operational and rig.client.suspicious == 0
    rig.inject(*rig.frames.heartbeat(NodeState.OPERATIONAL))
    assert not rig.client.operational and rig.client.suspicious == 1
    rig.feed([0.1, 0.2])  # the node really is back: its feedback confirms the heartbeat
    assert rig.client.operational


@pytest.mark.parametrize("state", [0x01, 0x42, 0x80, 0xFF])
def test_heartbeat_with_an_unknown_state_is_dropped_as_suspicious(rig: Rig, state: int) -> None:
    rig.inject(rig.frames.heartbeat_id, bytes([state]))
    assert rig.client.state is None and rig.client.heartbeats == 0
    (drop,) = rig.network.drops.recent
    assert drop.reason == DropReason.SUSPICIOUS
    assert drop.detail == f"node {NODE}: heartbeat state 0x{state:02X} does not exist"
    assert rig.client.suspicious == 1


def test_position_feedback_only_in_sequence(rig: Rig) -> None:
    rig.arm([0.1, 0.2])
    rig.feed([0.1001, 0.2001])
    assert rig.client.feedback.position_stamp == pytest.approx(0.04)
    rig.clock.tick()
    rig.inject(*rig.frames.position_feedback([0.1, 0.2], (rig.counter + 5) % 256))  # out of the window
    (drop,) = rig.network.drops.recent
    assert (drop.can_id, drop.reason) == (0x182, DropReason.COUNTER)
    assert drop.detail == f"node {NODE}: 0x182 counter {rig.counter + 5} out of sequence"
    assert rig.client.rejected_in_a_row == 1
    rig.counter += 1  # one genuine frame lost: the next is 2 ahead, within the window
    rig.feed([0.1002, 0.2002], tick=False)
    assert rig.client.feedback.positions == pytest.approx([0.1002, 0.2002], abs=8e-6)
    assert rig.client.rejected_in_a_row == 0 and rig.client.cycles_fresh == 5


def test_a_repeated_frame_is_dropped_and_a_conflicting_one_is_suspicious(rig: Rig) -> None:
    rig.arm([0.1, 0.2])
    rig.inject(*rig.frames.position_feedback([0.1, 0.2], rig.counter - 1))  # the same frame again
    assert rig.network.drops.recent[-1].reason == DropReason.COUNTER and rig.client.suspicious == 0
    rig.inject(*rig.frames.position_feedback([0.1, 0.25], rig.counter - 1))  # same counter, other payload
    assert rig.network.drops.recent[-1].reason == DropReason.SUSPICIOUS and rig.client.suspicious == 1
    assert rig.client.feedback.positions == pytest.approx([0.1, 0.2], abs=8e-6)


def test_forged_next_counter_with_a_valid_crc_is_implausible_beyond_the_joint_speed(rig: Rig) -> None:
    rig.arm([0.1, 0.2])
    # One period at 30 deg/s is 5.2 mrad; with the 1.5 margin and the floor, 7.9 mrad passes, 9 or 300 mrad never.
    rig.clock.tick()
    rig.inject(*rig.frames.position_feedback([0.4, 0.2], rig.counter))
    assert rig.network.drops.recent[-1].reason == DropReason.IMPLAUSIBLE
    assert rig.client.feedback.positions == pytest.approx([0.1, 0.2], abs=8e-6)
    rig.inject(*rig.frames.position_feedback([0.1 + 0.0079, 0.2], rig.counter))
    assert rig.client.feedback.positions == pytest.approx([0.1079, 0.2], abs=8e-6)
    rig.clock.tick()
    rig.inject(*rig.frames.position_feedback([0.1079 + 0.0090, 0.2], rig.counter + 1))
    assert rig.network.drops.recent[-1].reason == DropReason.IMPLAUSIBLE


def test_every_single_bit_flip_of_every_cyclic_frame_is_rejected_and_counted(rig: Rig) -> None:
    rig.arm([0.1, 0.2])
    rig.inject(*rig.frames.status([1.0, 2.0], ServoMode.POSITION, False, False, 0, 0))
    genuine = {
        "position": rig.frames.position_feedback([0.1, 0.2], rig.counter),
        "velocity": rig.frames.velocity_feedback([0.01, 0.02], 0),
        "status": rig.frames.status([1.0, 2.0], ServoMode.POSITION, False, False, 0, 1),
    }
    flips = 0
    for can_id, data in genuine.values():
        for bit in range(8 * len(data)):
            flipped = bytearray(data)
            flipped[bit // 8] ^= 1 << (bit % 8)
            rig.inject(can_id, bytes(flipped))
            flips += 1
            assert rig.network.drops.recent[-1].reason == DropReason.CRC, (hex(can_id), bit)
    assert rig.network.drops.counts[DropReason.CRC] == flips == 8 * (7 + 6 + 7)
    assert rig.client.rejected[DropReason.CRC] == flips and rig.client.rejected_in_a_row == flips
    assert rig.client.feedback.positions == pytest.approx([0.1, 0.2], abs=8e-6)
    assert rig.client.feedback.velocity_stamp is None


def test_implausible_positions_are_dropped(rig: Rig) -> None:
    rig.arm([1.5, 0.2])
    rig.clock.tick()
    rig.inject(*rig.frames.position_feedback([2.35 + 0.25, 0.2], rig.counter))  # beyond the limit by > 0.2 rad
    (drop,) = rig.network.drops.recent
    assert drop.reason == DropReason.IMPLAUSIBLE
    assert drop.detail == f"node {NODE}: joint 0 at 2.6000 rad, out of range"


def test_feedback_of_the_wrong_length_is_dropped_as_crc(rig: Rig) -> None:
    rig.inject(rig.frames.position_id, bytes(8))
    assert rig.network.drops.counts[DropReason.CRC] == 1
    assert rig.client.feedback.position_stamp is None


def test_velocity_and_status_feedback_and_the_status_fault_latches(rig: Rig) -> None:
    for k in range(3):
        rig.inject(*rig.frames.velocity_feedback([0.5, -0.25], k))
    assert rig.client.feedback.velocities == pytest.approx([0.5, -0.25], abs=1e-4)
    rig.inject(*rig.frames.velocity_feedback([1.2, -0.25], 3))  # beyond 2 x 30 deg/s
    assert rig.network.drops.recent[-1].reason == DropReason.IMPLAUSIBLE
    assert rig.client.mode is None
    for k in range(3):
        rig.inject(*rig.frames.status([100.0, -50.5], ServoMode.TORQUE, False, False, 0b10, k))
    assert rig.client.feedback.efforts == [100.0, -50.5]
    assert rig.client.mode == ServoMode.TORQUE and rig.client.fault_reason is None
    rig.inject(*rig.frames.status([0.0, 0.0], ServoMode.HOLD, True, True, 0, 9))  # out of sequence: unused
    assert rig.client.mode == ServoMode.TORQUE and rig.client.fault_reason is None
    rig.inject(*rig.frames.status([0.0, 0.0], ServoMode.HOLD, True, True, 0, 3))
    assert rig.client.fault_reason == "STATUS fault bit set"  # the driver prefixes the node
    assert rig.events[-1] == ("servo_fault", {"node": NODE, "reason": rig.client.fault_reason})
    rig.client.clear_fault()
    assert rig.client.fault_reason is None


def test_emcy_is_parsed_reported_and_latches_a_fault(rig: Rig) -> None:
    rig.inject(*rig.frames.emergency(EmcyCode.NO_ERROR, 0, 0xFF, 0.0))
    assert rig.client.fault_reason is None
    rig.inject(*rig.frames.emergency(EmcyCode.PRESSURE_FAULT, 0x01, 1, 2.5))
    emcy = rig.client.feedback.emergencies[-1]
    assert (emcy.code, emcy.register, emcy.joint, emcy.value) == (0x5000, 0x01, 1, 2.5)
    assert rig.client.fault_reason == "EMCY pressure fault on joint 1 (value 2.5)"
    assert ("servo_fault", {"node": NODE, "reason": rig.client.fault_reason}) in rig.events
    assert rig.events[-1] == (
        "emcy",
        {"node": NODE, "code": 0x5000, "joint": 1, "description": "pressure fault on joint 1 (value 2.5)"},
    )


def test_only_the_last_16_emergencies_are_kept(rig: Rig) -> None:
    for i in range(20):
        rig.inject(*rig.frames.emergency(EmcyCode.COMMAND_TIMEOUT, 0x10, 0xFF, i / 8))
    assert [e.value for e in rig.client.feedback.emergencies] == [i / 8 for i in range(4, 20)]


def test_frames_of_another_node_are_not_ours(rig: Rig) -> None:
    other = ServoFrames(1, 2)
    rig.inject(*other.heartbeat(NodeState.OPERATIONAL))
    assert rig.client.state is None
    assert rig.network.drops.counts[DropReason.UNKNOWN_ID] == 1
    rig.inject(rig.frames.position_id, other.position_feedback([0.1, 0.2], 0)[1])  # node 1's payload on our ID
    assert rig.network.drops.counts[DropReason.CRC] == 1
