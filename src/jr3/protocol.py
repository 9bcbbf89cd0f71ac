"""Frames of the jr3-mbed-firmware-can protocol (ID = op code + node ID), for both ends.

In: SYNC (0x080, broadcast), start sync (u16 LE cutoff in 0.01 Hz), start async (u16 cutoff + u32
period in us), stop, zero offsets, set filter (u16 cutoff), get state, get force / moment full scales,
reset. Out: acknowledge (byte 0: 0 ready, 1 not initialised; the 7-byte form adds 3 x u16 full
scales), forces and moments (3 x int16 LE counts + u16 frame counter), boot-up (no data).

Scaling (the firmware's convention): force [N] = counts * full_scale / 16384; moment [N m] =
counts * full_scale / (16384 * 10), the moment full scales being in units of 0.1 N m.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

from titan_driver.errors import ProtocolError
from titan_driver.protocol.ids import Jr3Op

FULL_SCALE_COUNTS = 16384
MOMENT_SCALE_DIVISOR = 10
_U16 = struct.Struct("<H")
_ASYNC = struct.Struct("<HI")
_DATA = struct.Struct("<hhhH")
_ACK_LONG = struct.Struct("<BHHH")


class Jr3State(IntEnum):
    READY = 0x00
    NOT_INITIALISED = 0x01


@dataclass(frozen=True)
class Ack:
    state: Jr3State
    full_scales: tuple[int, int, int] | None


def cutoff_to_raw(cutoff_hz: float) -> int:
    raw = round(cutoff_hz * 100)
    if not 0 <= raw <= 0xFFFF:
        raise ProtocolError(f"JR3 filter cutoff {cutoff_hz} Hz is outside 0 .. 655.35 Hz")
    return raw


class Jr3Frames:
    """Builders and parsers for JR3 node ``node_id``."""

    def __init__(self, node_id: int = 8) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"JR3 node ID must be 1..127, got {node_id}")
        self.node_id = node_id

    def id(self, op: Jr3Op) -> int:
        return int(op) + self.node_id

    # host -> sensor ------------------------------------------------------------------------
    def start_sync(self, cutoff_hz: float) -> tuple[int, bytes]:
        return self.id(Jr3Op.START_SYNC), _U16.pack(cutoff_to_raw(cutoff_hz))

    def start_async(self, cutoff_hz: float, period_s: float) -> tuple[int, bytes]:
        period_us = round(period_s * 1e6)
        if not 0 < period_us <= 0xFFFFFFFF:
            raise ProtocolError(f"JR3 async period {period_s} s is out of range")
        return self.id(Jr3Op.START_ASYNC), _ASYNC.pack(cutoff_to_raw(cutoff_hz), period_us)

    def set_filter(self, cutoff_hz: float) -> tuple[int, bytes]:
        return self.id(Jr3Op.SET_FILTER), _U16.pack(cutoff_to_raw(cutoff_hz))

    def simple(self, op: Jr3Op) -> tuple[int, bytes]:
        """stop, zero offsets, get state, get full scales, reset: no payload."""
        return self.id(op), b""

    @staticmethod
    def parse_cutoff(data: bytes) -> float:
        """The firmware reads a missing cutoff as 0 (filter off)."""
        return _U16.unpack_from(data)[0] / 100.0 if len(data) >= 2 else 0.0

    @staticmethod
    def parse_async(data: bytes) -> tuple[float, float]:
        cutoff = Jr3Frames.parse_cutoff(data)
        period_us = struct.unpack_from("<I", data, 2)[0] if len(data) >= 6 else 0
        return cutoff, period_us * 1e-6

    # sensor -> host ------------------------------------------------------------------------
    def ack(self, state: Jr3State, full_scales: tuple[int, int, int] | None = None) -> tuple[int, bytes]:
        if full_scales is None:
            return self.id(Jr3Op.ACK), bytes([int(state)])
        return self.id(Jr3Op.ACK), _ACK_LONG.pack(int(state), *full_scales)

    @staticmethod
    def parse_ack(data: bytes) -> Ack:
        if len(data) == 1:
            return Ack(_state(data[0]), None)
        if len(data) == 7:
            state, a, b, c = _ACK_LONG.unpack(data)
            return Ack(_state(state), (a, b, c))
        raise ProtocolError(f"JR3 acknowledge needs 1 or 7 bytes, got {len(data)}")

    def data(self, op: Jr3Op, counts: tuple[int, int, int], counter: int) -> tuple[int, bytes]:
        return self.id(op), _DATA.pack(*counts, counter & 0xFFFF)

    @staticmethod
    def parse_data(data: bytes) -> tuple[tuple[int, int, int], int]:
        if len(data) != 8:
            raise ProtocolError(f"JR3 force/moment data needs 8 bytes, got {len(data)}")
        a, b, c, counter = _DATA.unpack(data)
        return (a, b, c), counter

    def bootup(self) -> tuple[int, bytes]:
        return self.id(Jr3Op.BOOTUP), b""


def _state(value: int) -> Jr3State:
    try:
        return Jr3State(value)
    except ValueError:
        raise ProtocolError(f"JR3 acknowledge state {value} is neither 0 (ready) nor 1 (not initialised)") from None


def counts_to_forces(counts: tuple[int, int, int], full_scales: tuple[int, int, int]) -> tuple[float, float, float]:
    (a, b, c), (fa, fb, fc) = counts, full_scales  # written out: the per-frame call (a generator costs more)
    k = FULL_SCALE_COUNTS
    return (a * fa / k, b * fb / k, c * fc / k)


def counts_to_moments(counts: tuple[int, int, int], full_scales: tuple[int, int, int]) -> tuple[float, float, float]:
    (a, b, c), (fa, fb, fc) = counts, full_scales
    k = FULL_SCALE_COUNTS * MOMENT_SCALE_DIVISOR
    return (a * fa / k, b * fb / k, c * fc / k)
