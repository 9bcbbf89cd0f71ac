"""Frames of one servo processor, built and parsed from the DBC layouts.

Shared by both ends: the driver's client (devices layer) and the simulator's servo processor use
the same builders, so the two cannot disagree about a layout. Builders are pure: they return
``(can_id, payload)`` and send nothing.

Cyclic traffic per node and SYNC: position feedback (TPDO1) always; velocity (TPDO2) while in
torque mode; efforts and status (TPDO3) every ``STATUS_DIVISOR``-th SYNC. Commands: position
setpoints in RPDO1 (joints 0, 1) and RPDO2 (joint 2), or torque setpoints in RPDO3.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from titan_driver.protocol.database import CanDatabase, load_database
from titan_driver.protocol.ids import Function

STATUS_DIVISOR = 10
MAX_JOINTS_PER_NODE = 3


class ServoMode(IntEnum):
    HOLD = 0
    POSITION = 1
    TORQUE = 2


class EmcyCode(IntEnum):
    """EMCY error codes (CiA 301 ranges where one fits)."""

    NO_ERROR = 0x0000
    JOINT_LIMIT = 0x8611  # "following error"-like range: hard limit reached
    COMMAND_TIMEOUT = 0x8130  # life guard / heartbeat-style timeout of the commands
    COMMAND_OUT_OF_RANGE = 0x8200  # protocol error: a setpoint beyond the joint's range
    PRESSURE_FAULT = 0x5000  # device hardware


@dataclass(frozen=True)
class ServoStatus:
    efforts: tuple[float, float, float]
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
        self._pos = db.layout("POSITION").codec
        self._vel = db.layout("VELOCITY").codec
        self._status = db.layout("STATUS").codec
        self._cmd_a = db.layout("POSITION_CMD_A").codec
        self._cmd_b = db.layout("POSITION_CMD_B").codec
        self._torque = db.layout("TORQUE_CMD").codec
        self._emcy = db.layout("EMCY").codec
        self._hb = db.layout("HEARTBEAT").codec
        self.position_id = Function.TPDO1 + node_id
        self.velocity_id = Function.TPDO2 + node_id
        self.status_id = Function.TPDO3 + node_id
        self.command_a_id = Function.RPDO1 + node_id
        self.command_b_id = Function.RPDO2 + node_id
        self.torque_id = Function.RPDO3 + node_id
        self.emcy_id = Function.EMCY + node_id
        self.heartbeat_id = Function.HEARTBEAT + node_id
        self.uses_command_b = n_joints > 2

    def _pad(self, values: Sequence[float]) -> list[float]:
        if len(values) != self.n_joints:
            raise ValueError(f"node {self.node_id} drives {self.n_joints} joints, got {len(values)} values")
        return [*values, *([0.0] * (MAX_JOINTS_PER_NODE - self.n_joints))]

    # driver -> servo -----------------------------------------------------------------------
    def position_command(
        self, setpoints: Sequence[float], counter: int, enable: bool = True
    ) -> list[tuple[int, bytes]]:
        sp = self._pad(setpoints)
        frames = [(self.command_a_id, self._cmd_a.encode((sp[0], sp[1], int(enable), counter)))]
        if self.uses_command_b:
            frames.append((self.command_b_id, self._cmd_b.encode((sp[2], int(enable), counter))))
        return frames

    def torque_command(self, torques: Sequence[float], counter: int, enable: bool = True) -> tuple[int, bytes]:
        t = self._pad(torques)
        return self.torque_id, self._torque.encode((t[0], t[1], t[2], int(enable), counter))

    def parse_command_a(self, data: bytes) -> tuple[float, float, bool, int]:
        s0, s1, enable, counter = self._cmd_a.decode(data)
        return s0, s1, bool(enable), int(counter)

    def parse_command_b(self, data: bytes) -> tuple[float, bool, int]:
        s2, enable, counter = self._cmd_b.decode(data)
        return s2, bool(enable), int(counter)

    def parse_torque_command(self, data: bytes) -> tuple[tuple[float, ...], bool, int]:
        t0, t1, t2, enable, counter = self._torque.decode(data)
        return (t0, t1, t2)[: self.n_joints], bool(enable), int(counter)

    # servo -> driver -----------------------------------------------------------------------
    def position_feedback(self, positions: Sequence[float], counter: int) -> tuple[int, bytes]:
        p = self._pad(positions)
        return self.position_id, self._pos.encode((p[0], p[1], p[2], counter))

    def parse_position_feedback(self, data: bytes) -> tuple[tuple[float, ...], int]:
        p0, p1, p2, counter = self._pos.decode(data)
        return (p0, p1, p2)[: self.n_joints], int(counter)

    def velocity_feedback(self, velocities: Sequence[float], counter: int) -> tuple[int, bytes]:
        v = self._pad(velocities)
        return self.velocity_id, self._vel.encode((v[0], v[1], v[2], counter))

    def parse_velocity_feedback(self, data: bytes) -> tuple[tuple[float, ...], int]:
        v0, v1, v2, counter = self._vel.decode(data)
        return (v0, v1, v2)[: self.n_joints], int(counter)

    def status(
        self, efforts: Sequence[float], mode: ServoMode, fault: bool, hold: bool, at_limit: int, counter: int
    ) -> tuple[int, bytes]:
        e = self._pad(efforts)
        return self.status_id, self._status.encode(
            (e[0], e[1], e[2], int(mode), int(fault), int(hold), at_limit, counter)
        )

    def parse_status(self, data: bytes) -> ServoStatus:
        e0, e1, e2, mode, fault, hold, at_limit, counter = self._status.decode(data)
        return ServoStatus(
            (e0, e1, e2),
            ServoMode(int(mode) if mode in (0, 1, 2) else 0),
            bool(fault),
            bool(hold),
            int(at_limit),
            int(counter),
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
