"""Which bus to open (--bus > configuration > python-can's own > virtual:titan) and opening it."""

from __future__ import annotations

import uuid
from pathlib import Path

import can
import pytest

from titan_driver.config.models import BusConfig
from titan_driver.errors import BusError
from titan_driver.transport.bus import BusSpec, interface_names, open_bus, parse_bus_argument, resolve_bus


@pytest.fixture(autouse=True)
def no_python_can_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No CAN_* variables, no ~/.canrc and no can.rc of the machine running the tests."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / ".canrc")])
    monkeypatch.setattr(can, "rc", {})


def test_embedded_default_is_virtual_titan() -> None:
    spec = resolve_bus(None, BusConfig())
    assert (spec.interface, spec.channel, spec.bitrate, spec.source) == (
        "virtual",
        "titan",
        1_000_000,
        "embedded default",
    )
    assert str(spec) == "virtual:titan" and spec.is_virtual
    assert resolve_bus() == spec


def test_python_can_environment_comes_before_the_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "vcan3")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    spec = resolve_bus(None, BusConfig())
    assert (spec.interface, spec.channel, spec.bitrate, spec.source) == (
        "socketcan",
        "vcan3",
        500_000,
        "python-can configuration",
    )


def test_python_can_config_file_is_read(tmp_path: Path) -> None:
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = fromfile\n")
    spec = resolve_bus(None, BusConfig())
    assert (spec.interface, spec.channel, spec.source) == ("virtual", "fromfile", "python-can configuration")


def test_configured_bus_comes_before_python_can(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "vcan3")
    spec = resolve_bus(None, BusConfig(interface="virtual", channel="bench", bitrate=500_000))
    assert (spec.interface, spec.channel, spec.bitrate, spec.source) == ("virtual", "bench", 500_000, "configuration")


def test_bus_argument_comes_first(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    spec = resolve_bus("socketcan:vcan0", BusConfig(interface="virtual", channel="bench", bitrate=250_000))
    assert (spec.interface, spec.channel, spec.bitrate, spec.source) == ("socketcan", "vcan0", 250_000, "--bus")
    assert str(spec) == "socketcan:vcan0" and not spec.is_virtual


def test_bus_argument_without_channel() -> None:
    assert parse_bus_argument("virtual") == ("virtual", None)
    assert str(BusSpec("virtual", None)) == "virtual"


@pytest.mark.parametrize("text", ["sockcan:vcan0", "vcan0", ":vcan0", "SocketCAN:can0"])
def test_bad_bus_argument_lists_interfaces(text: str) -> None:
    with pytest.raises(BusError) as info:
        resolve_bus(text, None)
    message = str(info.value)
    assert message.startswith(f"--bus {text!r}: unknown python-can interface")
    assert "expected INTERFACE:CHANNEL with INTERFACE one of" in message
    for name in ("socketcan", "virtual", "pcan", "kvaser"):
        assert name in message


def test_empty_channel() -> None:
    with pytest.raises(BusError, match=r"--bus 'socketcan:': the channel after ':' is empty"):
        resolve_bus("socketcan:")


def test_configured_interface_must_exist() -> None:
    with pytest.raises(BusError, match=r"bus.interface 'vcan' is not a python-can interface"):
        resolve_bus(None, BusConfig(interface="vcan", channel="x"))


def test_interface_names_are_sorted_python_can_names() -> None:
    names = interface_names()
    assert names == sorted(names)
    assert set(names) == set(can.interfaces.VALID_INTERFACES)


def test_open_virtual_bus_and_exchange_a_frame() -> None:
    channel = f"test-{uuid.uuid4().hex}"
    spec = BusSpec("virtual", channel)
    a = open_bus(spec)
    b = open_bus(spec)
    try:
        a.send(can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False))
        msg = b.recv(1.0)
        assert msg is not None and msg.arbitration_id == 0x181 and bytes(msg.data) == b"\x01\x02"
        assert a.recv(0.0) is None  # no own messages unless asked
    finally:
        a.shutdown()
        b.shutdown()


def test_open_virtual_bus_with_own_messages() -> None:
    bus = open_bus(BusSpec("virtual", f"test-{uuid.uuid4().hex}"), receive_own_messages=True)
    try:
        bus.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
        msg = bus.recv(1.0)
        assert msg is not None and msg.arbitration_id == 0x080
    finally:
        bus.shutdown()


def test_open_failure_says_which_bus_and_how_to_make_it() -> None:
    spec = BusSpec("socketcan", "vcan-nope9", source="--bus")
    with pytest.raises(BusError) as info:
        open_bus(spec)
    message = str(info.value)
    assert message.startswith("cannot open CAN bus socketcan:vcan-nope9 (--bus): ")
    assert "ip link add dev vcan-nope9 type vcan" in message
