"""Writing a session: candump ``.log`` for raw CAN, MCAP for telemetry, rotated in segments, within a disk budget.

A segment is a ``.log`` + ``.mcap`` pair with one stem (``titan-<arm>-<UTC time>``). Both are flushed to
the operating system at least every ``flush_interval`` (the MCAP writer closes its chunk at each flush), so
a ``kill -9`` of the recorder loses at most that much: the OS already holds everything written before.
"""

from __future__ import annotations

import datetime as dt
import io
import logging
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
from mcap.writer import CompressionType, Writer

from titan_driver.apps.recorder.schemas import schema_bytes, topic_of

log = logging.getLogger(__name__)

CHUNK_SIZE = 256 * 1024
"""Upper bound of an MCAP chunk (bytes); the flush interval usually closes chunks well before."""


def stamp_name(t: float) -> str:
    """UTC time for file names: ``20261215T021530.123Z``."""
    d = dt.datetime.fromtimestamp(t, tz=dt.UTC)
    return d.strftime("%Y%m%dT%H%M%S.") + f"{d.microsecond // 1000:03d}Z"


def candump_channel(channel: object) -> str:
    """candump channel names are [A-Za-z0-9]+; python-can's virtual channels may hold other characters."""
    text = re.sub(r"[^A-Za-z0-9]", "", str(channel if channel is not None else "can0"))
    return text or "can0"


class McapFile:
    """One MCAP file; channels (one per topic key) and their JSON schemas registered on first use."""

    def __init__(self, path: Path, metadata: dict[str, str] | None = None) -> None:
        self.path = path
        self._file = path.open("wb")
        self.writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="titan-recorder")
        if metadata:
            self.writer.add_metadata("titan", metadata)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.messages = 0

    def channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
            topic = topic_of(key)
            sid = self._schemas.get(topic)
            if sid is None:
                sid = self.writer.register_schema(f"titan.{topic}", "jsonschema", schema_bytes(topic))
                self._schemas[topic] = sid
            cid = self.writer.register_channel(key, "json", sid)
            self._channels[key] = cid
        return cid

    def add(self, key: str, data: bytes, log_ns: int, publish_ns: int) -> None:
        self.writer.add_message(self.channel(key), log_ns, data, publish_ns, sequence=self.messages & 0xFFFFFFFF)
        self.messages += 1

    def flush(self) -> None:
        self.writer.flush()

    def size(self) -> int:
        return self._file.tell()

    def close(self) -> None:
        self.writer.finish()
        self._file.close()


class CanLogFile:
    """A candump ``-L`` log through python-can's :class:`can.CanutilsLogWriter` (cantools and can-utils read it)."""

    def __init__(self, path: Path, channel: str) -> None:
        self.path = path
        self._file = path.open("w", buffering=io.DEFAULT_BUFFER_SIZE)
        self.writer = can.CanutilsLogWriter(self._file, channel=channel)
        self.channel = channel
        self.frames = 0

    def add(self, msg: can.Message) -> None:
        msg.channel = self.channel
        self.writer.on_message_received(msg)
        self.frames += 1

    def flush(self) -> None:
        self._file.flush()

    def size(self) -> int:
        return self._file.tell()

    def close(self) -> None:
        self._file.close()


@dataclass
class Telemetry:
    """One telemetry message: its zenoh key, payload, receipt time and the driver's stamp (ns since the epoch)."""

    key: str
    data: bytes
    log_ns: int
    publish_ns: int


class SessionWriter:
    """Rotates segments by size and duration and keeps the directory within its disk budget (oldest go)."""

    def __init__(
        self,
        directory: Path,
        arm: str,
        *,
        rotate_size: int,
        rotate_duration: float,
        budget: int,
        can_channel: str = "can0",
        metadata: dict[str, str] | None = None,
    ) -> None:
        self.directory = directory
        self.arm = arm
        self.rotate_size = rotate_size
        self.rotate_duration = rotate_duration
        self.budget = budget
        self.can_channel = candump_channel(can_channel)
        self.metadata = metadata or {}
        directory.mkdir(parents=True, exist_ok=True)
        self.mcap: McapFile | None = None
        self.canlog: CanLogFile | None = None
        self.opened_at = 0.0
        self.segments: list[Path] = []
        self.deleted: list[Path] = []
        self.sticky: dict[str, Telemetry] = {}
        """Latest message of keys that each segment repeats at its start (the configuration)."""
        self.bytes_written = 0
        self.frames = 0
        self.messages = 0
        self._open()

    def _open(self) -> None:
        now = time.time()
        stem = f"titan-{self.arm}-{stamp_name(now)}"
        n = 1
        while (self.directory / f"{stem}.mcap").exists():
            n += 1
            stem = f"titan-{self.arm}-{stamp_name(now)}-{n}"
        self.mcap = McapFile(self.directory / f"{stem}.mcap", {**self.metadata, "arm": self.arm})
        self.canlog = CanLogFile(self.directory / f"{stem}.log", self.can_channel)
        self.opened_at = time.monotonic()
        self.segments.append(self.directory / stem)
        for item in self.sticky.values():
            self.mcap.add(item.key, item.data, item.log_ns, item.publish_ns)

    def _close_segment(self) -> None:
        if self.mcap is not None and self.canlog is not None:
            self.bytes_written += self.mcap.size() + self.canlog.size()
            self.mcap.close()
            self.canlog.close()
        self.mcap = self.canlog = None

    def add_frame(self, msg: can.Message) -> None:
        assert self.canlog is not None
        self.canlog.add(msg)
        self.frames += 1

    def add_telemetry(self, item: Telemetry, sticky: bool = False) -> None:
        assert self.mcap is not None
        if sticky:
            self.sticky[item.key] = item
        self.mcap.add(item.key, item.data, item.log_ns, item.publish_ns)
        self.messages += 1

    def size(self) -> int:
        return (self.mcap.size() if self.mcap else 0) + (self.canlog.size() if self.canlog else 0)

    def flush(self) -> None:
        """Flush both files to the OS; rotate and enforce the budget when due."""
        assert self.mcap is not None and self.canlog is not None
        self.mcap.flush()
        self.canlog.flush()
        if self.size() >= self.rotate_size or time.monotonic() - self.opened_at >= self.rotate_duration:
            self._close_segment()
            self._open()
            self.enforce_budget()

    def enforce_budget(self) -> None:
        current = self.segments[-1].name if self.segments else None
        self.deleted += enforce_budget(self.directory, f"titan-{self.arm}-", self.budget, keep=current)

    def close(self) -> None:
        self._close_segment()

    @property
    def total_bytes(self) -> int:
        return self.bytes_written + self.size()


def enforce_budget(directory: Path, prefix: str, budget: int, keep: str | None = None) -> list[Path]:
    """Delete the oldest files (by name: the UTC time) of ``prefix*`` until they fit ``budget`` bytes."""
    stems: dict[str, list[Path]] = {}
    for path in directory.glob(f"{prefix}*"):
        if path.suffix in (".mcap", ".log") and path.is_file():
            stems.setdefault(path.stem, []).append(path)
    total = sum(p.stat().st_size for paths in stems.values() for p in paths)
    deleted: list[Path] = []
    for stem in sorted(stems):
        if total <= budget:
            break
        if stem == keep:
            continue
        for path in stems[stem]:
            total -= path.stat().st_size
            path.unlink()
            deleted.append(path)
        log.info("recorder: disk budget %d B: deleted %s", budget, stem)
    return deleted


def describe_config(config: Any) -> dict[str, str]:
    """A few fields of the configuration as MCAP metadata (strings only)."""
    return {"rate_hz": str(config.control.rate), "approach": str(config.control.approach)}
