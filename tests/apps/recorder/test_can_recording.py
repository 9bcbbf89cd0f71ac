"""Raw CAN from the recorder's own process on the station's shared bus (the unix hub without vcan0).

Every frame of the session, both directions, against the driver's and the simulator's own counters;
``python -m cantools decode`` names every frame; after a SIGKILL of the recorder or of the driver the
CAN log and the MCAP are readable and at most 100 ms before the kill is missing from either.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import can
import cantools
import pytest
from recording_probes import MAX_LOSS, Observer, _wait
from telemetry_source import free_port

from titan_driver.apps.recorder.reading import read_canlog, read_mcap
from titan_driver.transport.bus import open_bus, resolve_bus

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]
DBC = Path(__file__).parents[3] / "config" / "titan.dbc"


def _log(directory: Path) -> Path:
    logs = sorted(directory.glob("*.log"))
    assert len(logs) == 1, logs
    return logs[0]


def _by_sender(log: Path) -> Counter[str]:
    """Frames of the log by direction, from the DBC's sender of each ID (DRIVER, or a device)."""
    db = cantools.database.load_file(str(DBC))
    senders = {m.frame_id: ("driver" if m.senders == ["DRIVER"] else "device") for m in db.messages}
    return Counter(senders.get(f.arbitration_id, "unknown") for f in read_canlog(log).frames)


def _decode(log: Path) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
        stdin=log.open("rb"),
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.splitlines()


def _assert_every_frame(log: Path, driver: dict, sim: dict) -> int:
    lines = _decode(log)
    named = [line for line in lines if " :: " in line and "Unknown frame id" not in line]
    assert len(named) == len(lines)  # cantools names every frame, with its signals
    assert any("POSITION_SERVO1(Position0: " in line for line in named)
    assert any("JR3_FORCES(Fx: " in line for line in named)
    directions = _by_sender(log)
    print(
        f"CAN log: {len(lines)} frames; driver sent {driver['frames_sent']}, logged {directions['driver']}; "
        f"devices sent {sim['frames_sent']}, logged {directions['device']}"
    )
    assert directions == {"driver": driver["frames_sent"], "device": sim["frames_sent"]}
    return len(lines)


def test_driver_sim_record_logs_every_frame_of_the_bus(tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    out = subprocess.run(
        [
            *TITAN,
            "driver",
            "--sim",
            "--record",
            str(rec),
            "--duration",
            "3",
            "--report",
            str(tmp_path / "driver.json"),
            "--sim-report",
            str(tmp_path / "sim.json"),
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--control-socket",
            str(tmp_path / "run" / "s.sock"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    driver = json.loads((tmp_path / "driver.json").read_text())
    sim = json.loads((tmp_path / "sim.json").read_text())
    assert driver["bus_spec"].startswith("unix:")
    assert _assert_every_frame(_log(rec), driver, sim) > 1000
    assert read_mcap(next(rec.glob("*.mcap"))).complete


def test_demo_record_logs_every_frame_of_the_bus(tmp_path: Path) -> None:
    rec, reports = tmp_path / "rec", tmp_path / "reports"
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    demo = subprocess.Popen(
        [
            *TITAN,
            "demo",
            "--no-console",
            "--record",
            str(rec),
            "--report-dir",
            str(reports),
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
    )
    try:
        _wait(lambda: (reports / "demo.json").exists(), 60, "the demo's station")
        pids = json.loads((reports / "demo.json").read_text())
        assert {"hub", "recorder", "sim", "driver"} <= set(pids)
        _wait(lambda: rec.exists() and any(rec.glob("*.log")) and _log(rec).stat().st_size > 50_000, 30, "frames")
    finally:
        demo.send_signal(signal.SIGTERM)
        _, err = demo.communicate(timeout=15)
    assert demo.returncode == 0, err
    # staged stop (talkers, recorder, hub): every process of the station is gone with the demo
    assert [name for name, pid in pids.items() if Path(f"/proc/{pid}").exists()] == []
    driver = json.loads((reports / "driver.json").read_text())
    sim = json.loads((reports / "sim.json").read_text())
    _assert_every_frame(_log(rec), driver, sim)
    assert read_mcap(next(rec.glob("*.mcap"))).complete


class BusObserver:
    """A third client on the hub: every frame with the time this process received it."""

    def __init__(self, spec: str) -> None:
        self.bus = open_bus(resolve_bus(spec))
        self.frames: list[tuple[float, int, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.1)
            except can.CanError:
                return
            if msg is not None:
                self.frames.append((time.time(), msg.arbitration_id, bytes(msg.data)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.bus.shutdown()


def can_loss(observed: list[tuple[float, int, bytes]], log: Path, t_kill: float) -> tuple[int, int, float]:
    """(frames seen before the kill, of those missing from the log, s of loss before the kill).

    The hub relays in one order to every client, so the observer's frames (it joined later) are a run of
    the log's; a frame missing in the middle counts like one at the end.
    """
    logged = [(f.arbitration_id, bytes(f.data)) for f in read_canlog(log).frames]
    seen = [(t, (i, d)) for t, i, d in observed if t < t_kill]
    keys = [key for _, key in seen]
    head = keys[:30]
    start = next(p for p in range(len(logged) - len(head) + 1) if logged[p : p + len(head)] == head)
    matched = 0
    while matched < len(keys) and start + matched < len(logged) and logged[start + matched] == keys[matched]:
        matched += 1
    missing = len(keys) - matched
    loss = t_kill - seen[matched][0] if missing else 0.0
    return len(keys), missing, loss


def _recorder_child(driver_pid: int) -> int:
    children = Path(f"/proc/{driver_pid}/task/{driver_pid}/children").read_text().split()
    for pid in children:
        if b"record" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0"):
            return int(pid)
    raise AssertionError("no recorder child")


@pytest.mark.parametrize("victim", ["recorder", "driver"])
def test_sigkill_loses_at_most_100_ms_of_can_and_telemetry(tmp_path: Path, victim: str) -> None:
    rec, endpoint = tmp_path / "rec", f"tcp/127.0.0.1:{free_port()}"
    report = tmp_path / "driver.json"
    driver = subprocess.Popen(
        [
            *TITAN,
            "driver",
            "--sim",
            "--record",
            str(rec),
            "--listen",
            endpoint,
            "--report",
            str(report),
            "--control-socket",
            str(tmp_path / "run" / "s.sock"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    observer = bus = None
    try:
        _wait(report.exists, 60, "the driver's report")
        bus = BusObserver(json.loads(report.read_text())["bus_spec"])
        observer = Observer(endpoint)
        mcap = _wait(lambda: next(rec.glob("*.mcap"), None), 30, "the recording")
        _wait(lambda: mcap.stat().st_size > 60_000 and len(bus.frames) > 1000, 30, "a few seconds recorded")
        recorder = _recorder_child(driver.pid)
        target = recorder if victim == "recorder" else driver.pid
        t_kill = time.time()
        os.kill(target, signal.SIGKILL)
        time.sleep(1.5)
        if victim == "driver":  # it takes the recorder with it (SIGTERM: files closed), and the sim and the hub
            assert driver.wait(timeout=10) == -signal.SIGKILL
            _wait(lambda: not Path(f"/proc/{recorder}").exists(), 10, "the recorder to follow its driver")
    finally:
        for o in (observer, bus):
            if o is not None:
                o.close()
        if driver.poll() is None:
            driver.send_signal(signal.SIGTERM)
            driver.wait(timeout=15)
    log = _log(rec)
    seen, missing, can_lost = can_loss(bus.frames, log, t_kill)
    recording = read_mcap(mcap)  # readable: complete, or recovered with a warning
    assert recording.complete == (victim == "driver")
    in_file = {m.publish_ns for m in recording.of("joints")}
    first = min(in_file)
    before = [(t, s) for t, s in observer.joints if t < t_kill and s >= first]
    gone = [t for t, s in before if s not in in_file]
    mcap_lost = t_kill - min(gone) if gone else 0.0
    print(
        f"SIGKILL of the {victim}: CAN {seen} frames before the kill, {missing} missing ({can_lost * 1e3:.0f} ms); "
        f"MCAP {len(before)} joints samples, {len(gone)} missing ({mcap_lost * 1e3:.0f} ms)"
    )
    assert seen > 1000 and len(before) > 50
    assert can_lost <= MAX_LOSS and mcap_lost <= MAX_LOSS
    # both stay tools' input: the report reads the MCAP, cantools the log
    out = subprocess.run([*TITAN, "report", str(mcap)], capture_output=True, text=True)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    assert len([line for line in _decode(log) if " :: " in line]) == len(read_canlog(log).frames)
