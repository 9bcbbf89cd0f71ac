"""The arm driver's cycle: SYNC, feedback, watchdogs, the active motion mode, commands.

One ``cycle()`` is one control period. The same code runs on wall time (paced by ``run()``) and in
lockstep (the simulator advances one period per SYNC; ``run()`` then goes as fast as replies come).

Fail-safe rules, applied every cycle before any motion is computed:

* trusted holds: ``q_command`` is the last position the operator or the controller commanded. Only the
  very first feedback (start-up, nothing commanded yet) becomes a command; hold, freeze, fault, recovery
  and re-initialisation keep ``q_command`` and never take it from measured feedback;
* a servo node without heartbeat for ``heartbeat_timeout``, or one whose heartbeat says anything but
  operational (after start-up, outside its own reboot) -> FAULT: every node is told to hold with its
  valves closed (``enable = 0``, the commanded setpoint unchanged);
* a servo processor's own fault (``fault_reason``: EMCY or the STATUS fault bit) -> FAULT with its reason;
* recovery from a lost node -> FROZEN with the valves still closed ("valves held": ``enable = 0`` and the
  commanded setpoint on the wire), never motion by itself. Only the operator's :meth:`ArmDriver.release`
  opens the valves, and it needs ``confirm=True`` when a joint is farther than
  ``control.limits.release_confirm_distance`` from its command (the servo then drives it back to the
  command). A node that comes back that far is itself a FAULT naming the node and joint;
* a node that boots again (boot-up heartbeat) is restarted (NMT start) -> FROZEN with valves held; the
  JR3 is re-initialised on its boot-up frame (in cartesian mode: FROZEN, and no re-zero);
* more than ``control.rejected_frames_freeze`` cyclic frames of one node (or the JR3) rejected in a row
  -> FROZEN with the reason;
* stale or saturated JR3 data in a force-controlled mode -> FROZEN (hold position);
* every setpoint sent passes one final guard (:meth:`ArmDriver.send_positions`): finite, within the
  joint limits, and no joint changes by more than its ``max_velocity`` x period per cycle, whatever
  produced it; torques finite and within ``max_torque``;
* any exception in a cycle: hold with valves closed, event ``cycle_error``, FAULT.

Cartesian mode (``control.cartesian``): the stability guard checks the configured impedance at
construction (the driver refuses to start with a StabilityError naming the DOF) and every run-time
change. The operator API for it, used by the zenoh service:

* ``enter_cartesian(approach=None)``: hand-controller mode from HOLD/JOINT; tares the JR3 with the
  last ``TARE_WINDOW`` s of free-space readings (tool weight removed, ``control.tool_load``); refused when
  their compensated force differs from the last tare by more than ``arm.tool.rest_force_limit``;
* ``tare()``: re-estimate the JR3 offsets at rest, outside cartesian mode (also automatic, once, the first
  time the arm rests after the JR3 zeroed itself);
* ``set_cartesian_rate(rates6)``: m/s, rad/s in the base frame; expires after ``control.rate_expiry``;
* ``set_fma_threshold(dof, value)``: N or N m, 0 = unsupervised;
* ``set_impedance(params, ramp_time=None)``: ramped; StabilityError if the guard refuses it;
* ``set_force_target(dof, surface, force, press_direction=-1, estimate=False)`` / ``clear_force_target()``;
* properties ``tool_pose``, ``base_wrench``, ``tool_wrench`` (compensated, sensor frame), ``fma_state``,
  ``estimator_report``, ``cartesian_report``.
"""

from __future__ import annotations

import logging
import math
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
from titan_driver.control.loop import LoopStats, Pacer, RealtimeSettings
from titan_driver.control.stability_guard import StabilityGuard
from titan_driver.control.stiffness_estimator import StiffnessEstimate
from titan_driver.control.tool_load import ToolLoad
from titan_driver.devices.servo import ServoProcessorClient
from titan_driver.errors import CommandRejected, ConfigError, ControlError, StabilityError
from titan_driver.protocol.ids import SYNC_ID
from titan_driver.protocol.nmt import NodeState
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

log = logging.getLogger(__name__)


CARTESIAN_DOF_NAMES = ("X", "Y", "Z", "roll", "pitch", "yaw")


SETTLE_TOLERANCE = 1e-3  # rad: a joint move has settled when every joint is this close to its target
SETTLE_TIMEOUT = 1.0  # s
STEP_TOLERANCE = 1e-9  # relative: floating-point slack of the per-cycle setpoint bound
_BOOTING = (NodeState.BOOT_UP, NodeState.PRE_OPERATIONAL)
MODES = ("joint", "cartesian")
"""Modes an operator may ask for by name (:meth:`ArmDriver.request_mode`)."""


class SetpointError(ControlError):
    """A setpoint that must never reach the encoder (NaN, inf, wrong shape): the cycle faults."""


REST_MOTION = 1e-3  # rad: the arm is at rest once no joint moved more than this for TARE_WINDOW
LOOP_STALL = 0.5
"""Fraction of the servo processors' command timeout between two cycles' commands past which the loop is said to
have stalled (``loop_stalled``): the computer did not run it, and the servo processors may hold on their timeout."""
STALL_REMEMBERED = 1.0
"""s after a stall during which a servo fault's reason names it (the command timeout it caused comes soon after)."""


class Mode(Enum):
    STARTING = "starting"
    HOLD = "hold"  # operational, holding the last commanded joint position
    JOINT = "joint"  # joint moves and jogs
    CARTESIAN = "cartesian"  # hand controller through impedance control
    FROZEN = "frozen"  # freeze: hold position until released
    FAULT = "fault"  # valves closed until released


VALVES_SHUT_MODES = (Mode.FAULT, Mode.STARTING)
"""Modes whose commands go out with the valves disabled (a module name: an enum member read through its class
costs a metaclass lookup, and the send paths test this every cycle)."""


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
        self.sync_sent = time.monotonic()
        """Monotonic time at which the last cycle's SYNC left (its ``send`` returned): the cycle's stamp."""
        self.reply_timeout = reply_timeout if reply_timeout is not None else (2.0 if lockstep else 0.6 * self.period)
        self._stall_limit = LOOP_STALL * config.arm.command_timeout
        self.stats = LoopStats(self.period, config.control.deadline_slack)
        self.on_feedback: Callable[[ArmDriver], None] | None = None
        """Called in each cycle once the nodes' feedback is read (``q``, ``qd``, ``effort``), before the control
        computation: what was measured can leave at once (the telemetry side publishes the joints while the loop
        computes). It must not block; an exception fails the cycle (hold, valves closed, FAULT)."""
        self.events: list[Event] = []
        self.event_listeners: list[Callable[[Event], None]] = []
        geometry, self.limits = from_arm_config(config.arm)
        self.kinematics = TitanKinematics(geometry, self.limits)
        self._lower, self._upper = self.limits.lower.tolist(), self.limits.upper.tolist()
        self.max_joint_speed = np.array([j.max_velocity for j in config.arm.joints])
        self.max_joint_step = self.max_joint_speed * self.period
        """Largest setpoint change per cycle (rad): each joint's max_velocity x period."""
        self.max_torque = np.array([j.max_torque for j in config.arm.joints])
        self._step = self.max_joint_step.tolist()  # the guard's per-cycle bound, as floats
        self._torque_top = self.max_torque.tolist()
        self.operator_limits = config.control.limits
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
            zero_allowed=self._jr3_zero_allowed,
        )
        self.mode = Mode.STARTING
        self.q = np.zeros(6)
        self.qd = np.zeros(6)
        self.effort = np.zeros(6)
        self.q_command = np.zeros(6)
        self._have_feedback = False
        self._replies_ok = True
        self.missed_replies = 0
        self.loop_stalls = 0
        """Cycles whose commands left more than LOOP_STALL of the command timeout after the last cycle's."""
        self._commands_at: float | None = None
        self._last_stall: tuple[float, float] | None = None
        """(clock time, s without commands) of the last stall."""
        self.late_replies = 0
        """Cycles that began with feedback already waiting: an answer to an earlier SYNC, come after that cycle
        stopped waiting for it. It is served before the SYNC goes out, so it never passes for this SYNC's."""
        self._move: JointMove | None = None
        self._settle_started: float | None = None
        self._jog = np.zeros(6)
        self._jog_stamp = -1.0
        self._fault_reason = ""
        self._fault_recoverable = False  # a lost node that comes back: FROZEN (valves held); others latch
        self._valves_closed = False  # FROZEN after a fault or a reboot: enable = 0 until the operator's release
        self._last_sent: np.ndarray | None = None  # the last position setpoint on the wire (the guard's origin)
        self._rebooting: set[int] = set()  # nodes between their boot-up and operational again
        self._jr3_zero_blocked = False  # the JR3 rebooted in cartesian mode: no re-zero (contact load)
        self.setpoint_limited = 0  # cycles in which the final guard bounded a setpoint
        self.torque_limited = 0  # cycles in which the final guard clipped a torque
        self.cycle_errors = 0
        self.bus_load = 0.0
        self._wrench_history: deque[tuple[float, ...]] = deque(maxlen=max(1, round(TARE_WINDOW * self.rate)))
        self._wrench_counter: int | None = None
        # The tool's weight (control.tool_load): history holds readings minus the weight, so their mean is the
        # offset; tool_offset is the last tare (None until the arm first rests after the JR3 zeroed).
        self.tool = ToolLoad.from_config(config.arm.tool)
        self.tool_offset: np.ndarray | None = None
        self._rest_q: np.ndarray | None = None
        self._rest_list: list[float] | None = None  # _rest_q as floats
        self._rest_since = 0.0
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
        if kind == "jr3_ready":  # the JR3 zeroed itself: the old offsets no longer hold
            self.tool_offset = None
            self._wrench_history.clear()
        if self.mode == Mode.STARTING:
            return
        if kind == "node_boot":
            self._rebooting.add(int(info["node"]))  # type: ignore[call-overload]
            self._close_valves(f"servo node {info['node']} rebooted: release to move")
        elif kind in ("jr3_boot", "jr3_reboot"):
            if self.mode == Mode.CARTESIAN:
                self._jr3_zero_blocked = True
                self.freeze("JR3 rebooted in cartesian mode")
            else:
                self._jr3_zero_blocked = False

    def _jr3_zero_allowed(self) -> bool:
        """The JR3 may zero its offsets: never in cartesian mode (the tool may be in contact)."""
        return self.mode != Mode.CARTESIAN and not self._jr3_zero_blocked

    def _close_valves(self, reason: str) -> None:
        """FROZEN with the valves held (enable = 0, setpoint unchanged) until the operator's release."""
        self._move = None
        self._jog[:] = 0
        self._valves_closed = True
        if self.mode != Mode.FAULT:
            self._set_mode(Mode.FROZEN, reason)

    def _fault(self, reason: str, *, recoverable: bool = False, kind: str = "fault", **info: Any) -> None:
        """FAULT (valves closed) with ``reason``; a second fault while in FAULT keeps the first reason."""
        self._move = None
        self._jog[:] = 0
        if self.mode == Mode.FAULT:
            if not recoverable:
                self._fault_recoverable = False
            return
        self._fault_reason = reason
        self._fault_recoverable = recoverable
        self.emit(kind, reason=reason, **info)
        self._set_mode(Mode.FAULT, reason)

    def _set_mode(self, mode: Mode, reason: str = "") -> None:
        if mode != self.mode:
            old, self.mode = self.mode, mode
            self.emit("mode", old=old.value, new=mode.value, reason=reason)

    # operator API ----------------------------------------------------------------------------
    def move_joints(self, target: np.ndarray, speed_fraction: float = 0.5) -> None:
        """Move to ``target`` (rad) along a straight joint-space line at ``speed_fraction`` of each joint's
        max_velocity (0 < f <= control.limits.max_move_speed_fraction); rejected beyond limits."""
        top = self.operator_limits.max_move_speed_fraction
        if (
            isinstance(speed_fraction, bool)
            or not isinstance(speed_fraction, int | float | np.floating)
            or not math.isfinite(speed_fraction)
            or not 0.0 < speed_fraction <= top
        ):
            raise CommandRejected(f"joint move speed fraction must be a number in (0, {top:g}], got {speed_fraction!r}")
        try:
            target = np.asarray(target, dtype=float)
        except (TypeError, ValueError) as exc:
            raise CommandRejected(f"a joint target needs 6 finite angles, got {target!r}") from exc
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
        self._move = JointMove(self.q_command, target, self.max_joint_speed * float(speed_fraction))
        self._set_mode(Mode.JOINT, "joint move")
        self.emit("command_accepted", command="move_joints", target=[round(float(t), 6) for t in target])

    @property
    def joint_move(self) -> JointMove | None:
        """The joint move under way, if any."""
        return self._move

    def jog_joints(self, rates: np.ndarray) -> None:
        """Joint rates (rad/s), each within control.joint_jog_limit, valid for control.rate_expiry."""
        try:
            rates = np.asarray(rates, dtype=float)
        except (TypeError, ValueError) as exc:
            raise CommandRejected(f"joint jog rates must be 6 numbers (rad/s), got {rates!r}") from exc
        limit = self.config.control.joint_jog_limit
        if rates.shape != (6,) or not np.isfinite(rates).all():
            raise CommandRejected(f"joint jog rates must be 6 finite numbers (rad/s), got {rates!r}")
        for i, name in enumerate(JOINT_NAMES):
            if abs(rates[i]) > limit:
                raise CommandRejected(
                    f"joint jog {name}: {rates[i]:g} rad/s exceeds the limit {limit:.4g} rad/s "
                    f"({math.degrees(limit):.1f} deg/s, control.joint_jog_limit)"
                )
        if self.mode in (Mode.FAULT, Mode.FROZEN, Mode.STARTING):
            raise CommandRejected(f"the arm is {self.mode.value}: release it first")
        self._move = None
        self._jog = rates
        self._jog_stamp = self.clock.now()
        self._set_mode(Mode.JOINT, "joint jog")

    def freeze(self, reason: str = "operator") -> None:
        """Hold the commanded position now; works in every mode, even during a fault (it then stays closed).

        The hold is the last commanded position (``q_command``), never the measured one.
        """
        self._move = None
        self._jog[:] = 0
        if self.mode != Mode.FAULT:
            self._set_mode(Mode.FROZEN, reason)
        self.emit("freeze", reason=reason)

    def far_joints(self) -> list[tuple[int, str, float]]:
        """(node, joint, distance rad) of every joint farther from its command than the release limit."""
        limit = self.operator_limits.release_confirm_distance
        out = []
        for node in self.nodes:
            for i in node.joint_indices:
                d = abs(float(self.q[i] - self.q_command[i]))
                if not d <= limit:  # NaN counts as far
                    out.append((node.node_id, JOINT_NAMES[i], d))
        return out

    def release(self, confirm: bool = False) -> None:
        """Release a freeze or a fault: the valves open on the commanded position (``q_command``).

        Refused (CommandRejected) while a device is unhealthy, and without ``confirm`` while a joint is
        farther than ``control.limits.release_confirm_distance`` from its command: the servo would drive it back.
        """
        if self.mode not in (Mode.FROZEN, Mode.FAULT):
            return
        if self.mode == Mode.FAULT:
            for node in self.nodes:
                clear = getattr(node, "clear_fault", None)
                if clear is not None:
                    clear()
            if not self.devices_healthy():
                raise CommandRejected(f"cannot release: {self._fault_reason} ({self._health_problem()})")
        far = self.far_joints()
        if far and not confirm:
            node, joint, d = max(far, key=lambda f: f[2])
            limit = self.operator_limits.release_confirm_distance
            raise CommandRejected(
                f"cannot release without confirmation: joint {joint} (servo node {node}) is {math.degrees(d):.1f} deg "
                f"from its commanded position (limit {math.degrees(limit):.1f} deg); release with confirm to drive "
                f"{'it' if len(far) == 1 else f'these {len(far)} joints'} back to the command"
            )
        self._valves_closed = False
        self._fault_recoverable = False
        self._rebooting.clear()
        self._set_mode(Mode.HOLD, "released (confirmed)" if far else "released")
        self.emit(
            "release", confirm=bool(confirm), far=[{"node": n, "joint": j, "distance": round(d, 6)} for n, j, d in far]
        )

    def request_mode(self, mode: str) -> None:
        """The operator's mode command by name (``MODES``); CommandRejected for anything else."""
        if mode == "cartesian":
            self.enter_cartesian()
        elif mode == "joint":
            self.jog_joints(np.zeros(6))
        else:
            raise CommandRejected(f"unknown mode {mode!r}; modes: {', '.join(MODES)}")

    # cartesian mode (control.cartesian) ------------------------------------------------------
    def _guard(self, approach: str) -> StabilityGuard:
        """The guard of an approach (see ``control.cartesian.tracking_guard`` for the torque based one)."""
        if approach not in ("position", "torque"):
            raise CommandRejected(f"control approach {approach!r} must be 'position' or 'torque'")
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
        if tare is not None and self.tool_offset is not None:
            residual = float(np.linalg.norm(tare[:3] - self.tool_offset[:3]))
            limit = self.config.arm.tool.rest_force_limit
            if residual > limit:
                reason = (
                    f"cartesian mode refused: the tool-compensated force at rest is {residual:.1f} N, more than "
                    f"{limit:.1f} N (a wrong tool in arm.tool, or a drifting sensor: check the tool, tare at rest)"
                )
                self.emit("cartesian_refused", reason=reason, force=round(residual, 3))
                raise CommandRejected(reason)
        if tare is not None:
            self.tool_offset = tare.copy()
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
            top = self.operator_limits.fma_max[i]
            if isinstance(value, int | float) and not isinstance(value, bool) and value > top:
                unit = "N" if i < 3 else "N m"
                raise CommandRejected(
                    f"FMA threshold of DOF {CARTESIAN_DOF_NAMES[i]}: {value:g} {unit} exceeds the operator limit "
                    f"{top:g} {unit} (control.limits.fma_max)"
                )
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

    def tare(self) -> None:
        """Re-estimate the JR3 offsets (tool weight removed) from the last TARE_WINDOW s; only at rest."""
        if self.mode == Mode.CARTESIAN:
            raise CommandRejected("tare: leave cartesian mode first (the tool may be in contact)")
        if not self.jr3.ready or self.jr3.stale():
            raise CommandRejected("tare: the JR3 is not running")
        if not self.at_rest or len(self._wrench_history) < (self._wrench_history.maxlen or 1):
            raise CommandRejected(f"tare: the arm must be at rest for {TARE_WINDOW:g} s first")
        self.tool_offset = np.mean(np.array(self._wrench_history), axis=0)
        self.emit("tare", offset=[round(float(v), 4) for v in self.tool_offset], auto=False)

    @property
    def at_rest(self) -> bool:
        """No joint moved more than REST_MOTION for the last TARE_WINDOW s."""
        return self._rest_q is not None and self.clock.now() - self._rest_since >= TARE_WINDOW - 1e-9

    @property
    def tool_wrench(self) -> np.ndarray:
        """JR3 wrench compensated for the tool's weight and the tare, sensor frame (N, N m)."""
        if self.mode == Mode.CARTESIAN:
            return self.cartesian_controller._tool_wrench.copy()
        w = self.jr3.wrench
        if w is None:
            return np.zeros(6)
        raw = (*w.force, *w.torque)
        if self.tool_offset is None:
            return np.array(raw)  # not tared yet: what the JR3 zeroed itself to
        return self.tool.compensate(raw, self.tool_pose.rotation, self.tool_offset)

    @property
    def tool_pose(self) -> Any:
        """The measured tool pose (titan_driver.arm.Pose) from the last joint feedback."""
        return self.kinematics.forward(self.q)

    @property
    def base_wrench(self) -> np.ndarray:
        """Contact wrench on the tool, base frame (N, N m), as cartesian mode sees it (tool weight removed, tared)."""
        if self.mode == Mode.CARTESIAN:
            return self.cartesian_controller.wrench.copy()
        w = self.tool_wrench
        r = self.tool_pose.rotation
        return np.concatenate([r @ w[:3], r @ w[3:]])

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
        return all(n.operational and getattr(n, "fault_reason", None) is None for n in self.nodes) and self.jr3.ready

    def _health_problem(self) -> str:
        for n in self.nodes:
            reason = getattr(n, "fault_reason", None)
            if reason:
                return f"servo node {n.node_id}: {reason}"
            if not n.operational:
                return f"servo node {n.node_id} is {n.state.name.lower() if n.state is not None else 'lost'}"
        return "JR3 not ready" if not self.jr3.ready else "devices healthy"

    def _check_watchdogs(self) -> None:
        """Heartbeats, node states, servo faults and rejected frames (see the module docstring)."""
        now = self.clock.now()
        limit = self.config.control.rejected_frames_freeze
        for node in self.nodes:
            alive = node.watchdog.check()
            if not alive and node.watchdog.lost_at is not None and node.state is not None:
                silent = round(now - (node.watchdog.last_seen or 0.0), 6)
                self._fault(
                    f"servo node {node.node_id} lost (no heartbeat for {silent:.3f} s)",
                    recoverable=True,
                    kind="heartbeat_lost",
                    node=node.node_id,
                    silent_for=silent,
                )
                node.state = None  # so that a fresh boot-up or heartbeat brings it back
            elif node.state == NodeState.OPERATIONAL:
                self._rebooting.discard(node.node_id)
            elif (
                node.state is not None
                and self.mode != Mode.STARTING
                and not (
                    node.node_id in self._rebooting and node.state in (NodeState.BOOT_UP, NodeState.PRE_OPERATIONAL)
                )
            ):
                state = node.state.name.lower()
                self._fault(
                    f"servo node {node.node_id} reported state {state} (not operational): counted as lost",
                    recoverable=True,
                    kind="heartbeat_lost",
                    node=node.node_id,
                    state=state,
                )
            reason = getattr(node, "fault_reason", None)
            if reason:
                self._fault(
                    f"servo node {node.node_id}: {reason}{self._stall_note()}",
                    kind="servo_fault_latched",
                    node=node.node_id,
                )
            in_a_row = getattr(node, "rejected_in_a_row", 0)
            if in_a_row > limit:
                self._freeze_for_rejected(node, in_a_row, limit)
        in_a_row = getattr(self.jr3, "rejected_in_a_row", 0)
        if in_a_row > limit:
            self._freeze_for_rejected(None, in_a_row, limit)
        jr3_fault = getattr(self.jr3, "fault_reason", None)
        if jr3_fault and self.mode not in (Mode.STARTING, Mode.FROZEN, Mode.FAULT):
            self.freeze(f"JR3: {jr3_fault}")

    def _freeze_for_rejected(self, node: ServoProcessorClient | None, in_a_row: int, limit: int) -> None:
        """FROZEN: a servo node (``None``: the JR3) had ``in_a_row`` cyclic frames rejected in a row, over ``limit``
        (the caller compares: most cycles reject nothing, and this is not called then)."""
        if self.mode not in (Mode.STARTING, Mode.FROZEN, Mode.FAULT):
            who = "JR3" if node is None else f"servo node {node.node_id}"  # named only when it is needed
            self.emit("rejected_frames", source=who, in_a_row=in_a_row, limit=limit)
            self.freeze(f"{who}: {in_a_row} cyclic frames rejected in a row (limit {limit})")

    # the cycle -------------------------------------------------------------------------------
    def _start_nodes(self) -> None:
        for node in self.nodes:
            if node.state in (NodeState.PRE_OPERATIONAL, NodeState.BOOT_UP, NodeState.STOPPED):
                node.start()
        self.jr3.step()

    def _collect_feedback(self, fresh_before: list[int]) -> bool:
        """Wait until every operational node sent its positions for this cycle (or the timeout)."""

        # Checked last node first: the nodes answer in order, so while one is still awaited the first test fails.
        pairs = list(zip(self.nodes, fresh_before, strict=True))[::-1]
        operational = NodeState.OPERATIONAL
        # In lockstep the JR3's reading of this SYNC is awaited too: it follows the servo frames, and
        # whether the final poll caught it was a race between threads, so the same feedback could give
        # different commands (seen by the recorder's bit-exact regression). In real time it stays optional;
        # a stale JR3 is not awaited (its loss is the stale check's business, not a reply timeout's).
        jr3 = self.jr3
        wrench_before = jr3.wrench if self.lockstep and jr3.ready and not jr3.stale() else False

        def complete() -> bool:  # called once per frame received: a plain loop, no generator
            for n, f in pairs:
                if n.cycles_fresh <= f and n.state == operational:
                    return False
            return wrench_before is False or jr3.wrench is not wrench_before

        waiting = False
        for n in self.nodes:  # any() over a generator costs more than three tests
            if n.state == operational:
                waiting = True
                break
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
        # Python lists, written into the arrays once each (18 numpy item assignments cost more).
        q, qd, effort = [0.0] * 6, [0.0] * 6, [0.0] * 6
        for node in self.nodes:
            fb = node.feedback
            for k, i in enumerate(node.joint_indices):
                q[i] = fb.positions[k]
                qd[i] = fb.velocities[k]
                effort[i] = fb.efforts[k]
        self.q[:] = q
        self.qd[:] = qd
        self.effort[:] = effort
        q = self.q.tolist()  # as float64 (the feedback is already floats: the same numbers)
        now = self.clock.now()
        rest = self._rest_list
        if rest is None or max([abs(a - b) for a, b in zip(q, rest, strict=True)]) > REST_MOTION:
            self._rest_q = self.q.copy()
            self._rest_list = q
            self._rest_since = now
        w = self.jr3.wrench
        if w is not None and w.counter != self._wrench_counter and self.mode != Mode.CARTESIAN:
            self._wrench_counter = w.counter
            if self.tool.mass:
                weight = self.tool.weight(self.kinematics.forward(self.q).rotation)
                self._wrench_history.append(
                    tuple(a - b for a, b in zip((*w.force, *w.torque), weight.tolist(), strict=True))
                )
            else:
                self._wrench_history.append((*w.force, *w.torque))
            if self.tool_offset is None and self.at_rest and len(self._wrench_history) == self._wrench_history.maxlen:
                self.tool_offset = np.mean(np.array(self._wrench_history), axis=0)
                self.emit("tare", offset=[round(float(v), 4) for v in self.tool_offset], auto=True)
        if not self._have_feedback and all(n.feedback.position_stamp is not None for n in self.nodes):
            # Start-up, nothing commanded yet: the only time a measured position becomes the command.
            self._have_feedback = True
            self.q_command = self.q.copy()
            self._last_sent = self.q_command.copy()

    def cycle(self) -> None:
        """One control period; any exception in it holds with valves closed and faults (never raises)."""
        try:
            self._cycle()
        except Exception as exc:  # the last line of defence: never leave the arm to the command timeout
            self._cycle_failed(exc)

    def _loop_stalled(self, silent: float) -> None:
        """The loop did not run for ``silent`` s: say so (an operator reading the servo fault that may follow would
        otherwise look for it on the bus or in the arm)."""
        self.loop_stalls += 1
        self._last_stall = (self.clock.now(), silent)
        timeout = self.config.arm.command_timeout
        self.emit(
            "loop_stalled",
            silent_for=round(silent, 6),
            command_timeout=timeout,
            reason=f"the control loop did not run for {silent * 1e3:.1f} ms: no command left in that time (the "
            f"servo processors hold after {timeout * 1e3:.0f} ms without one)",
        )

    def _stall_note(self) -> str:
        """`` (after ...)`` naming a recent stall of the loop, for a servo fault's reason; else empty."""
        if self._last_stall is None or self.clock.now() - self._last_stall[0] > STALL_REMEMBERED:
            return ""
        return f" (after the control loop did not run for {self._last_stall[1] * 1e3:.1f} ms)"

    def _cycle_failed(self, exc: BaseException) -> None:
        self.cycle_errors += 1
        log.exception("control cycle failed")
        hold = self._last_sent if self._last_sent is not None else self.q_command
        for node in self.nodes:
            try:
                node.send_positions([float(hold[i]) for i in node.joint_indices], False)
            except Exception:
                log.exception("hold of servo node %s failed", node.node_id)
        self._commands_at = self.clock.now()  # the hold went out: a cycle that fails has not stalled
        reason = f"exception in the control cycle: {exc!r}"
        try:
            self._fault(reason, kind="cycle_error", error=repr(exc))
        except Exception:
            log.exception("reporting the cycle error failed")
            self.mode = Mode.FAULT
            self._fault_reason = reason

    def _recover(self) -> None:
        """A lost node is back: FROZEN with valves held, unless a joint came back far from its command."""
        now = self.clock.now()
        fresh = all(
            n.feedback.position_stamp is not None and now - n.feedback.position_stamp <= 2.5 * self.period
            for n in self.nodes
        )
        if not fresh:
            return  # judge the positions only on fresh feedback of every node
        far = self.far_joints()
        if far:
            node, joint, d = max(far, key=lambda f: f[2])
            reason = (
                f"servo node {node} came back with joint {joint} {d:.3f} rad ({math.degrees(d):.1f} deg) from "
                "its commanded position"
            )
            self.emit("node_far", node=node, joint=joint, distance=round(d, 6), reason=reason)
            self._fault_reason = reason
            self._fault_recoverable = False
            return
        self.emit("recovered", reason=self._fault_reason)
        self._valves_closed = True
        self._fault_recoverable = False
        self._set_mode(Mode.FROZEN, "recovered from fault: valves held, release to move")

    def _cycle(self) -> None:
        start = time.monotonic()
        if self._commands_at is not None:
            silent = self.clock.now() - self._commands_at
            if silent > self._stall_limit:
                self._loop_stalled(silent)
        # Whatever came in since the last cycle answered an earlier SYNC: served now, before this SYNC, so that
        # only frames that follow it count as this cycle's feedback. Counted after the SYNC, a late answer would
        # pass for this one and the next answer would come late in turn: the loop would run a period behind its
        # nodes for good (seen on the unix hub, which shares the loop's CPU and relays only once the loop waits).
        fresh_before = [n.cycles_fresh for n in self.nodes]
        if self.network.poll(0.0):
            fresh_now = [n.cycles_fresh for n in self.nodes]
            if fresh_now != fresh_before:
                self.late_replies += 1
                fresh_before = fresh_now
        bits0 = self.network.bits_sent + self.network.bits_received
        self.network.send(SYNC_ID)
        self.sync_sent = time.monotonic()
        if isinstance(self.clock, LockstepClock):
            self.clock.tick()
        self._collect_feedback(fresh_before)
        work_start = time.monotonic()
        self._read_state()
        if self.on_feedback is not None:
            self.on_feedback(self)
        self._check_watchdogs()
        self._start_nodes()
        if self.mode == Mode.STARTING and self.devices_healthy() and self._have_feedback:
            self._set_mode(Mode.HOLD, "all nodes operational, JR3 ready")
        elif self.mode == Mode.FAULT and self._fault_recoverable and self.devices_healthy() and self._have_feedback:
            self._recover()
        self._compute_and_send()
        self._commands_at = self.clock.now()
        end = time.monotonic()
        self.stats.record(start, end - work_start, end, lockstep=self.lockstep)
        bits = self.network.bits_sent + self.network.bits_received - bits0
        self.bus_load = bits / (self.period * self.config.bus.bitrate)

    def _compute_and_send(self) -> None:
        enable = True
        if self.mode in (Mode.STARTING, Mode.FAULT) or not self._have_feedback or self._valves_closed:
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
            if self._move is None and self.clock.now() - self._jog_stamp <= self.config.control.rate_expiry + 1e-9:
                self.q_command = self.limits.clip(self.q_command + self._jog * self.period)
        elif self.mode == Mode.CARTESIAN:
            self.cartesian_controller.cycle(self)
            return
        elif self.mode not in (Mode.STARTING, Mode.HOLD, Mode.FROZEN, Mode.FAULT):
            raise ControlError(f"unknown driver mode {self.mode!r}")
        self.send_positions(self.q_command, enable)

    def _guard_setpoint(self, q: Any) -> np.ndarray:
        """The final guard of every position setpoint: finite, within limits, bounded step per cycle."""
        return np.array(self._guarded(q))

    def _guarded(self, q: Any) -> list[float]:
        """:meth:`_guard_setpoint` as a list of floats (the per-cycle call: the frames take floats).

        On Python floats (six of them: a dozen numpy calls on 6-vectors would cost more than the checks).
        """
        try:
            fast = type(q) is np.ndarray and q.ndim == 1 and q.dtype == np.float64
            values = q.tolist() if fast else [float(v) for v in q]
        except (TypeError, ValueError) as exc:
            raise SetpointError(f"joint setpoint {q!r} is not 6 numbers") from exc
        if len(values) != 6 or not all(map(math.isfinite, values)):
            raise SetpointError(f"joint setpoint {values!r} refused: not 6 finite angles")
        lower, upper, top = self._lower, self._upper, self._step
        last = None if self._last_sent is None else self._last_sent.tolist()
        worst, worst_ratio = -1, 0.0
        for i in range(6):
            v, lo, hi = values[i], lower[i], upper[i]
            v = lo if lo > v else v  # min(max(v, lo), hi) as the builtins decide it, without calling them
            v = hi if hi < v else v
            if last is not None:
                step = v - last[i]
                ratio = (step if step >= 0.0 else -step) / top[i]  # abs(step): v and last are finite
                if ratio > 1.0 + STEP_TOLERANCE:
                    v = last[i] + (top[i] if step > 0 else -top[i])
                    if ratio > worst_ratio:
                        worst, worst_ratio = i, ratio
            values[i] = v
        if worst >= 0:
            if self.setpoint_limited == 0 or self.events[-1].kind != "setpoint_limited":
                self.emit(
                    "setpoint_limited",
                    joint=JOINT_NAMES[worst],
                    ratio=round(worst_ratio, 3),
                    limit=round(top[worst], 6),
                )
            self.setpoint_limited += 1
        return values

    def track_measured(self) -> None:
        """Torque mode: the hold position follows the measured one, at most max_velocity x period per cycle,
        so that a freeze holds where the arm is but one forged frame moves it by one bounded step at most."""
        cmd, q, top = self.q_command.tolist(), self.q.tolist(), self._step
        lower, upper = self._lower, self._upper
        isfinite = math.isfinite
        # min(max(v, lo), hi) written as builtin min and max decide (max keeps the first unless the second is
        # greater, min unless it is less): the same results, without 18 builtin calls
        for i in range(6):
            d = q[i] - cmd[i]
            if isfinite(d):
                t = top[i]
                d = -t if -t > d else d
                d = t if t < d else d
                v = cmd[i] + d
                lo, hi = lower[i], upper[i]
                v = lo if lo > v else v
                cmd[i] = hi if hi < v else v
        self.q_command[:] = cmd
        self._last_sent = self.q_command.copy()

    def send_positions(self, q: np.ndarray, enable: bool = True) -> None:
        """Send a position setpoint (rad) through the final guard; what is sent becomes ``q_command``."""
        if self._have_feedback:
            target = self._guarded(q)
            self._last_sent = np.array(target)
            self.q_command = self._last_sent.copy()  # a copy of an array costs less than a second list conversion
        else:
            target = self.q_command.tolist()
        if self._valves_closed or self.mode in VALVES_SHUT_MODES:
            enable = False
        operational = NodeState.OPERATIONAL
        with self.network.batch():  # the cycle's commands leave together (one hub message)
            for node in self.nodes:
                # A hold with valves closed goes to every node, lost ones included: it can only stop motion.
                if node.state == operational or (not enable and self._have_feedback):
                    node.send_positions(node.joint_values(target), enable)

    def send_torques(self, tau: np.ndarray, enable: bool = True) -> None:
        """Send joint torques (N m): finite, clipped to each joint's ``max_torque`` (counted).

        On Python floats (the per-cycle call): the same clip as ``np.clip``, without its overhead.
        """
        if type(tau) is np.ndarray and tau.shape == (6,) and tau.dtype == np.float64:
            values = tau.tolist()
        else:
            try:
                torque = np.array(tau, dtype=float)
            except (TypeError, ValueError) as exc:
                raise SetpointError(f"joint torques {tau!r} are not 6 numbers") from exc
            if torque.shape != (6,):
                raise SetpointError(f"joint torques {torque!r} refused: not 6 finite values")
            values = torque.tolist()
        if not all(map(math.isfinite, values)):
            raise SetpointError(f"joint torques {np.array(values)!r} refused: not 6 finite values")
        top = self._torque_top
        # min(max(v, -m), m) as comparisons (no builtin calls; the same results: v is finite and m > 0)
        clipped = []
        for v, m in zip(values, top, strict=True):
            v = v if v > -m else -m
            clipped.append(v if v < m else m)
        if clipped != values:
            self.torque_limited += 1
        if self._valves_closed or self.mode in VALVES_SHUT_MODES:
            enable = False
        operational = NodeState.OPERATIONAL
        with self.network.batch():
            for node in self.nodes:
                if node.state == operational:
                    node.send_torques(node.joint_values(clipped), enable)

    # running ---------------------------------------------------------------------------------
    def run(
        self,
        duration: float | None = None,
        stop: Any = None,
        on_cycle: Callable[[ArmDriver], None] | None = None,
        realtime: RealtimeSettings | None = None,
    ) -> None:
        """Cycle until ``duration`` (driver clock, s) or ``stop.is_set()``.

        ``realtime``: the process's real-time hygiene (``control.loop.apply_realtime`` applied by the
        caller); here it decides whether the collector may run between cycles (:class:`Pacer`).
        """
        t0 = self.clock.now()
        pacer = self.pacer = Pacer(self.period, self.stats, realtime)
        while duration is None or self.clock.now() - t0 < duration - 1e-9:
            if stop is not None and stop.is_set():
                break
            self.cycle()
            if on_cycle is not None:
                try:
                    on_cycle(self)
                except Exception as exc:  # a hook's failure is a cycle's failure: hold, valves closed, FAULT
                    self._cycle_failed(exc)
            if not self.lockstep:
                pacer.wait()

    @property
    def status_valves_held(self) -> bool:
        """Whether the hold goes out with the valves closed (enable = 0)."""
        return self._valves_closed or self.mode in VALVES_SHUT_MODES

    def rejected_counts(self) -> dict[str, int]:
        """Frames rejected by CRC, by counter, by plausibility, and suspicious state frames (since start)."""
        counts = self.network.drops.counts
        suspicious = counts[DropReason.SUSPICIOUS] + sum(int(getattr(n, "suspicious", 0)) for n in self.nodes)
        return {
            "crc": counts[DropReason.CRC],
            "counter": counts[DropReason.COUNTER_JUMP],
            "implausible": counts[DropReason.IMPLAUSIBLE] + counts[DropReason.OUT_OF_RANGE],
            "suspicious": suspicious + int(getattr(self.jr3, "suspicious", 0)),
        }

    def status(self) -> dict[str, Any]:
        pct = self.stats.work_percentiles()
        return {
            "time": round(self.clock.now(), 6),
            "mode": self.mode.value,
            "nodes": {str(n.node_id): (n.state.name.lower() if n.state is not None else "lost") for n in self.nodes},
            "jr3": self.jr3.phase.value,
            "fault": self.fault_reason,
            "valves_held": self.status_valves_held,
            "guard": {"setpoint_limited": self.setpoint_limited, "torque_limited": self.torque_limited},
            "cycle_errors": self.cycle_errors,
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
                "loop_stalls": self.loop_stalls,
                "worst_work_s": self.stats.worst_work,
                "work_median_s": pct["median"],
                "work_p99_s": pct["p99"],
            },
            "bus": {
                "load": self.bus_load,
                "drops": self.network.drops.as_dict(),
                "rejected": self.rejected_counts(),
                "rejected_in_a_row": {
                    **{str(n.node_id): int(getattr(n, "rejected_in_a_row", 0)) for n in self.nodes},
                    "jr3": int(getattr(self.jr3, "rejected_in_a_row", 0)),
                },
                "frames_received": self.network.frames_received,
                "error_frames": self.network.health.error_frames,
                "state": self.network.health.state.value,
            },
        }
