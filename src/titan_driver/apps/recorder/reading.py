"""Reading recordings back, for replay and reports: one clear error per bad file, recovery of truncated ones.

A recording cut short by a ``kill -9`` has no MCAP footer and perhaps half a chunk or half a log line
at its end: everything up to the last complete chunk (line) is recovered, and :attr:`Recording.warning`
says what was cut. An empty, foreign or corrupted file raises :class:`RecordingError` naming the file.
"""

from __future__ import annotations

import io
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from titan_driver.apps.recorder.schemas import topic_of
from titan_driver.errors import TitanError

MCAP_MAGIC = b"\x89MCAP0\r\n"


class RecordingError(TitanError):
    """A recording that cannot be read: the message names the file and what is wrong."""


@dataclass
class Recorded:
    """One message of a recording."""

    key: str
    log_ns: int
    publish_ns: int
    data: bytes

    @property
    def topic(self) -> str:
        return topic_of(self.key)

    def payload(self) -> Any:
        return json.loads(self.data)


@dataclass
class Recording:
    path: Path
    messages: list[Recorded] = field(default_factory=list)
    schemas: dict[str, Schema] = field(default_factory=dict)
    """Channel topic -> its schema."""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True
    warning: str = ""

    @property
    def topics(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for m in self.messages:
            counts[m.key] = counts.get(m.key, 0) + 1
        return counts

    def of(self, topic: str) -> list[Recorded]:
        return [m for m in self.messages if m.topic == topic]

    @property
    def start_ns(self) -> int:
        return min((m.log_ns for m in self.messages), default=0)

    @property
    def end_ns(self) -> int:
        return max((m.log_ns for m in self.messages), default=0)

    @property
    def duration(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def arm(self) -> str:
        for meta in self.metadata.values():
            if meta.get("arm"):
                return meta["arm"]
        for key in self.topics:
            parts = key.split("/")
            if len(parts) >= 3 and parts[0] == "titan":
                return parts[1]
        return "arm0"


def _check_file(path: Path) -> bytes:
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a file")
    with path.open("rb") as f:
        head = f.read(16)
    if not head:
        raise RecordingError(f"{path}: empty file (0 bytes): nothing was recorded")
    return head


def read_mcap(path: str | Path) -> Recording:
    """Every message of an MCAP file, in file order; a truncated file is recovered (see the module doc)."""
    path = Path(path)
    head = _check_file(path)
    if not head.startswith(MCAP_MAGIC[: min(len(head), 8)]) or len(head) < 8:
        raise RecordingError(
            f"{path}: not an MCAP file (it starts with {head[:8]!r}, an MCAP file with {MCAP_MAGIC!r})"
        )
    rec = Recording(path)
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    size = path.stat().st_size
    with path.open("rb") as f:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=size)
        ended = False
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    if record.schema_id in schemas:
                        rec.schemas[record.topic] = schemas[record.schema_id]
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        raise RecordingError(
                            f"{path}: corrupted: a message on channel {record.channel_id}, never declared"
                        )
                    rec.messages.append(Recorded(ch.topic, record.log_time, record.publish_time, record.data))
                elif isinstance(record, Metadata):
                    rec.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, DataEnd | Footer):
                    ended = True
        except EndOfFile:
            pass
        except InvalidMagic as exc:
            raise RecordingError(f"{path}: corrupted: bad MCAP magic ({exc})") from None
        except RecordingError:
            raise
        except (McapError, ValueError, zlib.error, KeyError, UnicodeDecodeError, Exception) as exc:
            raise RecordingError(
                f"{path}: corrupted MCAP near byte {f.tell()} of {size}: {type(exc).__name__}: {exc}"
            ) from None
    if not ended:
        rec.complete = False
        if not rec.messages:
            raise RecordingError(f"{path}: truncated MCAP ({size} bytes) with no complete message: nothing to recover")
        rec.warning = (
            f"{path}: truncated (no MCAP footer: the recorder was killed?); recovered {len(rec.messages)} messages "
            f"up to {rec.duration:.3f} s"
        )
    return rec


@dataclass
class CanLog:
    path: Path
    frames: list[can.Message]
    complete: bool = True
    warning: str = ""


def read_canlog(path: str | Path) -> CanLog:
    """A candump ``-L`` log through python-can's reader; a cut last line is dropped and said."""
    path = Path(path)
    _check_file(path)
    raw = path.read_bytes()
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: not a candump log (byte {exc.start} is not ASCII text)") from None
    lines = text.split("\n")
    complete = True
    warning = ""
    if lines and lines[-1] != "":
        complete = False
        warning = f"{path}: truncated: the last line ({lines[-1][:40]!r}) was cut; dropped"
        lines = lines[:-1]
    frames: list[can.Message] = []
    try:
        frames = list(can.CanutilsLogReader(io.StringIO("\n".join(lines) + "\n")))
    except (ValueError, IndexError) as exc:
        for number, line in enumerate(lines, 1):  # find the line python-can refused, to name it
            try:
                list(can.CanutilsLogReader(io.StringIO(line + "\n")))
            except (ValueError, IndexError):
                raise RecordingError(f"{path}: line {number} is not a candump -L line ({line[:60]!r})") from None
        raise RecordingError(f"{path}: not a candump -L log: {exc}") from None
    if not frames:  # a foreign file without a newline looks "cut" at its one line: not a log either
        raise RecordingError(
            f"{path}: no CAN frame in the file" if complete else f"{path}: no complete candump -L line in the file"
        )
    return CanLog(path, frames, complete, warning)


def read_any(path: str | Path) -> Recording:
    """A recording for replay and reports: an ``.mcap`` (a session segment or an incident file)."""
    path = Path(path)
    if path.suffix == ".log":
        raise RecordingError(f"{path}: a CAN log; give the .mcap of the same segment (or use --to-bus)")
    return read_mcap(path)


def repair_mcap(path: str | Path, out: str | Path | None = None) -> tuple[Path, Recording]:
    """A truncated MCAP rewritten whole (summary, indexes, footer), from what :func:`read_mcap` recovers."""
    from titan_driver.apps.recorder.files import McapFile

    rec = read_mcap(path)
    target = Path(out) if out is not None else rec.path.with_name(rec.path.stem + ".repaired.mcap")
    if target.resolve() == rec.path.resolve():
        raise RecordingError(f"{target}: the repaired file must not overwrite the recording")
    meta = {k: v for d in rec.metadata.values() for k, v in d.items()}
    f = McapFile(target, {**meta, "repaired_from": rec.path.name} if meta else {"repaired_from": rec.path.name})
    for m in rec.messages:
        f.add(m.key, m.data, m.log_ns, m.publish_ns)
    f.close()
    return target, rec
