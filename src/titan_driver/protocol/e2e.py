"""End-to-end protection of the servo processors' cyclic frames, in the manner of AUTOSAR E2E profile 1/11.

Every cyclic command and feedback frame carries an 8-bit rolling ``Counter`` and a ``CRC`` byte:
CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF) over the 16-bit data ID of the
message (low byte, then high byte) followed by every payload byte except the CRC byte. The data ID is
the frame's CAN ID, so that a frame copied onto another ID (another node, another function) fails the
check although its payload is intact. CRC and counter are ordinary DBC signals: cantools decodes them.

What it protects against: corruption the CAN CRC misses (controllers, gateways, software on either
end), frames on the wrong ID, random or babbling traffic (1 in 256 random payloads passes the CRC), and
repeated or stale frames (the counter). What it does not: a sender that knows this (public) scheme can
compute valid frames; :class:`ReceiveGate` then makes such frames either conflict with the genuine
sequence or stand out as a second sequence, and plausibility checks limit what one frame can change.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Sequence

CRC_POLY = 0x1D
CRC_INIT = 0xFF
CRC_XOROUT = 0xFF
COUNTER_MODULO = 256


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


CRC_TABLE = _table()
_CRC_BYTES = tuple(bytes((b,)) for b in range(256))


def crc8_j1850(data: bytes | bytearray, init: int = CRC_INIT, xorout: int = CRC_XOROUT) -> int:
    """CRC-8 SAE J1850 of ``data`` (check value of b"123456789": 0x4B)."""
    crc = init
    table = CRC_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ xorout


def data_id_state(data_id: int) -> int:
    """The CRC register after the data ID's two bytes (low, high): precomputed once per CAN ID."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"an E2E data ID is 16 bits, got {data_id}")
    return crc8_j1850(bytes((data_id & 0xFF, data_id >> 8)), xorout=0)


class E2EProtector:
    """Computes and checks the CRC byte of one message (one CAN ID); the CRC byte is at ``crc_index``."""

    __slots__ = ("_state", "crc_index", "data_id", "length")

    def __init__(self, data_id: int, length: int, crc_index: int) -> None:
        if not 0 <= crc_index < length:
            raise ValueError(f"CRC byte {crc_index} is outside a {length}-byte payload")
        self.data_id = data_id
        self.length = length
        self.crc_index = crc_index
        self._state = data_id_state(data_id)

    def crc(self, payload: bytes | bytearray) -> int:
        crc = self._state
        table = CRC_TABLE
        i = self.crc_index
        for b in payload[:i]:
            crc = table[crc ^ b]
        if i + 1 < len(payload):  # the CRC byte is usually the last: no empty slice then
            for b in payload[i + 1 :]:
                crc = table[crc ^ b]
        return crc ^ CRC_XOROUT

    def protect(self, payload: bytes) -> bytes:
        """``payload`` with its CRC byte filled in."""
        i = self.crc_index
        crc = _CRC_BYTES[self.crc(payload)]
        if i + 1 == len(payload):
            return bytes(payload[:i]) + crc
        return bytes(payload[:i]) + crc + bytes(payload[i + 1 :])

    def valid(self, payload: bytes | bytearray) -> bool:
        return len(payload) == self.length and payload[self.crc_index] == self.crc(payload)


class Verdict(enum.Enum):
    """What :meth:`ReceiveGate.classify` makes of a CRC-valid frame's counter."""

    NEXT = "next"  # 1..window ahead of the last accepted: use it if plausible, then commit()
    REPEAT = "repeat"  # the last accepted counter and payload again: dropped (counter)
    CONFLICT = "conflict"  # the last accepted counter with another payload: someone else sends (suspicious)
    OUT_OF_SEQUENCE = "out of sequence"  # too far ahead or behind: dropped (counter)
    ARMING = "arming"  # the gate is not armed: the frame counts towards re-arming only


# The verdicts as module names: an enum member read through its class costs a metaclass attribute lookup
# (about 1 us on the control host), and classify() returns one per frame received.
_NEXT = Verdict.NEXT
_REPEAT = Verdict.REPEAT
_CONFLICT = Verdict.CONFLICT
_OUT_OF_SEQUENCE = Verdict.OUT_OF_SEQUENCE
_ARMING = Verdict.ARMING

Consistency = Callable[[Sequence[float], Sequence[float], int, float], bool]
"""(previous values, values, frames apart, seconds apart) -> whether the change is physically possible."""


class _Candidate:
    __slots__ = ("length", "next", "stamp", "values")

    def __init__(self, counter: int, values: Sequence[float], stamp: float, modulo: int) -> None:
        self.next = (counter + 1) % modulo
        self.values = tuple(values)
        self.stamp = stamp
        self.length = 1


class ReceiveGate:
    """Counter gate of one cyclic frame type; it never re-synchronises on rejected frames.

    Armed, it accepts a frame only if its counter is 1..``window`` ahead of the last *accepted* one
    (``window - 1`` lost frames are tolerated) and the caller found its values plausible. A frame
    repeating the last accepted counter with a different payload is a conflict. Frames out of the
    window never move the gate: a forger cannot pull it onto its own sequence.

    Unarmed (at start, after a reset, or when nothing was accepted for ``loss_after`` seconds), the
    gate re-arms on ``arm_frames`` consecutive frames (counter +1 each) whose values are consistent
    with each other (the caller's plausibility test between neighbours). Several candidate sequences
    are followed at once, so stray frames interleaved with the genuine ones do not stop it arming.
    While armed and live, a second sequence reaching ``arm_frames`` is reported (``competing``).
    """

    MAX_CANDIDATES = 4

    def __init__(
        self, *, window: int = 3, arm_frames: int = 3, loss_after: float, modulo: int = COUNTER_MODULO
    ) -> None:
        if not 1 <= window < modulo // 2 or arm_frames < 1 or loss_after <= 0:
            raise ValueError(
                f"gate needs 1 <= window < modulo / 2, arm_frames >= 1, loss_after > 0 "
                f"(got {window}, {arm_frames}, {loss_after})"
            )
        self.modulo = modulo
        self.window = window
        self.arm_frames = arm_frames
        self.loss_after = loss_after
        self.last_counter: int | None = None
        self.last_payload: bytes = b""
        self.last_values: tuple[float, ...] = ()
        self.last_stamp = 0.0
        self._candidates: list[_Candidate] = []
        self.accepted = 0
        self.rearmed = 0
        self.competing = False

    @property
    def armed(self) -> bool:
        return self.last_counter is not None

    def reset(self) -> None:
        self.last_counter = None
        self._candidates.clear()

    def classify(self, counter: int, payload: bytes, now: float) -> Verdict:
        last = self.last_counter
        if last is not None and now - self.last_stamp > self.loss_after:
            self.reset()  # lost: whatever comes next must prove itself over several frames
            last = None
        if last is None:
            return _ARMING
        ahead = (counter - last) % self.modulo
        if ahead == 0:
            return _REPEAT if payload == self.last_payload else _CONFLICT
        if ahead <= self.window:
            return _NEXT
        return _OUT_OF_SEQUENCE

    def elapsed_frames(self, counter: int) -> int:
        """Frames since the last accepted one (1 = the very next)."""
        return (counter - (self.last_counter or 0)) % self.modulo

    def commit(self, counter: int, payload: bytes, values: Sequence[float], now: float) -> None:
        """Take a NEXT frame that passed the caller's plausibility checks."""
        self.last_counter = counter
        self.last_payload = payload
        self.last_values = tuple(values)
        self.last_stamp = now
        self.accepted += 1

    def offer(self, counter: int, payload: bytes, values: Sequence[float], now: float, consistent: Consistency) -> bool:
        """Count an ARMING (or out-of-sequence) frame towards a candidate sequence; True once armed on it.

        ``consistent(previous_values, values, frames, elapsed)`` is the caller's plausibility test
        between two neighbours of a sequence. When the gate is armed the frame is only tracked: a
        sequence that reaches ``arm_frames`` then returns False and sets :attr:`competing`.
        """
        self.competing = False
        chosen = None
        for cand in self._candidates:
            if cand.next == counter and consistent(cand.values, values, 1, now - cand.stamp):
                chosen = cand
                break
        if chosen is None:
            chosen = _Candidate(counter, values, now, self.modulo)
            self._candidates.append(chosen)
            del self._candidates[: -self.MAX_CANDIDATES]
        else:
            chosen.next = (counter + 1) % self.modulo
            chosen.values = tuple(values)
            chosen.stamp = now
            chosen.length += 1
        if chosen.length < self.arm_frames:
            return False
        self._candidates.clear()
        if self.armed:
            self.competing = True
            return False
        self.commit(counter, payload, values, now)
        self.rearmed += 1
        return True
