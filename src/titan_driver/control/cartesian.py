"""The driver's CARTESIAN mode: hand-controller rates through impedance control, FMA and a force target.

One :meth:`CartesianController.cycle` per control period, called by ``ArmDriver._compute_and_send``:

1. the JR3 wrench (tool frame) minus the tare taken on entry and minus the tool's weight in the present
   orientation (``control.tool_load``), so it reads contact only, rotated into the base frame with the
   measured tool rotation; stale or saturated data freezes the arm (event ``jr3_stale`` / ``jr3_saturated``);
2. the FMA supervisor (``control.fma``): trips and releases are ``fma_trip`` / ``fma_release`` events; a
   freeze trip holds that DOF's virtual trajectory, accommodation adds its correction to ``x_v``;
3. the force target (if engaged): its contact setpoint bounds ``x_v`` along its DOF, so one constant
   rate command carries the arm through free motion into contact with no switching (thesis 4.4.2);
   with ``estimate=True`` the stiffness estimator's ``K_e`` places the setpoint so the force is ``F_d``;
4. the rate command (expires after ``control.rate_expiry``) integrates into ``x_v``;
5. position based: ``x_c = x_v + x_a`` -> inverse kinematics seeded with the last command ->
   ``send_positions``; an IK solution that needs any joint to move more than its ``max_velocity`` x period
   in one cycle (a branch flip, a singularity) freezes the arm with the reason instead;
   torque based: TIRT tracking -> ``send_torques``.

Entry takes the *commanded* pose (forward kinematics of ``q_command``) as ``x_v``, never the measured one.

Pose representation: ``x = [p, r]`` with ``p`` the tool point (base frame, m) and ``r`` the rotation
vector of ``R R_0^T`` (base axes, rad), ``R_0`` the tool rotation on entry. ``wrench`` is the wrench the
environment applies on the tool, base frame (a plate below pushes +Z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from titan_driver.arm import JOINT_NAMES, Pose, TitanDynamics, rotation_from_vector, rotation_vector_floats
from titan_driver.control.fma import FmaEvent, FmaState, FmaSupervisor
from titan_driver.control.force_target import ForceTarget
from titan_driver.control.impedance import CARTESIAN_DOFS, N_DOF, ImpedanceParams, dof_index
from titan_driver.control.position_impedance import PositionImpedanceController
from titan_driver.control.rate_command import RateCommand
from titan_driver.control.stability import PositionLoopModel
from titan_driver.control.stability_guard import StabilityGuard
from titan_driver.control.stiffness_estimator import EstimatorState, StiffnessEstimate, StiffnessEstimator
from titan_driver.control.torque_impedance import TorqueImpedanceController
from titan_driver.errors import CommandRejected, ConfigError, KinematicsError

Approach = Literal["position", "torque"]

TARE_WINDOW = 0.5
"""Seconds of free-space JR3 readings averaged into the tare taken on entry."""
TORQUE_RATE_ACCEL = (0.05, 0.05, 0.05, 0.5, 0.5, 0.5)
"""Slew of the hand-controller rate in the torque-based approach (m/s^2, rad/s^2): 0.5 in/s in 0.25 s. The
torque law feeds ``x_v''`` forward, so an unslewed rate step is a one-sample acceleration impulse on the arm;
slewed, the joint friction that starts and stops with a slide builds up slowly enough for the in-contact force
loop to hold the contact force within 10 % of the FMA threshold (position based: servo loops, no slew)."""
ESTIMATE_REST = 0.5
"""Seconds ``x_v`` must have been at rest before the stiffness estimator takes samples: the two-spring
equilibrium it assumes holds only once the contact transient has died out (the window would otherwise hold
the tail of the force's rise and bias ``K_e`` low: 2 % of force error is 100 % of ``alpha``)."""


def tracking_guard(stability: Any, control_period: float) -> StabilityGuard:
    """The stability guard of torque-based control with the TIRT tracking law (the driver's default).

    The thesis's torque model (3.28: ``f_c = m x''``, the impedance itself in the sampled loop) is the
    computed-torque law. With TIRT tracking the exact TIRT filter turns the measured force into the
    reference and the arm follows it: in contact that is the position-based loop of 3.22 around the
    tracking loop, so the guard checks the position-based boundary of the configured contact loop
    model (``stability.joint_loop``). A simplification: the tracking loop's own gains and the in-contact force
    loop (``torque_impedance.ContactGains``: gain margin about 3, integral margin about 4 on the simulated arm,
    measured, not computed) are not modelled.
    """
    td = control_period if stability.delay is None else stability.delay
    loop = stability.joint_loop
    model = PositionLoopModel(loop.km, loop.bm, loop.mc, stability.environment_stiffness, td)
    return StabilityGuard("position", model, stability.phase_margin_deg)


def impedance_from_config(section: Any) -> ImpedanceParams:
    """``ImpedanceParams`` of a config ``ImpedanceConfig`` (mass, damping, stiffness per DOF)."""
    return ImpedanceParams(section.mass, section.damping, section.stiffness)


@dataclass
class ForceTargetSpec:
    """What the operator engaged: DOF, surface position, F_d (N), press direction, estimate on/off."""

    dof: int
    surface: float
    force: float
    press_direction: int
    estimate: bool


class CartesianController:
    """CARTESIAN mode of one ArmDriver; ``start(driver)`` on entry, then ``cycle(driver)`` every period."""

    def __init__(self, driver: Any, approach: Approach | None = None) -> None:
        cfg = driver.config.control
        self.approach: Approach = approach or cfg.approach
        self.period = float(driver.period)
        self.kinematics = driver.kinematics
        self._max_step: list[float] = driver.max_joint_step.tolist()  # rad per cycle, as floats
        self.dynamics = TitanDynamics(self.kinematics, payload_mass=driver.config.arm.tool.mass)  # the tool's mass
        section = (
            cfg.impedance if self.approach == "position" or cfg.torque_impedance is None else (cfg.torque_impedance)
        )
        self.params = impedance_from_config(section)
        ramp = cfg.parameter_ramp_time
        self.ramp_time = ramp
        self.position: PositionImpedanceController | None = None
        self.torque: TorqueImpedanceController | None = None
        if self.approach == "position":
            self.position = PositionImpedanceController(self.params, self.period, ramp_time=ramp)
        else:
            limits = [j.max_torque for j in driver.config.arm.joints]
            self.torque = TorqueImpedanceController(self.params, self.period, self.dynamics, limits, ramp_time=ramp)
        self.fma = FmaSupervisor(cfg.fma.thresholds, cfg.fma.actions, self.period, ramp_time=ramp)
        accel = TORQUE_RATE_ACCEL if self.approach == "torque" else None
        self.rate = RateCommand(cfg.rate_limits, self.period, expiry=cfg.rate_expiry, max_accel=accel)
        self.force_target: ForceTarget | None = None
        self.target_spec: ForceTargetSpec | None = None
        self.estimator: StiffnessEstimator | None = None
        self.estimate = StiffnessEstimate(EstimatorState.NOT_IN_CONTACT, None, None, 0.0, 0.0, False)
        self.fma_trips = 0
        self.r0 = np.eye(3)
        self.x = np.zeros(N_DOF)
        self.xdot = np.zeros(N_DOF)
        self.x_v = np.zeros(N_DOF)
        self.x_c = np.zeros(N_DOF)
        self.wrench = np.zeros(N_DOF)
        self.tare = np.zeros(N_DOF)
        self.pose: Pose | None = None
        self._tool_wrench = np.zeros(N_DOF)
        # the force and moment halves of the two wrenches, as views made once (the per-cycle products write them)
        self._tool_force, self._tool_moment = self._tool_wrench[:3], self._tool_wrench[3:]
        self._base_force, self._base_moment = self.wrench[:3], self.wrench[3:]
        self._q_prev: np.ndarray | None = None
        self._q_last = np.zeros(6)
        self._last_counter: int | None = None
        self._rest = 0
        self._rest_needed = max(1, round(ESTIMATE_REST / self.period))
        self.active = False

    @property
    def r0(self) -> np.ndarray:
        """The tool rotation on entry (base<-tool): orientations are rotation vectors of ``R R_0^T``."""
        return self._r0

    @r0.setter
    def r0(self, rotation: np.ndarray) -> None:
        self._r0 = rotation
        self._r0_t = np.ascontiguousarray(rotation.T)  # R_0^T, C-ordered once per entry, not per cycle

    # entry -----------------------------------------------------------------------------------
    def start(self, driver: Any, tare: np.ndarray | None = None) -> None:
        """Take the present pose as ``x_v`` (at rest) and the given free-space wrench as the tare."""
        self.active = False
        pose = self.kinematics.forward(np.asarray(driver.q_command, dtype=float))
        self.r0 = pose.rotation.copy()
        self.pose = pose
        self.x[:3] = pose.position
        self.x[3:] = 0.0
        self.xdot[:] = 0.0
        self.rate.reset(self.x)
        self.rate.release()
        self.x_v[:] = self.x
        self.x_c[:] = self.x
        self.tare[:] = 0.0 if tare is None else tare
        self._q_prev = None
        self._rest = 0
        self._q_last = np.array(driver.q_command, dtype=float)
        self.fma.clear_correction()
        self.fma.release()
        if self.position is not None:
            self.position.reset()
        if self.torque is not None:
            self.torque.reset()
        if self.force_target is not None and self.target_spec is not None:
            self.engage_force_target(self.target_spec)
        self.active = True

    # operator commands -----------------------------------------------------------------------
    def command_rate(self, t: float, rates: Any) -> None:
        self.rate.command(t, rates)

    def set_params(self, params: ImpedanceParams, ramp_time: float | None = None) -> None:
        controller = self.position if self.position is not None else self.torque
        assert controller is not None
        controller.set_params(params, self.ramp_time if ramp_time is None else ramp_time)
        self.params = params
        if self.force_target is not None:
            k = float(params.stiffness[self.force_target.dof])
            self.force_target.set_stiffness(k)
            if self.estimator is not None:
                self.estimator.set_stiffness(k)

    def engage_force_target(self, spec: ForceTargetSpec) -> None:
        """Press along ``spec.dof`` on the surface at ``spec.surface`` with ``spec.force`` N."""
        k = float(self.params.stiffness[spec.dof])
        if k <= 0:
            raise CommandRejected(f"force target on DOF {CARTESIAN_DOFS[spec.dof]} needs a target stiffness > 0")
        ft = ForceTarget(
            spec.dof,
            spec.surface,
            spec.force,
            k,
            self.period,
            press_direction=spec.press_direction,
            ramp_time=1.0,
        )
        if self.active:
            lo, hi = ft.bounds()
            pos = float(self.rate.trajectory.position[spec.dof])
            if not lo <= pos <= hi:
                raise CommandRejected(
                    f"force target on DOF {CARTESIAN_DOFS[spec.dof]}: the virtual trajectory ({pos:.4f}) is "
                    f"already past the contact setpoint ({ft.setpoint:.4f}); back off first"
                )
        self.target_spec = spec
        self.force_target = ft
        self.estimator = StiffnessEstimator(k, self.period) if spec.estimate else None
        self.estimate = StiffnessEstimate(EstimatorState.NOT_IN_CONTACT, None, None, 0.0, 0.0, False)
        self._bound_target()

    def disengage_force_target(self) -> None:
        if self.force_target is not None:
            self.rate.set_bounds(self.force_target.dof)
        self.force_target = None
        self.target_spec = None
        self.estimator = None

    def _bound_target(self) -> None:
        ft = self.force_target
        assert ft is not None
        lo, hi = ft.bounds()
        rate, i = self.rate, ft.dof
        if rate.lower[i] != lo or rate.upper[i] != hi:  # set (and validate) only when they change
            rate.set_bounds(i, lo, hi)

    # the cycle -------------------------------------------------------------------------------
    def _freeze(self, driver: Any, kind: str, reason: str, **info: Any) -> None:
        driver.emit(kind, reason=reason, **info)
        driver.freeze(reason)
        self.active = False
        driver.send_positions(driver.q_command)

    def _read_wrench(self, driver: Any) -> bool:
        jr3 = driver.jr3
        w = jr3.wrench
        if w is None or jr3.stale():
            age = None if w is None else round(driver.clock.now() - w.stamp, 6)
            self._freeze(driver, "jr3_stale", "JR3 data stale in cartesian mode", age=age)
            return False
        if w.any_saturated:
            axes = [CARTESIAN_DOFS[i] for i, s in enumerate(w.saturated) if s]
            self._freeze(driver, "jr3_saturated", f"JR3 saturated on {', '.join(axes)}", axes=axes)
            return False
        reading, tare = (*w.force, *w.torque), self.tare.tolist()
        r = self.pose.rotation  # type: ignore[union-attr]
        tool = getattr(driver, "tool", None)  # the tool's weight in this orientation (control.tool_load)
        # reading minus tare (minus weight) on floats, written once (numpy calls on 6-vectors cost more)
        if tool is not None and tool.mass:
            weight = tool.weight(r).tolist()
            self._tool_wrench[:] = [(a - b) - c for a, b, c in zip(reading, tare, weight, strict=True)]
        else:
            self._tool_wrench[:] = [a - b for a, b in zip(reading, tare, strict=True)]
        np.dot(r, self._tool_force, out=self._base_force)
        np.dot(r, self._tool_moment, out=self._base_moment)
        return True

    def _velocities(self, driver: Any) -> np.ndarray:
        """Joint velocities: the nodes' own in torque mode (the driver's array itself), else a backward
        difference of q."""
        q = driver.q
        since = driver.clock.now() - 1e-9  # read once: every stamp was set before this cycle's computation
        fresh = True
        for n in driver.nodes:  # a plain loop: all() over a generator costs more than the three tests
            stamp = n.feedback.velocity_stamp
            if stamp is None or stamp < since:
                fresh = False
                break
        if fresh:
            qd = driver.qd  # read once, by the product that follows: no copy
        elif self._q_prev is None:
            qd = np.zeros(6)
        else:
            qd = (q - self._q_prev) / self.period
        self._q_prev = np.array(q, dtype=float)
        return qd

    def cycle(self, driver: Any) -> None:
        t = driver.clock.now()
        q = driver.q
        if self.torque is not None:
            pose, jac = self.kinematics.forward_jacobian(q)
        else:  # position based: the inverse kinematics needs no Jacobian and nothing reads xdot (5 % of the cycle)
            pose, jac = self.kinematics.forward(q), None
        self.pose = pose
        # [p, r] with r of R R_0^T (np.dot: less overhead than @), written once
        self.x[:] = [*pose.position.tolist(), *rotation_vector_floats(np.dot(pose.rotation, self._r0_t))]
        if jac is not None:
            np.dot(jac, self._velocities(driver), out=self.xdot)
        if not self._read_wrench(driver):
            return
        wrench = self.wrench
        rate = self.rate
        # The rate x_v actually moves at (zero where a bound such as the contact setpoint holds it): the
        # FMA cancels only motion into the environment, not a command that is not moving anything.
        state, events = self.fma.update(t, wrench, rate.trajectory.velocity)
        self._fma_events(driver, events, state)
        ft = self.force_target
        if ft is not None:
            ft.step()
            self._bound_target()
        traj = rate.step(t)
        # Estimate only with x_v at rest (for ESTIMATE_REST): sliding or approaching, or just after, the force
        # is not the two-spring equilibrium.
        self._rest = 0 if any(traj.velocity.tolist()) else self._rest + 1  # any() on a list: no numpy overhead
        if ft is not None and self.estimator is not None and self._rest >= self._rest_needed:
            self.estimate = self.estimator.update(ft.nominal_force, ft.pressing_force(wrench))
            est = self.estimate
            if est.state == EstimatorState.ESTIMATED and est.k_e is not None and ft.set_k_e(est.k_e):
                driver.emit("stiffness_estimate", dof=CARTESIAN_DOFS[ft.dof], k_e=round(est.k_e, 3), capped=est.capped)
        np.add(traj.position, state.correction, out=self.x_v)
        if jac is None:
            self._position_cycle(driver, wrench)
        else:
            self._torque_cycle(driver, q, jac, traj, wrench)

    def _fma_events(self, driver: Any, events: list[FmaEvent], state: FmaState) -> None:
        for ev in events:
            kind = "fma_trip" if ev.kind == "trip" else "fma_release"
            if ev.kind == "trip":
                self.fma_trips += 1
            driver.emit(
                kind,
                dof=ev.dof,
                value=round(ev.value, 6),
                threshold=round(ev.threshold, 6),
                action=ev.action,
                time=round(ev.time, 6),
            )
            if ev.kind == "trip" and ev.action == "freeze":
                self.rate.freeze(ev.dof)
        if not any(state.frozen.tolist()) and any(self.rate.frozen.tolist()):
            self.rate.release()

    def _position_cycle(self, driver: Any, wrench: np.ndarray) -> None:
        assert self.position is not None
        x_c = self.position.step(self.x_v, wrench)
        self.x_c[:] = x_c
        target = Pose(x_c[:3].copy(), rotation_from_vector(x_c[3:]) @ self.r0)
        try:
            q_c = self.kinematics.inverse(target, self._q_last)
        except KinematicsError as exc:
            self._freeze(
                driver,
                "kinematics_error",
                f"cartesian command unreachable: {exc}",
                position=[round(float(v), 6) for v in x_c[:3]],
            )
            return
        # Each joint's step within its max_velocity x period, on floats (the per-cycle call).
        for a, b, t in zip(q_c.tolist(), self._q_last.tolist(), self._max_step, strict=True):
            d = a - b
            if not (d if d >= 0.0 else -d) / t <= 1.0 + 1e-9:  # |d| / t; NaN counts as over
                break
        else:
            self._q_last = q_c
            driver.q_command = q_c
            driver.send_positions(q_c)
            return
        step = np.abs(q_c - self._q_last)
        over = step / driver.max_joint_step
        j = int(np.argmax(np.nan_to_num(over, nan=np.inf)))
        name = JOINT_NAMES[j]
        self._freeze(
            driver,
            "kinematics_error",
            f"cartesian command needs joint {name} to move {math.degrees(float(step[j])):.2f} deg in one cycle "
            f"(limit {math.degrees(float(driver.max_joint_step[j])):.2f} deg: its max_velocity x period)",
            position=[round(float(v), 6) for v in x_c[:3]],
            joint=name,
        )

    def _torque_cycle(self, driver: Any, q: np.ndarray, jac: np.ndarray, traj: Any, wrench: np.ndarray) -> None:
        assert self.torque is not None
        try:
            cmd = self.torque.step(q, self.x, self.xdot, jac, self.x_v, traj.velocity, traj.acceleration, wrench)
        except KinematicsError as exc:
            self._freeze(driver, "kinematics_error", f"torque impedance failed: {exc}")
            return
        ref = cmd.reference
        self.x_c[:] = ref.position if ref is not None else self.x_v
        saturated = cmd.saturated.tolist()
        if any(saturated):
            driver.emit("torque_saturated", joints=[i for i, s in enumerate(saturated) if s])
        driver.track_measured()
        driver.send_torques(cmd.torque)

    # reports ---------------------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        """The state for telemetry: approach, x, x_v, x_c, base wrench, FMA, force target, estimate."""
        ft = self.force_target
        est = self.estimate
        return {
            "approach": self.approach,
            "x": self.x.tolist(),
            "x_v": self.x_v.tolist(),
            "x_c": self.x_c.tolist(),
            "wrench": self.wrench.tolist(),
            "fma": {
                "threshold": self.fma.state.threshold.tolist(),
                "tripped": self.fma.state.tripped.tolist(),
                "frozen": self.fma.state.frozen.tolist(),
                "trips": self.fma_trips,
            },
            "force_target": None
            if ft is None
            else {
                "dof": CARTESIAN_DOFS[ft.dof],
                "desired_force": ft.desired_force,
                "setpoint": ft.setpoint,
                "surface": ft.surface_position,
                "k_e": ft.k_e,
            },
            "estimate": {
                "state": est.state.value,
                "k_e": est.k_e,
                "alpha": est.alpha,
                "force_mean": est.force_mean,
                "force_std": est.force_std,
                "capped": est.capped,
            },
        }


def make_force_target_spec(
    dof: int | str, surface: float, force: float, *, press_direction: int = -1, estimate: bool = False
) -> ForceTargetSpec:
    """Validated :class:`ForceTargetSpec` (CommandRejected with the reason otherwise)."""
    try:
        i = dof_index(dof)
    except ConfigError as exc:  # the dof_index error names the problem
        raise CommandRejected(str(exc)) from exc
    for name, v in (("surface position", surface), ("desired force", force)):
        if not (isinstance(v, int | float) and math.isfinite(v)):
            raise CommandRejected(f"force target: {name} must be a finite number, got {v!r}")
    if force <= 0:
        raise CommandRejected(f"force target: desired force must be > 0 N, got {force!r}")
    if press_direction not in (-1, 1):
        raise CommandRejected(f"force target: press direction must be +1 or -1, got {press_direction!r}")
    return ForceTargetSpec(i, float(surface), float(force), press_direction, bool(estimate))
