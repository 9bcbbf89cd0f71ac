"""The simulated servo processor's bus side: NMT state machine, heartbeat, commands, EMCY, feedback.

It shares the frame builders with the driver's client (``titan_driver.protocol.servo_frames``) but
is otherwise its own program: it knows the driver only through frames. As a real servo processor, it
puts counter and E2E CRC on its feedback and checks both on every command: a command with a wrong
length or CRC, a repeated or out-of-sequence counter is dropped and counted (``bad_commands``), and
the command timeout then holds the valves. Its counters start at 0 after every boot.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from titan_driver.errors import ProtocolError
from titan_driver.protocol.e2e import ReceiveGate, Verdict
from titan_driver.protocol.nmt import NMT_TRANSITIONS, NmtCommand, NodeState
from titan_driver.protocol.servo_frames import STATUS_DIVISOR, EmcyCode, ServoFrames, ServoMode

Send = Callable[[int, bytes], None]
Answer = tuple[list[tuple[int, bytes]], tuple[str, ...] | None]
"""A SYNC's answer: its frames, and the names of the counters they use (None: not operational, none counted)."""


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
        velocity_divisor: int = 1,
    ) -> None:
        self.node_id = node_id
        # Lockstep convention: a node that is not yet operational answers every SYNC with its heartbeat,
        # so that the driver can pace its SYNCs to the simulator during start-up too (an operational
        # node answers with its TPDOs). Not done on the wall clock, where heartbeats keep their period.
        self.heartbeat_every_sync = heartbeat_every_sync
        self.velocity_divisor = velocity_divisor  # TPDO2 every N-th SYNC in torque mode; 0: never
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
        # Commands arm on a few consecutive frames after a boot or when they stopped for a command
        # timeout, as the driver's gates do on feedback.
        self._gates = {
            self.frames.command_id: ReceiveGate(window=3, arm_frames=2, loss_after=command_timeout),
            self.frames.torque_id: ReceiveGate(window=3, arm_frames=2, loss_after=command_timeout),
        }
        self._next_heartbeat = 0.0
        self._sync_count = 0
        self._out_counters = {"position": 0, "velocity": 0, "status": 0}
        self.timed_out = False
        self.rejected_commands = 0
        self.bad_commands: dict[str, int] = {"crc": 0, "counter": 0}
        self._prepared: tuple[tuple[object, ...], tuple[object, ...], Answer] | None = None
        """(values, answer key, (frames, counters used)) of :meth:`prepare`, for the next SYNC."""
        self.prepared_answers = 0
        """SYNCs answered with the prepared frames (the rest were built at the SYNC)."""

    # life ------------------------------------------------------------------------------------
    def boot(self, now: float) -> None:
        """Power-on: the boot-up heartbeat, then pre-operational until the driver starts us."""
        self.state = NodeState.BOOT_UP
        self.send(*self.frames.heartbeat(NodeState.BOOT_UP))
        self.state = NodeState.PRE_OPERATIONAL
        self.mode = ServoMode.HOLD
        self.enabled = False
        self._next_heartbeat = now + self.heartbeat_period
        for gate in self._gates.values():
            gate.reset()
        self._out_counters = dict.fromkeys(self._out_counters, 0)
        self._sync_count = 0
        self._prepared = None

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

    def _admitted(self, can_id: int, data: bytes, now: float) -> bool:
        if not self.frames.crc_ok(can_id, data):
            self.bad_commands["crc"] += 1
            return False
        counter = self.frames.counter_of(can_id, data)
        gate = self._gates[can_id]
        verdict = gate.classify(counter, data, now)
        if verdict is Verdict.NEXT:
            gate.commit(counter, data, (), now)
            return True
        if verdict in (Verdict.ARMING, Verdict.OUT_OF_SEQUENCE) and gate.offer(counter, data, (), now, _any):
            return True
        if verdict is not Verdict.ARMING:
            self.bad_commands["counter"] += 1
        return False

    def on_command(self, data: bytes, now: float) -> None:
        if not self._admitted(self.frames.command_id, data, now):
            return
        setpoints, enable, _counter = self.frames.parse_position_command(data)
        self._accept(list(setpoints), ServoMode.POSITION, enable, now)

    def on_torque(self, data: bytes, now: float) -> None:
        if not self._admitted(self.frames.torque_id, data, now):
            return
        torques, enable, _counter = self.frames.parse_torque_command(data)
        self._accept(list(torques), ServoMode.TORQUE, enable, now)

    def _next(self, frame: str) -> int:
        """Take the next counter of ``frame`` (``position``, ``velocity``, ``status``)."""
        counter = self._out_counters[frame]
        self._out_counters[frame] = (counter + 1) & 0xFF
        return counter

    # feedback --------------------------------------------------------------------------------
    def _answer_key(self) -> tuple[object, ...]:
        """Everything besides the plant's values that this node's answer to a SYNC depends on."""
        c = self._out_counters
        return (self.state, self.mode, self.fault, self._sync_count, c["position"], c["velocity"], c["status"])

    def _answer(
        self,
        positions: Sequence[float],
        velocities: Sequence[float],
        efforts: Sequence[float],
        at_limit: Sequence[bool],
    ) -> Answer:
        """The frames that answer a SYNC, and the counters they use (None: not operational); changes nothing."""
        if self.state != NodeState.OPERATIONAL:
            return ([self.frames.heartbeat(self.state)] if self.heartbeat_every_sync else []), None
        mine = self.joint_indices
        counters = self._out_counters
        frames = [self.frames.position_feedback([positions[i] for i in mine], counters["position"])]
        used: tuple[str, ...] = ("position",)
        if self.mode == ServoMode.TORQUE and self.velocity_divisor and self._sync_count % self.velocity_divisor == 0:
            frames.append(self.frames.velocity_feedback([velocities[i] for i in mine], counters["velocity"]))
            used += ("velocity",)
        if self._sync_count % STATUS_DIVISOR == 0:
            limits = sum(1 << k for k, i in enumerate(mine) if at_limit[i])
            frames.append(
                self.frames.status(
                    [efforts[i] for i in mine],
                    self.mode,
                    self.fault,
                    self.mode == ServoMode.HOLD,
                    limits,
                    counters["status"],
                )
            )
            used += ("status",)
        return frames, used

    def prepare(
        self,
        positions: Sequence[float],
        velocities: Sequence[float],
        efforts: Sequence[float],
        at_limit: Sequence[bool],
    ) -> None:
        """Build the answer to the next SYNC now, from these values, so that the SYNC only sends it.

        In real time the simulator prepares after each physics chunk that a SYNC may follow: the frame building
        (counters, CRCs) then lies off the loop's path. :meth:`on_sync` sends it only if it gets the same value
        lists and nothing this node answers with has changed since (its state, mode, fault, counters): the
        answer is the one it would build at the SYNC, as a real servo processor latches its inputs there."""
        values = (positions, velocities, efforts, at_limit)
        self._prepared = (values, self._answer_key(), self._answer(*values))

    def on_sync(
        self,
        positions: Sequence[float],
        velocities: Sequence[float],
        efforts: Sequence[float],
        at_limit: Sequence[bool],
    ) -> bool:
        """Answer a SYNC with this node's TPDOs (only when operational, as CANopen PDOs are); True if the frames
        were the ones :meth:`prepare` built."""
        prepared, self._prepared = self._prepared, None
        from_prepared = (
            prepared is not None
            and prepared[0][0] is positions
            and prepared[0][1] is velocities
            and prepared[0][2] is efforts
            and prepared[0][3] is at_limit
            and prepared[1] == self._answer_key()
        )
        if from_prepared:
            frames, used = prepared[2]  # type: ignore[index]
            self.prepared_answers += 1
        else:
            frames, used = self._answer(positions, velocities, efforts, at_limit)
        for frame in frames:
            self.send(*frame)
        if used is not None:
            for name in used:
                self._next(name)
            self._sync_count += 1
        return from_prepared


def _any(previous: Sequence[float], values: Sequence[float], frames: int, elapsed: float) -> bool:
    return True
