"""The driver's telemetry and commands in the loop's own process, for lockstep runs that have no deadline.

A real-time station keeps zenoh out of the loop's process (:mod:`titan_driver.apps.driver_service`, the
telemetry side). A lockstep experiment recorded in-process (``titan experiment contact --record``,
:mod:`titan_driver.apps.recorder.local`) has no deadline to miss, so this builds each picked cycle's
:class:`StationSnapshot` here and hands it to a telemetry object (``submit``, ``event``,
``drain_commands``, ``reject``) in the same process.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from titan_driver.apps.operator_commands import apply_command
from titan_driver.apps.telemetry import (
    CommandLimits,
    StationSnapshot,
    TelemetryService,
)
from titan_driver.apps.telemetry.side import rotation_to_quaternion
from titan_driver.arm.pose import rotation_to_rpy
from titan_driver.config.models import TitanConfig
from titan_driver.control.driver import MODES, ArmDriver, Event, Mode
from titan_driver.errors import TitanError

log = logging.getLogger(__name__)


class LocalDriverService:
    """Builds snapshots in this process and applies the commands its telemetry object drains."""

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
            apply_command(d, command)
            self.commands_applied += 1
        except TitanError as exc:
            self.commands_rejected += 1
            self.telemetry.reject(command, str(exc))  # type: ignore[arg-type]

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
        tool_wrench = d.tool_wrench.tolist()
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
            force=tool_wrench[:3],  # tool weight and tare removed (control.tool_load)
            torque=tool_wrench[3:],
            raw_force=list(wrench.force) if wrench else [0.0, 0.0, 0.0],
            raw_torque=list(wrench.torque) if wrench else [0.0, 0.0, 0.0],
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
