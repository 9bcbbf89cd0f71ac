"""In lockstep the simulated station speaks only in answers to SYNC: its time moves only then.

A frame it sent in reply to anything else (a boot-up, an NMT state change) while the driver waited for a
SYNC's answer could be taken for that answer, and the driver ran its cycles a SYNC ahead of the device
(the recorder's bit-exact replay diverged). So in lockstep those frames go out at the front of the next
SYNC's replies; in real time at once, as a real device sends them.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import can
import pytest

from sim_device.station import SimulatedStation
from titan_driver.config import load_config
from titan_driver.protocol.ids import NMT_ID, SYNC_ID


@pytest.fixture
def station_and_listener() -> Iterator:
    made: list[tuple[SimulatedStation, can.BusABC]] = []

    def make(lockstep: bool) -> tuple[SimulatedStation, can.BusABC]:
        channel = f"lockstep-{uuid.uuid4().hex[:8]}"
        listener = can.Bus(interface="virtual", channel=channel)
        station = SimulatedStation(load_config(), can.Bus(interface="virtual", channel=channel), lockstep=lockstep)
        made.append((station, listener))
        return station, listener

    yield make
    for station, listener in made:
        listener.shutdown()
        station.network.shutdown()


def _drain(bus: can.BusABC) -> list[can.Message]:
    frames = []
    while (msg := bus.recv(0.05)) is not None:
        frames.append(msg)
    return frames


def _dispatch(station: SimulatedStation, can_id: int, data: bytes = b"") -> None:
    station.network.dispatch(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def test_lockstep_boot_ups_and_nmt_changes_wait_for_the_next_sync_and_lead_its_answer(station_and_listener) -> None:
    station, listener = station_and_listener(lockstep=True)
    node_ids = [n.node_id for n in station.nodes]
    station.boot()
    assert _drain(listener) == [], "a lockstep device sent before any SYNC"
    _dispatch(station, SYNC_ID)
    first = [m.arbitration_id for m in _drain(listener)]
    assert first[: len(node_ids)] == [0x700 + n for n in node_ids]  # the boot-ups, at the front
    for node_id in node_ids:
        _dispatch(station, NMT_ID, bytes([0x01, node_id]))  # start
    assert _drain(listener) == [], "an NMT state change was sent between SYNCs"
    _dispatch(station, SYNC_ID)
    answer = _drain(listener)
    beats = [m for m in answer if m.arbitration_id in {0x700 + n for n in node_ids}]
    assert [m.data[0] for m in beats][: len(node_ids)] == [0x05] * len(node_ids)  # operational
    assert answer.index(beats[0]) == 0
    positions = [m for m in answer if m.arbitration_id in {0x180 + n for n in node_ids}]
    assert len(positions) == len(node_ids)  # and the feedback of this SYNC in the same answer


def test_real_time_boot_ups_leave_at_once(station_and_listener) -> None:
    station, listener = station_and_listener(lockstep=False)
    station.boot()
    assert [m.arbitration_id for m in _drain(listener)][: len(station.nodes)] == [
        0x700 + n.node_id for n in station.nodes
    ]
