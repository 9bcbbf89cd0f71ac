"""The CAN database: ``config/titan.dbc`` loaded once, its messages grouped by function.

The DBC lists every frame at the default node IDs (servo processors 1 and 2, JR3 8), so that
``cantools decode`` and other tools read a candump of a default station. The code takes the layout
of each *function* (POSITION, TORQUE_CMD, JR3_FORCES, ...) and adds the configured node ID.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

from titan_driver.config.loader import dbc_path
from titan_driver.errors import ProtocolError
from titan_driver.protocol.codec import MessageCodec, SignalLayout

DEFAULT_SERVO_NODES = (1, 2)
DEFAULT_JR3_NODE = 8
_SERVO_SUFFIX = re.compile(r"^(?P<function>.+)_SERVO(?P<node>\d+)$")


@dataclass(frozen=True)
class FunctionLayout:
    """One function's frame: its base ID (ID minus node ID) and codec (at the default node's ID)."""

    function: str
    base_id: int
    codec: MessageCodec

    def frame_id(self, node_id: int) -> int:
        return self.base_id + node_id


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
                self.functions[function] = FunctionLayout(function, message.frame_id - node, codec)

    def layout(self, function: str) -> FunctionLayout:
        try:
            return self.functions[function]
        except KeyError:
            raise ProtocolError(f'the CAN database has no message "{function}"') from None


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
