"""Frames of the jr3-mbed-firmware-can protocol: IDs, payloads, acknowledges, counts to SI."""

from __future__ import annotations

import struct

import pytest

from jr3.protocol import (
    FULL_SCALE_COUNTS,
    Ack,
    Jr3Frames,
    Jr3State,
    counts_to_forces,
    counts_to_moments,
    cutoff_to_raw,
)
from titan_driver.errors import ProtocolError
from titan_driver.protocol.database import load_database
from titan_driver.protocol.ids import Jr3Op

LBF = 4.4482216152605
INCH = 0.0254


def test_ids_are_op_code_plus_node() -> None:
    f = Jr3Frames(8)
    assert f.id(Jr3Op.ACK) == 0x108
    assert f.id(Jr3Op.FORCES) == 0x608 and f.id(Jr3Op.MOMENTS) == 0x688
    assert f.bootup() == (0x708, b"")
    assert f.simple(Jr3Op.ZERO_OFFSETS) == (0x308, b"")
    assert Jr3Frames(17).simple(Jr3Op.GET_STATE) == (0x411, b"")


@pytest.mark.parametrize("node", [0, 128])
def test_bad_node_id(node: int) -> None:
    with pytest.raises(ValueError, match=rf"JR3 node ID must be 1..127, got {node}"):
        Jr3Frames(node)


@pytest.mark.parametrize(("hz", "raw"), [(31.25, 3125), (0.0, 0), (655.35, 65535), (0.014, 1), (125.0, 12500)])
def test_cutoff_in_hundredths_of_a_hertz(hz: float, raw: int) -> None:
    assert cutoff_to_raw(hz) == raw
    can_id, data = Jr3Frames(8).start_sync(hz)
    assert can_id == 0x188 and data == struct.pack("<H", raw)
    assert Jr3Frames.parse_cutoff(data) == pytest.approx(raw / 100)


@pytest.mark.parametrize("hz", [-0.01, 655.36, 1000.0])
def test_cutoff_out_of_range(hz: float) -> None:
    with pytest.raises(ProtocolError, match=rf"JR3 filter cutoff {hz} Hz is outside 0 .. 655.35 Hz"):
        Jr3Frames(8).set_filter(hz)


def test_start_sync_and_set_filter_decode_with_the_dbc() -> None:
    db = load_database()
    f = Jr3Frames(8)
    can_id, data = f.start_sync(31.25)
    assert db.cantools_db.get_message_by_frame_id(can_id).decode(data) == {"Cutoff": 31.25}
    can_id, data = f.set_filter(7.81)
    assert db.cantools_db.get_message_by_frame_id(can_id).decode(data) == {"Cutoff": pytest.approx(7.81)}


def test_start_async() -> None:
    f = Jr3Frames(8)
    can_id, data = f.start_async(62.5, 0.002)
    assert can_id == 0x208 and data == struct.pack("<HI", 6250, 2000)
    assert Jr3Frames.parse_async(data) == (pytest.approx(62.5), pytest.approx(0.002))
    with pytest.raises(ProtocolError, match=r"async period 0\.0 s is out of range"):
        f.start_async(10.0, 0.0)


def test_missing_cutoff_reads_as_filter_off() -> None:
    assert Jr3Frames.parse_cutoff(b"") == 0.0
    assert Jr3Frames.parse_async(b"\x10\x27") == (100.0, 0.0)


def test_acknowledges() -> None:
    f = Jr3Frames(8)
    assert f.ack(Jr3State.READY) == (0x108, b"\x00")
    can_id, data = f.ack(Jr3State.READY, (4448, 4448, 17793))
    assert can_id == 0x108 and len(data) == 7
    assert Jr3Frames.parse_ack(data) == Ack(Jr3State.READY, (4448, 4448, 17793))
    assert Jr3Frames.parse_ack(b"\x01") == Ack(Jr3State.NOT_INITIALISED, None)


@pytest.mark.parametrize("data", [b"", b"\x00\x01", bytes(8)])
def test_ack_of_the_wrong_length(data: bytes) -> None:
    with pytest.raises(ProtocolError, match=rf"JR3 acknowledge needs 1 or 7 bytes, got {len(data)}"):
        Jr3Frames.parse_ack(data)


def test_ack_with_an_unknown_state() -> None:
    with pytest.raises(ProtocolError, match=r"JR3 acknowledge state 2 is neither 0 \(ready\) nor 1"):
        Jr3Frames.parse_ack(b"\x02")


def test_data_frames_round_trip_and_counter_wraps() -> None:
    f = Jr3Frames(8)
    can_id, data = f.data(Jr3Op.FORCES, (-16384, 0, 16383), 0x1_0005)
    assert can_id == 0x608
    assert Jr3Frames.parse_data(data) == ((-16384, 0, 16383), 5)
    with pytest.raises(ProtocolError, match="JR3 force/moment data needs 8 bytes, got 6"):
        Jr3Frames.parse_data(data[:6])


def test_counts_to_si_with_the_real_full_scales() -> None:
    force_fs = (round(1000 * LBF), round(1000 * LBF), round(4000 * LBF))  # 4448, 4448, 17793 N
    moment_fs = (round(4000 * LBF * INCH * 10),) * 3  # 4519 in 0.1 N m
    assert force_fs == (4448, 4448, 17793) and moment_fs == (4519, 4519, 4519)
    fx, fy, fz = counts_to_forces((FULL_SCALE_COUNTS, -8192, 1), force_fs)
    assert (fx, fy) == (4448.0, -2224.0)
    assert fz == pytest.approx(17793 / 16384)
    mx, my, mz = counts_to_moments((FULL_SCALE_COUNTS, 1638, -16384), moment_fs)
    assert mx == pytest.approx(451.9)
    assert my == pytest.approx(1638 * 4519 / 163840)
    assert mz == pytest.approx(-451.9)


def test_dbc_scales_match_the_default_full_scales() -> None:
    db = load_database()
    forces = db.layout("JR3_FORCES").codec
    moments = db.layout("JR3_MOMENTS").codec
    assert forces.signals[0].scale == pytest.approx(1000 * LBF / 16384, rel=1e-6)
    assert forces.signals[2].scale == pytest.approx(4000 * LBF / 16384, rel=1e-6)
    # The DBC's moment scale (0.02758301) is 5e-5 off 4000 in-lbf / 16384: far below the 1.5 in-lbf resolution.
    assert moments.signals[0].scale == pytest.approx(4000 * LBF * INCH / 16384, rel=1e-4)
    data = Jr3Frames(8).data(Jr3Op.FORCES, (1000, -1000, 100), 3)[1]
    fx, fy, fz, counter = forces.decode(data)
    assert (fx, fy, counter) == (pytest.approx(1000 * 0.2714979), pytest.approx(-1000 * 0.2714979), 3)
    assert fz == pytest.approx(100 * 1.0859916)
