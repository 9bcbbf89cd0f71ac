"""The simulated station's bookkeeping between physics and devices: when the JR3 sees the wrench, and which
commands the plant runs on."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import can
import pytest

from sim_device.plant import ServoMode
from sim_device.station import JR3_EVERY, SimulatedStation
from titan_driver.config import load_config


@pytest.fixture
def make_station() -> Iterator:
    buses: list[can.BusABC] = []

    def make(lockstep: bool, rate: float = 500.0) -> SimulatedStation:
        bus = can.Bus(interface="virtual", channel=f"sensing-{uuid.uuid4().hex[:8]}")
        buses.append(bus)
        station = SimulatedStation(load_config(), bus, lockstep=lockstep, rate=rate)
        station.boot()
        station.jr3.mode = "sync"
        return station

    yield make
    for bus in buses:
        bus.shutdown()


def test_real_time_the_jr3_has_seen_each_chunk_of_physics_before_a_sync_comes(make_station) -> None:
    """The sensor model runs with the physics, between SYNCs: a SYNC's reply sends what it has, never waits for it."""
    station = make_station(lockstep=False)
    for _ in range(JR3_EVERY + 1):
        station.advance(station.plant.inner_dt)
        assert station.sensor.time == pytest.approx(station.time)
    before = station.sensor.time
    station.on_sync()
    assert station.sensor.time == before  # the reply ran no sensor model


@pytest.mark.parametrize("rate", [50.0, 500.0])
def test_lockstep_the_jr3_has_seen_every_step_at_each_sync(make_station, rate: float) -> None:
    station = make_station(lockstep=True, rate=rate)
    for _ in range(7):
        station.on_sync()
        assert station.sensor.time == pytest.approx(station.time)
    assert station.time == pytest.approx(7 / rate)


def test_the_plant_runs_on_the_latest_command_and_the_same_command_is_not_rebuilt(make_station) -> None:
    station = make_station(lockstep=False)
    first = station._commands()
    assert station._commands() is first  # nothing changed: the validated commands are kept
    node = station.nodes[0]
    node.mode, node.setpoints = ServoMode.POSITION, [0.25] * len(node.joint_indices)
    changed = station._commands()
    assert changed is not first
    for i in node.joint_indices:
        assert changed.mode[i] == ServoMode.POSITION
        assert changed.setpoint[i] == 0.25
    node.setpoints = [0.25] * len(node.joint_indices)  # a new list with the same values
    assert station._commands() is changed
    node.setpoints = [0.26] * len(node.joint_indices)
    assert station._commands().setpoint[node.joint_indices[0]] == 0.26
