"""An optional timing trace of the bus messages of every process of a station: where a cycle's time goes.

Set ``TITAN_BUS_TRACE=DIR`` and each process that uses the unix hub (the driver, the simulator, a logger) records
each hub message it sends or receives, and each time it starts to wait for one; the hub records each message it
relays, when it took it in and when it had handed it on. All on CLOCK_MONOTONIC, one clock for the whole
machine, so the records of the processes line up. At exit each process writes ``DIR/<pid>.json``:
``{"argv": [...], "events": [[t, kind, can_id, frames, extra], ...]}`` (see :data:`KINDS`).
``python -m benchmarks bus_trace`` runs a station so and prints the parts of its cycles.

Unset (the default), nothing is recorded: each message costs one test of a module attribute.
"""

from __future__ import annotations

import atexit
import functools
import json
import logging
import os
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)

ENV = "TITAN_BUS_TRACE"
MAX_EVENTS = 1_000_000
"""Events a process keeps at most (about 60 MB of JSON); the rest of a long run is not recorded."""
KINDS = {
    "send": "a client sent a hub message (can_id: its first frame's ID, frames: how many it holds)",
    "recv": "a client took a hub message in (the same fields)",
    "wait": "a client started to wait for the next message (select)",
    "relay": "the hub took a message in at t and had handed it to every other client at extra (s)",
}

Event = tuple[float, str, int, int, float]


class BusTrace:
    """The events of this process, written to ``directory`` at exit (or by :meth:`write`)."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self.events: list[Event] = []
        self._written = False
        atexit.register(self.write)

    def add(self, kind: str, can_id: int = 0, frames: int = 0, extra: float = 0.0, at: float | None = None) -> None:
        if len(self.events) < MAX_EVENTS:
            self.events.append((time.monotonic() if at is None else at, kind, can_id, frames, extra))

    def write(self) -> Path | None:
        """Write the events once (at exit); returns the file, None if it could not be written."""
        if self._written:
            return None
        self._written = True
        path = self.directory / f"{os.getpid()}.json"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps({"argv": sys.argv, "events": self.events}))
        except OSError as exc:  # a trace is a measurement aid: its loss must not end the process with an error
            log.warning("bus trace not written to %s: %s", path, exc)
            return None
        return path


@functools.cache
def recorder() -> BusTrace | None:
    """This process's trace if ``TITAN_BUS_TRACE`` is set (one per process, made at the first call), else None."""
    directory = os.environ.get(ENV)
    return BusTrace(directory) if directory else None


def load(directory: str | os.PathLike[str]) -> list[dict[str, object]]:
    """Every process's trace in ``directory``: ``{"pid", "argv", "events"}`` each."""
    out = []
    for path in sorted(Path(directory).glob("*.json")):
        data = json.loads(path.read_text())
        out.append({"pid": int(path.stem), "argv": data["argv"], "events": [tuple(e) for e in data["events"]]})
    return out
