"""Bus health follows the controller state from SocketCAN error frames (linux/can/error.h)."""

from __future__ import annotations

import can
import pytest

from titan_driver.transport.health import (
    CAN_ERR_ACK,
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_ACTIVE,
    CAN_ERR_CRTL_RX_PASSIVE,
    CAN_ERR_CRTL_RX_WARNING,
    CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_CRTL_TX_WARNING,
    CAN_ERR_PROT,
    CAN_ERR_RESTARTED,
    BusHealth,
    BusState,
)


def error_frame(cls: int, ctrl: int = 0) -> can.Message:
    return can.Message(arbitration_id=cls, data=bytes([0, ctrl, 0, 0, 0, 0, 0, 0]), is_error_frame=True)


def test_starts_error_active() -> None:
    health = BusHealth()
    assert (health.state, health.error_frames, health.by_class) == (BusState.ACTIVE, 0, {})


@pytest.mark.parametrize(
    ("ctrl", "state"),
    [
        (CAN_ERR_CRTL_RX_WARNING, BusState.WARNING),
        (CAN_ERR_CRTL_TX_WARNING, BusState.WARNING),
        (CAN_ERR_CRTL_RX_PASSIVE, BusState.PASSIVE),
        (CAN_ERR_CRTL_TX_PASSIVE | CAN_ERR_CRTL_TX_WARNING, BusState.PASSIVE),
    ],
)
def test_controller_problems(ctrl: int, state: BusState) -> None:
    health = BusHealth()
    health.on_error_frame(error_frame(CAN_ERR_CRTL, ctrl))
    assert health.state == state
    assert health.by_class == {"controller": 1}


def test_bus_off_then_restarted() -> None:
    health = BusHealth()
    health.on_error_frame(error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE))
    health.on_error_frame(error_frame(CAN_ERR_BUSOFF))
    assert health.state == BusState.BUS_OFF
    health.on_error_frame(error_frame(CAN_ERR_RESTARTED))
    assert health.state == BusState.ACTIVE
    assert health.error_frames == 3
    assert health.by_class == {"controller": 1, "bus_off": 1, "restarted": 1}


def test_back_to_active_from_the_controller() -> None:
    health = BusHealth()
    health.on_error_frame(error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_WARNING))
    health.on_error_frame(error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE))
    assert health.state == BusState.ACTIVE


def test_several_classes_in_one_frame_are_each_counted() -> None:
    health = BusHealth()
    health.on_error_frame(error_frame(CAN_ERR_PROT | CAN_ERR_ACK))
    health.on_error_frame(error_frame(CAN_ERR_ACK))
    assert health.by_class == {"protocol": 1, "no_ack": 2}
    assert health.error_frames == 2
    assert health.state == BusState.ACTIVE  # protocol and ACK errors alone do not change the state


def test_bus_off_wins_over_controller_bits_in_the_same_frame() -> None:
    health = BusHealth()
    health.on_error_frame(error_frame(CAN_ERR_BUSOFF | CAN_ERR_CRTL, CAN_ERR_CRTL_RX_WARNING))
    assert health.state == BusState.BUS_OFF


def test_short_controller_frame_does_not_crash() -> None:
    health = BusHealth()
    health.on_error_frame(can.Message(arbitration_id=CAN_ERR_CRTL, data=b"\x00", is_error_frame=True))
    assert health.state == BusState.ACTIVE and health.by_class == {"controller": 1}
