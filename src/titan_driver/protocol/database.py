"""The CAN database: ``config/titan.dbc`` loaded once, its messages grouped by function.

The DBC lists every frame at the default node IDs (servo processors 1, 2 and 3, JR3 8), so that
``cantools decode`` and other tools read a candump of a default station. The code takes the layout
of each *function* (POSITION, TORQUE_CMD, JR3_FORCES, ...) and adds the configured node ID.
Messages with the ``E2EProfile`` attribute carry ``Counter`` and ``CRC`` signals (``protocol/e2e.py``);
their data ID is the ``E2EDataID`` attribute, which the DBC sets to the frame's CAN ID.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

from titan_driver.config.loader import dbc_path
from titan_driver.errors import ProtocolError
from titan_driver.protocol.codec import MessageCodec, SignalLayout
from titan_driver.protocol.e2e import E2EProtector

DEFAULT_SERVO_NODES = (1, 2, 3)
E2E_PROFILE = "CRC8_SAE_J1850_DataID16_Counter8"
DEFAULT_JR3_NODE = 8
_SERVO_SUFFIX = re.compile(r"^(?P<function>.+)_SERVO(?P<node>\d+)$")


@dataclass(frozen=True)
class FunctionLayout:
    """One function's frame: its base ID (ID minus node ID) and codec (at the default node's ID)."""

    function: str
    base_id: int
    codec: MessageCodec
    e2e_data_id_offset: int | None = None  # data ID minus CAN ID; None: not E2E protected
    crc_index: int = -1  # the CRC signal's byte
    counter_index: int = -1  # the Counter signal's position among the codec's values

    def frame_id(self, node_id: int) -> int:
        return self.base_id + node_id

    @property
    def protected(self) -> bool:
        return self.e2e_data_id_offset is not None

    def protector(self, node_id: int) -> E2EProtector:
        if self.e2e_data_id_offset is None:
            raise ProtocolError(f'message "{self.function}" is not E2E protected')
        frame_id = self.frame_id(node_id)
        return E2EProtector(frame_id + self.e2e_data_id_offset, self.codec.length, self.crc_index)


class CanDatabase:
    """The frames of Titan, by function name; see ``config/titan.dbc``."""

    def __init__(self, path: Path) -> None:
        import cantools

        self.path = path
        try:
            self.cantools_db = cantools.database.load_file(str(path))
        except Exception as exc:
            raise ProtocolError(f"{path}: cannot load the CAN database: {exc}") from exc
        self.functions: dict[str, FunctionLayout] = {}
        for message in self.cantools_db.messages:
            codec = _codec_from_cantools(message)
            match = _SERVO_SUFFIX.match(message.name)
            if match:
                function, node = match["function"], int(match["node"])
            elif message.name.startswith("JR3_"):
                function, node = message.name, DEFAULT_JR3_NODE
            else:
                function, node = message.name, 0
            if function not in self.functions:
                self.functions[function] = _layout(function, message, node, codec)

    def layout(self, function: str) -> FunctionLayout:
        try:
            return self.functions[function]
        except KeyError:
            raise ProtocolError(f'the CAN database has no message "{function}"') from None


def _layout(function: str, message: object, node: int, codec: MessageCodec) -> FunctionLayout:
    base = message.frame_id - node  # type: ignore[attr-defined]
    attributes = message.dbc.attributes if message.dbc else {}  # type: ignore[attr-defined]
    profile = attributes.get("E2EProfile")
    if profile is None or not profile.value:
        return FunctionLayout(function, base, codec)
    if profile.value != E2E_PROFILE:
        raise ProtocolError(f'message "{function}": E2E profile {profile.value!r} is not {E2E_PROFILE!r}')
    names = codec.signal_names
    if "CRC" not in names or "Counter" not in names:
        raise ProtocolError(f'message "{function}" is E2E protected but lacks a "CRC" or "Counter" signal')
    crc = codec.signals[names.index("CRC")]
    counter = codec.signals[names.index("Counter")]
    if crc.start % 8 or crc.length != 8 or counter.start % 8 or counter.length != 8:
        raise ProtocolError(f'message "{function}": CRC and Counter must each be a whole byte')
    data_id = attributes.get("E2EDataID")
    offset = (int(data_id.value) if data_id is not None else message.frame_id) - message.frame_id  # type: ignore[attr-defined]
    return FunctionLayout(function, base, codec, offset, crc.start // 8, names.index("Counter"))


def _codec_from_cantools(message: object) -> MessageCodec:
    signals = []
    for s in message.signals:  # type: ignore[attr-defined]
        if s.byte_order != "little_endian":
            raise ProtocolError(f'signal "{s.name}" of "{message.name}": only little-endian signals are supported')  # type: ignore[attr-defined]
        signals.append(
            SignalLayout(
                name=s.name,
                start=s.start,
                length=s.length,
                signed=s.is_signed,
                scale=float(s.scale),
                offset=float(s.offset),
                minimum=s.minimum,
                maximum=s.maximum,
                unit=s.unit or "",
            )
        )
    return MessageCodec(message.name, message.frame_id, message.length, signals)  # type: ignore[attr-defined]


@functools.cache
def load_database(path: Path | None = None) -> CanDatabase:
    """The shipped database (cached)."""
    return CanDatabase(path or dbc_path())
