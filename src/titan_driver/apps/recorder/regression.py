"""Regression against a recording: the recorded device side played frame for frame against a live lockstep driver.

The script is the recorded log in order. A frame the DBC says the DRIVER sends is awaited from the live
driver and compared bit for bit (ID and data); any other frame (servo processors, JR3) is sent when its
turn comes. In lockstep the driver's clock and inputs depend only on what it receives, so the same
configuration fed the same feedback must send the same commands.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import can
import cantools

from titan_driver.config.loader import dbc_path
from titan_driver.transport.bus import BusSpec, open_bus

DRIVER_NODE = "DRIVER"


def driver_ids(dbc: str | None = None) -> set[int]:
    """CAN IDs whose sender in the DBC is the driver."""
    db = cantools.database.load_file(dbc or str(dbc_path()))
    return {m.frame_id for m in db.messages if DRIVER_NODE in (m.senders or [])}


@dataclass
class RegressionResult:
    driver_frames: int = 0
    """Driver frames in the recording."""
    compared: int = 0
    matched: int = 0
    device_frames_sent: int = 0
    first_mismatch: str = ""
    mismatches: int = 0
    missing: int = 0
    """Recorded driver frames the live driver never sent (timeout)."""
    notes: list[str] = field(default_factory=list)

    @property
    def bit_exact(self) -> bool:
        return self.driver_frames > 0 and self.matched == self.driver_frames and self.mismatches == 0

    def as_dict(self) -> dict[str, object]:
        return {
            "bit_exact": self.bit_exact,
            "driver_frames": self.driver_frames,
            "matched": self.matched,
            "mismatches": self.mismatches,
            "missing": self.missing,
            "device_frames_sent": self.device_frames_sent,
            "first_mismatch": self.first_mismatch,
        }


class RecordedDevice:
    """Stands in for the simulator on ``spec``; see the module docstring."""

    def __init__(self, frames: list[can.Message], spec: BusSpec, ids: set[int], timeout: float = 5.0) -> None:
        self.frames = frames
        self.ids = ids
        self.timeout = timeout
        self.result = RegressionResult(driver_frames=sum(1 for f in frames if f.arbitration_id in ids))
        self.bus = open_bus(spec)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, name="titan-replay-device", daemon=True)

    def start(self) -> None:
        """Once the driver is on the bus (a virtual bus does not keep frames for who joins later)."""
        self._thread.start()

    def _play(self) -> None:
        r = self.result
        for index, rec in enumerate(self.frames):
            if self._stop.is_set():
                return
            if rec.arbitration_id not in self.ids:
                self.bus.send(can.Message(arbitration_id=rec.arbitration_id, data=rec.data, is_extended_id=False))
                r.device_frames_sent += 1
                continue
            got = self.bus.recv(self.timeout)
            if got is None:
                r.missing = r.driver_frames - r.compared
                r.notes.append(f"the driver went silent at recorded frame {index}")
                return
            r.compared += 1
            if got.arbitration_id == rec.arbitration_id and bytes(got.data) == bytes(rec.data):
                r.matched += 1
            else:
                r.mismatches += 1
                if not r.first_mismatch:
                    r.first_mismatch = (
                        f"frame {index} (t={rec.timestamp - self.frames[0].timestamp:.3f} s): recorded "
                        f"{rec.arbitration_id:03X}#{bytes(rec.data).hex().upper()}, driver sent "
                        f"{got.arbitration_id:03X}#{bytes(got.data).hex().upper()}"
                    )

    def close(self) -> None:
        if self._thread.is_alive():
            self._thread.join(timeout=self.timeout)
        self._stop.set()
        self.bus.shutdown()
