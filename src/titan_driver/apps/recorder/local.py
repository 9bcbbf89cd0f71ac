"""Recording a station that runs in this process in lockstep (the thesis experiment): no deadline to miss.

A real-time station is recorded by the ``titan record`` process; a lockstep run (``titan experiment
contact --record DIR``) has no deadlines, so here a listener on the same python-can channel takes every
frame of both sides, and the driver's telemetry payloads (the same builders as on zenoh) are handed
to the recorder at the telemetry rate, counted in cycles, stamped (log and publish time) with the
driver's lockstep clock; CAN frames too (the cycle during which the listener took them), so both files
share one time axis: driver time from the wall-clock moment the run started.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from titan_driver.apps.recorder.core import Recorder
from titan_driver.apps.recorder.files import describe_config
from titan_driver.config import resolved_dict
from titan_driver.transport.bus import BusSpec, open_bus
from titan_driver.wire import payloads
from titan_driver.wire.keys import ArmKeys


class _LocalTelemetry:
    """What :class:`DriverService` needs of a telemetry service, writing to a recorder instead of zenoh."""

    console_present = False

    def __init__(self, recorder: Recorder, keys: ArmKeys, status_every: int, clock: Any, epoch: float) -> None:
        self.recorder = recorder
        self.clock = clock
        self.epoch = epoch
        """Driver time 0 on the wall clock: stamps are the driver's (lockstep) cycle times."""
        self.keys = keys
        self.status_every = max(1, status_every)
        self._n = 0

    def submit(self, snapshot: Any) -> None:
        snapshot.stamp = self.epoch + self.clock.now()
        ns = round(snapshot.stamp * 1e9)
        for topic, build in payloads.FAST_BUILDERS.items():
            self.recorder.telemetry(self.keys.topic(topic), payloads.encode(build(snapshot)), ns)
        if self._n % self.status_every == 0:
            self.recorder.telemetry(self.keys.status, payloads.encode(payloads.status_payload(snapshot)), ns)
        self._n += 1

    def event(self, kind: str, **fields: Any) -> None:
        stamp = self.epoch + float(fields.get("driver_time", self.clock.now()))
        body = payloads.event_payload(stamp, kind, **fields)
        self.recorder.telemetry(self.keys.events, payloads.encode(body), round(stamp * 1e9))

    def drain_commands(self) -> list[Any]:
        return []

    def reject(self, command: Any, reason: str) -> None:
        self.event("command_rejected", source="local", reason=reason)

    def close(self) -> None:
        pass


class LocalRecording:
    """Attach to an in-process lockstep station: a bus listener thread and the driver's payloads."""

    def __init__(self, cfg: Any, spec: BusSpec, directory: Path, black_box: bool = False) -> None:
        self.config = cfg
        self.epoch = time.time()
        self.clock: Any = None
        self.keys = ArmKeys(cfg.arm.name)
        self.recorder = Recorder(
            cfg.record,
            cfg.arm.name,
            directory=directory,
            can_channel=str(spec.channel),
            metadata={**describe_config(cfg), "bus": str(spec), "lockstep": "true"},
            black_box=black_box,
        ).start()
        self.recorder.telemetry(self.keys.config, payloads.encode(resolved_dict(cfg)), round(self.epoch * 1e9))
        self.bus = open_bus(spec)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True, name="titan-record-can")
        self._thread.start()
        self.service: Any = None

    @classmethod
    def before_start(cls, cfg: Any, spec: BusSpec, directory: Path, black_box: bool = False) -> LocalRecording:
        """Join the bus before the simulator and the driver do, so the boot-up frames are in the log."""
        return cls(cfg, spec, directory, black_box)

    def attach(self, station: Any) -> None:
        from titan_driver.apps.local_service import LocalDriverService

        cfg = self.config
        status_every = round(float(cfg.telemetry.telemetry_rate) / float(cfg.telemetry.status_rate))
        self.clock = station.driver.clock
        self.telemetry = _LocalTelemetry(self.recorder, self.keys, status_every, self.clock, self.epoch)
        self.service = LocalDriverService(cfg, station.driver, self.telemetry)  # type: ignore[arg-type]

    def on_cycle(self, driver: Any) -> None:
        if self.service is not None:
            self.service.on_cycle(driver)

    def _stamp(self, msg: Any) -> Any:
        msg.timestamp = self.epoch + (self.clock.now() if self.clock is not None else 0.0)
        return msg

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None:
                self.recorder.frame(self._stamp(msg))

    def close(self) -> Recorder:
        self._stop.set()
        self._thread.join(timeout=2)
        while (msg := self.bus.recv(0.0)) is not None:  # what was still queued at the end
            self.recorder.frame(self._stamp(msg))
        self.bus.shutdown()
        self.recorder.close()
        return self.recorder
