"""The generated codec agrees with cantools on every message of config/titan.dbc, and refuses what does not fit."""

from __future__ import annotations

import math
import random
import subprocess
import sys

import cantools
import pytest

from titan_driver.config.loader import dbc_path
from titan_driver.errors import ProtocolError
from titan_driver.protocol.codec import MessageCodec, SignalLayout
from titan_driver.protocol.database import _codec_from_cantools, load_database
from titan_driver.protocol.servo_frames import ServoFrames

DB = cantools.database.load_file(str(dbc_path()))
MESSAGES = DB.messages
TRIALS = 200


def raw_limits(signal: cantools.database.Signal) -> tuple[int, int]:
    """The raw range that is both representable in the bits and inside the DBC's [min|max]."""
    lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    if signal.minimum is not None:
        lo = max(lo, math.ceil((signal.minimum - signal.offset) / signal.scale - 1e-9))
    if signal.maximum is not None:
        hi = min(hi, math.floor((signal.maximum - signal.offset) / signal.scale + 1e-9))
    return lo, hi


def random_values(message: cantools.database.Message, rng: random.Random) -> list[float]:
    values = []
    for s in message.signals:
        lo, hi = raw_limits(s)
        raw = rng.choice([lo, hi, 0 if lo <= 0 <= hi else lo, rng.randint(lo, hi)])
        values.append(raw * s.scale + s.offset if (s.scale, s.offset) != (1, 0) else raw)
    return values


def test_every_message_of_the_dbc_is_covered() -> None:
    assert len(MESSAGES) == 36
    assert {m.name for m in MESSAGES} >= {"SYNC", "POSITION_SERVO1", "JR3_FORCES", "TORQUE_CMD_SERVO3"}


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_ours_and_cantools_agree(message: cantools.database.Message) -> None:
    codec = _codec_from_cantools(message)
    assert (codec.frame_id, codec.length, codec.signal_names) == (
        message.frame_id,
        message.length,
        tuple(s.name for s in message.signals),
    )
    rng = random.Random(message.frame_id)
    for _ in range(TRIALS if message.signals else 1):
        values = random_values(message, rng)
        ours = codec.encode(values)
        theirs = message.encode(dict(zip(codec.signal_names, values, strict=True)), strict=True)
        assert ours == theirs
        decoded_by_cantools = message.decode(ours, decode_choices=False)
        decoded_by_us = codec.decode(theirs)
        for s, value, mine in zip(message.signals, values, decoded_by_us, strict=True):
            assert decoded_by_cantools[s.name] == pytest.approx(value, abs=s.scale / 2), s.name
            assert mine == pytest.approx(value, abs=s.scale / 2), s.name
            assert mine == pytest.approx(decoded_by_cantools[s.name], abs=s.scale * 1e-6), s.name


@pytest.mark.parametrize("message", [m for m in MESSAGES if m.signals], ids=lambda m: m.name)
def test_values_between_steps_round_to_the_nearest(message: cantools.database.Message) -> None:
    codec = _codec_from_cantools(message)
    rng = random.Random(1000 + message.frame_id)
    for _ in range(50):
        values = []
        for s in message.signals:
            lo, hi = raw_limits(s)
            raw = rng.randint(lo, hi)
            frac = rng.uniform(-0.45, 0.45) if s.scale != 1 or s.offset != 0 else 0.0
            values.append((raw + frac) * s.scale + s.offset)
        for s, value, back in zip(message.signals, values, codec.decode(codec.encode(values)), strict=True):
            assert abs(back - value) <= s.scale / 2 + 1e-12, s.name


@pytest.mark.parametrize("message", [m for m in MESSAGES if m.signals], ids=lambda m: m.name)
def test_out_of_range_value_names_the_signal(message: cantools.database.Message) -> None:
    codec = _codec_from_cantools(message)
    base = [0.0] * len(message.signals)
    for i, s in enumerate(message.signals):
        top = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        for raw in (top + 1, (-(1 << (s.length - 1)) - 1) if s.is_signed else -1):
            values = list(base)
            values[i] = raw * s.scale + s.offset
            with pytest.raises(ProtocolError, match=rf'signal "{s.name}" of "{message.name}": .* out of range'):
                codec.encode(values)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_value_names_the_signal(bad: float) -> None:
    codec = _codec_from_cantools(DB.get_message_by_name("POSITION_CMD_SERVO1"))
    with pytest.raises(ProtocolError, match=r'signal "Setpoint1" of "POSITION_CMD_SERVO1": .* is not finite'):
        codec.encode([0.1, bad, 1, 0, 3, 0])


def test_wrong_number_of_values() -> None:
    codec = _codec_from_cantools(DB.get_message_by_name("TORQUE_CMD_SERVO1"))
    with pytest.raises(ProtocolError, match=r'message "TORQUE_CMD_SERVO1" takes 6 values, got 3'):
        codec.encode([1.0, 2.0, 3.0])


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_wrong_length_raises(message: cantools.database.Message) -> None:
    codec = _codec_from_cantools(message)
    for n in {0, message.length - 1, message.length + 1, 9} - {message.length, -1}:
        with pytest.raises(ProtocolError, match=rf'message "{message.name}" needs {message.length} bytes, got {n}'):
            codec.decode(bytes(n))


def test_single_signal_decodes_to_a_tuple() -> None:
    codec = MessageCodec("ONE", 0x10, 2, [SignalLayout("X", 0, 16, True, 0.5, 0.0, None, None, "m")])
    assert codec.decode(codec.encode([-3.5])) == (-3.5,)
    assert codec.decode_dict(b"\xff\x7f") == {"X": 32767 * 0.5}


def test_offset_signal() -> None:
    codec = MessageCodec("OFF", 0x10, 1, [SignalLayout("T", 0, 8, False, 0.5, -40.0, None, None, "degC")])
    assert codec.encode([-40.0]) == b"\x00"
    assert codec.encode([87.5]) == bytes([255])
    assert codec.decode(b"\x64") == (10.0,)
    with pytest.raises(ProtocolError, match=r"out of range \[-40.0, 87.5\] degC"):
        codec.encode([88.0])


def test_cantools_decode_command_line_reads_our_frames(tmp_path: object) -> None:
    """A candump log of frames our builders produce decodes with `python -m cantools decode`."""
    node1 = ServoFrames(1, 2)
    node2 = ServoFrames(2, 2)
    node3 = ServoFrames(3, 2)
    db = load_database()
    forces = db.layout("JR3_FORCES")
    frames = [
        node1.position_feedback([0.5, -1.25], 7),
        node2.position_command([0.1, -0.2], 4),
        node3.torque_command([100.0, -50.5], 9),
        node1.heartbeat(0x05),
        node2.emergency(0x8130, 0x10, 0xFF, 0.125),
        (forces.frame_id(8), forces.codec.encode([271.4979, -0.2714979, 1085.9916, 42])),
    ]
    log = "".join(
        f"({i * 0.002:.6f}) vcan0 {can_id:03X}#{data.hex().upper()}\n" for i, (can_id, data) in enumerate(frames)
    )
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(dbc_path())],
        input=log,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    decoded = parse_decode_output(result.stdout)
    assert [name for name, _ in decoded] == [
        "POSITION_SERVO1",
        "POSITION_CMD_SERVO2",
        "TORQUE_CMD_SERVO3",
        "HEARTBEAT_SERVO1",
        "EMCY_SERVO2",
        "JR3_FORCES",
    ]
    expected: list[dict[str, float | str]] = [
        {"Position0": 0.5, "Position1": -1.25, "Counter": 7, "CRC": frames[0][1][6]},
        {"Setpoint0": 0.1, "Setpoint1": -0.2, "Enable": 1, "Reserved": 0, "Counter": 4, "CRC": frames[1][1][7]},
        {"Torque0": 100.0, "Torque1": -50.5, "Enable": 1, "Reserved": 0, "Counter": 9, "CRC": frames[2][1][6]},
        {"State": "operational"},
        {"ErrorCode": 0x8130, "ErrorRegister": 0x10, "Joint": 0xFF, "Value": 0.125},
        {"Fx": 271.4979, "Fy": -0.2714979, "Fz": 1085.9916, "FrameCounter": 42},
    ]
    for (name, signals), want in zip(decoded, expected, strict=True):
        assert set(signals) == set(want), name
        for key, value in want.items():
            if isinstance(value, str):
                assert signals[key] == value, (name, key)
            else:
                assert float(signals[key].split()[0]) == pytest.approx(value, abs=3e-7), (name, key)


def parse_decode_output(text: str) -> list[tuple[str, dict[str, str]]]:
    """`cantools decode` prints `<log line> ::`, then `NAME(`, one `Signal: value unit,` per line, `)`."""
    messages: list[tuple[str, dict[str, str]]] = []
    for line in text.splitlines():
        line = line.strip()
        if line.endswith("(") and not line.startswith("("):
            messages.append((line[:-1], {}))
        elif ": " in line and messages and not line.endswith("::"):
            key, value = line.rstrip(",").split(": ", 1)
            messages[-1][1][key] = value
    return messages
