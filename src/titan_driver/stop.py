"""A stop flag that signal handlers may set: no lock is taken, so a second signal cannot deadlock it.

``threading.Event.set`` takes the event's lock. A handler runs in the main thread between two bytecodes,
so a signal that lands while the main thread holds that lock (inside ``Event.wait``, or inside the first
handler's ``set`` when SIGTERM from a parent and SIGTERM from PR_SET_PDEATHSIG come together) waits for
itself forever: the CAN hub of ``titan demo`` hung so in one closing of three
(tests/apps/test_demo_e2e.py). :class:`StopFlag` sets a plain attribute and writes a byte to a pipe, both
safe in a handler; ``wait`` sleeps on the pipe.

:func:`die_with_parent` is the other way a station's child learns to stop. It lives here, below the transport,
so that a child that has no bus (the telemetry side) does not import python-can for it: an import that costs
0.15 s here and 10-20 s in the emulated HIL VM, which starts a process about a hundred times slower.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import sys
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


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux PR_SET_PDEATHSIG).

    True if set. Children of a station call it first thing, so that a killed parent never leaves them behind.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        if libc.prctl(pr_set_pdeathsig, sig, 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    # the parent may have died before prctl: then we are already orphaned
    return os.getppid() != 1
