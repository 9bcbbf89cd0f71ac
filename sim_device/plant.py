"""The whole physical Titan II: hydraulic joints, rigid arm, joint friction and end stops, the plate,
and the servo processors' inner loops.

Equation of motion (reduced, as in ``titan_driver.arm.dynamics``: no Coriolis/centrifugal terms):

    H(q) w' = D (p_A - p_B) - G(q) - tau_friction(w) + tau_stops(q, w) + J_v(q)^T F_contact

Time stepping: the inner loop runs at ``inner_rate_hz`` (1 kHz default). Each inner step samples
q, w and the actuator torques, computes the valve commands, then takes ``substeps`` hydraulic /
mechanical sub-steps: spool (exact ZOH), chamber pressures (linearly implicit Euler), then a
symplectic Euler of the links (velocity from the new torques, then position from the new
velocity). Friction and end-stop damping enter implicitly through the diagonal of H^-1, so a
stiff Coulomb smoothing or a small wrist inertia cannot destabilise the step. H^-1 and G are
refreshed every ``model_update_every`` inner steps (they change slowly); the tool pose and
Jacobian then too, and sooner whenever a joint has moved ``POSE_RELINEARISE`` since; in between,
the tool point is linearised about them.

Stability of the default step (1 kHz, one sub-step): the fastest modes are the wrist-rotate oil
column (about 250 rad/s) and the tool on the plate (about 400 rad/s for 22 kg on 3.4e6 N/m), i.e.
omega * dt <= 0.4, well inside the symplectic limit of 2; ``substeps`` raises the margin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_device.environment import Contact, Plate, PlateParams
from sim_device.hydraulics import HydraulicJoints, HydraulicParams, titan_hydraulic_params
from sim_device.joint_servo import JointServo, ServoGains, ServoMode, default_servo_gains
from titan_driver.arm import (
    DEFAULT_LINK_MASSES,
    DEFAULT_ROTOR_INERTIA,
    JOINT_NAMES,
    READY_Q,
    ArmGeometry,
    JointLimits,
    Pose,
    TitanDynamics,
    TitanKinematics,
)
from titan_driver.errors import ConfigError

POSE_RELINEARISE = 2e-4
"""Joint motion (rad) after which the tool pose and Jacobian are re-evaluated between model
updates. Within it the tool point is linearised: the error is below L |dq|^2 / 2 = 0.03 um for
L = 1.5 m, i.e. 0.1 N on the default plate."""


@dataclass(frozen=True)
class JointFriction:
    """One joint's friction and end stops (SI)."""

    viscous: float
    """Viscous friction, N m s/rad."""
    coulomb: float
    """Coulomb friction, N m (smoothed as coulomb * w / sqrt(w^2 + smoothing^2))."""
    stop_frequency_hz: float = 50.0
    """End-stop stiffness as the natural frequency of the joint's own inertia on it, Hz."""
    stop_damping_ratio: float = 0.5
    """End-stop damping ratio on that inertia."""


def titan_friction() -> tuple[JointFriction, ...]:
    """About 1 % of stall torque as Coulomb friction (seals), light viscous friction."""
    return (
        JointFriction(viscous=60.0, coulomb=20.0),
        JointFriction(viscous=60.0, coulomb=30.0),
        JointFriction(viscous=40.0, coulomb=20.0),
        JointFriction(viscous=0.5, coulomb=1.0),
        JointFriction(viscous=0.3, coulomb=1.0),
        JointFriction(viscous=0.05, coulomb=0.5),
    )


@dataclass(frozen=True)
class PlantConfig:
    """Everything the physical arm is made of (SI)."""

    inner_rate_hz: float = 1000.0
    """Rate of the servo processors' joint loops, Hz."""
    substeps: int = 1
    """Hydraulic/mechanical sub-steps per inner step."""
    model_update_every: int = 5
    """Refresh H(q)^-1 and G(q) every this many inner steps (1 = every step)."""
    hydraulics: tuple[HydraulicParams, ...] = field(default_factory=titan_hydraulic_params)
    gains: tuple[ServoGains, ...] | None = None
    """Inner-loop gains; None derives them from the hydraulics (``default_servo_gains``)."""
    friction: tuple[JointFriction, ...] = field(default_factory=titan_friction)
    friction_smoothing: float = 0.05
    """Smoothing speed w_s of Coulomb friction, coulomb * w / sqrt(w^2 + w_s^2), rad/s. Below it the
    friction acts as a steep viscous term; much smaller values make the pressure feedback of the
    inner loops creep on small steps (the loops were tuned with 0.05)."""
    plate: PlateParams = field(default_factory=PlateParams)
    geometry: ArmGeometry = field(default_factory=ArmGeometry)
    limits: JointLimits = field(default_factory=JointLimits)
    link_masses: tuple[float, ...] = DEFAULT_LINK_MASSES
    payload_mass: float = 0.0
    rotor_inertia: tuple[float, ...] = DEFAULT_ROTOR_INERTIA
    sensor_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """JR3 sensing point relative to the tool point, in tool axes, m (0: the tool point itself)."""
    joint_sensor_noise: float = 0.0
    """Std of the white noise on the servo processors' angle readings, rad (0: exact)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.inner_rate_hz) and 100.0 <= self.inner_rate_hz <= 20_000.0):
            raise ConfigError(f"plant: inner_rate_hz must be in [100, 20000] Hz, got {self.inner_rate_hz!r}")
        for key in ("substeps", "model_update_every"):
            value = getattr(self, key)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"plant: {key} must be an integer >= 1, got {value!r}")
        for key, items in (("hydraulics", self.hydraulics), ("friction", self.friction)):
            if len(items) != len(JOINT_NAMES):
                raise ConfigError(f"plant: {key} must have {len(JOINT_NAMES)} joints, got {len(items)}")
        if self.gains is not None and len(self.gains) != len(JOINT_NAMES):
            raise ConfigError(f"plant: gains must have {len(JOINT_NAMES)} joints, got {len(self.gains)}")
        if not (math.isfinite(self.friction_smoothing) and self.friction_smoothing > 0):
            raise ConfigError(f"plant: friction_smoothing must be > 0, got {self.friction_smoothing!r}")
        if not (math.isfinite(self.joint_sensor_noise) and self.joint_sensor_noise >= 0):
            raise ConfigError(f"plant: joint_sensor_noise must be >= 0, got {self.joint_sensor_noise!r}")


@dataclass
class JointCommands:
    """Per-joint mode and setpoint (rad in POSITION, N m in TORQUE, ignored in HOLD)."""

    mode: np.ndarray
    setpoint: np.ndarray

    def __post_init__(self) -> None:
        mode = np.asarray(self.mode)
        if mode.shape == ():
            mode = np.full(len(JOINT_NAMES), int(mode))
        setpoint = np.asarray(self.setpoint, dtype=float)
        if mode.shape != (len(JOINT_NAMES),) or setpoint.shape != (len(JOINT_NAMES),):
            raise ConfigError(
                f"joint commands: mode and setpoint must have {len(JOINT_NAMES)} entries, "
                f"got shapes {mode.shape} and {setpoint.shape}"
            )
        valid = {int(m) for m in ServoMode}
        bad = [JOINT_NAMES[i] for i, m in enumerate(mode.tolist()) if int(m) not in valid]
        if bad:
            raise ConfigError(f"joint commands: unknown mode for {', '.join(bad)}")
        if not np.isfinite(setpoint).all():
            raise ConfigError(f"joint commands: setpoint must be finite, got {setpoint!r}")
        self.mode = mode.astype(int)
        self.setpoint = setpoint

    @classmethod
    def hold(cls) -> JointCommands:
        return cls(np.full(len(JOINT_NAMES), ServoMode.HOLD), np.zeros(len(JOINT_NAMES)))

    @classmethod
    def position(cls, q: Sequence[float]) -> JointCommands:
        return cls(np.full(len(JOINT_NAMES), ServoMode.POSITION), np.asarray(q, dtype=float))

    @classmethod
    def torque(cls, tau: Sequence[float]) -> JointCommands:
        return cls(np.full(len(JOINT_NAMES), ServoMode.TORQUE), np.asarray(tau, dtype=float))


class ArmPlant:
    """The physical arm, advanced in lockstep by :meth:`advance`."""

    def __init__(self, config: PlantConfig | None = None, q0: Sequence[float] | None = None, seed: int = 0):
        self.config = cfg = config or PlantConfig()
        self.kinematics = TitanKinematics(cfg.geometry, cfg.limits)
        self.dynamics = TitanDynamics(self.kinematics, cfg.link_masses, cfg.payload_mass, cfg.rotor_inertia)
        self.inner_dt = 1.0 / cfg.inner_rate_hz
        self.sub_dt = self.inner_dt / cfg.substeps
        self.hydraulics = HydraulicJoints(cfg.hydraulics, self.sub_dt)
        gains = cfg.gains if cfg.gains is not None else default_servo_gains(cfg.hydraulics)
        self.servo = JointServo(gains, cfg.inner_rate_hz, cfg.hydraulics)
        self.plate = Plate(cfg.plate)
        self._rng = np.random.default_rng(seed)
        self._lower = np.asarray(cfg.limits.lower, dtype=float)
        self._upper = np.asarray(cfg.limits.upper, dtype=float)
        self._visc = np.array([f.viscous for f in cfg.friction])
        self._coul = np.array([f.coulomb for f in cfg.friction])
        self._ws2 = cfg.friction_smoothing**2
        q = np.array(READY_Q if q0 is None else q0, dtype=float)
        if q.shape != (len(JOINT_NAMES),) or not np.isfinite(q).all():
            raise ConfigError(f"plant: q0 must be {len(JOINT_NAMES)} finite angles, got {q0!r}")
        # End stops sized on the joint's own inertia at the start (diagonal of H).
        h_diag = np.diag(self.dynamics.mass_matrix(q))
        wn = 2.0 * math.pi * np.array([f.stop_frequency_hz for f in cfg.friction])
        self._k_stop = h_diag * wn * wn
        self._c_stop = 2.0 * np.array([f.stop_damping_ratio for f in cfg.friction]) * h_diag * wn
        # the same as Python floats, for the per-step code (_substeps)
        self._lower_list, self._upper_list = self._lower.tolist(), self._upper.tolist()
        self._visc_list, self._coul_list = self._visc.tolist(), self._coul.tolist()
        self._k_stop_list, self._c_stop_list = self._k_stop.tolist(), self._c_stop.tolist()
        self._sensor_offset = np.asarray(cfg.sensor_offset, dtype=float)
        self._has_sensor_offset = bool(np.any(self._sensor_offset != 0.0))
        self._rotation_at: tuple[bytes, np.ndarray] | None = None
        self._sensor_wrench_at: tuple[Contact, bytes, np.ndarray] | None = None
        self.time = 0.0
        self._steps = 0
        self._debt = 0.0
        self.commands = JointCommands.hold()
        self.reset(q)

    # -- state -------------------------------------------------------------------------------------

    def reset(self, q: Sequence[float], w: Sequence[float] | None = None) -> None:
        """Put the arm at rest at ``q`` with chamber pressures that already hold it against gravity."""
        self.q = np.array(q, dtype=float)
        self.w = np.zeros(6) if w is None else np.array(w, dtype=float)
        self._refresh_model()
        self._refresh_pose()
        self.hydraulics.set_balanced_pressures(self._g)
        self.hydraulics.spool = np.zeros(6)
        self.hydraulics.spool_rate = np.zeros(6)
        self.servo.reset(self.hydraulics.torque())
        self._contact = Contact((0.0, 0.0, 0.0), self.plate.penetration(self._x_ref), 0.0)
        self._steps = 0

    def _refresh_model(self) -> None:
        h, self._g = self.dynamics.mass_and_gravity(self.q)  # one evaluation of the closed form for both
        self._hinv = np.linalg.inv(h)
        self._hinv_diag = self._hinv.diagonal().copy()
        self._hinv_diag_list, self._g_list = self._hinv_diag.tolist(), self._g.tolist()

    def _refresh_pose(self) -> None:
        pose, jac = self.kinematics.forward_jacobian(self.q)
        self._pose = pose
        self._jv = np.ascontiguousarray(jac[:3])
        self._jvt = np.ascontiguousarray(jac[:3].T)
        self._x_ref = pose.position
        self._q_ref = self.q.copy()
        self._q_ref_list = self._q_ref.tolist()

    @property
    def actuator_torque(self) -> np.ndarray:
        """D (p_A - p_B) per joint, N m."""
        return self.hydraulics.torque()

    @property
    def pressures(self) -> np.ndarray:
        """(2, 6) chamber pressures, Pa: row 0 chamber A, row 1 chamber B."""
        return self.hydraulics.p.reshape(2, -1).copy()

    @property
    def valve_command(self) -> np.ndarray:
        """Last spool command of the inner loops, [-1, 1]."""
        return self.servo.command.copy()

    @property
    def spool_position(self) -> np.ndarray:
        """Normalised spool positions, [-1, 1]."""
        return self.hydraulics.spool.copy()

    @property
    def gravity_torque(self) -> np.ndarray:
        return self.dynamics.gravity_torque(self.q)

    def tool_pose(self) -> Pose:
        """Tool pose at the current q (exact, not linearised)."""
        return self.kinematics.forward(self.q)

    @property
    def contact(self) -> Contact:
        return self._contact

    @property
    def penetration(self) -> float:
        """True depth of the tool point below the plate surface, m (negative: clear)."""
        return self._contact.penetration

    @property
    def contact_wrench_base(self) -> np.ndarray:
        """Wrench the plate applies on the tool at the tool point, base frame [F; M]."""
        return np.array(self._contact.wrench)

    def tool_rotation(self) -> np.ndarray:
        """Base<-tool rotation at the current q (exact), kept until q changes: do not modify it.

        The station reads it for the tool's weight and the contact wrench in tool axes at every JR3 update
        and SYNC, on the same q; one forward kinematics serves them all."""
        key = self.q.tobytes()
        if self._rotation_at is None or self._rotation_at[0] != key:
            self._rotation_at = (key, self.kinematics.forward(self.q).rotation)
        return self._rotation_at[1]

    @property
    def contact_wrench_tool(self) -> np.ndarray:
        """The same wrench in tool axes (what a sensor at the tool point reads)."""
        c = self._contact
        if c.normal_force == 0.0:
            return np.zeros(6)
        # The moments of the point contact are zero at the tool point, and R^T 0 is +0.0 exactly: only the force
        # is turned (one matrix product, not two and a concatenation, every JR3 update in contact).
        wt = np.zeros(6)
        wt[:3] = self.tool_rotation().T @ np.array(c.force)
        return wt

    def sensor_wrench(self) -> np.ndarray:
        """Wrench at the JR3 sensing point (``sensor_offset`` from the tool point), tool axes.

        Read at every JR3 update and again at the SYNC on the same state, so the last one is kept (per
        contact and q; a fresh copy is returned). Avoids numpy's slow ``cross``.
        """
        c = self._contact
        if c.normal_force == 0.0:
            return np.zeros(6)
        key = self.q.tobytes()
        kept = self._sensor_wrench_at
        if kept is not None and kept[0] is c and kept[1] == key:
            return kept[2].copy()
        wt = self.contact_wrench_tool
        if self._has_sensor_offset:
            # Moment about the sensor point: M + (p_tool - p_sensor) x F, with p_tool - p_sensor = -offset.
            rx, ry, rz = (-self._sensor_offset).tolist()
            fx, fy, fz = wt[:3].tolist()
            wt[3] += ry * fz - rz * fy
            wt[4] += rz * fx - rx * fz
            wt[5] += rx * fy - ry * fx
        self._sensor_wrench_at = (c, key, wt)
        return wt.copy()

    # -- stepping ----------------------------------------------------------------------------------

    def advance(self, duration: float, commands: JointCommands | None = None) -> int:
        """Run the inner loops for ``duration`` s (whole inner steps; the remainder carries over).

        ``commands`` (if given) replaces the held per-joint modes and setpoints. Returns the number
        of inner steps taken.
        """
        if not (math.isfinite(duration) and duration >= 0):
            raise ConfigError(f"plant: advance duration must be >= 0 s, got {duration!r}")
        if commands is not None:
            self.commands = commands
        self._debt += duration
        n = int(self._debt / self.inner_dt + 1e-9)
        debt = self._debt - n * self.inner_dt
        self._debt = debt if debt > 0.0 else 0.0  # max(0.0, debt), without the builtin call
        for _ in range(n):
            self._inner_step()
        return n

    def _inner_step(self) -> None:
        cfg = self.config
        if self._steps % cfg.model_update_every == 0:
            self._refresh_model()
            self._refresh_pose()
        elif any(abs(a - b) > POSE_RELINEARISE for a, b in zip(self.q.tolist(), self._q_ref_list, strict=True)):
            self._refresh_pose()
        self._steps += 1
        hyd = self.hydraulics
        q_meas = self.q
        if cfg.joint_sensor_noise > 0:
            q_meas = q_meas + cfg.joint_sensor_noise * self._rng.standard_normal(6)
        u = self.servo.update_values(self.commands.mode, self.commands.setpoint, q_meas, self.w, hyd.torque_values())
        self._substeps(u)
        self.time += self.inner_dt

    def _substeps(self, u: np.ndarray | list[float]) -> None:
        """The inner step's sub-steps under valve commands ``u``: element-wise on Python floats, the products
        in numpy. The same operations in the same order as :meth:`_substeps_vectorised`, so the same numbers
        to the bit (tests/sim_device/test_plant.py), for less (one inner step 82-90 -> 67-75 us here): for
        6-vectors numpy's call overhead is most of the work, and the simulator runs this 1 000 times per simulated s."""
        hyd = self.hydraulics
        dt = self.sub_dt
        hinv = self._hinv
        hdiag, g = self._hinv_diag_list, self._g_list
        visc, coul, ws2 = self._visc_list, self._coul_list, self._ws2
        lower, upper = self._lower_list, self._upper_list
        plate_on = self.config.plate.enabled
        for _ in range(self.config.substeps):
            q, w = self.q, self.w
            ql, wl = q.tolist(), w.tolist()
            hyd.step(u, wl)
            # Joint by joint: tau = D (p_A - p_B) - G, damp = visc + coul / sqrt(w^2 + ws^2), and the end stops:
            # stiff springs beyond the limits, damped while inside them, i.e. with the vectorised
            # beyond = max(q - upper, 0) - max(lower - q, 0), tau -= k_stop beyond and damp += c_stop where beyond != 0
            # (within the limits beyond is 0.0 - 0.0, which changes neither: only beyond them is it computed).
            tau, damp = [], []
            for i, (t, gi, v, c, wi, qi, lo, hi) in enumerate(
                zip(hyd.torque_values(), g, visc, coul, wl, ql, lower, upper, strict=True)
            ):
                t = t - gi
                d = v + c / math.sqrt(wi * wi + ws2)
                if not lo <= qi <= hi:
                    b = max(qi - hi, 0.0) - max(lo - qi, 0.0)
                    t = t - self._k_stop_list[i] * b
                    d = d + (self._c_stop_list[i] if b != 0.0 else 0.0)
                tau.append(t)
                damp.append(d)
            pressing = self._plate_torque(q, w) if plate_on else None
            if pressing is not None:
                tau = [a + b for a, b in zip(tau, pressing.tolist(), strict=True)]
            accel = (hinv @ np.array(tau)).tolist()
            w_new = [(wi + dt * a) / (1.0 + dt * hd * c) for wi, a, hd, c in zip(wl, accel, hdiag, damp, strict=True)]
            self.q = np.array([qi + dt * wi for qi, wi in zip(ql, w_new, strict=True)])
            self.w = np.array(w_new)

    def _plate_torque(self, q: np.ndarray, w: np.ndarray) -> np.ndarray | None:
        """Joint torques of the plate's push on the tool at ``q``, ``w`` (linearised pose); None when not pressing."""
        x = self._x_ref + self._jv @ (q - self._q_ref)
        v = self._jv @ w
        contact = self.plate.contact(x.tolist(), v.tolist())
        self._contact = contact
        if contact.normal_force > 0.0:
            return self._jvt @ np.array(contact.force)
        return None

    def _substeps_vectorised(self, u: np.ndarray) -> None:
        """:meth:`_substeps` on whole arrays: the reference it is tested against."""
        cfg = self.config
        hyd = self.hydraulics
        dt = self.sub_dt
        hinv, hdiag, g = self._hinv, self._hinv_diag, self._g
        visc, coul, ws2 = self._visc, self._coul, self._ws2
        lower, upper = self._lower, self._upper
        plate_on = self.config.plate.enabled
        for _ in range(cfg.substeps):
            q, w = self.q, self.w
            hyd.step(u, w)
            tau = hyd.torque() - g
            damp = visc + coul / np.sqrt(w * w + ws2)
            # End stops: stiff springs beyond the limits, damped while inside them.
            beyond = np.maximum(q - upper, 0.0) - np.maximum(lower - q, 0.0)
            if beyond.any():
                tau = tau - self._k_stop * beyond
                damp = damp + np.where(beyond != 0.0, self._c_stop, 0.0)
            pressing = self._plate_torque(q, w) if plate_on else None
            if pressing is not None:
                tau = tau + pressing
            w_new = (w + dt * (hinv @ tau)) / (1.0 + dt * hdiag * damp)
            self.q = q + dt * w_new
            self.w = w_new


def cartesian_joint_step(kinematics: TitanKinematics, q: np.ndarray, axis: int, step: float) -> np.ndarray:
    """Joint angles that move the tool point by ``step`` along Cartesian ``axis`` (orientation kept)."""
    dx = np.zeros(6)
    dx[axis] = step
    return q + np.linalg.solve(kinematics.jacobian(q), dx)


def cartesian_step_response(
    plant: ArmPlant, axis: int = 2, step: float = 1e-3, duration: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised tool motion along ``axis`` after a Cartesian position step through the joint loops.

    The plant first holds its pose in position mode for 0.2 s; then every joint is commanded to
    the angles that move the tool point by ``step`` along ``axis`` with the orientation kept.
    Returns ``(t, y)`` with ``y = (x(t) - x(0)) / step`` sampled every inner step.
    """
    if not 0 <= axis < 3:
        raise ConfigError(f"cartesian step: axis must be 0, 1 or 2 (X, Y, Z), got {axis!r}")
    if not (math.isfinite(step) and step != 0):
        raise ConfigError(f"cartesian step: step must be a non-zero distance, got {step!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"cartesian step: duration must be > 0 s, got {duration!r}")
    q0 = plant.q.copy()
    plant.advance(0.2, JointCommands.position(q0))
    x0 = plant.tool_pose().position[axis]
    cmd = JointCommands.position(cartesian_joint_step(plant.kinematics, q0, axis, step))
    n = max(1, round(duration / plant.inner_dt))
    t = np.arange(1, n + 1) * plant.inner_dt
    y = np.empty(n)
    for i in range(n):
        plant.advance(plant.inner_dt, cmd)
        y[i] = (plant.tool_pose().position[axis] - x0) / step
    return t, y


def cartesian_mass(plant: ArmPlant, axis: int, q: np.ndarray | None = None) -> float:
    """Effective mass at the tool point along Cartesian ``axis`` at ``q`` (default: now), kg.

    ``1 / (J H^-1 J^T)_aa``: the mass a force along that axis meets, the other joints free.
    """
    q = plant.q if q is None else q
    jac = plant.kinematics.jacobian(q)
    lam_inv = jac @ np.linalg.solve(plant.dynamics.mass_matrix(q), jac.T)
    return float(1.0 / lam_inv[axis, axis])


def identify_cartesian_loop(
    plant: ArmPlant | None = None, axis: int = 2, step: float = 1e-3, duration: float = 1.0
) -> tuple[float, float, float]:
    """Fit ``k_m x_c = (m_c s^2 + b_m s + k_m) x`` (thesis 3.21) along one Cartesian axis.

    Uses :func:`cartesian_step_response` on ``plant`` (default: a fresh one at READY_Q with the
    plate removed). ``m_c`` is the arm's effective Cartesian mass along ``axis``
    (:func:`cartesian_mass`): a position step response only fixes ``k_m / m_c`` and ``b_m / m_c``,
    which a least-squares fit of the second-order step response to the measured tool motion gives.
    Returns ``(k_m N/m, b_m N s/m, m_c kg)``.
    """
    if plant is None:
        plant = ArmPlant(PlantConfig(plate=PlateParams(enabled=False)))
    m_c = cartesian_mass(plant, axis)
    t, y = cartesian_step_response(plant, axis, step, duration)
    wn, zeta = fit_second_order(t, y)
    return m_c * wn * wn, 2.0 * zeta * wn * m_c, m_c


def second_order_step(t: np.ndarray, wn: float, zeta: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        phi = math.acos(zeta)
        return 1.0 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1.0 - zeta * zeta)
    if zeta == 1.0:
        return 1.0 - np.exp(-wn * t) * (1.0 + wn * t)
    r = math.sqrt(zeta * zeta - 1.0)
    p1, p2 = -wn * (zeta - r), -wn * (zeta + r)
    return 1.0 + (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p1 - p2)


def fit_second_order(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares (wn, zeta) of a unit step response, by a coarse grid then local refinement."""

    def cost(wn: float, zeta: float) -> float:
        return float(np.sum((second_order_step(t, wn, zeta) - y) ** 2))

    best = (math.inf, 10.0, 1.0)
    for wn in np.geomspace(1.0, 500.0, 80):
        for zeta in np.linspace(0.1, 3.0, 59):
            c = cost(float(wn), float(zeta))
            if c < best[0]:
                best = (c, float(wn), float(zeta))
    _, wn, zeta = best
    scale_w, scale_z = 0.05, 0.03
    for _ in range(60):
        improved = False
        for dw, dz in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            cand_w = wn * (1.0 + dw * scale_w)
            cand_z = max(0.05, zeta + dz * scale_z)
            c = cost(cand_w, cand_z)
            if c < best[0]:
                best, wn, zeta, improved = (c, cand_w, cand_z), cand_w, cand_z, True
        if not improved:
            scale_w, scale_z = scale_w / 2, scale_z / 2
            if scale_w < 1e-4:
                break
    return wn, zeta
