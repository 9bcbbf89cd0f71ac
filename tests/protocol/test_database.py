"""The database groups the DBC's messages by function; a node ID is added to the function's base ID."""

from __future__ import annotations

from pathlib import Path

import pytest

from titan_driver.errors import ProtocolError
from titan_driver.protocol.database import CanDatabase, load_database
from titan_driver.protocol.ids import Function, Jr3Op

FUNCTIONS = {
    # function: (CANopen / JR3 code, default node in the DBC, length)
    "EMCY": (Function.EMCY, 1, 8),
    "POSITION": (Function.TPDO1, 1, 7),
    "VELOCITY": (Function.TPDO2, 1, 6),
    "STATUS": (Function.TPDO3, 1, 7),
    "POSITION_CMD": (Function.RPDO1, 1, 8),
    "TORQUE_CMD": (Function.RPDO3, 1, 7),
    "HEARTBEAT": (Function.HEARTBEAT, 1, 1),
    "JR3_ACK": (Jr3Op.ACK, 8, 7),
    "JR3_START_SYNC": (Jr3Op.START_SYNC, 8, 2),
    "JR3_FORCES": (Jr3Op.FORCES, 8, 8),
    "JR3_MOMENTS": (Jr3Op.MOMENTS, 8, 8),
    "JR3_BOOTUP": (Jr3Op.BOOTUP, 8, 0),
}


@pytest.mark.parametrize("function", sorted(FUNCTIONS))
def test_function_base_ids_match_the_protocol_codes(function: str) -> None:
    code, node, length = FUNCTIONS[function]
    layout = load_database().layout(function)
    assert layout.base_id == int(code)
    assert layout.frame_id(node) == int(code) + node
    assert layout.frame_id(5) == int(code) + 5  # a node ID that is not in the DBC
    assert layout.codec.length == length


def test_broadcast_frames_have_no_node() -> None:
    db = load_database()
    assert db.layout("SYNC").frame_id(0) == 0x080
    assert db.layout("NMT").frame_id(0) == 0x000
    assert db.layout("SYNC").codec.length == 0


def test_servo_functions_appear_once_for_the_three_default_nodes() -> None:
    db = load_database()
    names = set(db.functions)
    assert not any(name.endswith(("_SERVO1", "_SERVO2", "_SERVO3")) for name in names)
    assert len(db.cantools_db.messages) == 36
    assert len(names) == 36 - 2 * 7  # 7 servo functions are listed for nodes 1, 2 and 3


@pytest.mark.parametrize("function", ["POSITION", "VELOCITY", "STATUS", "POSITION_CMD", "TORQUE_CMD"])
def test_cyclic_servo_frames_are_e2e_protected_with_the_can_id_as_data_id(function: str) -> None:
    layout = load_database().layout(function)
    assert layout.protected
    assert layout.codec.signal_names[-2:] == ("Counter", "CRC")
    assert layout.crc_index == layout.codec.length - 1  # the last byte
    protector = layout.protector(3)
    assert protector.data_id == layout.frame_id(3) and protector.length == layout.codec.length


@pytest.mark.parametrize("function", ["EMCY", "HEARTBEAT", "SYNC", "JR3_FORCES", "JR3_MOMENTS", "JR3_BOOTUP"])
def test_other_frames_are_not_e2e_protected(function: str) -> None:
    layout = load_database().layout(function)
    assert not layout.protected
    with pytest.raises(ProtocolError, match="is not E2E protected"):
        layout.protector(1)


def test_the_dbc_describes_the_e2e_scheme_for_tools() -> None:
    db = load_database().cantools_db
    message = db.get_message_by_name("POSITION_SERVO2")
    assert message.dbc.attributes["E2EProfile"].value == "CRC8_SAE_J1850_DataID16_Counter8"
    assert message.dbc.attributes["E2EDataID"].value == 0x182
    assert "E2E protected" in message.comment
    text = load_database().path.read_text()
    assert "CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF) over the 16-bit data ID" in text


def test_unknown_function() -> None:
    with pytest.raises(ProtocolError, match=r'the CAN database has no message "POSITON"'):
        load_database().layout("POSITON")


def test_load_database_is_cached() -> None:
    assert load_database() is load_database()


def test_unreadable_dbc_is_a_protocol_error(tmp_path: Path) -> None:
    path = tmp_path / "broken.dbc"
    path.write_text("BO_ this is not a dbc\n")
    with pytest.raises(ProtocolError, match=r"broken\.dbc: cannot load the CAN database"):
        CanDatabase(path)


def test_big_endian_signal_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "be.dbc"
    path.write_text(
        'VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: A\n\nBO_ 256 BIG: 2 A\n SG_ Word : 7|16@0+ (1,0) [0|65535] "" A\n'
    )
    with pytest.raises(ProtocolError, match=r'signal "Word" of "BIG": only little-endian signals are supported'):
        CanDatabase(path)
