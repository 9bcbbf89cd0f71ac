"""The channel between the control loop's process and its telemetry side: framed messages on two pipes.

Loop -> side (one pipe): ``Q`` a cycle's measured joints, as soon as its feedback is read (:data:`JOINTS_BODY`),
``S`` the whole cycle's numbers at its end (a fixed :data:`CYCLE` struct, ~350 bytes), ``X`` the
slowly changing text state (mode, nodes, faults, pickled, sent only when it changed), ``E`` an event,
``C`` the start-up message (configuration and settings), ``R``/``W`` the status (in ``P`` parts
before its ``R`` when it is larger than one write: :func:`report_frames`) and JR3 readings for the driver's
``--report`` file (the side encodes and writes it: 1.4 ms of JSON per report is not
the loop's business; the readings packed, :data:`WRENCH_READING`). Side -> loop (the other pipe): ``K`` an operator
command (a :mod:`titan_driver.wire.commands` object, already parsed and validated by the side).

Each message is one ``os.write`` of at most ``PIPE_BUF`` bytes, so on the loop's non-blocking end a
write either goes in whole or fails at once (the message is then dropped and counted): the loop never
waits for its telemetry side, and the side never sees half a message.
"""

from __future__ import annotations

import json
import os
import pickle
import select
import struct
from collections.abc import Iterator
from typing import Any

HEADER = struct.Struct("<IB")
"""Length of the body, then the kind (one byte)."""
PIPE_BUF = select.PIPE_BUF
CYCLE = struct.Struct("<d q 6d 6d 6d 6d 3d 3d 6d 6d B d q d d ? 3d 3d")
"""stamp (wall s of the cycle's SYNC), cycle number, q, qd, effort, q_command (rad, rad/s, N m, rad),
force (N), torque (N m) with the tool's weight and the tare removed, fma threshold and value, fma tripped
bits, loop rate (Hz), deadline misses, worst cycle (s), bus load (0..1), have_wrench, raw JR3 force (N) and
torque (N m)."""

SNAPSHOT, TEXT, EVENT, CONFIG, COMMAND = b"S"[0], b"X"[0], b"E"[0], b"C"[0], b"K"[0]
REPORT, WRENCH, REJECTED = b"R"[0], b"W"[0], b"J"[0]
"""The driver's status for its ``--report`` file, and JR3 readings for it (the side writes the JSON)."""
REPORT_PART = b"P"[0]
"""A part of a status larger than one atomic write; the ``R`` message that follows holds its last part."""
JOINTS = b"Q"[0]
"""The measured joints of a cycle the decimation picked, sent as soon as the feedback is read (before the
control computation); its ``S`` message follows at the end of the cycle with the same stamp."""
JOINTS_BODY = struct.Struct("<d 6d 6d 6d")
"""stamp (wall s of the cycle's SYNC), q (rad), qd (rad/s, measured or zero), effort (N m): the first fields of
:data:`CYCLE` but the cycle number."""
REPORT_HEAD = struct.Struct("<IH")
"""Each report part begins with the report's number and how many parts it has."""
REPORT_CHUNK = PIPE_BUF - HEADER.size - REPORT_HEAD.size


WRENCH_READING = struct.Struct("<dq3d3d")
"""A JR3 reading for the ``--report``: stamp (driver s), the sensor's counter, force (N), torque (N m). Packed in
the cycle it arrived in, sent with the next report in ``W`` messages of :data:`WRENCH_PER_MESSAGE`: a dict per
reading, pickled at report time, took 0.3 ms of the loop per report at 1 kHz (250 readings)."""
WRENCH_PER_MESSAGE = (PIPE_BUF - HEADER.size) // WRENCH_READING.size
WRENCH_KEPT = 200
"""The readings a ``--report`` lists (the latest)."""


def pack_wrench(stamp: float, counter: int, force: Any, torque: Any) -> bytes:
    return WRENCH_READING.pack(stamp, counter, *force, *torque)


def wrench_frames(readings: Any) -> list[bytes]:
    """Packed readings (:func:`pack_wrench`) as ``W`` messages, each one atomic write."""
    readings = list(readings)
    return [
        frame(WRENCH, b"".join(readings[i : i + WRENCH_PER_MESSAGE]))
        for i in range(0, len(readings), WRENCH_PER_MESSAGE)
    ]


def wrench_readings(body: bytes) -> list[dict[str, Any]]:
    """The readings of a ``W`` message (or of joined :func:`pack_wrench` bytes) as the report lists them."""
    return [
        {"stamp": round(v[0], 6), "counter": v[1], "force": list(v[2:5]), "torque": list(v[5:8])}
        for v in WRENCH_READING.iter_unpack(body)
    ]


def frame(kind: int, body: bytes) -> bytes:
    return HEADER.pack(len(body), kind) + body


def frame_object(kind: int, obj: Any) -> bytes:
    return frame(kind, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def report_frames(status: Any, number: int) -> list[bytes]:
    """The status as ``P`` ... ``P`` ``R`` messages, each at most :data:`PIPE_BUF` bytes (one atomic write).

    A status that grew past one write (at 1 kHz its lateness bins took it to 4.4 kB) was written as JSON by
    the loop itself, a missed period each time; parts keep that in the side."""
    data = pickle.dumps(status, protocol=pickle.HIGHEST_PROTOCOL)
    chunks = [data[i : i + REPORT_CHUNK] for i in range(0, len(data), REPORT_CHUNK)] or [b""]
    head = REPORT_HEAD.pack(number & 0xFFFFFFFF, len(chunks))
    return [frame(REPORT_PART, head + c) for c in chunks[:-1]] + [frame(REPORT, head + chunks[-1])]


class ReportAssembler:
    """The side's end of :func:`report_frames`: a report is whole only with all its parts, in order."""

    def __init__(self) -> None:
        self._number: int | None = None
        self._parts: list[bytes] = []
        self.incomplete = 0
        """Reports dropped because a part was missing (a part the loop could not write: the side was behind)."""

    def feed(self, kind: int, body: bytes) -> Any | None:
        """A ``P`` or ``R`` message; the status once its ``R`` completes it, else None."""
        number, total = REPORT_HEAD.unpack_from(body)
        chunk = body[REPORT_HEAD.size :]
        if number != self._number:
            if self._parts:
                self.incomplete += 1
            self._number, self._parts = number, []
        self._parts.append(chunk)
        if kind != REPORT:
            return None
        parts, self._number, self._parts = self._parts, None, []
        if len(parts) != total:
            self.incomplete += 1
            return None
        return pickle.loads(b"".join(parts))


def write_report_file(path: str | os.PathLike[str], status: dict[str, Any]) -> None:
    """The ``--report`` JSON, by whichever end writes it (the side; the loop only at exit or without a side).

    Atomically: a reader never sees half a file. One line, by json's C encoder (``json.dump`` and any
    ``indent`` take the pure-Python one, several times slower)."""
    tmp = f"{os.fspath(path)}.tmp"
    text = json.dumps(status)
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_all(fd: int, data: bytes) -> None:
    """Blocking write of a whole buffer (start-up only: the configuration can exceed PIPE_BUF)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


class Reader:
    """Splits a byte stream into (kind, body) messages; :meth:`feed` what ``os.read`` returned."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> Iterator[tuple[int, bytes]]:
        buf = self._buf
        buf += data
        start = 0
        size = HEADER.size
        while len(buf) - start >= size:
            length, kind = HEADER.unpack_from(buf, start)
            end = start + size + length
            if end > len(buf):
                break
            yield kind, bytes(buf[start + size : end])
            start = end
        del buf[:start]
