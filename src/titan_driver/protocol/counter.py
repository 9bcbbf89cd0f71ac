"""Rolling counters carried in every cyclic command and feedback frame."""

from __future__ import annotations


class RollingCounter:
    """Produces 0, 1, ..., 2**bits - 1, 0, ... for outgoing frames."""

    __slots__ = ("_mask", "_value")

    def __init__(self, bits: int = 4) -> None:
        self._mask = (1 << bits) - 1
        self._value = self._mask  # so that the first next() gives 0

    def next(self) -> int:
        self._value = (self._value + 1) & self._mask
        return self._value


class CounterCheck:
    """Checks incoming counters; a jump means frames were lost or repeated."""

    __slots__ = ("_last", "_mask", "jumps")

    def __init__(self, bits: int = 4) -> None:
        self._mask = (1 << bits) - 1
        self._last: int | None = None
        self.jumps = 0

    def check(self, value: int) -> int:
        """Return how many frames were skipped (0 when in sequence); repeats count as a jump of -1."""
        last, self._last = self._last, value
        if last is None:
            return 0
        gap = (value - last - 1) & self._mask
        if gap == 0:
            return 0
        self.jumps += 1
        return -1 if gap == self._mask else gap

    def reset(self) -> None:
        self._last = None


class SequenceGate:
    """Accepts a frame only when its counter follows the last accepted one.

    A frame out of sequence is dropped; two frames in sequence re-synchronise the gate. So a stray or
    forged frame on a feedback ID cannot inject data (it would need the next counter *and* a
    follow-up), while a genuinely lost frame costs one more frame before data flows again.
    """

    __slots__ = ("_candidate", "_expected", "_mask", "accepted", "rejected")

    def __init__(self, bits: int = 4) -> None:
        self._mask = (1 << bits) - 1
        self._expected: int | None = None
        self._candidate: int | None = None
        self.accepted = 0
        self.rejected = 0

    def admit(self, counter: int) -> bool:
        if self._expected is None or counter == self._expected or counter == self._candidate:
            self._expected = (counter + 1) & self._mask
            self._candidate = None
            self.accepted += 1
            return True
        self._candidate = (counter + 1) & self._mask
        self.rejected += 1
        return False

    def reset(self) -> None:
        self._expected = None
        self._candidate = None
