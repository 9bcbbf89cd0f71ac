"""``titan record`` as its own process against a real driver process: SIGKILL loss, and the black box."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from recording_probes import MAX_LOSS, Observer, _wait
from telemetry_source import TelemetrySource, free_port

from titan_driver.apps.recorder.reading import read_mcap
from titan_driver.apps.telemetry import ServiceSettings
from titan_driver.wire.endpoints import open_session
from titan_driver.wire.payloads import stamp_seconds

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]


def _recorder(tmp_path: Path, endpoint: str, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [*TITAN, "record", "--no-can", "--connect", endpoint, *extra],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def test_sigkill_of_the_recorder_loses_at_most_100_ms(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sock = tmp_path / "run" / "titan-arm0.sock"
    driver = subprocess.Popen(
        [*TITAN, "driver", "--sim", "--listen", endpoint, "--control-socket", str(sock)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    observer = Observer(endpoint)
    rec = _recorder(tmp_path, endpoint, "--dir", str(tmp_path / "rec"))
    try:
        _wait(lambda: len(observer.joints) > 20, 30, "the driver's telemetry")
        mcap = _wait(lambda: next((tmp_path / "rec").glob("*.mcap"), None), 20, "the recording")
        _wait(lambda: mcap.stat().st_size > 60_000, 30, "a few seconds recorded")
        t_kill = time.time()
        os.kill(rec.pid, signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        if rec.poll() is None:
            rec.kill()
        observer.close()
        driver.send_signal(signal.SIGTERM)
        driver.wait(timeout=15)
    assert rec.returncode == -signal.SIGKILL
    recording = read_mcap(mcap)
    assert not recording.complete and "truncated" in recording.warning
    in_file = {m.publish_ns for m in recording.of("joints")}
    assert len(in_file) > 50
    first = min(in_file)
    sent_before_kill = [(t, stamp) for t, stamp in observer.joints if t < t_kill and stamp >= first]
    missing = [t for t, stamp in sent_before_kill if stamp not in in_file]
    loss = t_kill - min(missing) if missing else 0.0
    print(
        f"SIGKILL: {len(sent_before_kill)} joints samples before the kill, {len(missing)} missing, "
        f"loss {loss * 1e3:.0f} ms"
    )
    assert loss <= MAX_LOSS
    # the truncated file is still a report's input (recovered), with one warning line
    out = subprocess.run([*TITAN, "report", str(mcap)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stderr.startswith("warning: ") and "truncated" in out.stderr and "Traceback" not in out.stderr
    assert "joints" in out.stdout
    # and rewritten whole: the standard reader finds the summary again
    out = subprocess.run([*TITAN, "record", "--repair", str(mcap)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    repaired = mcap.with_name(mcap.stem + ".repaired.mcap")
    from mcap.reader import make_reader

    with repaired.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count == len(recording.messages)


def test_an_fma_trip_gives_exactly_one_incident_file_covering_it(tmp_path: Path) -> None:
    settings = ServiceSettings(
        arm="arm0", listen=(f"tcp/127.0.0.1:{free_port()}",), control_socket=str(tmp_path / "run" / "s.sock")
    )
    overlay = tmp_path / "record.yaml"
    overlay.write_text(
        f"record:\n  black_box_window: 3 s\n  black_box_after: 1 s\n  incident_directory: {tmp_path / 'incidents'}\n"
    )
    with TelemetrySource(settings, rate_hz=100.0) as source:
        observer = Observer(settings.listen[0])
        rec = _recorder(tmp_path, settings.listen[0], "--black-box-only", "--config", str(overlay))
        try:
            _wait(lambda: len(observer.joints) > 10, 20, "telemetry")
            time.sleep(4.5)  # more than the window before the trip
            t_trip = time.time()
            # what the driver publishes on a trip with the freeze action: the trip, the freeze, the mode
            source.service.event("fma_trip", dof="X", value=50.1, threshold=44.48, action="freeze")
            source.service.event("freeze", reason="FMA trip on X")
            source.service.event("mode", old="cartesian", new="frozen", reason="FMA trip on X")
            _wait(lambda: any(e.get("kind") == "incident" for e in observer.events), 15, "the incident event")
            time.sleep(1.0)
        finally:
            rec.send_signal(signal.SIGTERM)
            rec.wait(timeout=15)
            observer.close()
    files = sorted((tmp_path / "incidents").glob("incident-*.mcap"))
    assert len(files) == 1, files
    assert files[0].name.endswith("-fma_trip.mcap")
    incident = next(e for e in observer.events if e.get("kind") == "incident")
    assert incident["cause"] == "fma_trip" and incident["file"].endswith(files[0].name)
    recording = read_mcap(files[0])
    assert recording.complete
    kinds = [m.payload()["kind"] for m in recording.of("events")]
    assert kinds.count("fma_trip") == 1 and "freeze" in kinds
    joints = [m.log_ns * 1e-9 for m in recording.of("joints")]
    assert min(joints) <= t_trip - 2.9 and min(joints) >= t_trip - 3.3  # 3 s before
    assert max(joints) >= t_trip + 0.9  # 1 s after
    assert recording.metadata["titan"]["cause"] == "fma_trip"
    assert rec.returncode == 0
    assert not (tmp_path / "recordings").exists()  # black box only: nothing else written


def test_the_recorder_outlives_a_killed_driver(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    driver = subprocess.Popen(
        [*TITAN, "driver", "--sim", "--listen", endpoint, "--control-socket", str(tmp_path / "run" / "s.sock")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rec = _recorder(tmp_path, endpoint, "--dir", str(tmp_path / "rec"))
    try:
        mcap = _wait(lambda: next((tmp_path / "rec").glob("*.mcap"), None), 30, "the recording")
        _wait(lambda: mcap.stat().st_size > 30_000, 30, "telemetry recorded")
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(timeout=10)
        t_kill = time.time()
        time.sleep(1.5)
        assert rec.poll() is None, "the recorder died with the driver"
    finally:
        if driver.poll() is None:
            driver.kill()
        rec.send_signal(signal.SIGTERM)
        rec.wait(timeout=15)
    assert rec.returncode == 0
    recording = read_mcap(mcap)
    assert recording.complete  # closed cleanly by the recorder, whatever happened to the driver
    notes = [(m.log_ns * 1e-9, m.payload()["kind"]) for m in recording.of("recorder")]
    assert ("driver_alive" in [k for _, k in notes]) and any(k == "driver_gone" and t >= t_kill - 0.5 for t, k in notes)
    # No cycle after the kill: the last joints were stamped (their SYNC) before it. (Their receipt may follow the
    # kill by microseconds: the side publishes what the loop had written to its pipe before it died.)
    assert max(stamp_seconds(m.payload()["header"]) for m in recording.of("joints")) < t_kill


def test_operator_commands_are_recorded_with_source_and_verdict(tmp_path: Path) -> None:
    from titan_driver.apps.telemetry import ArmKeys, RateCommand
    from titan_driver.wire.commands import command_payload
    from titan_driver.wire.endpoints import open_control_client

    sock = tmp_path / "run" / "s.sock"
    settings = ServiceSettings(arm="arm0", listen=(f"tcp/127.0.0.1:{free_port()}",), control_socket=str(sock))
    keys = ArmKeys("arm0")
    with TelemetrySource(settings, rate_hz=50.0):
        rec = _recorder(tmp_path, settings.listen[0], "--dir", str(tmp_path / "rec"))
        console = open_control_client(sock)
        remote = open_session(connect=[settings.listen[0]])
        try:
            mcap = _wait(lambda: next((tmp_path / "rec").glob("*.mcap"), None), 20, "the recording")
            _wait(lambda: mcap.stat().st_size > 5_000, 20, "telemetry recorded")
            time.sleep(0.5)
            for i in range(5):
                kind, data = command_payload(RateCommand("cartesian", (0.0, 0.0, 0.01, 0.0, 0.0, 0.0), seq=i))
                console.put(keys.cmd(kind), data)
                time.sleep(0.05)
            console.put(keys.cmd("rate"), b'{"space": "cartesian", "rate": [1, 2]}')  # malformed: rejected
            remote.put(keys.cmd("release"), b"{}")  # from a remote peer: rejected, read-only
            time.sleep(1.0)
        finally:
            console.close()
            remote.close()
            rec.send_signal(signal.SIGTERM)
            rec.wait(timeout=15)
    notes = [m.payload() for m in read_mcap(mcap).of("commands")]
    accepted = [n for n in notes if n["accepted"]]
    assert [n["source"] for n in accepted] == ["console"] * 5
    assert all(n["command"] == "rate" and n["rate"][2] == 0.01 for n in accepted)
    # The two rejections come through two sessions (control socket, public peer): their order is not defined.
    rejected = sorted((n["source"], n["key"]) for n in notes if not n["accepted"])
    assert rejected == [("console", "titan/arm0/cmd/rate"), ("remote", "titan/arm0/cmd/release")]
