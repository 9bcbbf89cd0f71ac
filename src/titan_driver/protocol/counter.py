"""Rolling counters carried in every cyclic command and feedback frame (8 bits; the receive gate is
``protocol/e2e.py``'s ReceiveGate)."""

from __future__ import annotations


class RollingCounter:
    """Produces 0, 1, ..., 2**bits - 1, 0, ... for outgoing frames."""

    __slots__ = ("_mask", "_value")

    def __init__(self, bits: int = 8) -> None:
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
