"""A running station: the bus, the driver, the simulator (a child process, or in-process for unit tests), zenoh.

One process per role (issue 10): ``sim_process=True`` starts ``titan sim`` as a child process on a bus
both can reach: ``socketcan:vcan0`` where it exists, else a CAN hub on 127.0.0.1 (python-can's ``remote``
interface, :mod:`titan_driver.transport.hub`) started as another child. The children ask the kernel to
be killed with this process (PR_SET_PDEATHSIG), so a driver that dies never leaves them behind. The
zenoh service runs in a third child, the telemetry side (:mod:`titan_driver.apps.driver_service`).

``in_process_sim=True`` keeps the simulator in this process on python-can's ``virtual`` bus: for the
single-layer tests and experiments that step the driver in lockstep and read the simulator's true state.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from titan_driver.config import resolved_dict
from titan_driver.config.models import TitanConfig
from titan_driver.control.driver import ArmDriver
from titan_driver.control.loop import RealtimeSettings
from titan_driver.stop import StopFlag
from titan_driver.transport.bus import BusSpec, open_bus, resolve_bus, vcan_available
from titan_driver.transport.hub import spawn_hub
from titan_driver.transport.network import BusNetwork

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]
STOP_TIMEOUT = 2.0
"""s a child gets after SIGTERM before SIGKILL."""


def station_bus(
    argument: str | None, config: TitanConfig, fifo_priority: int | None = None
) -> tuple[BusSpec, subprocess.Popen[bytes] | None]:
    """The bus for a station of separate processes: ``--bus``, else vcan0 if it exists, else a new hub.

    ``--bus unix`` or ``--bus remote`` (no channel) starts a hub of that kind.
    """
    if argument in ("unix", "remote"):
        hub, arg = spawn_hub(argument, fifo_priority=fifo_priority)
        spec = resolve_bus(arg, config.bus)
        return BusSpec(spec.interface, spec.channel, spec.bitrate, f"a {argument} CAN hub started for it"), hub
    if argument:
        return resolve_bus(argument, config.bus), None
    if vcan_available("vcan0"):
        return BusSpec("socketcan", "vcan0", int(config.bus.bitrate), "vcan0 exists"), None
    hub, arg = spawn_hub(fifo_priority=fifo_priority)
    spec = resolve_bus(arg, config.bus)
    return BusSpec(spec.interface, spec.channel, spec.bitrate, "no vcan0: a unix-socket CAN hub"), hub


# SCHED_FIFO levels under the loop's of the station's other processes. The hub relays while the loop waits for
# the nodes. The simulator and the telemetry side share a CPU once the loop is pinned. The side waits, and
# publishes a cycle's joints, just above the simulator (a few hundred us, 50 times a second, right after the
# simulator has answered the SYNC), and does everything else below it: with all of the side above, its report
# (a JSON file, 1-10 ms) held the simulator's replies and the loop missed 271 periods in 30 s at 1 kHz (3 with
# the simulator above). The simulator stands in for hardware, which answers whatever this machine does.
HUB_BELOW = 5
TELEMETRY_JOINTS_BELOW = 9
SIM_BELOW = 10
TELEMETRY_BELOW = 20


def helper_priority(loop_priority: int | None, below: int) -> int | None:
    """The SCHED_FIFO priority of another process of the station (hub, side, sim): ``below`` under the loop's."""
    return max(1, loop_priority - below) if loop_priority else None


def write_resolved_config(config: TitanConfig, directory: Path) -> Path:
    """The configuration as one YAML file, so a child process loads exactly this one."""
    path = directory / "resolved-config.yaml"
    path.write_text(yaml.safe_dump(resolved_dict(config)))
    return path


def stop_child(proc: subprocess.Popen[bytes] | None, timeout: float = STOP_TIMEOUT) -> None:
    if proc is None or proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@dataclass
class Station:
    config: TitanConfig
    bus_spec: BusSpec
    driver: ArmDriver
    sim: Any = None
    sim_thread: threading.Thread | None = None
    sim_proc: subprocess.Popen[bytes] | None = None
    hub_proc: subprocess.Popen[bytes] | None = None
    service: Any = None
    workdir: Path | None = None
    _stop_sim: threading.Event = field(default_factory=threading.Event)

    @classmethod
    def create(
        cls,
        config: TitanConfig,
        *,
        bus_argument: str | None = None,
        in_process_sim: bool = False,
        sim_process: bool = False,
        sim_log: Path | None = None,
        sim_report: Path | None = None,
        lockstep: bool = False,
        rate: float | None = None,
        realtime_priority: int | None = None,
        zenoh: bool = True,
        listen: list[str] | None = None,
        connect: list[str] | None = None,
        control_socket: str | None = None,
        report: str | None = None,
        on_bus: Callable[[BusSpec], None] | None = None,
        on_open: Callable[[BusSpec], None] | None = None,
    ) -> Station:
        """``on_bus`` is called with the chosen bus before anything joins it (a recorder's listener);
        ``on_open`` once the driver listens on it, before the simulator and the telemetry side start (a
        device that powers on from then is heard from its boot-up on, while the side is still starting)."""
        hub = None
        if in_process_sim:
            # The embedded default: python-can's virtual bus, one channel per station.
            spec = BusSpec("virtual", f"titan-{uuid.uuid4().hex[:8]}", int(config.bus.bitrate), "in-process sim")
        elif sim_process:
            spec, hub = station_bus(bus_argument, config, helper_priority(realtime_priority, HUB_BELOW))
        else:
            spec = resolve_bus(bus_argument, config.bus)
        try:
            if on_bus is not None:
                on_bus(spec)
            network = BusNetwork(open_bus(spec))
            station = cls(config, spec, ArmDriver(config, network, lockstep=lockstep, rate=rate), hub_proc=hub)
        except BaseException:
            stop_child(hub)
            raise
        try:
            if on_open is not None:
                on_open(spec)
            if in_process_sim:
                from sim_device.station import SimulatedStation

                station.sim = SimulatedStation(config, open_bus(spec), lockstep=lockstep, rate=rate)
                station.sim_thread = threading.Thread(
                    target=station.sim.run, kwargs={"stop": station._stop_sim}, name="titan-sim", daemon=True
                )
                station.sim_thread.start()
            elif sim_process:
                station._spawn_sim(lockstep, rate, sim_log, sim_report, helper_priority(realtime_priority, SIM_BELOW))
            if zenoh:
                side_priority = helper_priority(realtime_priority, TELEMETRY_BELOW)
                joints_priority = helper_priority(realtime_priority, TELEMETRY_JOINTS_BELOW)
                station.service = _start_service(
                    station, listen, connect, control_socket, report, (side_priority, joints_priority)
                )
        except BaseException:
            station.close()
            raise
        return station

    def _spawn_sim(
        self, lockstep: bool, rate: float | None, log: Path | None, report: Path | None, priority: int | None
    ) -> None:
        self.workdir = Path(tempfile.mkdtemp(prefix="titan-station-"))
        argv = [*TITAN, "sim", "--bus", str(self.bus_spec), "--with-parent"]
        argv += ["--config", str(write_resolved_config(self.config, self.workdir))]
        if lockstep:
            argv.append("--lockstep")
        if rate:
            argv += ["--rate", str(rate)]
        if report:
            argv += ["--report", str(report)]
        if priority:
            argv += ["--fifo-priority", str(priority)]
        out = log.open("ab") if log is not None else None
        try:
            self.sim_proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out)
        finally:
            if out is not None:
                out.close()

    @property
    def pids(self) -> dict[str, int | None]:
        """The station's processes (this one is the driver's)."""
        import os

        return {
            "driver": os.getpid(),
            "sim": self.sim_proc.pid if self.sim_proc is not None else None,
            "hub": self.hub_proc.pid if self.hub_proc is not None else None,
            "telemetry": self.service.pid if self.service is not None else None,
        }

    def run(
        self,
        duration: float | None,
        stop: threading.Event | StopFlag,
        on_cycle: Callable[[ArmDriver], None] | None = None,
        realtime: RealtimeSettings | None = None,
    ) -> None:
        service = self.service
        if service is None:
            hook = on_cycle
        elif on_cycle is None:
            hook = service.on_cycle
        else:

            def hook(driver: ArmDriver) -> None:
                service.on_cycle(driver)
                on_cycle(driver)

        self.driver.run(duration, stop, hook, realtime)

    def close(self) -> None:
        if self.service is not None:
            self.service.close()
        self._stop_sim.set()
        if self.sim_thread is not None:
            self.sim_thread.join(timeout=2)
            self.sim.network.shutdown()
        stop_child(self.sim_proc)
        self.driver.network.shutdown()
        stop_child(self.hub_proc)
        if self.workdir is not None:
            shutil.rmtree(self.workdir, ignore_errors=True)


def _start_service(
    station: Station,
    listen: list[str] | None,
    connect: list[str] | None,
    control_socket: str | None,
    report: str | None,
    priorities: tuple[int | None, int | None],
) -> Any:
    """The telemetry side, at SCHED_FIFO ``priorities``: (its work, its wait and the joints)."""
    from titan_driver.apps.driver_service import DriverService

    return DriverService.start(
        station.config,
        station.driver,
        listen=listen,
        connect=connect,
        control_socket=control_socket,
        report=report,
        fifo_priority=priorities[0],
        joints_priority=priorities[1],
    )
