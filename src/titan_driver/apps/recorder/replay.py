"""``titan replay``: a recording served on zenoh as a live driver would, read-only; or its raw CAN onto a bus.

Same keys, same payloads, the driver's liveliness token and the config queryable, so ``titan console``
and ``titan monitor`` show it. Status payloads carry a ``replay`` object (file, time in the recording,
speed, paused) so the console can say that it is a replay. Every command put on ``cmd/**`` is refused
with a ``command_rejected`` event; ``titan/<arm>/replay/control`` takes pause, speed and seek.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
import zenoh

from titan_driver.apps.recorder.reading import Recording
from titan_driver.errors import CommandRejected
from titan_driver.wire.endpoints import close_quietly, open_control_listener, open_session
from titan_driver.wire.keys import ArmKeys

log = logging.getLogger(__name__)

SPEED_RANGE = (0.25, 10.0)
SERVED_TOPICS = ("joints", "wrench", "pose", "fma", "status", "events", "commands")
PAUSED_REPEAT = 0.1
"""While paused the latest payloads are repeated at this period (s), so a console does not go stale."""


def check_speed(speed: float) -> float:
    lo, hi = SPEED_RANGE
    if not lo <= speed <= hi:
        raise CommandRejected(f"replay speed {speed:g}x is outside {lo:g}x..{hi:g}x")
    return float(speed)


def replay_key(keys: ArmKeys) -> str:
    return keys.topic("replay/control")


class ReplayServer:
    """Plays ``recording`` on zenoh from its own thread."""

    def __init__(
        self,
        recording: Recording,
        *,
        listen: Sequence[str],
        control_socket: Path | None,
        speed: float = 1.0,
        start: float = 0.0,
        loop: bool = False,
    ) -> None:
        self.rec = recording
        self.keys = ArmKeys(recording.arm)
        self.name = recording.path.name
        self.listen = list(listen)
        self.control_socket = control_socket
        self.speed = check_speed(speed)
        self.loop = loop
        self.messages = [m for m in recording.messages if m.topic in SERVED_TOPICS]
        self.t0 = recording.start_ns
        self.duration = recording.duration
        if not 0.0 <= start <= self.duration:
            raise CommandRejected(f"--start {start:g} s is outside the recording (0..{self.duration:.3f} s)")
        self.position = start
        """Seconds into the recording."""
        self.paused = False
        self.finished = False
        self.published = 0
        self.rejected = 0
        config = recording.of("config")
        self.config_data = config[-1].data if config else b"{}"
        self._lock = threading.Lock()
        self._seeks = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._sessions: list[zenoh.Session] = []
        self._entities: list[Any] = []
        self._latest: dict[str, bytes] = {}
        self._thread: threading.Thread | None = None

    # --- life cycle -----------------------------------------------------------------------------
    def start(self) -> ReplayServer:
        try:
            self._sessions.append(open_session(listen=self.listen))
            if self.control_socket is not None:
                self._sessions.append(open_control_listener(self.control_socket))
            k = self.keys
            for s in self._sessions:
                self._entities.append(s.liveliness().declare_token(k.alive))
                self._entities.append(s.declare_queryable(k.config, self._answer_config))
                self._entities.append(s.declare_subscriber(k.cmd_all, self._command))
                self._entities.append(s.declare_subscriber(replay_key(k), self._control))
        except BaseException:
            self.close()
            raise
        self._thread = threading.Thread(target=self._run, name="titan-replay", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        for s in self._sessions:
            close_quietly(s)
        self._sessions.clear()
        if self.control_socket is not None:
            self.control_socket.unlink(missing_ok=True)

    def wait(self, timeout: float | None = None) -> bool:
        """Until the end of the recording (never with ``loop``); True when it ended."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    # --- controls (zenoh threads, or the caller) ------------------------------------------------
    def set_paused(self, paused: bool) -> None:
        with self._lock:
            self.paused = paused
        self._wake.set()

    def set_speed(self, speed: float) -> None:
        with self._lock:
            self.speed = check_speed(speed)
        self._wake.set()

    def seek(self, position: float) -> None:
        with self._lock:
            self.position = min(max(0.0, position), self.duration)
            self.finished = False
            self._seeks += 1
        self._wake.set()

    def _control(self, sample: zenoh.Sample) -> None:
        try:
            body = json.loads(sample.payload.to_bytes())
            if not isinstance(body, dict):
                raise ValueError("not a JSON object")
            if "pause" in body:
                self.set_paused(bool(body["pause"]))
            if "toggle_pause" in body:
                self.set_paused(not self.paused)
            if "speed" in body:
                self.set_speed(float(body["speed"]))
            if "seek" in body:
                self.seek(float(body["seek"]))
            if "skip" in body:
                self.seek(self.position + float(body["skip"]))
        except (ValueError, TypeError, CommandRejected) as exc:
            self._event("replay_control_rejected", reason=str(exc))

    def _command(self, sample: zenoh.Sample) -> None:
        self.rejected += 1
        key = str(sample.key_expr)
        self._event(
            "command_rejected",
            source="replay",
            key=key,
            reason=f"this is a replay of {self.name}: read-only, commands go nowhere",
        )

    def _answer_config(self, query: zenoh.Query) -> None:
        query.reply(self.keys.config, self.config_data, encoding=zenoh.Encoding.APPLICATION_JSON)

    # --- the player thread ------------------------------------------------------------------------
    def _put(self, key: str, data: bytes) -> None:
        for s in self._sessions:
            try:
                s.put(key, data, encoding=zenoh.Encoding.APPLICATION_JSON)
            except zenoh.ZError as exc:
                log.warning("replay: put on %s failed: %s", key, exc)
        self.published += 1

    def _event(self, kind: str, **fields: Any) -> None:
        ns = time.time_ns()
        body = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "kind": kind, **fields}
        self._put(self.keys.events, json.dumps(body).encode())

    def replay_info(self) -> dict[str, Any]:
        return {
            "file": self.name,
            "time_s": round(self.position, 3),
            "duration_s": round(self.duration, 3),
            "speed": self.speed,
            "paused": self.paused,
        }

    def _with_info(self, key: str, data: bytes) -> bytes:
        if not key.endswith("/status"):
            return data
        try:
            body = json.loads(data)
        except ValueError:
            return data
        body["replay"] = self.replay_info()
        return json.dumps(body, separators=(",", ":")).encode()

    def _index_at(self, position: float) -> int:
        ns = self.t0 + round(position * 1e9)
        lo, hi = 0, len(self.messages)
        while lo < hi:
            mid = (lo + hi) // 2
            if self.messages[mid].log_ns < ns:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def _run(self) -> None:
        seen_seek = -1
        anchor_wall, anchor_pos, last_speed, index = time.monotonic(), self.position, self.speed, 0
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                paused, speed, seek = self.paused, self.speed, self._seeks
                if seek != seen_seek:  # a seek (or the start)
                    seen_seek, index = seek, self._index_at(self.position)
                    anchor_wall, anchor_pos = now, self.position
                if speed != last_speed or paused:
                    anchor_wall, anchor_pos, last_speed = now, self.position, speed
            if paused:
                for key, data in list(self._latest.items()):
                    self._put(key, self._with_info(key, data))
                self._wake.wait(PAUSED_REPEAT)
                self._wake.clear()
                continue
            position = min(anchor_pos + (now - anchor_wall) * speed, self.duration)
            with self._lock:
                self.position = position
            limit = self.t0 + round(position * 1e9)
            while index < len(self.messages) and self.messages[index].log_ns <= limit:
                msg = self.messages[index]
                if msg.topic != "events":
                    self._latest[msg.key] = msg.data
                self._put(msg.key, self._with_info(msg.key, msg.data))
                index += 1
            if index >= len(self.messages):
                if self.loop:
                    self.seek(0.0)
                    continue
                self.finished = True
                return
            delay = ((self.messages[index].log_ns - limit) * 1e-9) / speed
            self._wake.wait(min(delay, PAUSED_REPEAT))
            self._wake.clear()


def play_to_bus(frames: list[can.Message], bus: can.BusABC, speed: float = 1.0, skip: float = 0.0) -> int:
    """python-can's :class:`can.MessageSync` pacing (the recorded gaps, scaled), as ``can.player`` does."""
    check_speed(speed)
    t0 = frames[0].timestamp if frames else 0.0
    chosen = [m for m in frames if m.timestamp - t0 >= skip - 1e-9]
    sent = 0
    if speed != 1.0:
        chosen = [
            can.Message(
                timestamp=t0 + (m.timestamp - t0) / speed,
                arbitration_id=m.arbitration_id,
                is_extended_id=m.is_extended_id,
                data=m.data,
            )
            for m in chosen
        ]
    for msg in can.MessageSync(chosen, timestamps=True, skip=3600.0):
        bus.send(msg)
        sent += 1
    return sent
