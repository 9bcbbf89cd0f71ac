"""Bus health: error frames counted by class, and the controller's state followed from them.

SocketCAN reports errors as error frames whose CAN ID carries CAN_ERR_* class bits (linux/can/error.h);
python-can passes them up with ``is_error_frame``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import can

CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100

CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

_CLASSES = {
    CAN_ERR_TX_TIMEOUT: "tx_timeout",
    CAN_ERR_LOSTARB: "lost_arbitration",
    CAN_ERR_CRTL: "controller",
    CAN_ERR_PROT: "protocol",
    CAN_ERR_TRX: "transceiver",
    CAN_ERR_ACK: "no_ack",
    CAN_ERR_BUSOFF: "bus_off",
    CAN_ERR_BUSERROR: "bus_error",
    CAN_ERR_RESTARTED: "restarted",
}


class BusState(Enum):
    ACTIVE = "error-active"
    WARNING = "error-warning"
    PASSIVE = "error-passive"
    BUS_OFF = "bus-off"


@dataclass
class BusHealth:
    """Counts error frames by class and follows the controller state."""

    state: BusState = BusState.ACTIVE
    error_frames: int = 0
    by_class: dict[str, int] = field(default_factory=dict)

    def on_error_frame(self, msg: can.Message) -> None:
        self.error_frames += 1
        cls = msg.arbitration_id
        for bit, name in _CLASSES.items():
            if cls & bit:
                self.by_class[name] = self.by_class.get(name, 0) + 1
        if cls & CAN_ERR_BUSOFF:
            self.state = BusState.BUS_OFF
        elif cls & CAN_ERR_RESTARTED:
            self.state = BusState.ACTIVE
        elif cls & CAN_ERR_CRTL and len(msg.data) > 1:
            ctrl = msg.data[1]
            if ctrl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                self.state = BusState.PASSIVE
            elif ctrl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
                self.state = BusState.WARNING
            elif ctrl & CAN_ERR_CRTL_ACTIVE:
                self.state = BusState.ACTIVE
