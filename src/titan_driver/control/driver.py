"""The arm driver's cycle: SYNC, feedback, watchdogs, the active motion mode, commands.

One ``cycle()`` is one control period. The same code runs on wall time (paced by ``run()``) and in
lockstep (the simulator advances one period per SYNC; ``run()`` then goes as fast as replies come).

Fail-safe rules, applied every cycle before any motion is computed:

* a servo node without heartbeat for ``heartbeat_timeout`` -> FAULT: every node is told to hold
  (valves closed, ``enable = 0``), nothing moves until the operator releases;
* a node that boots again (boot-up heartbeat) is restarted (NMT start) and the JR3 is re-initialised
  on its boot-up frame; after recovery the arm stays FROZEN until released;
* stale or saturated JR3 data in a force-controlled mode -> FROZEN (hold position).

Cartesian mode (``control.cartesian``): the stability guard checks the configured impedance at
construction (the driver refuses to start with a StabilityError naming the DOF) and every run-time
change. The operator API for it, used by the zenoh service:

* ``enter_cartesian(approach=None)``: hand-controller mode from HOLD/JOINT; tares the JR3 with the
  last ``TARE_WINDOW`` s of free-space readings;
* ``set_cartesian_rate(rates6)``: m/s, rad/s in the base frame; expires after ``control.rate_expiry``;
* ``set_fma_threshold(dof, value)``: N or N m, 0 = unsupervised;
* ``set_impedance(params, ramp_time=None)``: ramped; StabilityError if the guard refuses it;
* ``set_force_target(dof, surface, force, press_direction=-1, estimate=False)`` / ``clear_force_target()``;
* properties ``tool_pose``, ``base_wrench``, ``fma_state``, ``estimator_report``, ``cartesian_report``.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from jr3.client import Jr3Client
from titan_driver.arm import JOINT_NAMES, TitanKinematics, from_arm_config
from titan_driver.clock import Clock, LockstepClock, WallClock
from titan_driver.config.models import TitanConfig
from titan_driver.control.cartesian import (
    TARE_WINDOW,
    CartesianController,
    impedance_from_config,
    make_force_target_spec,
    tracking_guard,
)
from titan_driver.control.fma import FmaState
from titan_driver.control.impedance import ImpedanceParams, dof_index
from titan_driver.control.loop import LoopStats, sleep_until
from titan_driver.control.stability_guard import StabilityGuard
from titan_driver.control.stiffness_estimator import StiffnessEstimate
from titan_driver.devices.servo import ServoProcessorClient
from titan_driver.errors import CommandRejected, ConfigError, StabilityError
from titan_driver.protocol.ids import SYNC_ID
from titan_driver.protocol.nmt import NodeState
from titan_driver.transport.network import BusNetwork

log = logging.getLogger(__name__)


CARTESIAN_DOF_NAMES = ("X", "Y", "Z", "roll", "pitch", "yaw")


SETTLE_TOLERANCE = 1e-3  # rad: a joint move has settled when every joint is this close to its target
SETTLE_TIMEOUT = 1.0  # s


class Mode(Enum):
    STARTING = "starting"
    HOLD = "hold"  # operational, holding the last commanded joint position
    JOINT = "joint"  # joint moves and jogs
    CARTESIAN = "cartesian"  # hand controller through impedance control
    FROZEN = "frozen"  # freeze: hold position until released
    FAULT = "fault"  # valves closed until released


@dataclass
class Event:
    stamp: float
    kind: str
    info: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"stamp": round(self.stamp, 6), "kind": self.kind, **self.info}


class JointMove:
    """A straight-line joint move at a bounded joint speed."""

    def __init__(self, start: np.ndarray, target: np.ndarray, speed: np.ndarray) -> None:
        self.start = start.copy()
        self.target = target.copy()
        span = np.abs(target - start)
        self.duration = float(np.max(span / speed)) if span.any() else 0.0
        self.elapsed = 0.0

    def step(self, dt: float) -> np.ndarray:
        self.elapsed = min(self.duration, self.elapsed + dt)
        s = 1.0 if self.duration == 0 else self.elapsed / self.duration
        return self.start + s * (self.target - self.start)

    @property
    def done(self) -> bool:
        return self.elapsed >= self.duration


class ArmDriver:
    """Owns the devices on one bus and runs the control cycle."""

    def __init__(
        self,
        config: TitanConfig,
        network: BusNetwork,
        *,
        lockstep: bool,
        rate: float | None = None,
        reply_timeout: float | None = None,
    ) -> None:
        self.config = config
        self.network = network
        self.lockstep = lockstep
        self.rate = rate or config.control.rate
        self.period = 1.0 / self.rate
        self.clock: Clock = LockstepClock(self.period) if lockstep else WallClock()
        # How long a cycle waits for its feedback: in lockstep the simulator may be slow (a VM).
        self.reply_timeout = reply_timeout if reply_timeout is not None else (2.0 if lockstep else 0.6 * self.period)
        self.stats = LoopStats(self.period, config.control.deadline_slack)
        self.events: list[Event] = []
        self.event_listeners: list[Callable[[Event], None]] = []
        geometry, self.limits = from_arm_config(config.arm)
        self.kinematics = TitanKinematics(geometry, self.limits)
        self.max_joint_speed = np.array([j.max_velocity for j in config.arm.joints])
        self.nodes = [
            ServoProcessorClient(
                network,
                n.node_id,
                [config.arm.joint_index(j) for j in n.joints],
                heartbeat_timeout=config.arm.heartbeat_timeout,
                clock=self.clock,
                position_limits=[
                    (
                        config.arm.joints[config.arm.joint_index(j)].lower,
                        config.arm.joints[config.arm.joint_index(j)].upper,
                    )
                    for j in n.joints
                ],
                max_velocities=[config.arm.joints[config.arm.joint_index(j)].max_velocity for j in n.joints],
                period=self.period,
                on_event=self._device_event,
            )
            for n in config.arm.nodes
        ]
        self.jr3 = Jr3Client(
            network,
            node_id=config.jr3.node_id,
            clock=self.clock,
            filter_cutoff=config.jr3.filter_cutoff,
            zero_delay=config.jr3.zero_delay,
            stale_timeout=max(config.jr3.stale_timeout, 2.5 * self.period),
            force_full_scales=config.jr3.force_full_scale,
            moment_full_scales=config.jr3.moment_full_scale,
            period=self.period,
            on_event=self._device_event,
        )
        self.mode = Mode.STARTING
        self.q = np.zeros(6)
        self.qd = np.zeros(6)
        self.effort = np.zeros(6)
        self.q_command = np.zeros(6)
        self._have_feedback = False
        self._replies_ok = True
        self.missed_replies = 0
        self._move: JointMove | None = None
        self._settle_started: float | None = None
        self._jog = np.zeros(6)
        self._jog_stamp = -1.0
        self._fault_reason = ""
        self._bits_cycle_start = 0
        self.bus_load = 0.0
        self._wrench_history: deque[tuple[float, ...]] = deque(maxlen=max(1, round(TARE_WINDOW * self.rate)))
        self._wrench_counter: int | None = None
        # The stability guard: refuse to start with an impedance outside the boundary (with margin).
        self.stability_guard = self._guard(config.control.approach)
        self.stability_guard.check(self._configured_impedance(config.control.approach))
        self.cartesian_controller: Any = CartesianController(self, config.control.approach)
        network.apply_kernel_filters()

    # events ----------------------------------------------------------------------------------
    def emit(self, kind: str, **info: Any) -> None:
        event = Event(self.clock.now(), kind, info)
        self.events.append(event)
        del self.events[:-1000]
        for listener in self.event_listeners:
            listener(event)

    def _device_event(self, kind: str, info: dict[str, Any]) -> None:
        self.emit(kind, **info)
        if kind == "node_boot" and self.mode not in (Mode.STARTING,):
            self._set_mode(Mode.FROZEN if self.mode != Mode.FAULT else Mode.FAULT, f"node {info['node']} rebooted")

    def _set_mode(self, mode: Mode, reason: str = "") -> None:
        if mode != self.mode:
            old, self.mode = self.mode, mode
            self.emit("mode", old=old.value, new=mode.value, reason=reason)

    # operator API ----------------------------------------------------------------------------
    def move_joints(self, target: np.ndarray, speed_fraction: float = 0.5) -> None:
        """Move to ``target`` (rad) along a straight joint-space line; rejected beyond limits."""
        target = np.asarray(target, dtype=float)
        if target.shape != (6,) or not np.isfinite(target).all():
            raise CommandRejected(f"a joint target needs 6 finite angles, got {target!r}")
        for i, name in enumerate(JOINT_NAMES):
            if not self.limits.lower[i] <= target[i] <= self.limits.upper[i]:
                raise CommandRejected(
                    f"joint {name}: target {np.degrees(target[i]):.2f} deg is beyond its limits "
                    f"[{np.degrees(self.limits.lower[i]):.1f}, {np.degrees(self.limits.upper[i]):.1f}] deg"
                )
        if self.mode in (Mode.FAULT, Mode.FROZEN, Mode.STARTING):
            raise CommandRejected(f"the arm is {self.mode.value}: release it first")
        self._move = JointMove(self.q_command, target, self.max_joint_speed * speed_fraction)
        self._set_mode(Mode.JOINT, "joint move")
        self.emit("command_accepted", command="move_joints", target=[round(float(t), 6) for t in target])

    @property
    def joint_move(self) -> JointMove | None:
        """The joint move under way, if any."""
        return self._move

    def jog_joints(self, rates: np.ndarray) -> None:
        rates = np.asarray(rates, dtype=float)
        limit = self.config.control.joint_jog_limit
        if rates.shape != (6,) or not np.isfinite(rates).all() or np.abs(rates).max() > limit:
            raise CommandRejected(f"joint jog rates must be 6 values within ±{limit:.3f} rad/s")
        if self.mode in (Mode.FAULT, Mode.FROZEN, Mode.STARTING):
            raise CommandRejected(f"the arm is {self.mode.value}: release it first")
        self._move = None
        self._jog = rates
        self._jog_stamp = self.clock.now()
        self._set_mode(Mode.JOINT, "joint jog")

    def freeze(self, reason: str = "operator") -> None:
        """Hold position now; works in every mode, even during a fault (it then stays closed)."""
        self._move = None
        self._jog[:] = 0
        if self.mode != Mode.FAULT:
            self.q_command = self.q.copy() if self._have_feedback else self.q_command
            self._set_mode(Mode.FROZEN, reason)
        self.emit("freeze", reason=reason)

    def release(self) -> None:
        if self.mode == Mode.FAULT and not self.devices_healthy():
            raise CommandRejected(f"cannot release: {self._fault_reason}")
        if self.mode in (Mode.FROZEN, Mode.FAULT):
            self.q_command = self.q.copy()
            self._set_mode(Mode.HOLD, "released")
            self.emit("release")

    # cartesian mode (control.cartesian) ------------------------------------------------------
    def _guard(self, approach: str) -> StabilityGuard:
        """The guard of an approach (see ``control.cartesian.tracking_guard`` for the torque based one)."""
        if approach not in ("position", "torque"):
            raise ConfigError(f"control approach {approach!r} must be 'position' or 'torque'")
        if approach == "torque":
            return tracking_guard(self.config.control.stability, self.period)
        return StabilityGuard.from_config(self.config.control.stability, "position", self.period)

    def _configured_impedance(self, approach: str) -> ImpedanceParams:
        c = self.config.control
        section = c.torque_impedance if approach == "torque" and c.torque_impedance is not None else c.impedance
        return impedance_from_config(section)

    def enter_cartesian(self, approach: str | None = None) -> None:
        """Switch to hand-controller (impedance) mode at the present pose; the arm stays put until rates come.

        ``approach`` (position | torque; default: the configured one) must pass the stability guard. The
        JR3 is tared with the mean of the last readings taken outside cartesian mode (tool in free space).
        """
        if self.mode in (Mode.FAULT, Mode.FROZEN, Mode.STARTING) or not self._have_feedback:
            raise CommandRejected(f"the arm is {self.mode.value}: release it first")
        if not self.jr3.ready or self.jr3.stale():
            raise CommandRejected("cartesian mode needs fresh JR3 data; the sensor is not running")
        wanted = approach or self.cartesian_controller.approach
        if wanted != self.cartesian_controller.approach:
            guard = self._guard(wanted)
            guard.check(self._configured_impedance(wanted))
            spec = self.cartesian_controller.target_spec
            self.stability_guard = guard
            self.cartesian_controller = CartesianController(self, wanted)  # type: ignore[arg-type]
            if spec is not None:
                self.cartesian_controller.engage_force_target(spec)
        self._move = None
        self._jog[:] = 0
        tare = np.mean(np.array(self._wrench_history), axis=0) if self._wrench_history else None
        self.cartesian_controller.start(self, tare)
        self._set_mode(Mode.CARTESIAN, f"cartesian ({self.cartesian_controller.approach} based)")
        self.emit(
            "command_accepted",
            command="enter_cartesian",
            approach=self.cartesian_controller.approach,
            tare=None if tare is None else [round(float(v), 4) for v in tare],
        )

    def set_cartesian_rate(self, rates: Any) -> None:
        """Hand-controller rates (X, Y, Z m/s; roll, pitch, yaw rad/s; base frame), valid for rate_expiry."""
        if self.mode != Mode.CARTESIAN:
            raise CommandRejected(f"rates need cartesian mode; the arm is {self.mode.value}")
        self.cartesian_controller.command_rate(self.clock.now(), rates)

    def set_fma_threshold(self, dof: int | str, value: float) -> None:
        """FMA threshold of one DOF (N for X, Y, Z; N m for roll, pitch, yaw; 0 = unsupervised).

        Ramped while force control runs (cartesian mode); at once otherwise, since nothing is then
        commanded from it (and the ramp only advances with the cartesian cycle).
        """
        try:
            i = dof_index(dof)
            ramp = None if self.mode == Mode.CARTESIAN else 0.0
            events = self.cartesian_controller.fma.set_threshold(i, value, ramp_time=ramp)
        except ConfigError as exc:
            raise CommandRejected(str(exc)) from exc
        for ev in events:
            self.emit("fma_release", dof=ev.dof, value=ev.value, threshold=ev.threshold, action=ev.action)
        self.emit("fma_threshold", dof=CARTESIAN_DOF_NAMES[i], threshold=float(value))

    def set_impedance(self, params: ImpedanceParams | Any, ramp_time: float | None = None) -> None:
        """New target impedance (ImpedanceParams or anything with mass/damping/stiffness), ramped.

        Raises StabilityError (and emits ``impedance_rejected``) when the stability guard refuses it.
        """
        if not isinstance(params, ImpedanceParams):
            try:
                params = ImpedanceParams(params.mass, params.damping, params.stiffness)
            except (AttributeError, ConfigError, TypeError, ValueError) as exc:
                raise CommandRejected(f"impedance needs mass, damping, stiffness (6 each): {exc}") from exc
        try:
            self.stability_guard.check(params)
        except StabilityError as exc:
            self.emit("impedance_rejected", reason=str(exc))
            raise
        self.cartesian_controller.set_params(params, ramp_time)
        self.emit(
            "impedance", mass=params.mass.tolist(), damping=params.damping.tolist(), stiffness=params.stiffness.tolist()
        )

    def set_force_target(
        self, dof: int | str, surface: float, force: float, *, press_direction: int = -1, estimate: bool = False
    ) -> None:
        """Press along ``dof`` against the surface at ``surface`` (base frame, m or rad) with ``force`` N.

        The contact setpoint bounds the virtual trajectory, so a rate toward the surface carries the arm
        into contact and stops there; ``estimate`` places it with the online K_e estimate (4.3.1).
        """
        spec = make_force_target_spec(dof, surface, force, press_direction=press_direction, estimate=estimate)
        self.cartesian_controller.engage_force_target(spec)
        self.emit(
            "force_target",
            dof=CARTESIAN_DOF_NAMES[spec.dof],
            surface=spec.surface,
            force=spec.force,
            estimate=spec.estimate,
        )

    def clear_force_target(self) -> None:
        self.cartesian_controller.disengage_force_target()
        self.emit("force_target", dof=None)

    @property
    def tool_pose(self) -> Any:
        """The measured tool pose (titan_driver.arm.Pose) from the last joint feedback."""
        return self.kinematics.forward(self.q)

    @property
    def base_wrench(self) -> np.ndarray:
        """Contact wrench on the tool, base frame (N, N m), as cartesian mode sees it (tared)."""
        if self.mode == Mode.CARTESIAN:
            return self.cartesian_controller.wrench.copy()
        w = self.jr3.wrench
        if w is None:
            return np.zeros(6)
        r = self.tool_pose.rotation
        return np.concatenate([r @ np.array(w.force), r @ np.array(w.torque)])

    @property
    def fma_state(self) -> FmaState:
        return self.cartesian_controller.fma.state

    @property
    def estimator_report(self) -> StiffnessEstimate:
        return self.cartesian_controller.estimate

    @property
    def cartesian_report(self) -> dict[str, Any]:
        return self.cartesian_controller.report()

    # health ----------------------------------------------------------------------------------
    @property
    def fault_reason(self) -> str:
        """Why the arm is in FAULT ("" in any other mode)."""
        return self._fault_reason if self.mode == Mode.FAULT else ""

    def devices_healthy(self) -> bool:
        return all(n.operational for n in self.nodes) and self.jr3.ready

    def _check_watchdogs(self) -> None:
        for node in self.nodes:
            alive = node.watchdog.check()
            if not alive and node.watchdog.lost_at is not None and node.state is not None:
                if self.mode != Mode.FAULT:
                    self._fault_reason = f"servo node {node.node_id} lost (no heartbeat)"
                    self.emit(
                        "heartbeat_lost",
                        node=node.node_id,
                        silent_for=round(self.clock.now() - (node.watchdog.last_seen or 0.0), 6),
                    )
                    self._set_mode(Mode.FAULT, self._fault_reason)
                node.state = None  # so that a fresh boot-up or heartbeat brings it back

    # the cycle -------------------------------------------------------------------------------
    def _start_nodes(self) -> None:
        for node in self.nodes:
            if node.state in (NodeState.PRE_OPERATIONAL, NodeState.BOOT_UP, NodeState.STOPPED):
                node.start()
        self.jr3.step()

    def _collect_feedback(self, fresh_before: list[int]) -> bool:
        """Wait until every operational node sent its positions for this cycle (or the timeout)."""

        pairs = list(zip(self.nodes, fresh_before, strict=True))
        operational = NodeState.OPERATIONAL

        def complete() -> bool:  # called once per frame received: a plain loop, no generator
            for n, f in pairs:  # noqa: SIM110
                if n.cycles_fresh <= f and n.state == operational:
                    return False
            return True

        waiting = any(n.state == NodeState.OPERATIONAL for n in self.nodes)
        if not waiting:
            if not self.lockstep:
                self.network.poll(0.0)  # nobody owes us feedback: serve what is there
                return False
            # In lockstep a node that is not operational answers each SYNC with its heartbeat: wait for
            # one, so that the driver never runs ahead of the simulator (queued SYNCs would come back
            # as stale feedback, a growing delay).
            beats = sum(n.heartbeats for n in self.nodes)
            timeout = self.reply_timeout if self._replies_ok else min(self.reply_timeout, 0.2)
            self._replies_ok = self.network.poll_until(lambda: sum(n.heartbeats for n in self.nodes) > beats, timeout)
            self.network.poll(0.0)
            return False
        # After a cycle without replies wait less, so a dead node is detected in few wall seconds.
        timeout = self.reply_timeout if self._replies_ok else min(self.reply_timeout, 0.2)
        self._replies_ok = self.network.poll_until(complete, timeout)
        self.network.poll(0.0)
        if not self._replies_ok:
            self.missed_replies += 1
        return self._replies_ok

    def _read_state(self) -> None:
        for node in self.nodes:
            fb = node.feedback
            for k, i in enumerate(node.joint_indices):
                self.q[i] = fb.positions[k]
                self.qd[i] = fb.velocities[k]
                self.effort[i] = fb.efforts[k]
        w = self.jr3.wrench
        if w is not None and w.counter != self._wrench_counter and self.mode != Mode.CARTESIAN:
            self._wrench_counter = w.counter
            self._wrench_history.append((*w.force, *w.torque))
        if not self._have_feedback and all(n.feedback.position_stamp is not None for n in self.nodes):
            self._have_feedback = True
            self.q_command = self.q.copy()

    def cycle(self) -> None:
        start = time.monotonic()
        fresh_before = [n.cycles_fresh for n in self.nodes]
        bits0 = self.network.bits_sent + self.network.bits_received
        self.network.send(SYNC_ID)
        if isinstance(self.clock, LockstepClock):
            self.clock.tick()
        self._collect_feedback(fresh_before)
        work_start = time.monotonic()
        self._read_state()
        self._check_watchdogs()
        self._start_nodes()
        if self.mode == Mode.STARTING and self.devices_healthy() and self._have_feedback:
            self._set_mode(Mode.HOLD, "all nodes operational, JR3 ready")
        elif self.mode == Mode.FAULT and self.devices_healthy() and self._have_feedback:
            self.emit("recovered", reason=self._fault_reason)
            self.q_command = self.q.copy()
            self._set_mode(Mode.FROZEN, "recovered from fault: release to move")
        self._compute_and_send()
        end = time.monotonic()
        self.stats.record(start, end - work_start, end, lockstep=self.lockstep)
        bits = self.network.bits_sent + self.network.bits_received - bits0
        self.bus_load = bits / (self.period * self.config.bus.bitrate)

    def _compute_and_send(self) -> None:
        enable = True
        if self.mode in (Mode.STARTING, Mode.FAULT) or not self._have_feedback:
            enable = False
        elif self.mode == Mode.JOINT:
            if self._move is not None:
                self.q_command = self._move.step(self.period)
                if self._move.done:
                    self._move = None
                    self._settle_started = self.clock.now()
                    self.emit("move_done", error_max=float(np.max(np.abs(self.q - self.q_command))))
            elif self._settle_started is not None:
                # The joints lag their command; report once they are within tolerance, or after 1 s.
                error = float(np.max(np.abs(self.q - self.q_command)))
                waited = self.clock.now() - self._settle_started
                if error < SETTLE_TOLERANCE or waited >= SETTLE_TIMEOUT:
                    self._settle_started = None
                    self.emit(
                        "move_settled",
                        error_max=error,
                        settle_time=round(waited, 6),
                        within_tolerance=error < SETTLE_TOLERANCE,
                    )
            if self._move is None and self.clock.now() - self._jog_stamp <= self.config.control.rate_expiry:
                self.q_command = self.limits.clip(self.q_command + self._jog * self.period)
        elif self.mode == Mode.CARTESIAN and self.cartesian_controller is not None:
            self.cartesian_controller.cycle(self)
            return
        self.send_positions(self.q_command, enable)

    def send_positions(self, q: np.ndarray, enable: bool = True) -> None:
        for node in self.nodes:
            if node.state == NodeState.OPERATIONAL:
                node.send_positions([float(q[i]) for i in node.joint_indices], enable)

    def send_torques(self, tau: np.ndarray, enable: bool = True) -> None:
        for node in self.nodes:
            if node.state == NodeState.OPERATIONAL:
                node.send_torques([float(tau[i]) for i in node.joint_indices], enable)

    # running ---------------------------------------------------------------------------------
    def run(
        self,
        duration: float | None = None,
        stop: Any = None,
        on_cycle: Callable[[ArmDriver], None] | None = None,
    ) -> None:
        """Cycle until ``duration`` (driver clock, s) or ``stop.is_set()``."""
        t0 = self.clock.now()
        next_start = time.monotonic()
        while duration is None or self.clock.now() - t0 < duration - 1e-9:
            if stop is not None and stop.is_set():
                break
            self.cycle()
            if on_cycle is not None:
                on_cycle(self)
            if not self.lockstep:
                next_start += self.period
                if time.monotonic() > next_start + self.period:
                    next_start = time.monotonic()  # overran badly: do not try to catch up in a burst
                sleep_until(next_start)

    def status(self) -> dict[str, Any]:
        pct = self.stats.work_percentiles()
        return {
            "time": round(self.clock.now(), 6),
            "mode": self.mode.value,
            "nodes": {str(n.node_id): (n.state.name.lower() if n.state is not None else "lost") for n in self.nodes},
            "jr3": self.jr3.phase.value,
            "fault": self.fault_reason,
            "joints": {
                "name": list(JOINT_NAMES),
                "position": self.q.tolist(),
                "command": self.q_command.tolist(),
            },
            "wrench": None
            if self.jr3.wrench is None
            else {
                "force": list(self.jr3.wrench.force),
                "torque": list(self.jr3.wrench.torque),
                "stamp": round(self.jr3.wrench.stamp, 6),
            },
            "loop": {
                "rate_hz": self.rate,
                "cycles": self.stats.cycles,
                "deadline_misses": self.stats.deadline_misses,
                "worst_work_s": self.stats.worst_work,
                "work_median_s": pct["median"],
                "work_p99_s": pct["p99"],
            },
            "bus": {
                "load": self.bus_load,
                "drops": self.network.drops.as_dict(),
                "error_frames": self.network.health.error_frames,
                "state": self.network.health.state.value,
            },
        }
