"""The simulated servo processor's bus side: NMT state machine, heartbeat, commands, EMCY, feedback.

It shares the frame builders with the driver's client (``titan_driver.protocol.servo_frames``) but
is otherwise its own program: it knows the driver only through frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from titan_driver.errors import ProtocolError
from titan_driver.protocol.counter import SequenceGate
from titan_driver.protocol.nmt import NMT_TRANSITIONS, NmtCommand, NodeState
from titan_driver.protocol.servo_frames import STATUS_DIVISOR, EmcyCode, ServoFrames, ServoMode

Send = Callable[[int, bytes], None]


class SimServoNode:
    """One servo processor driving ``joint_indices`` of the plant."""

    def __init__(
        self,
        node_id: int,
        joint_indices: Sequence[int],
        *,
        send: Send,
        heartbeat_period: float,
        command_timeout: float,
        lower: Sequence[float],
        upper: Sequence[float],
        heartbeat_every_sync: bool = False,
    ) -> None:
        self.node_id = node_id
        # Lockstep convention: a node that is not yet operational answers every SYNC with its heartbeat,
        # so that the driver can pace its SYNCs to the simulator during start-up too (an operational
        # node answers with its TPDOs). Not done on the wall clock, where heartbeats keep their period.
        self.heartbeat_every_sync = heartbeat_every_sync
        self.joint_indices = tuple(joint_indices)
        self.frames = ServoFrames(node_id, len(self.joint_indices))
        self.send = send
        self.heartbeat_period = heartbeat_period
        self.command_timeout = command_timeout
        self.lower = [lower[i] for i in self.joint_indices]
        self.upper = [upper[i] for i in self.joint_indices]
        self.state = NodeState.BOOT_UP
        self.mode = ServoMode.HOLD
        self.setpoints = [0.0] * len(self.joint_indices)
        self.enabled = False
        self.fault = False
        self.last_command_time: float | None = None
        self._pending_a: tuple[float, float, bool, int] | None = None
        self._gate_a = SequenceGate()
        self._gate_b = SequenceGate()
        self._gate_t = SequenceGate()
        self._next_heartbeat = 0.0
        self._sync_count = 0
        self._out_counters = {"position": 0, "velocity": 0, "status": 0}
        self.timed_out = False
        self.rejected_commands = 0

    # life ------------------------------------------------------------------------------------
    def boot(self, now: float) -> None:
        """Power-on: the boot-up heartbeat, then pre-operational until the driver starts us."""
        self.state = NodeState.BOOT_UP
        self.send(*self.frames.heartbeat(NodeState.BOOT_UP))
        self.state = NodeState.PRE_OPERATIONAL
        self.mode = ServoMode.HOLD
        self.enabled = False
        self._next_heartbeat = now + self.heartbeat_period
        for gate in (self._gate_a, self._gate_b, self._gate_t):
            gate.reset()

    def on_nmt(self, data: bytes, now: float) -> None:
        if len(data) != 2:
            raise ProtocolError(f"NMT needs 2 bytes, got {len(data)}")
        command, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        try:
            cmd = NmtCommand(command)
        except ValueError:
            raise ProtocolError(f"NMT command 0x{command:02X} is unknown") from None
        if cmd in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            self.boot(now)
            return
        self.state = NMT_TRANSITIONS[cmd]
        if self.state != NodeState.OPERATIONAL:
            self.mode = ServoMode.HOLD
        self.send(*self.frames.heartbeat(self.state))

    def tick(self, now: float) -> None:
        """Housekeeping at sim time ``now``: heartbeat, and hold when commands stopped."""
        if now + 1e-9 >= self._next_heartbeat:
            self.send(*self.frames.heartbeat(self.state))
            self._next_heartbeat += self.heartbeat_period
            if self._next_heartbeat < now:
                self._next_heartbeat = now + self.heartbeat_period
        if (
            self.mode != ServoMode.HOLD
            and self.last_command_time is not None
            and now - self.last_command_time > self.command_timeout
        ):
            self.mode = ServoMode.HOLD
            self.timed_out = True
            self.send(*self.frames.emergency(EmcyCode.COMMAND_TIMEOUT, 0x10, 0xFF, now - self.last_command_time))

    # commands --------------------------------------------------------------------------------
    def _accept(self, setpoints: list[float], mode: ServoMode, enable: bool, now: float) -> None:
        if self.state != NodeState.OPERATIONAL:
            self.rejected_commands += 1
            return
        if mode == ServoMode.POSITION:
            for i, (sp, lo, hi) in enumerate(zip(setpoints, self.lower, self.upper, strict=True)):
                if not lo - 1e-6 <= sp <= hi + 1e-6:
                    self.rejected_commands += 1
                    self.send(*self.frames.emergency(EmcyCode.COMMAND_OUT_OF_RANGE, 0x20, i, sp))
                    return
        self.last_command_time = now
        self.timed_out = False
        self.enabled = enable
        self.mode = mode if enable else ServoMode.HOLD
        self.setpoints = setpoints

    def on_command_a(self, data: bytes, now: float) -> None:
        s0, s1, enable, counter = self.frames.parse_command_a(data)
        if not self._gate_a.admit(counter):
            return
        if self.frames.uses_command_b:
            self._pending_a = (s0, s1, enable, counter)
        else:
            self._accept([s0, s1][: len(self.joint_indices)], ServoMode.POSITION, enable, now)

    def on_command_b(self, data: bytes, now: float) -> None:
        s2, enable, counter = self.frames.parse_command_b(data)
        if not self._gate_b.admit(counter):
            return
        pending, self._pending_a = self._pending_a, None
        if pending is None or pending[3] != counter:
            self.rejected_commands += 1  # halves of different cycles are never mixed
            return
        self._accept([pending[0], pending[1], s2], ServoMode.POSITION, enable and pending[2], now)

    def on_torque(self, data: bytes, now: float) -> None:
        torques, enable, counter = self.frames.parse_torque_command(data)
        if not self._gate_t.admit(counter):
            return
        self._accept(list(torques), ServoMode.TORQUE, enable, now)

    def _next(self, frame: str) -> int:
        counter = self._out_counters[frame]
        self._out_counters[frame] = (counter + 1) & 0xF
        return counter

    # feedback --------------------------------------------------------------------------------
    def on_sync(
        self,
        positions: Sequence[float],
        velocities: Sequence[float],
        efforts: Sequence[float],
        at_limit: Sequence[bool],
    ) -> None:
        """Answer a SYNC with this node's TPDOs (only when operational, as CANopen PDOs are)."""
        if self.state != NodeState.OPERATIONAL:
            if self.heartbeat_every_sync:
                self.send(*self.frames.heartbeat(self.state))
            return
        mine = self.joint_indices
        self.send(*self.frames.position_feedback([positions[i] for i in mine], self._next("position")))
        if self.mode == ServoMode.TORQUE:
            self.send(*self.frames.velocity_feedback([velocities[i] for i in mine], self._next("velocity")))
        if self._sync_count % STATUS_DIVISOR == 0:
            limits = sum(1 << k for k, i in enumerate(mine) if at_limit[i])
            self.send(
                *self.frames.status(
                    [efforts[i] for i in mine],
                    self.mode,
                    self.fault,
                    self.mode == ServoMode.HOLD,
                    limits,
                    self._next("status"),
                )
            )
        self._sync_count += 1
