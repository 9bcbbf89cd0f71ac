"""A running station: the bus, the driver, optionally the in-process simulator and the zenoh service."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from titan_driver.config.models import TitanConfig
from titan_driver.control.driver import ArmDriver
from titan_driver.transport.bus import BusSpec, open_bus, resolve_bus
from titan_driver.transport.network import BusNetwork


@dataclass
class Station:
    config: TitanConfig
    bus_spec: BusSpec
    driver: ArmDriver
    sim: Any = None
    sim_thread: threading.Thread | None = None
    service: Any = None
    _stop_sim: threading.Event = field(default_factory=threading.Event)

    @classmethod
    def create(
        cls,
        config: TitanConfig,
        *,
        bus_argument: str | None = None,
        in_process_sim: bool = False,
        lockstep: bool = False,
        rate: float | None = None,
        zenoh: bool = True,
        listen: list[str] | None = None,
        connect: list[str] | None = None,
        control_socket: str | None = None,
        on_bus: Callable[[BusSpec], None] | None = None,
    ) -> Station:
        """``on_bus`` is called with the chosen bus before anything joins it (a recorder's listener)."""
        if in_process_sim:
            # The embedded default: python-can's virtual bus, one channel per station.
            spec = BusSpec("virtual", f"titan-{uuid.uuid4().hex[:8]}", int(config.bus.bitrate), "in-process sim")
        else:
            spec = resolve_bus(bus_argument, config.bus)
        if on_bus is not None:
            on_bus(spec)
        network = BusNetwork(open_bus(spec))
        station = cls(config, spec, ArmDriver(config, network, lockstep=lockstep, rate=rate))
        if in_process_sim:
            from sim_device.station import SimulatedStation

            station.sim = SimulatedStation(config, open_bus(spec), lockstep=lockstep, rate=rate)
            station.sim_thread = threading.Thread(
                target=station.sim.run, kwargs={"stop": station._stop_sim}, name="titan-sim", daemon=True
            )
            station.sim_thread.start()
        if zenoh:
            station.service = _start_service(station, listen, connect, control_socket)
        return station

    def run(
        self,
        duration: float | None,
        stop: threading.Event,
        on_cycle: Callable[[ArmDriver], None] | None = None,
    ) -> None:
        def cycle_hook(driver: ArmDriver) -> None:
            if self.service is not None:
                self.service.on_cycle(driver)
            if on_cycle is not None:
                on_cycle(driver)

        self.driver.run(duration, stop, cycle_hook)

    def close(self) -> None:
        if self.service is not None:
            self.service.close()
        self._stop_sim.set()
        if self.sim_thread is not None:
            self.sim_thread.join(timeout=2)
            self.sim.network.shutdown()
        self.driver.network.shutdown()


def _start_service(
    station: Station, listen: list[str] | None, connect: list[str] | None, control_socket: str | None
) -> Any:
    from titan_driver.apps.driver_service import DriverService

    return DriverService.start(
        station.config, station.driver, listen=listen, connect=connect, control_socket=control_socket
    )
