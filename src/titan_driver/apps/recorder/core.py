"""The recorder's engine: takes CAN frames and telemetry from any thread, writes on its own thread.

Callers (a python-can listener thread, zenoh callbacks) only put on a queue: never a file operation.
The writer thread feeds the black box always, and the session files when recording is on.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from titan_driver.apps.recorder.blackbox import BlackBox
from titan_driver.apps.recorder.files import SessionWriter, Telemetry

log = logging.getLogger(__name__)

_STOP = object()


def stamp_ns(payload: dict[str, Any]) -> int | None:
    """The driver's stamp of a payload (``header.stamp`` or an event's ``stamp``), ns since the epoch."""
    stamp = payload.get("header", {}).get("stamp") if isinstance(payload.get("header"), dict) else None
    if stamp is None:
        stamp = payload.get("stamp")
    if isinstance(stamp, dict) and "sec" in stamp:
        return int(stamp["sec"]) * 1_000_000_000 + int(stamp.get("nanosec", 0))
    return None


class Recorder:
    """Black box always; session files in ``directory`` when given."""

    def __init__(
        self,
        record: Any,
        arm: str,
        *,
        directory: Path | None,
        can_channel: str = "can0",
        metadata: dict[str, str] | None = None,
        on_incident: Callable[[Path, str], None] | None = None,
        black_box: bool = True,
    ) -> None:
        self.settings = record
        self.arm = arm
        self.queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.session = (
            SessionWriter(
                directory,
                arm,
                rotate_size=int(record.rotate_size),
                rotate_duration=float(record.rotate_duration),
                budget=int(record.budget),
                can_channel=can_channel,
                metadata=metadata,
            )
            if directory is not None
            else None
        )
        self.black_box = (
            BlackBox(
                Path(record.incident_directory),
                arm,
                window=float(record.black_box_window),
                after=float(record.black_box_after),
                budget=int(record.incident_budget),
                triggers=tuple(record.incident_triggers),
            )
            if black_box
            else None
        )
        self.on_incident = on_incident
        self.flush_interval = float(record.flush_interval)
        self.frames = 0
        self.messages = 0
        self.bad_payloads = 0
        self.incidents: list[Path] = []
        self.error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._last_arrival = time.monotonic()

    # --- any thread ------------------------------------------------------------------------------
    def frame(self, msg: can.Message) -> None:
        self.queue.put(msg)

    def telemetry(self, key: str, data: bytes, log_ns: int | None = None) -> None:
        self.queue.put((key, data, time.time_ns() if log_ns is None else log_ns))

    # --- life cycle ----------------------------------------------------------------------------
    def start(self) -> Recorder:
        self._thread = threading.Thread(target=self._run, name="titan-recorder", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        if self._thread is not None:
            self.queue.put(_STOP)
            self._thread.join(timeout=30)
            self._thread = None
        else:
            self._drain()
            self._finish()

    # --- the writer thread -----------------------------------------------------------------------
    def _run(self) -> None:
        try:
            next_flush = time.monotonic() + self.flush_interval
            while True:
                timeout = max(0.0, next_flush - time.monotonic())
                try:
                    item = self.queue.get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    self._handle(item)
                    if not self._drain(limit=5000):
                        break
                if time.monotonic() >= next_flush:
                    self._flush()
                    next_flush = time.monotonic() + self.flush_interval
        except BaseException as exc:  # a full disk: say so, do not take the process down silently
            self.error = exc
            log.exception("recorder: writing failed")
        finally:
            self._finish()

    def _drain(self, limit: int | None = None) -> bool:
        """Handle what is queued (at most ``limit``); False when the stop marker was met."""
        n = 0
        while limit is None or n < limit:
            try:
                item = self.queue.get_nowait()
            except queue.Empty:
                return True
            if item is _STOP:
                return False
            self._handle(item)
            n += 1
        return True

    def _handle(self, item: Any) -> None:
        self._last_arrival = time.monotonic()
        if isinstance(item, can.Message):
            self.frames += 1
            if self.session is not None:
                self.session.add_frame(item)
            if self.black_box is not None:
                self.black_box.add(item.timestamp, item)
            return
        key, data, log_ns = item
        try:
            payload = json.loads(data)
        except ValueError:
            self.bad_payloads += 1
            return
        publish_ns = stamp_ns(payload) if isinstance(payload, dict) else None
        msg = Telemetry(key, data, log_ns, publish_ns if publish_ns is not None else log_ns)
        self.messages += 1
        if self.session is not None:
            self.session.add_telemetry(msg, sticky=key.endswith("/config"))
        if self.black_box is not None:
            t = log_ns * 1e-9
            self.black_box.add(t, msg)
            if key.endswith("/events") and isinstance(payload, dict):
                self.black_box.event(t, payload)
            elif key.endswith("/status") and isinstance(payload, dict):
                self.black_box.status(payload)
            if self.black_box.due():
                self._write_incident()

    def _write_incident(self) -> None:
        assert self.black_box is not None
        cause = self.black_box.pending.cause if self.black_box.pending else "unknown"
        path = self.black_box.write()
        if path is None:
            return
        self.incidents.append(path)
        note = json.dumps({"kind": "incident", "cause": cause, "file": str(path)}).encode()
        if self.session is not None:
            now = time.time_ns()
            self.session.add_telemetry(Telemetry(f"titan/{self.arm}/recorder", note, now, now))
        if self.on_incident is not None:
            try:
                self.on_incident(path, cause)
            except Exception:
                log.exception("recorder: incident callback failed")

    def _flush(self) -> None:
        if self.session is not None:
            self.session.flush()
        bb = self.black_box
        # data stopped coming (the driver died?): write what there is once the after-window has passed
        if bb is not None and bb.pending is not None and (bb.due() or time.monotonic() - self._last_arrival > bb.after):
            self._write_incident()

    def _finish(self) -> None:
        if self.black_box is not None and self.black_box.pending is not None:
            self._write_incident()  # what has arrived of its after-window
        if self.session is not None:
            self.session.close()
