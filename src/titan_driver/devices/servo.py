"""Client of one servo processor (a C30 in the original controller): NMT, commands, feedback, watchdog.

The node's joints map onto the arm's six joints by the configured node-to-joint map. Feedback that is
malformed, out of sequence or out of range is counted and dropped by the network, never raised.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can

from titan_driver.clock import Clock
from titan_driver.devices.heartbeat import HeartbeatWatchdog
from titan_driver.errors import ProtocolError
from titan_driver.protocol.counter import RollingCounter, SequenceGate
from titan_driver.protocol.ids import NMT_ID
from titan_driver.protocol.nmt import NmtCommand, NodeState
from titan_driver.protocol.servo_frames import Emergency, ServoFrames, ServoMode, ServoStatus
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

log = logging.getLogger(__name__)


@dataclass
class ServoFeedback:
    """The latest accepted feedback of one node, in the node's joint order."""

    positions: list[float]
    velocities: list[float]
    efforts: list[float]
    position_stamp: float | None = None
    velocity_stamp: float | None = None
    status: ServoStatus | None = None
    emergencies: list[Emergency] = field(default_factory=list)


class ServoProcessorClient:
    """The driver's end of one servo processor."""

    def __init__(
        self,
        network: BusNetwork,
        node_id: int,
        joint_indices: Sequence[int],
        *,
        heartbeat_timeout: float,
        clock: Clock,
        position_limits: Sequence[tuple[float, float]] | None = None,
        on_event: Callable[[str, dict[str, object]], None] | None = None,
    ) -> None:
        self.network = network
        self.node_id = node_id
        self.joint_indices = tuple(joint_indices)
        self.frames = ServoFrames(node_id, len(self.joint_indices))
        self.clock = clock
        self.watchdog = HeartbeatWatchdog(heartbeat_timeout, clock)
        self.state: NodeState | None = None
        self.boot_count = 0
        n = len(self.joint_indices)
        self.feedback = ServoFeedback([0.0] * n, [0.0] * n, [0.0] * n)
        # Feedback beyond the joint's range by more than this is implausible: dropped, never used.
        self._plausible = [(lo - 0.2, hi + 0.2) for lo, hi in position_limits] if position_limits else None
        self._counter = RollingCounter()
        self._gates = {
            fid: SequenceGate() for fid in (self.frames.position_id, self.frames.velocity_id, self.frames.status_id)
        }
        self._on_event = on_event or (lambda kind, info: None)
        self.cycles_fresh = 0
        self.heartbeats = 0
        # The driver's safety API (helper "e2e" owns the receive checks that feed these):
        self.fault_reason: str | None = None
        """The servo processor's own fault: latched by an EMCY with a code, or a STATUS with Fault=1."""
        self.rejected_in_a_row = 0
        """Cyclic feedback frames rejected since the last accepted one."""
        self.suspicious = 0
        """State frames (boot-up, heartbeat) that disagree with the node's other traffic."""
        for can_id, handler in (
            (self.frames.heartbeat_id, self._on_heartbeat),
            (self.frames.emcy_id, self._on_emcy),
            (self.frames.position_id, self._on_position),
            (self.frames.velocity_id, self._on_velocity),
            (self.frames.status_id, self._on_status),
        ):
            network.subscribe(can_id, handler)

    # NMT -------------------------------------------------------------------------------------
    def nmt(self, command: NmtCommand) -> None:
        self.network.send(NMT_ID, bytes([int(command), self.node_id]))

    def start(self) -> None:
        self.nmt(NmtCommand.START)

    @property
    def operational(self) -> bool:
        return self.state == NodeState.OPERATIONAL and self.watchdog.check()

    # commands --------------------------------------------------------------------------------
    def send_positions(self, setpoints: Sequence[float], enable: bool = True) -> None:
        counter = self._counter.next()
        for can_id, data in self.frames.position_command(setpoints, counter, enable):
            self.network.send(can_id, data)

    def send_torques(self, torques: Sequence[float], enable: bool = True) -> None:
        can_id, data = self.frames.torque_command(torques, self._counter.next(), enable)
        self.network.send(can_id, data)

    # feedback handlers -----------------------------------------------------------------------
    def _on_heartbeat(self, msg: can.Message) -> None:
        state_byte = self.frames.parse_heartbeat(bytes(msg.data))
        try:
            state = NodeState(state_byte)
        except ValueError:
            raise ProtocolError(f"heartbeat of node {self.node_id}: state {state_byte} is out of range") from None
        self.watchdog.feed()
        self.heartbeats += 1
        if state == NodeState.BOOT_UP:
            self.boot_count += 1
            for gate in self._gates.values():
                gate.reset()
            self._on_event("node_boot", {"node": self.node_id, "boots": self.boot_count})
        if state != self.state:
            self._on_event("node_state", {"node": self.node_id, "state": state.name.lower()})
        self.state = state

    def clear_fault(self) -> None:
        """Forget the latched fault (the operator's release); a fault still present latches again."""
        self.fault_reason = None

    def _on_emcy(self, msg: can.Message) -> None:
        emcy = self.frames.parse_emergency(bytes(msg.data))
        if emcy.code != 0:
            self.fault_reason = f"EMCY {emcy.description}"
        self.feedback.emergencies.append(emcy)
        del self.feedback.emergencies[:-16]
        self._on_event(
            "emcy",
            {"node": self.node_id, "code": emcy.code, "joint": emcy.joint, "description": emcy.description},
        )

    def _admit(self, msg: can.Message, counter: int) -> bool:
        if self._gates[msg.arbitration_id].admit(counter):
            self.rejected_in_a_row = 0
            return True
        self.rejected_in_a_row += 1
        self.network.drops.drop(
            msg.arbitration_id,
            DropReason.COUNTER_JUMP,
            f"node {self.node_id}: counter {counter} out of sequence",
        )
        return False

    def _on_position(self, msg: can.Message) -> None:
        positions, counter = self.frames.parse_position_feedback(bytes(msg.data))
        if self._plausible:
            for i, (p, (lo, hi)) in enumerate(zip(positions, self._plausible, strict=True)):
                if not lo <= p <= hi:
                    raise ProtocolError(f"node {self.node_id} joint {i}: position {p:.4f} rad is out of range")
        if self._admit(msg, counter):
            self.feedback.positions[:] = positions
            self.feedback.position_stamp = self.clock.now()
            self.cycles_fresh += 1

    def _on_velocity(self, msg: can.Message) -> None:
        velocities, counter = self.frames.parse_velocity_feedback(bytes(msg.data))
        if self._admit(msg, counter):
            self.feedback.velocities[:] = velocities
            self.feedback.velocity_stamp = self.clock.now()

    def _on_status(self, msg: can.Message) -> None:
        status = self.frames.parse_status(bytes(msg.data))
        if self._admit(msg, status.counter):
            if status.fault:
                self.fault_reason = "STATUS fault bit set"
            self.feedback.status = status
            self.feedback.efforts[:] = status.efforts[: len(self.joint_indices)]

    @property
    def mode(self) -> ServoMode | None:
        return self.feedback.status.mode if self.feedback.status else None
