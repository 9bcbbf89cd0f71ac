"""An optional timing trace of the bus messages of every process of a station: where a cycle's time goes.

Set ``TITAN_BUS_TRACE=DIR`` and each process that uses the unix hub (the driver, the simulator, a logger) records
each hub message it sends or receives, and each time it starts to wait for one; the hub records each message it
relays, when it took it in and when it had handed it on. All on CLOCK_MONOTONIC, one clock for the whole
machine, so the records of the processes line up. At exit each process writes ``DIR/<pid>.json``:
``{"argv": [...], "events": [[t, kind, can_id, frames, extra], ...]}`` (see :data:`KINDS`).
``python -m benchmarks bus_trace`` runs a station so and prints the parts of its cycles.

Unset (the default), nothing is recorded: each message costs one test of a module attribute.

Set, the events go into typed arrays, one column per field: a tuple per event is an object the garbage collector
tracks, and the simulator's young-generation passes (0.1-0.3 ms each, some of them between a SYNC and its answer)
came more than ten times as often as without the trace, which then measured its own cost.
"""

from __future__ import annotations

import array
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
    "chunk": "the simulator advanced its physics (and prepared its next answer) from t until extra (s)",
}

Event = tuple[float, str, int, int, float]
_KIND_NAMES = tuple(KINDS)
_KIND_CODES = {name: code for code, name in enumerate(_KIND_NAMES)}


class BusTrace:
    """The events of this process, written to ``directory`` at exit (or by :meth:`write`).

    Kept in five typed arrays (time, kind, CAN ID, frames, extra): appending to them makes no object that the
    garbage collector tracks, so tracing does not bring the collector's passes into the path it measures."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self._t = array.array("d")
        self._kind = array.array("B")
        self._can_id = array.array("l")
        self._frames = array.array("l")
        self._extra = array.array("d")
        self._written = False
        atexit.register(self.write)

    def add(self, kind: str, can_id: int = 0, frames: int = 0, extra: float = 0.0, at: float | None = None) -> None:
        if len(self._t) < MAX_EVENTS:
            self._t.append(time.monotonic() if at is None else at)
            self._kind.append(_KIND_CODES[kind])
            self._can_id.append(can_id)
            self._frames.append(frames)
            self._extra.append(extra)

    @property
    def events(self) -> list[Event]:
        """The events so far, as tuples (built on demand: at exit, or by a test)."""
        names = _KIND_NAMES
        return [
            (t, names[k], c, f, e)
            for t, k, c, f, e in zip(self._t, self._kind, self._can_id, self._frames, self._extra, strict=True)
        ]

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
