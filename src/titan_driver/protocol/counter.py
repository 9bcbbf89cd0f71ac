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
