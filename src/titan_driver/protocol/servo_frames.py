"""Frames of one servo processor, built and parsed from the DBC layouts.

Shared by both ends: the driver's client (devices layer) and the simulator's servo processor use
the same builders, so the two cannot disagree about a layout. Builders are pure: they return
``(can_id, payload)`` and send nothing.

Cyclic traffic per node (1 or 2 joints) and SYNC: position feedback (TPDO1) always; velocity
(TPDO2) while in torque mode; efforts and status (TPDO3) every ``STATUS_DIVISOR``-th SYNC.
Commands: position setpoints in RPDO1 or torque setpoints in RPDO3, one frame per node and cycle.
Every cyclic frame is E2E protected (``protocol/e2e.py``): builders fill in the CRC, and
:meth:`ServoFrames.crc_ok` checks it before any parser's value may be used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from titan_driver.errors import ProtocolError
from titan_driver.protocol.database import CanDatabase, load_database
from titan_driver.protocol.ids import Function

STATUS_DIVISOR = 10
MAX_JOINTS_PER_NODE = 2


class ServoMode(IntEnum):
    HOLD = 0
    POSITION = 1
    TORQUE = 2


_SERVO_MODES = tuple(ServoMode)  # by value 0, 1, 2: a tuple lookup instead of the enum call per frame


class EmcyCode(IntEnum):
    """EMCY error codes (CiA 301 ranges where one fits)."""

    NO_ERROR = 0x0000
    JOINT_LIMIT = 0x8611  # "following error"-like range: hard limit reached
    COMMAND_TIMEOUT = 0x8130  # life guard / heartbeat-style timeout of the commands
    COMMAND_OUT_OF_RANGE = 0x8200  # protocol error: a setpoint beyond the joint's range
    PRESSURE_FAULT = 0x5000  # device hardware


@dataclass(frozen=True)
class ServoStatus:
    efforts: tuple[float, ...]
    mode: ServoMode
    fault: bool
    hold: bool
    at_limit: int
    counter: int


@dataclass(frozen=True)
class Emergency:
    code: int
    register: int
    joint: int
    value: float

    @property
    def description(self) -> str:
        try:
            name = EmcyCode(self.code).name.lower().replace("_", " ")
        except ValueError:
            name = f"error 0x{self.code:04X}"
        joint = f" on joint {self.joint}" if self.joint != 0xFF else ""
        return f"{name}{joint} (value {self.value:g})"


class ServoFrames:
    """Builders and parsers for the frames of servo processor ``node_id`` driving ``n_joints`` joints."""

    def __init__(self, node_id: int, n_joints: int, db: CanDatabase | None = None) -> None:
        if not 1 <= n_joints <= MAX_JOINTS_PER_NODE:
            raise ValueError(f"a servo node drives 1 to {MAX_JOINTS_PER_NODE} joints, got {n_joints}")
        db = db or load_database()
        self.node_id = node_id
        self.n_joints = n_joints
        layouts = {name: db.layout(name) for name in ("POSITION", "VELOCITY", "STATUS", "POSITION_CMD", "TORQUE_CMD")}
        self._pos = layouts["POSITION"].codec
        self._vel = layouts["VELOCITY"].codec
        self._status = layouts["STATUS"].codec
        self._cmd = layouts["POSITION_CMD"].codec
        self._torque = layouts["TORQUE_CMD"].codec
        self._emcy = db.layout("EMCY").codec
        self._hb = db.layout("HEARTBEAT").codec
        self.position_id = Function.TPDO1 + node_id
        self.velocity_id = Function.TPDO2 + node_id
        self.status_id = Function.TPDO3 + node_id
        self.command_id = Function.RPDO1 + node_id
        self.torque_id = Function.RPDO3 + node_id
        self.emcy_id = Function.EMCY + node_id
        self.heartbeat_id = Function.HEARTBEAT + node_id
        # One protector per CAN ID: the data ID is folded into its initial CRC state once.
        self.e2e = {layout.frame_id(node_id): layout.protector(node_id) for layout in layouts.values()}
        self._cmd_protector = self.e2e[self.command_id]
        self._torque_protector = self.e2e[self.torque_id]
        self._counter_byte = {
            layout.frame_id(node_id): layout.codec.signals[layout.counter_index].start // 8
            for layout in layouts.values()
        }

    def _pad(self, values: Sequence[float]) -> Sequence[float]:
        if len(values) != self.n_joints:
            raise ValueError(f"node {self.node_id} drives {self.n_joints} joints, got {len(values)} values")
        if self.n_joints == MAX_JOINTS_PER_NODE:
            return values
        return [*values, *([0.0] * (MAX_JOINTS_PER_NODE - self.n_joints))]

    def crc_ok(self, can_id: int, data: bytes | bytearray) -> bool:
        """True when ``data`` has the length of ``can_id``'s message and a valid E2E CRC."""
        protector = self.e2e.get(can_id)
        return protector is not None and protector.valid(data)

    def counter_of(self, can_id: int, data: bytes | bytearray) -> int:
        """The Counter of a cyclic frame (call after :meth:`crc_ok`)."""
        return data[self._counter_byte[can_id]]

    def restamp(self, can_id: int, data: bytes, counter: int) -> bytes:
        """``data`` with another Counter and its CRC recomputed (replays, and forgers in the tests)."""
        out = bytearray(data)
        out[self._counter_byte[can_id]] = counter & 0xFF
        return self.e2e[can_id].protect(bytes(out))

    def _protect(self, can_id: int, payload: bytes) -> tuple[int, bytes]:
        return can_id, self.e2e[can_id].protect(payload)

    # driver -> servo -----------------------------------------------------------------------
    # The per-cycle builders call the codec's generated encoder directly: the tuple has its six values by
    # construction (MessageCodec.encode only adds that length check); every value is still range-checked.
    def position_command(self, setpoints: Sequence[float], counter: int, enable: bool = True) -> tuple[int, bytes]:
        s0, s1 = self._pad(setpoints)
        return self.command_id, self._cmd_protector.protect(self._cmd._encode((s0, s1, int(enable), 0, counter, 0)))

    def torque_command(self, torques: Sequence[float], counter: int, enable: bool = True) -> tuple[int, bytes]:
        t0, t1 = self._pad(torques)
        return self.torque_id, self._torque_protector.protect(
            self._torque._encode((t0, t1, int(enable), 0, counter, 0))
        )

    def parse_position_command(self, data: bytes) -> tuple[tuple[float, ...], bool, int]:
        s0, s1, enable, _reserved, counter, _crc = self._cmd.decode(data)
        return (s0, s1)[: self.n_joints], bool(enable), int(counter)

    def parse_torque_command(self, data: bytes) -> tuple[tuple[float, ...], bool, int]:
        t0, t1, enable, _reserved, counter, _crc = self._torque.decode(data)
        return (t0, t1)[: self.n_joints], bool(enable), int(counter)

    # servo -> driver -----------------------------------------------------------------------
    def position_feedback(self, positions: Sequence[float], counter: int) -> tuple[int, bytes]:
        p = self._pad(positions)
        return self._protect(self.position_id, self._pos.encode((p[0], p[1], counter, 0)))

    def parse_position_feedback(self, data: bytes) -> tuple[tuple[float, ...], int]:
        p0, p1, counter, _crc = self._pos.decode(data)  # integer signals decode to ints
        return (p0, p1)[: self.n_joints], counter

    def velocity_feedback(self, velocities: Sequence[float], counter: int) -> tuple[int, bytes]:
        v = self._pad(velocities)
        return self._protect(self.velocity_id, self._vel.encode((v[0], v[1], counter, 0)))

    def parse_velocity_feedback(self, data: bytes) -> tuple[tuple[float, ...], int]:
        v0, v1, counter, _crc = self._vel.decode(data)
        return (v0, v1)[: self.n_joints], counter

    def status(
        self, efforts: Sequence[float], mode: ServoMode, fault: bool, hold: bool, at_limit: int, counter: int
    ) -> tuple[int, bytes]:
        e = self._pad(efforts)
        return self._protect(
            self.status_id,
            self._status.encode((e[0], e[1], int(mode), int(fault), int(hold), at_limit, counter, 0)),
        )

    def parse_status(self, data: bytes) -> ServoStatus:
        """Raises ProtocolError for a mode that does not exist (3)."""
        e0, e1, mode, fault, hold, at_limit, counter, _crc = self._status.decode(data)
        if mode not in (0, 1, 2):
            raise ProtocolError(f"status of node {self.node_id}: mode {int(mode)} does not exist")
        return ServoStatus(
            (e0, e1)[: self.n_joints], _SERVO_MODES[mode], bool(fault), bool(hold), int(at_limit), int(counter)
        )

    def emergency(self, code: int, register: int, joint: int, value: float) -> tuple[int, bytes]:
        return self.emcy_id, self._emcy.encode((code, register, joint, value))

    def parse_emergency(self, data: bytes) -> Emergency:
        code, register, joint, value = self._emcy.decode(data)
        return Emergency(int(code), int(register), int(joint), float(value))

    def heartbeat(self, state: int) -> tuple[int, bytes]:
        return self.heartbeat_id, self._hb.encode((state,))

    def parse_heartbeat(self, data: bytes) -> int:
        return int(self._hb.decode(data)[0])
