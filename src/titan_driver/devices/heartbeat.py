"""The driver's heartbeat consumer: python-can and canopen have no timeout for it, so we keep our own."""

from __future__ import annotations

from titan_driver.clock import Clock


class HeartbeatWatchdog:
    """Declares a node lost when no heartbeat arrived for ``timeout`` seconds of ``clock``."""

    def __init__(self, timeout: float, clock: Clock) -> None:
        self.timeout = timeout
        self.clock = clock
        self.last_seen: float | None = None
        self.lost_at: float | None = None
        self.losses = 0

    def feed(self) -> None:
        self.last_seen = self.clock.now()
        self.lost_at = None

    def check(self) -> bool:
        """True while the node is alive; the first False after a loss records when it was detected."""
        now = self.clock.now()
        if self.last_seen is None or now - self.last_seen > self.timeout:
            if self.lost_at is None and self.last_seen is not None:
                self.lost_at = now
                self.losses += 1
            return False
        return True

    def reset(self) -> None:
        self.last_seen = None
        self.lost_at = None
