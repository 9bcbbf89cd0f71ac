"""The black box: the last N s of CAN and telemetry in memory; on an incident, a file from N s before to M s after.

Several triggers close together (an FMA trip is followed by its freeze and a mode change) make one
incident: a trigger that arrives while an incident is still being collected joins it.
"""

from __future__ import annotations

import collections
import json
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import can

from titan_driver.apps.recorder.files import McapFile, Telemetry, enforce_budget, stamp_name

log = logging.getLogger(__name__)

INCIDENT_PREFIX = "incident-"


@dataclass
class Incident:
    at: float
    """Receipt time of the first trigger (s since the epoch)."""
    causes: list[dict] = field(default_factory=list)

    @property
    def cause(self) -> str:
        return self.causes[0]["cause"] if self.causes else "unknown"


#: Events that are part of starting up, not incidents, while the driver is still starting.
STARTUP_KINDS = ("node_boot", "jr3_boot", "jr3_reboot", "node_state")


def trigger_of(event: dict, triggers: tuple[str, ...], mode: str | None = "hold") -> str | None:
    """The incident cause an event stands for, or None (``mode``: the driver's mode before the event)."""
    kind = str(event.get("kind", ""))
    if kind in STARTUP_KINDS and mode in (None, "starting"):
        return None
    if kind == "mode" and event.get("new") == "fault":
        return "fault" if "fault" in triggers else None
    return kind if kind in triggers and kind != "fault" else None


class BlackBox:
    """Ring buffer of ``(time, frame | telemetry)`` and the incidents being collected; single-threaded (the writer)."""

    def __init__(
        self,
        directory: Path,
        arm: str,
        *,
        window: float,
        after: float,
        budget: int,
        triggers: tuple[str, ...],
    ) -> None:
        self.directory = directory
        self.arm = arm
        self.window = window
        self.after = after
        self.budget = budget
        self.triggers = triggers
        self.ring: collections.deque[tuple[float, can.Message | Telemetry]] = collections.deque()
        self.pending: Incident | None = None
        self.written: list[Path] = []
        self.now = 0.0
        self.mode: str | None = None
        """The driver's mode as last seen (status or a mode event): boot-ups while starting are no incident."""

    def add(self, t: float, item: can.Message | Telemetry) -> None:
        self.ring.append((t, item))
        self.now = max(self.now, t)
        horizon = self.now - self.window - (self.after if self.pending else 0.0) - 1.0
        if self.pending is not None:
            horizon = min(horizon, self.pending.at - self.window)
        ring = self.ring
        while ring and ring[0][0] < horizon:
            ring.popleft()

    def status(self, payload: dict) -> None:
        if isinstance(payload.get("mode"), str):
            self.mode = payload["mode"]

    def event(self, t: float, event: dict) -> None:
        cause = trigger_of(event, self.triggers, self.mode)
        if event.get("kind") == "mode" and isinstance(event.get("new"), str):
            self.mode = event["new"]
        if cause is None:
            return
        note = {"cause": cause, "time": t, "event": event}
        if self.pending is None:
            self.pending = Incident(t, [note])
            log.warning("recorder: incident (%s) at %.3f: collecting %.0f s more", cause, t, self.after)
        else:
            self.pending.causes.append(note)

    def due(self) -> bool:
        return self.pending is not None and self.now >= self.pending.at + self.after

    def write(self) -> Path | None:
        """Write the pending incident (whatever has arrived of its after-window) and forget it."""
        inc = self.pending
        if inc is None:
            return None
        self.pending = None
        self.directory.mkdir(parents=True, exist_ok=True)
        slug = re.sub(r"[^A-Za-z0-9_]+", "_", inc.cause)
        path = self.directory / f"{INCIDENT_PREFIX}{stamp_name(inc.at)}-{slug}.mcap"
        meta = {
            "arm": self.arm,
            "cause": inc.cause,
            "at": f"{inc.at:.6f}",
            "window_before_s": f"{self.window:g}",
            "window_after_s": f"{self.after:g}",
            "causes": json.dumps([c["cause"] for c in inc.causes]),
        }
        out = McapFile(path, meta)
        can_key = f"titan/{self.arm}/can"
        lo, hi = inc.at - self.window, inc.at + self.after
        frames = messages = 0
        for t, item in self.ring:
            if not lo <= t <= hi:
                continue
            if isinstance(item, Telemetry):
                out.add(item.key, item.data, item.log_ns, item.publish_ns)
                messages += 1
            else:
                ns = round(item.timestamp * 1e9)
                out.add(can_key, frame_json(item), ns, ns)
                frames += 1
        for c in inc.causes:
            ns = round(c["time"] * 1e9)
            body = {"kind": "incident_cause", "cause": c["cause"], "event": c["event"]}
            out.add(f"titan/{self.arm}/recorder", json.dumps(body).encode(), ns, ns)
        out.close()
        self.written.append(path)
        enforce_budget(self.directory, INCIDENT_PREFIX, self.budget, keep=path.stem)
        log.warning("recorder: incident file %s (%d frames, %d messages)", path, frames, messages)
        return path


def frame_json(msg: can.Message) -> bytes:
    return json.dumps(
        {
            "timestamp": msg.timestamp,
            "id": msg.arbitration_id,
            "extended": msg.is_extended_id,
            "dlc": msg.dlc,
            "data": bytes(msg.data).hex(),
        },
        separators=(",", ":"),
    ).encode()
