"""CANopen NMT commands and node states (heartbeat state byte)."""

from __future__ import annotations

from enum import IntEnum


class NmtCommand(IntEnum):
    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NodeState(IntEnum):
    """The state byte of a heartbeat; 0 is the boot-up message."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


NMT_TRANSITIONS: dict[NmtCommand, NodeState] = {
    NmtCommand.START: NodeState.OPERATIONAL,
    NmtCommand.STOP: NodeState.STOPPED,
    NmtCommand.ENTER_PRE_OPERATIONAL: NodeState.PRE_OPERATIONAL,
}
