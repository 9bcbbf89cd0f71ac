"""Torque-based impedance control (thesis 3.7, 4.6-4.10): joint torques from the model and the TIRT.

Conventions: ``wrench`` is the wrench the environment applies to the tool (base frame), i.e. the thesis's
``-f_ext``; the arm model is then ``H q'' + C q' + g = tau + J^T wrench`` (4.1). Cartesian positions and
velocities ``x``, ``x'`` come from the kinematics (the orientation part as a small rotation vector about the
base axes, in the same representation as the virtual trajectory). ``C q'`` is neglected (slow motion), and
``J' q'`` is neglected unless the caller passes it.

Two laws, both resolved-acceleration forms ``tau = H J^-1 (a* - J' q') + g - J^T wrench``:

``"tirt_tracking"`` (the default)
    the TIRT (4.10) is integrated exactly from the measured wrench, and a task-space PD makes ``x`` follow
    it: ``a* = x_r'' + Kd (x_r' - x') + Kp (x_r - x)``. In Cartesian form
    ``f = Lambda a* - wrench``, ``tau = J^T f + g``.
``"computed_torque"``
    the thesis's 4.6/4.7: ``a* = x_v'' + M^-1 [K (x_v - x) + B (x_v' - x') + wrench]``, which puts the
    target impedance itself in closed loop with the arm (``M`` must be > 0 on every DOF).

Why TIRT tracking is the default: in the computed-torque form the target gains ``K/M``, ``B/M`` and the
environment's stiffness (through the force feedback, ``K_e/M``) act directly as gains of the sampled 50 Hz
loop. On the thesis's plate (3.43e6 N/m, ``alpha = K/K_e = 0.02``, so ``K = 6.9e4 N/m`` on Z) it needs a
large target mass (about 1000 kg or more on Z with a 50 kg arm) and ``B T / M`` well below 2, or it
diverges; with a small target mass it is unstable whatever the damping (tests/control/
test_torque_impedance.py shows both). With TIRT tracking, the impedance, including the plate's force, is
integrated by an exact, unconditionally stable filter, and the sampled loop only sees the PD tracking gains
``Kp``, ``Kd``, chosen for the arm and the loop rate (default 25 rad/s, damping ratio 0.9: ``wn T = 0.5`` at
50 Hz) independently of the target impedance; it stays stable for target masses from 0 to 100s of kg and
dampings from 2e4 to 2e5 N s/m on that plate. The steady-state behaviour is the same for both laws: in
contact ``x -> x_r`` and the force is ``F_d / (1 + alpha)`` for a virtual trajectory ``F_d / K`` beyond the
surface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from titan_driver.control.impedance import (
    CARTESIAN_DOFS,
    N_DOF,
    FloatArray,
    ImpedanceParams,
    VectorLike,
    as_dof_vector,
)
from titan_driver.control.tirt import ContactDetector, Tirt, TirtReference
from titan_driver.errors import ConfigError, KinematicsError

LAWS = ("tirt_tracking", "computed_torque")
JOINT_NAMES = ("waist_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw", "wrist_rotate")


class DynamicsModel(Protocol):
    """What the controller needs from the driver's arm model (titan_driver.arm.TitanDynamics)."""

    def mass_matrix(self, q: FloatArray) -> FloatArray: ...

    def gravity_torque(self, q: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class TrackingGains:
    """Task-space PD gains of the TIRT tracking law: ``kp`` (1/s^2) and ``kd`` (1/s), 6-vectors."""

    kp: FloatArray
    kd: FloatArray

    @classmethod
    def from_bandwidth(
        cls, natural_frequency: VectorLike = 25.0, damping_ratio: VectorLike = 0.9
    ) -> TrackingGains:
        """``kp = wn^2``, ``kd = 2 zeta wn`` per DOF (wn in rad/s)."""
        wn = as_dof_vector(natural_frequency, "tracking natural frequency")
        z = as_dof_vector(damping_ratio, "tracking damping ratio")
        return cls(wn * wn, 2.0 * z * wn)


@dataclass
class TorqueCommand:
    """One cycle's output: joint torques (N m, joint order), which joints saturated, and the reference."""

    torque: FloatArray
    saturated: FloatArray
    acceleration: FloatArray  # a*, the commanded task-space acceleration
    reference: TirtReference | None  # the TIRT (None for the computed-torque law)


class TorqueImpedanceController:
    """Per-cycle torque-based impedance control; see the module docstring for the laws and conventions."""

    def __init__(
        self,
        params: ImpedanceParams,
        period: float,
        dynamics: DynamicsModel,
        torque_limits: VectorLike,
        *,
        law: str = "tirt_tracking",
        gains: TrackingGains | None = None,
        detector: ContactDetector | None = None,
        ramp_time: float = 0.5,
    ) -> None:
        if law not in LAWS:
            raise ConfigError(f"torque impedance law must be one of {', '.join(LAWS)}, got {law!r}")
        self.law = law
        self.dynamics = dynamics
        lim = as_dof_vector(torque_limits, "joint torque limit")
        for i, v in enumerate(lim):
            if v <= 0.0:
                raise ConfigError(f"joint torque limit of {JOINT_NAMES[i]} must be > 0 N m, got {v}")
        self.torque_limits = lim
        self._neg_limits = -lim
        self.gains = gains if gains is not None else TrackingGains.from_bandwidth()
        self._tirt = Tirt(params, period, detector=detector, ramp_time=ramp_time)
        self._params = params
        self._check_law_params(params)
        self._a = np.zeros(N_DOF)
        self._tmp = np.zeros(N_DOF)
        self._tau = np.zeros(N_DOF)
        self._sat = np.zeros(N_DOF, dtype=bool)
        self._cmd = TorqueCommand(self._tau, self._sat, self._a, None)

    def _check_law_params(self, params: ImpedanceParams) -> None:
        if self.law == "computed_torque":
            for i in range(N_DOF):
                if params.mass[i] <= 0.0:
                    raise ConfigError(
                        "the computed-torque law needs a target mass > 0 on every DOF; "
                        f"DOF {CARTESIAN_DOFS[i]} "
                        f"has {params.mass[i]}"
                    )
            self._minv = 1.0 / params.mass

    @property
    def tirt(self) -> Tirt:
        return self._tirt

    @property
    def params(self) -> ImpedanceParams:
        return self._tirt.params if self.law == "tirt_tracking" else self._params

    def set_params(self, params: ImpedanceParams, ramp_time: float | None = None) -> None:
        """New impedance; ramped in the TIRT (tracking law), immediate for the computed-torque law."""
        self._check_law_params(params)
        self._params = params
        self._tirt.set_params(params, ramp_time)

    def reset(self) -> None:
        self._tirt.reset()

    def step(
        self,
        q: FloatArray,
        x: FloatArray,
        xdot: FloatArray,
        jacobian: FloatArray,
        x_v: FloatArray,
        v_v: FloatArray,
        a_v: FloatArray,
        wrench: FloatArray,
        jdot_qdot: FloatArray | None = None,
    ) -> TorqueCommand:
        """One period: joint torques from the joint angles ``q``, the measured ``x``, ``x'``, the Jacobian
        (6x6, ``x' = J q'``), the virtual trajectory and the wrench on the tool. Arrays in the result are
        reused by the next call.
        """
        a, tmp = self._a, self._tmp
        if self.law == "tirt_tracking":
            r = self._tirt.step(x_v, v_v, a_v, wrench)
            kp, kd = self.gains.kp, self.gains.kd
            np.subtract(r.position, x, out=a)
            a *= kp
            np.subtract(r.velocity, xdot, out=tmp)
            tmp *= kd
            a += tmp
            a += r.acceleration
            self._cmd.reference = r
        else:
            p = self._params
            np.subtract(x_v, x, out=a)
            a *= p.stiffness
            np.subtract(v_v, xdot, out=tmp)
            tmp *= p.damping
            a += tmp
            a += wrench
            a *= self._minv
            a += a_v
        rhs = a if jdot_qdot is None else a - jdot_qdot
        try:
            qdd = np.linalg.solve(jacobian, rhs)
        except np.linalg.LinAlgError as exc:
            raise KinematicsError(
                "torque impedance: the Jacobian is singular; cannot resolve accelerations"
            ) from exc
        h = self.dynamics.mass_matrix(q)
        g = self.dynamics.gravity_torque(q)
        tau = self._tau
        np.dot(h, qdd, out=tau)
        tau += g
        tau -= np.dot(jacobian.T, wrench, out=tmp)
        if not np.all(np.isfinite(tau)):
            raise KinematicsError(
                "torque impedance: non-finite joint torque (singular Jacobian or bad input)"
            )
        lim = self.torque_limits
        np.greater(np.abs(tau, out=tmp), lim, out=self._sat)
        np.clip(tau, self._neg_limits, lim, out=tau)
        return self._cmd
