"""Client of one servo processor (a C30 in the original controller): NMT, commands, feedback, watchdog.

The node's joints map onto the arm's six joints by the configured node-to-joint map. Every cyclic
feedback frame passes the receive gate in this order before any of its values is used:

1. length and E2E CRC (``protocol/e2e.py``; the data ID is the CAN ID) -> else dropped as CRC;
2. the counter against the last *accepted* frame (:class:`ReceiveGate`): repeats and frames out of
   the window are dropped as COUNTER; the last counter with another payload is a conflict
   (SUSPICIOUS: a second sender on the ID);
3. plausibility: positions within the joint's range (+- ``RANGE_MARGIN``), and changed by no more than
   the configured joint speed allows in the time since the last accepted frame (``RATE_MARGIN``),
   velocities within ``VELOCITY_MARGIN`` x the joint speed, status modes that exist -> else IMPLAUSIBLE.

A boot-up heartbeat disarms the node's gates: the next data is used only after ``ARM_FRAMES``
consecutive, mutually consistent, CRC-valid frames, so a forged boot-up cannot open them to arbitrary
data. A boot-up or heartbeat state that the node's other traffic contradicts (its cyclic feedback
keeps flowing in sequence) is counted as suspicious and reported ("suspicious_frame"); an operational
heartbeat from a node whose feedback has been silent for a heartbeat timeout does not feed the
watchdog. Frames that fail are counted and dropped by reason (``transport/drops.py``), never raised.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from operator import itemgetter

import can

from titan_driver.clock import Clock
from titan_driver.devices.heartbeat import HeartbeatWatchdog
from titan_driver.errors import ProtocolError
from titan_driver.protocol.counter import RollingCounter
from titan_driver.protocol.e2e import ReceiveGate, Verdict
from titan_driver.protocol.ids import NMT_ID
from titan_driver.protocol.nmt import NmtCommand, NodeState
from titan_driver.protocol.servo_frames import STATUS_DIVISOR, Emergency, ServoFrames, ServoMode, ServoStatus
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

log = logging.getLogger(__name__)

RANGE_MARGIN = 0.2
"""rad beyond a joint's configured range that feedback may still report (end-stop compliance, calibration)."""
RATE_MARGIN = 1.5
"""Factor on max joint speed x elapsed time. The elapsed time is estimated from the counters (frames x
period) and from the receive times, the larger of the two; SYNC jitter of up to half a period and a
hydraulic joint briefly overrunning its rated speed by the same fraction stay inside it, while a
frame of 1.5 periods of motion at full speed is what a forger can move a joint per frame at most."""
RATE_FLOOR = 2 * 8e-6 + 2e-4
"""rad always allowed between two frames: two position quanta (8 urad) and 0.2 mrad of sensor noise."""
VELOCITY_MARGIN = 2.0
"""Velocity feedback beyond 2 x the configured joint speed is implausible (it is not integrated into
any setpoint; the margin leaves room for impacts in torque mode)."""
GATE_WINDOW = 3
"""Counter may be 1..3 ahead of the last accepted one: two lost frames in a row are tolerated."""
ARM_FRAMES = 3
"""Consecutive consistent CRC-valid frames needed to (re-)arm a gate after a boot-up or a loss."""
LOSS_PERIODS = 10
"""Nothing accepted for this many periods: the gate is considered lost and must re-arm."""
SUSPICIOUS_EVENT_INTERVAL = 1.0
"""s: at most one "suspicious_frame" event per node per second (the count is exact)."""

_CYCLIC_KINDS = ("position", "velocity", "status")
# Enum members as module names: one read through its class costs a metaclass lookup (~1 us here), and the
# heartbeat and cycle paths compare states several times per frame.
_NEXT = Verdict.NEXT
_OPERATIONAL = NodeState.OPERATIONAL
_BOOT_UP = NodeState.BOOT_UP
_NODE_STATES = {int(state): state for state in NodeState}
"""NodeState by heartbeat state byte: a dict lookup where ``NodeState(byte)`` goes through the enum's call."""


def _joint_picker(indices: tuple[int, ...]) -> Callable[[Sequence[float]], tuple[float, ...]]:
    """``values -> tuple(values[i] for i in indices)``: an itemgetter (no Python frame) for two joints or more."""
    if len(indices) > 1:
        return itemgetter(*indices)
    (index,) = indices
    return lambda values: (values[index],)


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
        max_velocities: Sequence[float] | None = None,
        period: float = 0.02,
        on_event: Callable[[str, dict[str, object]], None] | None = None,
    ) -> None:
        self.network = network
        self.node_id = node_id
        self.joint_indices = tuple(joint_indices)
        n = len(self.joint_indices)
        self.frames = ServoFrames(node_id, n)
        self.joint_values = _joint_picker(self.joint_indices)
        """This node's entries of a six-joint sequence (setpoints, torques), in its joint order."""
        self.clock = clock
        self.period = period
        self.heartbeat_timeout = heartbeat_timeout
        self.watchdog = HeartbeatWatchdog(heartbeat_timeout, clock)
        self.state: NodeState | None = None
        self.boot_count = 0
        self.feedback = ServoFeedback([0.0] * n, [0.0] * n, [0.0] * n)
        self._range = (
            [(lo - RANGE_MARGIN, hi + RANGE_MARGIN) for lo, hi in position_limits] if position_limits else None
        )
        self._vmax = [float(v) for v in max_velocities] if max_velocities is not None else None
        if self._vmax is not None and len(self._vmax) != n:
            raise ValueError(f"node {node_id}: {len(self._vmax)} joint speeds for {n} joints")
        # One counter per data ID, as E2E wants: switching between position and torque frames continues
        # each ID's own sequence, so the servo processor's gate on that ID never sees a jump.
        self._position_counter = RollingCounter(8)
        self._torque_counter = RollingCounter(8)
        f = self.frames
        self._gates = {
            f.position_id: ReceiveGate(window=GATE_WINDOW, arm_frames=ARM_FRAMES, loss_after=LOSS_PERIODS * period),
            f.velocity_id: ReceiveGate(window=GATE_WINDOW, arm_frames=ARM_FRAMES, loss_after=LOSS_PERIODS * period),
            f.status_id: ReceiveGate(
                window=GATE_WINDOW, arm_frames=ARM_FRAMES, loss_after=LOSS_PERIODS * STATUS_DIVISOR * period
            ),
        }
        self._e2e = f.e2e
        self._on_event = on_event or (lambda kind, info: None)
        self.cycles_fresh = 0
        """Position frames of this node that passed CRC and counter (accepted, or arming the gate): paces the loop."""
        self.heartbeats = 0
        self.fault_reason: str | None = None
        self.rejected_in_a_row = 0
        self.suspicious = 0
        self.rejected = {reason: 0 for reason in (DropReason.CRC, DropReason.COUNTER, DropReason.IMPLAUSIBLE)}
        self._last_suspicious_event = -math.inf
        self._suspicious_since_event = 0
        self._last_position_frame: float | None = None  # CRC-valid position frame, any verdict
        self._boot_shadow: int | None = None  # last accepted position counter before a boot-up
        self._stopped_after: tuple[NodeState, float | None] | None = None  # left OPERATIONAL, last feedback then
        self._last_heartbeat_state: NodeState | None = None
        self._unconfirmed_heartbeats = 0
        self._arming = False
        for can_id, handler in (
            (f.heartbeat_id, self._on_heartbeat),
            (f.emcy_id, self._on_emcy),
            (f.position_id, self._on_position),
            (f.velocity_id, self._on_velocity),
            (f.status_id, self._on_status),
        ):
            network.subscribe(can_id, handler)

    # NMT -------------------------------------------------------------------------------------
    def nmt(self, command: NmtCommand) -> None:
        self.network.send(NMT_ID, bytes([int(command), self.node_id]))

    def start(self) -> None:
        self.nmt(NmtCommand.START)

    @property
    def operational(self) -> bool:
        return self.state == _OPERATIONAL and self.watchdog.check()

    def clear_fault(self) -> None:
        """Forget a latched EMCY / status fault (the operator acknowledged it)."""
        self.fault_reason = None

    # commands --------------------------------------------------------------------------------
    def send_positions(self, setpoints: Sequence[float], enable: bool = True) -> None:
        self.network.send(*self.frames.position_command(setpoints, self._position_counter.next(), enable))

    def send_torques(self, torques: Sequence[float], enable: bool = True) -> None:
        self.network.send(*self.frames.torque_command(torques, self._torque_counter.next(), enable))

    # reporting -------------------------------------------------------------------------------
    def _suspect(self, can_id: int, detail: str) -> None:
        self.suspicious += 1
        self._suspicious_since_event += 1
        self.network.drops.drop(can_id, DropReason.SUSPICIOUS, f"node {self.node_id}: {detail}")
        now = self.clock.now()
        if now - self._last_suspicious_event >= SUSPICIOUS_EVENT_INTERVAL:
            self._on_event(
                "suspicious_frame",
                {"node": self.node_id, "detail": detail, "count": self._suspicious_since_event},
            )
            self._last_suspicious_event = now
            self._suspicious_since_event = 0

    def _reject(self, can_id: int, reason: DropReason, detail: str) -> None:
        self.rejected_in_a_row += 1
        if reason in self.rejected:
            self.rejected[reason] += 1
        self.network.drops.drop(can_id, reason, f"node {self.node_id}: {detail}")

    # state frames ----------------------------------------------------------------------------
    def _on_heartbeat(self, msg: can.Message) -> None:
        state_byte = self.frames.parse_heartbeat(bytes(msg.data))
        state = _NODE_STATES.get(state_byte)
        if state is None:
            self._suspect(msg.arbitration_id, f"heartbeat state 0x{state_byte:02X} does not exist")
            return
        now = self.clock.now()
        previous, self._last_heartbeat_state = self._last_heartbeat_state, state
        if state is _OPERATIONAL and previous is _OPERATIONAL:
            last = self._last_position_frame
            if last is not None and now - last > self.heartbeat_timeout:
                # An operational node answers every SYNC: a heartbeat alone does not prove it alive. The
                # watchdog is fed once its feedback confirms it; a second unconfirmed one is suspicious.
                self._unconfirmed_heartbeats += 1
                if self._unconfirmed_heartbeats >= 2:
                    self._suspect(msg.arbitration_id, "operational heartbeats while its feedback is silent")
                return
        self._unconfirmed_heartbeats = 0
        self.watchdog.feed()
        self.heartbeats += 1
        if state is _BOOT_UP:
            self.boot_count += 1
            position_gate = self._gates[self.frames.position_id]
            if position_gate.armed:
                self._boot_shadow = position_gate.last_counter
            for gate in self._gates.values():
                gate.reset()
            self._on_event("node_boot", {"node": self.node_id, "boots": self.boot_count})
        elif state is not _OPERATIONAL and previous is _OPERATIONAL:
            self._stopped_after = (state, self.feedback.position_stamp)
        if state != self.state:
            self._on_event("node_state", {"node": self.node_id, "state": state.name.lower()})
        self.state = state

    def _on_emcy(self, msg: can.Message) -> None:
        emcy = self.frames.parse_emergency(bytes(msg.data))
        self.feedback.emergencies.append(emcy)
        del self.feedback.emergencies[:-16]
        if emcy.code != 0 and self.fault_reason is None:
            self.fault_reason = f"EMCY {emcy.description}"  # the driver names the node
            self._on_event("servo_fault", {"node": self.node_id, "reason": self.fault_reason})
        self._on_event(
            "emcy",
            {"node": self.node_id, "code": emcy.code, "joint": emcy.joint, "description": emcy.description},
        )

    # cyclic frames ---------------------------------------------------------------------------
    def _position_consistent(
        self, previous: Sequence[float], values: Sequence[float], frames: int, elapsed: float
    ) -> bool:
        if self._vmax is None:
            return True
        dt = frames * self.period
        if elapsed > dt:
            dt = elapsed
        dt *= RATE_MARGIN
        for p0, p1, vmax in zip(previous, values, self._vmax):  # noqa: B905, SIM110 (per joint; faster than all())
            if abs(p1 - p0) > vmax * dt + RATE_FLOOR:
                return False
        return True

    @staticmethod
    def _always(previous: Sequence[float], values: Sequence[float], frames: int, elapsed: float) -> bool:
        return True

    def _gate(
        self,
        can_id: int,
        data: bytes,
        counter: int,
        values: Sequence[float],
        consistent: Callable[[Sequence[float], Sequence[float], int, float], bool],
        now: float,
    ) -> bool:
        """Counter and rate checks of a CRC-valid, in-range frame; True when its values may be used.

        Sets ``self._arming`` when the frame is consistent but only counts towards (re-)arming the gate."""
        self._arming = False
        gate = self._gates[can_id]
        verdict = gate.classify(counter, data, now)
        if verdict is _NEXT:
            frames = (counter - (gate.last_counter or 0)) % gate.modulo  # gate.elapsed_frames(counter), inline
            if not consistent(gate.last_values, values, frames, now - gate.last_stamp):
                self._reject(can_id, DropReason.IMPLAUSIBLE, f"0x{can_id:03X} changed faster than the joints can")
                return False
            gate.commit(counter, data, values, now)
            self.rejected_in_a_row = 0
            return True
        if verdict is Verdict.REPEAT:
            self._reject(can_id, DropReason.COUNTER, f"0x{can_id:03X} counter {counter} repeated")
            return False
        if verdict is Verdict.CONFLICT:
            self.rejected_in_a_row += 1
            self._suspect(can_id, f"0x{can_id:03X} counter {counter} again with another payload")
            return False
        # ARMING or OUT_OF_SEQUENCE: the frame only counts towards a (re-)armed sequence.
        armed = gate.offer(counter, data, values, now, consistent)
        if gate.competing:
            self.rejected_in_a_row += 1
            self._suspect(can_id, f"0x{can_id:03X}: a second consistent sequence beside the accepted one")
            return False
        if armed:
            self.rejected_in_a_row = 0
            return True
        if verdict is Verdict.OUT_OF_SEQUENCE:
            self._reject(can_id, DropReason.COUNTER, f"0x{can_id:03X} counter {counter} out of sequence")
            return False
        self._arming = True  # consistent so far, but not used yet
        return False

    def _checked(self, msg: can.Message) -> bytes | None:
        data = bytes(msg.data)
        protector = self._e2e.get(msg.arbitration_id)  # frames.crc_ok, inline (the per-frame call)
        if protector is None or not protector.valid(data):
            self._reject(msg.arbitration_id, DropReason.CRC, f"0x{msg.arbitration_id:03X} length or CRC wrong")
            return None
        return data

    def _on_position(self, msg: can.Message) -> None:
        data = self._checked(msg)
        if data is None:
            return
        can_id = msg.arbitration_id
        positions, counter = self.frames.parse_position_feedback(data)
        if self._range:
            for p, (lo, hi) in zip(positions, self._range):  # noqa: B905 (both have one entry per joint)
                if not lo <= p <= hi:
                    i = positions.index(p)
                    self._reject(can_id, DropReason.IMPLAUSIBLE, f"joint {i} at {p:.4f} rad, out of range")
                    return
        now = self.clock.now()
        accepted = self._gate(can_id, data, counter, positions, self._position_consistent, now)
        if self._boot_shadow is not None or self._stopped_after is not None:
            self._check_contradictions(can_id, counter, accepted)
        if accepted or self._arming:
            self._last_position_frame = now
            self.cycles_fresh += 1
            if self._unconfirmed_heartbeats:
                self._unconfirmed_heartbeats = 0
                self.watchdog.feed()  # the heartbeat it sent is confirmed by its feedback
        if accepted:
            self.feedback.positions[:] = positions
            self.feedback.position_stamp = now

    def _check_contradictions(self, can_id: int, counter: int, armed_now: bool) -> None:
        """Cyclic feedback that goes on in sequence contradicts a boot-up or a non-operational heartbeat."""
        shadow = self._boot_shadow
        if shadow is not None:
            # A rebooted node restarts its counters at 0: a frame that continues the old sequence (and
            # cannot be a fresh start) contradicts the boot-up.
            if 1 <= (counter - shadow) % 256 <= GATE_WINDOW and counter >= ARM_FRAMES:
                self._boot_shadow = None
                self._suspect(can_id, "boot-up while its feedback continues in sequence")
            elif armed_now:
                self._boot_shadow = None
        stopped = self._stopped_after
        if stopped is not None and armed_now:
            self._stopped_after = None
            state, stamp = stopped
            # A node that left OPERATIONAL skipped at least one SYNC; a forged heartbeat skips none.
            if stamp is not None and self.clock.now() - stamp < 1.5 * self.period:
                self._suspect(can_id, f"{state.name.lower()} heartbeat while its feedback went on without a gap")

    def _on_velocity(self, msg: can.Message) -> None:
        data = self._checked(msg)
        if data is None:
            return
        velocities, counter = self.frames.parse_velocity_feedback(data)
        vmax = self._vmax
        if vmax is not None:
            for i, v in enumerate(velocities):  # one entry per joint in both
                if abs(v) > VELOCITY_MARGIN * vmax[i]:
                    self._reject(msg.arbitration_id, DropReason.IMPLAUSIBLE, f"joint {i} at {v:.3f} rad/s")
                    return
        now = self.clock.now()
        if self._gate(msg.arbitration_id, data, counter, velocities, self._always, now):
            self.feedback.velocities[:] = velocities
            self.feedback.velocity_stamp = now

    def _on_status(self, msg: can.Message) -> None:
        data = self._checked(msg)
        if data is None:
            return
        try:
            status = self.frames.parse_status(data)
        except ProtocolError as exc:
            self._reject(msg.arbitration_id, DropReason.IMPLAUSIBLE, str(exc))
            return
        if self._gate(msg.arbitration_id, data, status.counter, status.efforts, self._always, self.clock.now()):
            self.feedback.status = status
            self.feedback.efforts[:] = status.efforts
            if status.fault and self.fault_reason is None:
                self.fault_reason = "STATUS fault bit set"
                self._on_event("servo_fault", {"node": self.node_id, "reason": self.fault_reason})

    @property
    def mode(self) -> ServoMode | None:
        return self.feedback.status.mode if self.feedback.status else None
