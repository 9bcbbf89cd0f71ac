"""The driver as a service on zenoh: telemetry out, the local console's commands in.

Runs on the control loop's thread through :meth:`DriverService.on_cycle`; it never blocks: the
snapshot is handed to the publisher thread, and commands are drained from a queue that zenoh's
threads fill. Which commands are accepted at all (only those from the local control endpoint) is
decided by :class:`~titan_driver.apps.telemetry.TelemetryService`.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from titan_driver.apps.telemetry import (
    CommandLimits,
    ConsoleLost,
    FmaThresholdCommand,
    FreezeCommand,
    ModeCommand,
    RateCommand,
    ReleaseCommand,
    ServiceSettings,
    StationSnapshot,
    TelemetryService,
)
from titan_driver.arm.pose import rotation_to_rpy
from titan_driver.config import resolved_dict
from titan_driver.config.models import TitanConfig
from titan_driver.control.driver import MODES, ArmDriver, Event, Mode
from titan_driver.errors import TitanError

log = logging.getLogger(__name__)


def rotation_to_quaternion(r: np.ndarray) -> list[float]:
    """Rotation matrix -> quaternion (x, y, z, w), Shepperd's method."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    return [x, y, z, w]


class DriverService:
    """Publishes the driver's state and applies the console's commands."""

    def __init__(self, config: TitanConfig, driver: ArmDriver, telemetry: TelemetryService) -> None:
        self.config = config
        self.driver = driver
        self.telemetry = telemetry
        self._every = max(1, round(driver.rate / config.telemetry.telemetry_rate))
        self._count = 0
        self._last_q: np.ndarray | None = None
        self._last_t = 0.0
        self.publish_cost = 0.0
        self.commands_applied = 0
        self.commands_rejected = 0
        self._limits = CommandLimits.from_config(config).as_dict()
        driver.event_listeners.append(self._forward_event)

    @classmethod
    def start(
        cls,
        config: TitanConfig,
        driver: ArmDriver,
        *,
        listen: list[str] | None = None,
        connect: list[str] | None = None,
        control_socket: str | None = None,
    ) -> DriverService:
        settings = ServiceSettings.from_config(
            config,
            listen=tuple(listen) if listen else None,
            connect=tuple(connect) if connect else None,
            control_socket=control_socket,
        )
        telemetry = TelemetryService(settings, config_provider=lambda: resolved_dict(config)).start()
        return cls(config, driver, telemetry)

    def close(self) -> None:
        self.telemetry.close()

    # events ----------------------------------------------------------------------------------
    def _forward_event(self, event: Event) -> None:
        self.telemetry.event(event.kind, driver_time=round(event.stamp, 6), **event.info)

    # per cycle -------------------------------------------------------------------------------
    def on_cycle(self, driver: ArmDriver) -> None:
        for command in self.telemetry.drain_commands():
            self._apply(command)
        self._count += 1
        if self._count % self._every == 0:
            t0 = time.perf_counter()
            self.telemetry.submit(self.snapshot())
            self.publish_cost = time.perf_counter() - t0

    def _apply(self, command: object) -> None:
        d = self.driver
        try:
            if isinstance(command, ConsoleLost):
                d.freeze("console lost")
            elif isinstance(command, FreezeCommand):
                d.freeze("operator")
            elif isinstance(command, ReleaseCommand):
                d.release(confirm=command.confirm)
            elif isinstance(command, RateCommand):
                if command.space == "joint":
                    d.jog_joints(np.array(command.rate))
                else:
                    d.set_cartesian_rate(np.array(command.rate))
            elif isinstance(command, FmaThresholdCommand):
                d.set_fma_threshold(command.dof, command.threshold)
            elif isinstance(command, ModeCommand):
                self._set_mode(command.mode)
            self.commands_applied += 1
        except TitanError as exc:
            self.commands_rejected += 1
            self.telemetry.reject(command, str(exc))  # type: ignore[arg-type]

    def _set_mode(self, mode: str) -> None:
        self.driver.request_mode(mode)

    def snapshot(self) -> StationSnapshot:
        d = self.driver
        now = d.clock.now()
        q = d.q.copy()
        if d.mode == Mode.CARTESIAN and self.config.control.approach == "torque":
            velocity = d.qd.tolist()
        elif self._last_q is not None and now > self._last_t:
            velocity = ((q - self._last_q) / (now - self._last_t)).tolist()
        else:
            velocity = [0.0] * 6
        self._last_q, self._last_t = q, now
        pose = d.kinematics.forward(q)
        wrench = d.jr3.wrench
        fma = getattr(d, "fma_state", None)
        snap = StationSnapshot(
            stamp=time.time(),
            joint_position=q.tolist(),
            joint_velocity=velocity,
            joint_effort=d.effort.tolist(),
            joint_lower=d.limits.lower.tolist(),
            joint_upper=d.limits.upper.tolist(),
            position=pose.position.tolist(),
            orientation=rotation_to_quaternion(pose.rotation),
            rpy=list(rotation_to_rpy(pose.rotation)),
            force=list(wrench.force) if wrench else [0.0, 0.0, 0.0],
            torque=list(wrench.torque) if wrench else [0.0, 0.0, 0.0],
            mode=d.mode.value,
            modes=list(MODES),
            frozen=d.mode in (Mode.FROZEN, Mode.FAULT, Mode.STARTING),
            nodes={
                **{f"sp{n.node_id}": (n.state.name.lower() if n.state is not None else "missing") for n in d.nodes},
                "jr3": "operational" if d.jr3.ready else d.jr3.phase.value,
            },
            jr3_state="ok" if d.jr3.ready and not d.jr3.stale() else ("stale" if d.jr3.ready else d.jr3.phase.value),
            faults=[d.fault_reason] if d.fault_reason else [],
            loop_rate_hz=d.stats.rate if not d.lockstep else d.rate,
            deadline_misses=d.stats.deadline_misses,
            worst_cycle_s=d.stats.worst_cycle,
            bus_load=d.bus_load,
            console_present=self.telemetry.console_present,
            frames_rejected=d.rejected_counts(),
            valves_held=bool(d.status_valves_held),
            operator_limits=self._limits,
        )
        if fma is not None:
            snap.fma_threshold = [float(v) for v in fma.threshold]
            snap.fma_value = [float(v) for v in fma.value]
            snap.fma_tripped = [bool(v) for v in fma.tripped]
            snap.fma_action = [str(a) for a in fma.action]
        return snap
