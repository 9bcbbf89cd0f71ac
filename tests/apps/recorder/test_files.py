"""Segments rotate by size and by duration; past the disk budget the oldest go, the newest stay."""

from __future__ import annotations

import time
from pathlib import Path

import can

from titan_driver.apps.recorder.files import SessionWriter, Telemetry, enforce_budget
from titan_driver.apps.recorder.reading import read_canlog, read_mcap


def _fill(w: SessionWriter, frames: int, t0: float = 1000.0) -> None:
    for i in range(frames):
        w.add_frame(can.Message(timestamp=t0 + i * 1e-3, arbitration_id=0x181, data=bytes([i % 256] * 7)))
        if i % 100 == 0:
            ns = round((t0 + i * 1e-3) * 1e9)
            w.add_telemetry(Telemetry("titan/arm0/joints", b'{"position":[%d]}' % i, ns, ns))
            w.flush()


def test_rotation_by_size_keeps_every_frame_and_repeats_the_config(tmp_path: Path) -> None:
    w = SessionWriter(tmp_path, "arm0", rotate_size=20_000, rotate_duration=3600, budget=10**9)
    w.add_telemetry(Telemetry("titan/arm0/config", b'{"arm":{"name":"arm0"}}', 1, 1), sticky=True)
    _fill(w, 3000)
    w.close()
    logs = sorted(tmp_path.glob("*.log"))
    assert len(logs) >= 3 and len(logs) == len(list(tmp_path.glob("*.mcap")))
    frames = [f for log in logs for f in read_canlog(log).frames]
    assert [f.data[0] for f in frames] == [i % 256 for i in range(3000)]
    for mcap in sorted(tmp_path.glob("*.mcap")):
        rec = read_mcap(mcap)
        assert rec.complete and rec.topics["titan/arm0/config"] == 1  # each segment is self-contained


def test_rotation_by_duration(tmp_path: Path) -> None:
    w = SessionWriter(tmp_path, "arm0", rotate_size=10**9, rotate_duration=0.2, budget=10**9)
    _fill(w, 50)
    time.sleep(0.25)
    w.flush()
    _fill(w, 50)
    w.close()
    assert len(list(tmp_path.glob("*.log"))) == 2


def test_budget_deletes_the_oldest_segments_first(tmp_path: Path) -> None:
    w = SessionWriter(tmp_path, "arm0", rotate_size=20_000, rotate_duration=3600, budget=60_000)
    _fill(w, 6000)
    w.close()
    kept = sorted(p.stem for p in tmp_path.glob("*.log"))
    assert w.deleted, "nothing was deleted"
    assert sum(p.stat().st_size for p in tmp_path.iterdir()) <= 60_000 + 25_000  # the open segment may exceed
    deleted = sorted({p.stem for p in w.deleted})
    assert max(deleted) < min(kept)  # the oldest went
    assert w.segments[-1].name in kept  # the newest stays


def test_enforce_budget_never_deletes_the_kept_one(tmp_path: Path) -> None:
    for name in ("incident-a", "incident-b"):
        (tmp_path / f"{name}.mcap").write_bytes(bytes(1000))
    deleted = enforce_budget(tmp_path, "incident-", 10, keep="incident-b")
    assert [p.name for p in deleted] == ["incident-a.mcap"]
    assert (tmp_path / "incident-b.mcap").exists()
