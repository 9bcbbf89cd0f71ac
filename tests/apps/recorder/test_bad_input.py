"""Bad recordings: one clear error naming the file and what is wrong, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from titan_driver.apps.recorder.files import McapFile
from titan_driver.apps.recorder.reading import RecordingError, read_canlog, read_mcap

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]


def _good(path: Path, n: int = 400) -> Path:
    f = McapFile(path, {"arm": "arm0"})
    for i in range(n):
        body = b'{"header":{"stamp":{"sec":%d,"nanosec":0},"frame_id":"base"},"position":[0.1,0.2]}' % (1000 + i)
        f.add("titan/arm0/joints", body, (1000 + i) * 10**9, (1000 + i) * 10**9)
        if i % 50 == 0:
            f.flush()
    f.close()
    return path


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*TITAN, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("command", ["report", "replay"])
@pytest.mark.parametrize(
    "kind, expected",
    [
        ("empty", "empty file (0 bytes)"),
        ("foreign", "not an MCAP file"),
        ("corrupted", "corrupted MCAP near byte"),
        ("header_only", "truncated MCAP"),
        ("missing", "no such file"),
    ],
)
def test_bad_file_gives_one_clear_error(tmp_path: Path, command: str, kind: str, expected: str) -> None:
    path = tmp_path / f"{kind}.mcap"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "foreign":
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    elif kind == "corrupted":
        data = bytearray(_good(tmp_path / "good.mcap").read_bytes())
        middle = len(data) // 2
        data[middle : middle + 16] = b"\xff" * 16
        path.write_bytes(bytes(data))
    elif kind == "header_only":
        path.write_bytes(_good(tmp_path / "good.mcap").read_bytes()[:30])
    out = _cli(command, str(path), *(["--listen", "tcp/127.0.0.1:1"] if command == "replay" else []))
    assert out.returncode == 1
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: {path}: ") and expected in lines[0]


def test_truncated_file_is_recovered_and_says_so(tmp_path: Path) -> None:
    good = _good(tmp_path / "good.mcap")
    data = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rec = read_mcap(cut)
    assert not rec.complete and "truncated" in rec.warning and str(cut) in rec.warning
    assert 100 < len(rec.messages) < 400
    # every recovered message is one that was written, in order
    stamps = [m.publish_ns // 10**9 for m in rec.messages]
    assert stamps == list(range(1000, 1000 + len(stamps)))


def test_bad_can_logs(tmp_path: Path) -> None:
    log = tmp_path / "a.log"
    log.write_text("(1.000000) can0 080# R\n(1.001000) can0 181#0102 R\nthis is not candump\n")
    with pytest.raises(RecordingError, match=r"a\.log: line 3 is not a candump -L line"):
        read_canlog(log)
    log.write_bytes(b"(1.000000) can0 080# R\n\xff\xfe")
    with pytest.raises(RecordingError, match="not ASCII text"):
        read_canlog(log)
    log.write_text("(1.000000) can0 080# R\n(1.001000) can0 18")
    cut = read_canlog(log)
    assert len(cut.frames) == 1 and not cut.complete and "truncated" in cut.warning
    out = _cli("replay", str(tmp_path / "a.log"))
    assert out.returncode == 1 and "give the .mcap" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize(
    "content, expected",
    [
        (b"", "empty file (0 bytes)"),
        (b"\x7fELF\x02\x01\x01" + bytes(64), "no complete candump -L line"),  # ASCII, no newline
        (b"\x7fELF\x02\x01\x01\xff" + bytes(64), "not a candump log (byte 7 is not ASCII text)"),
        (b"# a README, not a log\n", "line 1 is not a candump -L line"),
    ],
)
def test_bad_can_log_onto_a_bus_gives_one_clear_error(tmp_path: Path, content: bytes, expected: str) -> None:
    log = tmp_path / "bad.log"
    log.write_bytes(content)
    out = _cli("replay", str(log), "--to-bus", "virtual:titan-bad-input")
    assert out.returncode == 1 and "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {log}: ") and expected in lines[0], lines


def test_a_cut_can_log_plays_its_whole_lines_and_warns(tmp_path: Path) -> None:
    log = tmp_path / "cut.log"
    log.write_text("(1.000000) can0 080# R\n(1.001000) can0 181#0102 R\n(1.002000) can0 18")
    out = _cli("replay", str(log), "--to-bus", "virtual:titan-bad-input", "--all-frames")
    assert out.returncode == 0, out.stderr
    assert out.stderr.startswith(f"warning: {log}: truncated") and "2 frames" in out.stderr
