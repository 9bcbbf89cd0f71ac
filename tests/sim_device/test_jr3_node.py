"""The simulated JR3 board answers like the jr3-mbed-firmware-can firmware."""

from __future__ import annotations

import pytest

from jr3.protocol import Jr3Frames, Jr3State
from sim_device.jr3_node import SimJr3Node
from sim_device.jr3_sensor import Jr3SensorModel
from titan_driver.protocol.ids import Jr3Op

NODE = 8
F = Jr3Frames(NODE)


class Board:
    def __init__(self) -> None:
        self.sent: list[tuple[int, bytes]] = []
        self.sensor = Jr3SensorModel(seed=5)
        self.node = SimJr3Node(NODE, self.sensor, send=lambda i, d: self.sent.append((i, d)))

    def take(self) -> list[tuple[int, bytes]]:
        out, self.sent = self.sent, []
        return out

    def command(self, frame: tuple[int, bytes], now: float = 0.0) -> list[tuple[int, bytes]]:
        self.node.on_command(*frame, now)
        return self.take()


def test_not_initialised_until_boot() -> None:
    b = Board()
    assert b.command(F.simple(Jr3Op.GET_STATE)) == [F.ack(Jr3State.NOT_INITIALISED)]
    b.node.boot()
    assert b.take() == [(0x708, b"")]
    assert b.command(F.simple(Jr3Op.GET_STATE)) == [(0x108, b"\x00")]


def test_full_scales_in_n_and_tenths_of_n_m() -> None:
    b = Board()
    b.node.boot()
    b.take()
    ((_, force),) = b.command(F.simple(Jr3Op.GET_FORCE_SCALES))
    ((_, moment),) = b.command(F.simple(Jr3Op.GET_MOMENT_SCALES))
    assert Jr3Frames.parse_ack(force).full_scales == (4448, 4448, 17793)
    assert Jr3Frames.parse_ack(moment).full_scales == (4519, 4519, 4519)


def test_start_sync_sets_the_cutoff_and_sends_data_on_sync() -> None:
    b = Board()
    b.node.boot()
    b.take()
    b.node.on_sync()
    assert b.take() == []  # not started
    assert b.command(F.start_sync(31.25)) == [F.ack(Jr3State.READY)]
    assert b.sensor.cutoff_hz == 31.25
    b.sensor.update(0.002, [0.0] * 6)
    b.node.on_sync()
    (fid, fdata), (mid, mdata) = b.take()
    assert (fid, mid) == (0x608, 0x688)
    (_, fc), (_, mc) = Jr3Frames.parse_data(fdata), Jr3Frames.parse_data(mdata)
    assert fc == mc == 1  # both halves carry the same acquisition's counter
    b.node.on_sync()
    assert [Jr3Frames.parse_data(d)[1] for _, d in b.take()] == [2, 2]


def test_data_follows_the_sensor() -> None:
    b = Board()
    b.node.boot()
    b.command(F.start_sync(0.0))  # filter off
    for _ in range(5):
        b.sensor.update(0.002, [0.0] * 6)
    b.command(F.simple(Jr3Op.ZERO_OFFSETS))
    b.sensor.update(0.002, [0.0, 0.0, -1000.0, 0.0, 0.0, 0.0])
    b.node.on_sync()
    (_, fdata), _ = b.take()
    counts, _ = Jr3Frames.parse_data(fdata)
    assert counts[2] * 17793 / 16384 == pytest.approx(-1000.0, abs=20.0)


def test_stop_and_async_mode() -> None:
    b = Board()
    b.node.boot()
    b.take()
    b.command(F.start_sync(10.0))
    b.command(F.simple(Jr3Op.STOP))
    b.node.on_sync()
    assert b.take() == []
    assert b.command(F.start_async(10.0, 0.01), now=1.0) == [F.ack(Jr3State.READY)]
    b.node.on_sync()
    assert b.take() == []  # async: SYNC is not what paces it
    sent_at = []
    for k in range(1, 31):
        t = 1.0 + k * 0.001
        b.node.tick(t)
        if b.take():
            sent_at.append(round(t, 3))
    assert sent_at == [1.01, 1.02, 1.03]


def test_set_filter_reset_and_unsupported() -> None:
    b = Board()
    b.node.boot()
    b.take()
    assert b.command(F.set_filter(7.81)) == [F.ack(Jr3State.READY)]
    assert b.sensor.cutoff_hz == pytest.approx(7.81)
    b.command(F.start_sync(10.0))
    assert b.command(F.simple(Jr3Op.RESET)) == [F.ack(Jr3State.READY)]
    assert b.node.mode is None
    assert b.command((0x080 + NODE, b"")) == []  # not a command: no answer


def test_accepts_only_commands_for_its_node() -> None:
    node = Board().node
    assert node.accepts(0x188) and node.accepts(0x408) and node.accepts(0x308)
    assert not node.accepts(0x189)
    for op in (Jr3Op.ACK, Jr3Op.FORCES, Jr3Op.MOMENTS, Jr3Op.BOOTUP):
        assert not node.accepts(op + NODE)  # its own outputs
