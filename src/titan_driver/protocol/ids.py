"""CAN identifiers: CANopen function codes for the servo processors, op codes for the JR3.

Both follow ``ID = code + node ID`` (11-bit IDs, node IDs 1..127), which is what can-utils,
Wireshark's CANopen dissector and the jr3-mbed-firmware-can board already expect.
"""

from __future__ import annotations

from enum import IntEnum

NODE_MASK = 0x07F
FUNCTION_MASK = 0x780


class Function(IntEnum):
    """CANopen function codes used by Titan (DESIGN.md section 4)."""

    NMT = 0x000
    SYNC = 0x080  # broadcast, no node ID
    EMCY = 0x080  # + node ID (1..127)
    TPDO1 = 0x180  # servo -> driver: joint positions
    RPDO1 = 0x200  # driver -> servo: position setpoints
    TPDO2 = 0x280  # servo -> driver: joint velocities (torque mode)
    RPDO2 = 0x300  # unused since nodes drive at most two joints (was: position setpoint B)
    TPDO3 = 0x380  # servo -> driver: efforts and status
    RPDO3 = 0x400  # driver -> servo: torque setpoints
    HEARTBEAT = 0x700


class Jr3Op(IntEnum):
    """Op codes of the jr3-mbed-firmware-can protocol (current main)."""

    SYNC = 0x080  # the broadcast SYNC, no node ID
    ACK = 0x100
    START_SYNC = 0x180
    START_ASYNC = 0x200
    STOP = 0x280
    ZERO_OFFSETS = 0x300
    SET_FILTER = 0x380
    GET_STATE = 0x400
    GET_FORCE_SCALES = 0x480
    GET_MOMENT_SCALES = 0x500
    RESET = 0x580
    FORCES = 0x600
    MOMENTS = 0x680
    BOOTUP = 0x700


SYNC_ID = 0x080
NMT_ID = 0x000


def node_of(can_id: int) -> int:
    return can_id & NODE_MASK


def code_of(can_id: int) -> int:
    return can_id & FUNCTION_MASK
