"""A lockstep station for driver-level safety tests: simulator + driver on python-can's virtual bus.

``WireTap`` listens on the same virtual channel and decodes the frames the *driver* sends (position and
torque commands) with a second, idle simulated servo processor per node, so a test reads the setpoints and
the enable bit exactly as a servo processor would see them on the wire.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import can
import numpy as np

from sim_device.station import SimulatedStation
from titan_driver.apps.station import Station
from titan_driver.config import load_config
from titan_driver.config.models import TitanConfig
from titan_driver.control.driver import ArmDriver
from titan_driver.protocol.ids import NMT_ID, SYNC_ID
from titan_driver.protocol.nmt import NodeState


class WireTap:
    """The driver's commands as the servo processors decode them (setpoints, enable)."""

    def __init__(self, config: TitanConfig, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self._decoder = SimulatedStation(
            config, can.Bus(interface="virtual", channel=f"tap-{uuid.uuid4().hex[:8]}"), lockstep=True
        )
        for node in self._decoder.nodes:
            node.state = NodeState.OPERATIONAL
        self.frames: list[can.Message] = []

    def read(self) -> tuple[np.ndarray, list[bool]]:
        """(setpoints of the six joints as last commanded on the wire, enable bit per node)."""
        while (msg := self.bus.recv(0.0)) is not None:
            self.frames.append(msg)
            del self.frames[:-5000]
            if msg.arbitration_id in (SYNC_ID, NMT_ID):
                continue  # the decoder must not advance or reboot
            self._decoder.network.dispatch(msg)
        q = np.zeros(6)
        for node in self._decoder.nodes:
            for k, i in enumerate(node.joint_indices):
                q[i] = node.setpoints[k]
        return q, [bool(n.enabled) for n in self._decoder.nodes]

    def send(self, can_id: int, data: bytes) -> None:
        """A third party on the bus (a forger, another tool)."""
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def close(self) -> None:
        self.bus.shutdown()
        self._decoder.network.shutdown()


@dataclass
class Rig:
    station: Station
    tap: WireTap

    @property
    def driver(self) -> ArmDriver:
        return self.station.driver

    @property
    def sim(self) -> SimulatedStation:
        return self.station.sim

    def cycles(self, n: int, each: Callable[[ArmDriver], object] | None = None) -> None:
        d = self.driver
        for _ in range(n):
            if each is not None:
                each(d)
            d.cycle()

    def until(self, predicate: Callable[[ArmDriver], bool], limit: int, each: Callable | None = None) -> int:
        """Cycle until ``predicate(driver)``; returns the cycles it took (AssertionError after ``limit``)."""
        d = self.driver
        for n in range(1, limit + 1):
            if each is not None:
                each(d)
            d.cycle()
            if predicate(d):
                return n
        raise AssertionError(f"not reached in {limit} cycles: mode {d.mode.value}, fault {d.fault_reason!r}")

    def wire(self) -> tuple[np.ndarray, list[bool]]:
        return self.tap.read()

    def true_q(self) -> np.ndarray:
        return np.array(self.sim.plant.q)

    def pause_sim(self, on_sync: Callable[[], None] | None = None) -> None:
        """The simulator stops answering SYNCs (no physics, heartbeats, feedback); ``on_sync`` instead."""
        self.sim.on_sync = on_sync or (lambda: None)  # type: ignore[method-assign]

    def resume_sim(self) -> None:
        del self.sim.on_sync


def kinds(d: ArmDriver) -> list[str]:
    return [e.kind for e in d.events]


@contextmanager
def rig(config: TitanConfig | None = None, *, settle: int = 30) -> Iterator[Rig]:
    """Boot a lockstep station to HOLD (shipped settings unless ``config`` says otherwise)."""
    cfg = config or load_config()
    station = Station.create(cfg, in_process_sim=True, lockstep=True, zenoh=False)
    tap = WireTap(cfg, station.bus_spec.channel)
    r = Rig(station, tap)
    try:
        r.until(lambda d: d.mode.value == "hold", 200)
        r.cycles(settle)
        r.wire()
        yield r
    finally:
        tap.close()
        station.close()
