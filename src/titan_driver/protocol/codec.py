"""A fast codec generated from the DBC's signal layouts, checked against cantools in the tests.

cantools takes tens of microseconds per frame; the control loop encodes and decodes several frames
per cycle within a 200 us budget, so each message gets a small generated function instead.
Only little-endian signals (``@1``) are used in ``config/titan.dbc``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from titan_driver.errors import ProtocolError


@dataclass(frozen=True)
class SignalLayout:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    unit: str

    @property
    def is_integer(self) -> bool:
        return self.scale == 1 and self.offset == 0


class MessageCodec:
    """Encodes and decodes one message; values are physical (scaled) in signal order."""

    def __init__(self, name: str, frame_id: int, length: int, signals: Sequence[SignalLayout]) -> None:
        self.name = name
        self.frame_id = frame_id
        self.length = length
        self.signals = tuple(signals)
        self.signal_names = tuple(s.name for s in signals)
        self.decode: Callable[[bytes | bytearray], tuple[float, ...]] = _build_decoder(self)
        self._encode = _build_encoder(self)

    def encode(self, values: Sequence[float]) -> bytes:
        """Return the payload; raise ProtocolError naming the signal when a value does not fit."""
        if len(values) != len(self.signals):
            raise ProtocolError(f'message "{self.name}" takes {len(self.signals)} values, got {len(values)}')
        return self._encode(values)

    def decode_dict(self, data: bytes | bytearray) -> dict[str, float]:
        return dict(zip(self.signal_names, self.decode(data), strict=True))

    def __repr__(self) -> str:
        return f"MessageCodec({self.name!r}, 0x{self.frame_id:03X}, length={self.length})"


def _build_decoder(codec: MessageCodec) -> Callable[[bytes | bytearray], tuple[float, ...]]:
    lines = ["def decode(data, _from=int.from_bytes):"]
    lines.append(f"    if len(data) != {codec.length}:")
    lines.append(
        f"        raise ProtocolError('message \"{codec.name}\" needs {codec.length} bytes, got %d' % len(data))"
    )
    lines.append("    raw = _from(data, 'little')")
    names = []
    for i, s in enumerate(codec.signals):
        # No shift for a signal at bit 0, no mask for one that ends at the top bit (the length is checked).
        bits = f"(raw >> {s.start})" if s.start else "raw"
        if s.start + s.length < 8 * codec.length:
            bits = f"{bits} & {(1 << s.length) - 1}"
        lines.append(f"    v{i} = {bits}")
        if s.signed:
            lines.append(f"    if v{i} & {1 << (s.length - 1)}: v{i} -= {1 << s.length}")
        if s.is_integer:
            names.append(f"v{i}")
        elif s.offset == 0:
            names.append(f"v{i} * {s.scale!r}")
        else:
            names.append(f"v{i} * {s.scale!r} + {s.offset!r}")
    lines.append(f"    return ({', '.join(names)}{',' if len(names) == 1 else ''})")
    namespace: dict[str, object] = {"ProtocolError": ProtocolError}
    exec("\n".join(lines), namespace)
    return namespace["decode"]  # type: ignore[return-value]


def _build_encoder(codec: MessageCodec) -> Callable[[Sequence[float]], bytes]:
    """The encoder of ``codec``: it takes exactly one value per signal (``encode`` checks the count)."""
    lines = ["def encode(values, _round=round, _isfinite=isfinite):"]
    if not codec.signals:
        lines.append(f"    return bytes({codec.length})")
    else:
        lines.append(f"    {', '.join(f'x{i}' for i in range(len(codec.signals)))}, = values")
    terms = []
    for i, s in enumerate(codec.signals):
        lo = -(1 << (s.length - 1)) if s.signed else 0
        hi = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
        x, n = f"x{i}", f"n{i}"
        lines.append(f"    if not _isfinite({x}):")
        lines.append(f'        raise ProtocolError(\'signal "{s.name}" of "{codec.name}": %r is not finite\' % ({x},))')
        if s.is_integer:
            lines.append(f"    {n} = _round({x})")
        elif s.offset == 0:
            lines.append(f"    {n} = _round({x} / {s.scale!r})")
        else:
            lines.append(f"    {n} = _round(({x} - {s.offset!r}) / {s.scale!r})")
        lines.append(f"    if {n} < {lo} or {n} > {hi}:")
        lines.append(
            f'        raise ProtocolError(\'signal "{s.name}" of "{codec.name}": %r is out of range '
            f"[{lo * s.scale + s.offset!r}, {hi * s.scale + s.offset!r}] {s.unit}' % ({x},))"
        )
        # In range, an unsigned value is its own bit pattern; a signed one is masked to two's complement.
        bits = f"({n} & {(1 << s.length) - 1})" if s.signed else n
        terms.append(f"({bits} << {s.start})" if s.start else bits)
    if terms:
        lines.append(f"    return ({' | '.join(terms)}).to_bytes({codec.length}, 'little')")
    namespace: dict[str, object] = {"ProtocolError": ProtocolError, "isfinite": math.isfinite}
    exec("\n".join(lines), namespace)
    return namespace["encode"]  # type: ignore[return-value]
