"""A lockstep contact experiment recorded, read back with the standard tools, and replayed bit for bit."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader

from titan_driver.apps.experiments.contact import run_contact
from titan_driver.apps.recorder.reading import read_canlog, read_mcap
from titan_driver.apps.recorder.regression import RecordedDevice, driver_ids
from titan_driver.apps.recorder.schemas import TELEMETRY_TOPICS
from titan_driver.config import load_config
from titan_driver.config.loader import dbc_path

SLIDE = 1.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("contact-recording")
    result = run_contact(load_config(), slide_time=SLIDE, record_dir=folder)
    (log,) = folder.glob("*.log")
    (mcap,) = folder.glob("*.mcap")
    return result, log, mcap


def test_can_log_holds_every_frame_both_directions(recorded) -> None:
    result, log, _ = recorded
    frames = list(can.LogReader(str(log)))
    assert len(frames) == result.frames_sent_driver + result.frames_sent_device
    ids = driver_ids()
    from_driver = sum(1 for f in frames if f.arbitration_id in ids)
    assert from_driver == result.frames_sent_driver
    assert len(frames) - from_driver == result.frames_sent_device
    syncs = [f for f in frames if f.arbitration_id == 0x080]
    assert len(syncs) == result.cycles
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps)


def test_cantools_decodes_every_frame_with_named_signals(recorded) -> None:
    _, log, _ = recorded
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(dbc_path())],
        stdin=log.open("rb"),
        capture_output=True,
        check=True,
    ).stdout.decode()
    lines = re.findall(r"^\(\d+\.\d+\) \S+ ([0-9A-F]+)#([0-9A-F]*) [RT] :: (.*)$", out, re.M)
    assert len(lines) == len(read_canlog(log).frames)
    named = [(i, d, text) for i, d, text in lines if re.match(r"^[A-Z0-9_]+\(", text)]
    # The JR3's 1-byte acknowledge (the DBC documents a short and a 7-byte form under one ID) is the
    # only frame cantools cannot size; everything else is decoded by name.
    short_ack = [(i, d) for i, d, text in lines if text.startswith("Wrong data size") and i == "108" and len(d) == 2]
    assert len(named) + len(short_ack) == len(lines)
    assert len(named) > 0.99 * len(lines)
    assert any(text.startswith("NMT(NMT_Command: start") for _, _, text in named)
    assert sum(1 for _, _, text in named if text.startswith("SYNC(")) == sum(1 for i, _, _ in lines if i == "080")


def test_mcap_has_every_channel_with_a_schema_and_the_driver_counts(recorded) -> None:
    result, _, mcap = recorded
    with mcap.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {ch.topic: ch for ch in summary.channels.values()}
        for topic in (*(t for t in TELEMETRY_TOPICS if t != "commands"), "config"):  # no operator in the experiment
            ch = topics[f"titan/arm0/{topic}"]
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema" and schema.data.startswith(b"{")
            assert ch.message_encoding == "json"
        counted = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        read = sum(1 for _ in reader.iter_messages())
    assert read == summary.statistics.message_count
    every = round(result.rate_hz / load_config().telemetry.telemetry_rate)
    assert counted["titan/arm0/joints"] == result.cycles // every
    assert counted["titan/arm0/wrench"] == counted["titan/arm0/joints"]
    assert counted["titan/arm0/config"] == 1
    rec = read_mcap(mcap)
    kinds = [m.payload()["kind"] for m in rec.of("events")]
    assert "mode" in kinds
    # the driver's lockstep stamps: the recorded telemetry spans the driver time of the run
    assert rec.duration == pytest.approx(result.cycles / result.rate_hz, abs=0.1)


def _regress(log: Path, tamper: int | None = None):
    frames = read_canlog(log).frames
    if tamper is not None:  # one JR3 force frame, mid-run, changed by a large amount on Z
        jr3 = [i for i, f in enumerate(frames) if f.arbitration_id == 0x608]
        i = jr3[tamper]
        data = bytearray(frames[i].data)
        data[4] ^= 0x40
        frames[i] = can.Message(arbitration_id=0x608, data=bytes(data), is_extended_id=False)
    played: list[RecordedDevice] = []

    def device(spec):
        played.append(RecordedDevice(frames, spec, driver_ids()))
        return played[-1]

    result = run_contact(load_config(), slide_time=SLIDE, device=device)
    return result, played[0].result


def test_replayed_feedback_gives_the_recorded_commands_bit_for_bit(recorded) -> None:
    original, log, _ = recorded
    result, regression = _regress(log)
    assert regression.bit_exact, regression.first_mismatch
    assert regression.matched == original.frames_sent_driver > 1000
    assert regression.device_frames_sent == original.frames_sent_device
    assert result.as_json() | {"deadline_misses": 0} == original.as_json() | {"deadline_misses": 0}


def test_regression_sees_one_changed_feedback_frame(recorded) -> None:
    _, log, _ = recorded
    _, regression = _regress(log, tamper=-200)
    assert not regression.bit_exact
    assert regression.mismatches > 0 and "driver sent" in regression.first_mismatch


def test_a_real_fma_trip_writes_exactly_one_incident_with_can_and_telemetry(tmp_path: Path) -> None:
    overlay = tmp_path / "trip.yaml"
    overlay.write_text(
        "control:\n  fma:\n    thresholds: [1.5 N, 0 N, 20 lbf, 0 N*m, 0 N*m, 0 N*m]\n"
        "    actions: [freeze, accommodate, accommodate, freeze, freeze, freeze]\n"
        f"record:\n  black_box_window: 5 s\n  black_box_after: 1 s\n  incident_directory: {tmp_path / 'inc'}\n"
    )
    result = run_contact(load_config([overlay]), slide_time=SLIDE, record_dir=tmp_path / "rec", black_box=True)
    assert result.fma_trips == 1
    files = list((tmp_path / "inc").glob("incident-*.mcap"))
    assert len(files) == 1 and files[0].name.endswith("-fma_trip.mcap"), files  # start-up boot-ups are no incident
    incident = read_mcap(files[0])
    (trip,) = [m for m in incident.of("events") if m.payload()["kind"] == "fma_trip"]
    assert trip.payload()["dof"] == "X"
    frames = [m.payload() for m in incident.of("can")]
    assert len(frames) > 1000 and {f["id"] for f in frames} >= {0x080, 0x608}
    t_trip = trip.log_ns * 1e-9
    joints = [m.log_ns * 1e-9 for m in incident.of("joints")]
    assert min(joints) == pytest.approx(t_trip - 5.0, abs=0.05) and max(joints) == pytest.approx(t_trip + 1.0, abs=0.05)
    assert min(f["timestamp"] for f in frames) == pytest.approx(t_trip - 5.0, abs=0.05)
    # the session recording lists it
    notes = [m.payload() for m in read_mcap(next((tmp_path / "rec").glob("*.mcap"))).of("recorder")]
    assert [n["cause"] for n in notes if n["kind"] == "incident"] == ["fma_trip"]
    # the report of the session: the trip with its DOF, value and threshold, and the plots
    session = next((tmp_path / "rec").glob("*.mcap"))
    out = subprocess.run(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "report", str(session), "--json", "--plot", str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(out.stdout)
    (trip_row,) = report["fma_trips"]
    assert trip_row["dof"] == "X" and trip_row["unit"] == "N"
    assert abs(trip_row["value"]) > trip_row["threshold"] == pytest.approx(1.5)
    assert trip_row["t_s"] == pytest.approx(t_trip - session_start(session), abs=0.05)
    assert report["peak_force_n"]["z"] > 80.0  # pressing on the plate
    assert isinstance(report["deadline_misses"], int) and [m["mode"] for m in report["modes"]][-1] == "cartesian"
    for name in ("wrench", "pose", "joints", "loop"):
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def session_start(path: Path) -> float:
    from titan_driver.apps.recorder.report import Series

    return Series(read_mcap(path)).t0
