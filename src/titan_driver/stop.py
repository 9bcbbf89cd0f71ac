"""A stop flag that signal handlers may set: no lock is taken, so a second signal cannot deadlock it.

``threading.Event.set`` takes the event's lock. A handler runs in the main thread between two bytecodes,
so a signal that lands while the main thread holds that lock (inside ``Event.wait``, or inside the first
handler's ``set`` when SIGTERM from a parent and SIGTERM from PR_SET_PDEATHSIG come together) waits for
itself forever: the CAN hub of ``titan demo`` hung so in one closing of three
(tests/apps/test_demo_e2e.py). :class:`StopFlag` sets a plain attribute and writes a byte to a pipe, both
safe in a handler; ``wait`` sleeps on the pipe.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
from collections.abc import Iterable


class StopFlag:
    """``is_set`` / ``set`` / ``wait`` like ``threading.Event``, safe to set from a signal handler."""

    def __init__(self) -> None:
        self._flag = False
        self._read, self._write = os.pipe()
        os.set_blocking(self._read, False)
        os.set_blocking(self._write, False)

    def is_set(self) -> bool:
        return self._flag

    def set(self) -> None:
        self._flag = True
        with contextlib.suppress(OSError):  # a full pipe: set already, and a waiter wakes on the bytes there
            os.write(self._write, b"x")

    def wait(self, timeout: float | None = None) -> bool:
        """Until set or ``timeout`` s; returns whether it is set."""
        if not self._flag:
            select.select([self._read], [], [], timeout)
        return self._flag

    def fileno(self) -> int:
        """Readable once set: for a ``select`` on more than this flag."""
        return self._read

    def on_signals(self, signals: Iterable[signal.Signals]) -> StopFlag:
        """Set this flag on each of ``signals`` (main thread only, as ``signal.signal``)."""
        for sig in signals:
            signal.signal(sig, lambda *_: self.set())
        return self
