"""A SYNC's answer built before the SYNC (real time): the same frames, byte for byte, as one built at the SYNC.

Two stations of the same seed run the same physics and the same events; one prepares its answers after each
chunk, the other builds them at the SYNC as before. Whatever happens between the preparation and the SYNC (a
node stopped, a command that changes the mode, more physics, the JR3 stopped), both send the same frames.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Iterator

import can
import pytest

from sim_device.station import SimulatedStation, realtime_chunk
from titan_driver.config import load_config
from titan_driver.protocol.ids import SYNC_ID
from titan_driver.protocol.nmt import NmtCommand
from titan_driver.protocol.servo_frames import ServoFrames

Frames = list[tuple[int, bytes]]


class Twin:
    """A station on its own virtual channel and a listener that takes what it sends."""

    def __init__(self, rate: float = 500.0) -> None:
        channel = f"prepared-{uuid.uuid4().hex[:8]}"
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.listener = can.Bus(interface="virtual", channel=channel)
        self.station = SimulatedStation(load_config(), self.bus, lockstep=False, rate=rate, seed=3)
        self.station.boot()
        for node in self.station.nodes:
            node.on_nmt(bytes([NmtCommand.START, 0]), self.station.time)
        self.station.jr3.mode = "sync"
        self.chunk = realtime_chunk(self.station.plant.inner_dt, self.station.period)
        self.counters = {node.node_id: 0 for node in self.station.nodes}
        self.take()

    def take(self) -> Frames:
        out = []
        while (msg := self.listener.recv(0.0)) is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
        return out

    def command(self, enable: bool) -> None:
        """Every node gets a position command at the joints' present angles (enabled: POSITION mode)."""
        q = self.station.plant.q.tolist()
        for node in self.station.nodes:
            frames = ServoFrames(node.node_id, len(node.joint_indices))
            data = frames.position_command([q[i] for i in node.joint_indices], self.counters[node.node_id], enable)[1]
            self.counters[node.node_id] = (self.counters[node.node_id] + 1) & 0xFF
            node.on_command(data, self.station.time)

    def close(self) -> None:
        self.listener.shutdown()
        self.bus.shutdown()


@pytest.fixture
def twins() -> Iterator[tuple[Twin, Twin]]:
    pair = Twin(), Twin()
    yield pair
    for t in pair:
        t.close()


def _period(twins: tuple[Twin, Twin], between: Callable[[Twin], None] = lambda t: None) -> tuple[Frames, Frames]:
    """One chunk of physics on both; the first prepares its answer; ``between`` on both; a SYNC on both."""
    prepared, built = twins
    for t in twins:
        t.station.advance(t.chunk)
    prepared.station.prepare_answer()
    for t in twins:
        between(t)
        t.take()  # what ``between`` made them send (an NMT answer, an EMCY) is not the SYNC's answer
        t.station.on_sync()
    return prepared.take(), built.take()


def _prepared_count(t: Twin) -> int:
    return sum(n.prepared_answers for n in t.station.nodes) + t.station.jr3.prepared_answers


def test_an_answer_prepared_with_nothing_changed_is_sent_and_is_the_one_built_at_the_sync(twins) -> None:
    prepared, built = twins
    for i in range(12):  # past STATUS_DIVISOR: the periods with and without status frames
        if i == 3:
            for t in twins:
                t.command(enable=True)
        a, b = _period(twins)
        assert a == b
        assert len(a) >= 5  # three position frames and the JR3's two at least
    assert _prepared_count(prepared) == 12 * 4  # three nodes and the JR3, every SYNC
    assert _prepared_count(built) == 0


@pytest.mark.parametrize(
    "event",
    [
        pytest.param(lambda t: t.station.nodes[1].on_nmt(bytes([NmtCommand.STOP, 0]), 0.0), id="node-stopped"),
        pytest.param(lambda t: t.command(enable=True), id="mode-changed-by-a-command"),
        pytest.param(lambda t: t.station.advance(t.chunk), id="more-physics"),
        pytest.param(lambda t: setattr(t.station.jr3, "mode", None), id="jr3-stopped"),
    ],
)
def test_what_changed_after_the_preparation_is_in_the_answer(twins, event: Callable[[Twin], None]) -> None:
    prepared, _ = twins
    for _ in range(3):  # commands that keep the valves held (HOLD) arm the nodes' command gates
        a, b = _period(twins, lambda t: t.command(enable=False))
        assert a == b
    before = _prepared_count(prepared)
    a, b = _period(twins, event)
    assert a == b  # built again where the prepared one no longer held
    assert _prepared_count(prepared) - before < 4
    for _ in range(3):  # and on from there, prepared again, still the same
        a, b = _period(twins)
        assert a == b


def test_the_real_time_station_answers_from_prepared_frames() -> None:
    """Driven by SYNCs at 500 Hz on the wall clock, the station has each answer ready before its SYNC comes."""
    channel = f"prepared-rt-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=channel)
    master = can.Bus(interface="virtual", channel=channel)
    station = SimulatedStation(load_config(), bus, lockstep=False, rate=500.0, seed=3)
    stop = threading.Event()
    runner = threading.Thread(target=station.run, kwargs={"stop": stop}, daemon=True)
    runner.start()
    try:
        time.sleep(0.2)  # booted
        start_all = bytes([NmtCommand.START, 0])
        master.send(can.Message(arbitration_id=0, data=start_all, is_extended_id=False))
        next_sync = time.monotonic()
        for _ in range(250):
            next_sync = max(next_sync + 1 / 500.0, time.monotonic())  # late: no burst of SYNCs to catch up
            time.sleep(max(0.0, next_sync - time.monotonic()))
            master.send(can.Message(arbitration_id=SYNC_ID, data=b"", is_extended_id=False))
            while master.recv(0.0) is not None:
                pass
    finally:
        stop.set()
        runner.join(5)
        master.shutdown()
        bus.shutdown()
    assert station.stats.syncs >= 240
    # After every chunk a SYNC may follow, and after a SYNC that came late, the next answer is built: here every
    # SYNC found it ready (249 or 250 of 250); only a SYNC closer than half a chunk behind another can miss it.
    assert station.stats.answers_prepared >= 0.8 * station.stats.syncs
