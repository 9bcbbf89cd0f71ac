"""Torque-based impedance control (thesis 3.7, 4.6-4.10): joint torques from the model and the TIRT.

Conventions: ``wrench`` is the wrench the environment applies to the tool (base frame), i.e. the thesis's
``-f_ext``; the arm model is then ``H q'' + C q' + g = tau + J^T wrench`` (4.1). Cartesian positions and
velocities ``x``, ``x'`` come from the kinematics (the orientation part as a small rotation vector about the
base axes, in the same representation as the virtual trajectory). ``C q'`` is neglected (slow motion), and
``J' q'`` is neglected unless the caller passes it.

Two laws, both resolved-acceleration forms ``tau = H J^-1 (a* - J' q') + g - J^T (beta wrench - f_c)``:

``"tirt_tracking"`` (the default)
    the TIRT (4.10) is integrated exactly from the measured wrench and the arm is made to follow it:
    ``a* = x_r'' + Kd (x_r' - x') + Kp (x_r - x) + Ki int (x_r - x)`` (PID tracking, the integral on the
    DOFs not in contact), plus, on the DOFs in contact, the contact force loop
    ``f_c = c K [kp_c (x_r - x) + ki_c int (x_r - x)]`` (:class:`ContactGains`), and no wrench
    feedforward (``beta = 0``).
``"computed_torque"``
    the thesis's 4.6/4.7: ``a* = x_v'' + M^-1 [K (x_v - x) + B (x_v' - x') + wrench]`` with the full
    feedforward ``beta = 1``, which puts the target impedance itself in closed loop with the arm.

Why the tracking law looks like this (measured on the simulated Titan II, 50 Hz, the thesis's plate
``K_e = 3.43e6 N/m``, ``K = alpha K_e = 6.9e4 N/m`` on Z; see tests/apps/test_experiment_contact.py):

* The static force must come from the target impedance alone: ``x = x_r`` gives
  ``F = K (x_e - x_v) / (1 + alpha)``. A PD tracker only gets ``x_r - x = d / (Lambda Kp)`` for a
  disturbance ``d`` (joint friction, the torque loop's error); the force error is then
  ``K / (Lambda Kp)`` times ``d``: about 5 with ``Lambda_z = 22.5 kg`` and ``Kp = 625 /s^2``, the most
  50 Hz allows in free space (``wn T = 0.5``). The joint friction of a slide (~35 N along Z) became +10 lbf.
  Hence integral action, and in contact a gain in force units: ``K (x_r - x)`` is the impedance's own force
  error (``K (x_v - x) + wrench`` quasi-statically), so ``kp_c`` is a dimensionless loop gain independent
  of the arm's inertia and of ``K``. Pinned on the plate, the arm turns ``f_c`` into contact force through
  the inner torque loop; ``kp_c = 1.5`` and ``ki_c = 20 /s`` keep a gain margin of about 3 (5 diverges)
  and an integral margin of about 4; the force settles in about 0.2 s.
* No wrench feedforward: cancelling the measured wrench (4.6's ``J^T f_ext``) is a positive force
  feedback of unit DC gain; behind the sampling delay, the JR3 filter and the inner torque loop's lag it
  turns the pinned arm into an integrator of the command and amplifies the first-touch impact (peaks of 23
  to 31 lbf depending on the phase of the touch, tripping the 30 lbf FMA). Without it the wrench enters
  only through the TIRT and the contact integrator supplies the static force: 20.4 to 21.4 lbf peaks.
* The tracking integral holds on DOFs in contact (the contact loop takes over), ``c`` ramps in over
  ``ramp_time`` after the TIRT's contact detector flags a DOF and out (with its integral) over
  ``release_time`` after it ends, so neither the friction compensation stored during the approach nor the
  contact loop's integral is a step when contact begins or ends. No integration while a torque is clipped.

Why not computed torque (4.6/4.7) as the default: the target gains ``K/M``, ``B/M`` and the plate's
stiffness (through the force feedback, ``K_e/M``) act directly as gains of the sampled 50 Hz loop; on the
plate it needs a target mass of about 1000 kg on Z or it diverges (tests/control/test_torque_impedance.py
shows both), and the static force error is then ``M / Lambda`` times any disturbance (50x).
"""

from __future__ import annotations

import math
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

try:  # the gufunc behind np.linalg.solve: the per-cycle solve without the wrapper's checks and conversions
    from numpy.linalg._umath_linalg import solve1 as _lapack_solve1
except ImportError:  # pragma: no cover - a numpy without it: the public function (same result)
    _lapack_solve1 = None

LAWS = ("tirt_tracking", "computed_torque")
JOINT_NAMES = ("waist_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw", "wrist_rotate")


def _raise_singular(err: str, flag: int) -> None:
    raise np.linalg.LinAlgError("Singular matrix")


# np.errstate as a decorator may be reused (as a context manager it is one instance per entry); the same error
# state as np.linalg.solve's: a singular matrix raises LinAlgError.
@np.errstate(call=_raise_singular, invalid="call", over="ignore", divide="ignore", under="ignore")
def _solve_float64(jacobian: FloatArray, rhs: FloatArray, out: FloatArray) -> FloatArray:
    return _lapack_solve1(jacobian, rhs, signature="dd->d", out=out)  # type: ignore[misc]


_FLOAT64 = np.dtype(np.float64)  # the dtype object of float64 arrays (compared by identity: a cheap test)
_SQUARE, _VECTOR = (N_DOF, N_DOF), (N_DOF,)


def _solve_jacobian(jacobian: FloatArray, rhs: FloatArray, out: FloatArray) -> FloatArray:
    """``np.linalg.solve(jacobian, rhs)``, into ``out`` for the per-cycle case (float64 arrays, 6x6 and 6).

    The same LAPACK gufunc under the same floating-point error state as ``np.linalg.solve`` (a singular
    Jacobian raises LinAlgError), without the wrapper's conversions and checks of arguments that need none.
    """
    if (
        _lapack_solve1 is not None
        and type(jacobian) is np.ndarray
        and type(rhs) is np.ndarray
        and jacobian.dtype is _FLOAT64
        and rhs.dtype is _FLOAT64
        and jacobian.shape == _SQUARE
        and rhs.shape == _VECTOR
    ):
        return _solve_float64(jacobian, rhs, out)
    return np.linalg.solve(jacobian, rhs)


class DynamicsModel(Protocol):
    """What the controller needs from the driver's arm model (titan_driver.arm.TitanDynamics)."""

    def mass_matrix(self, q: FloatArray) -> FloatArray: ...

    def gravity_torque(self, q: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class TrackingGains:
    """Task-space PID gains of the TIRT tracking law: ``kp`` (1/s^2), ``kd`` (1/s), ``ki`` (1/s^3), 6-vectors."""

    kp: FloatArray
    kd: FloatArray
    ki: FloatArray

    @classmethod
    def from_bandwidth(
        cls,
        natural_frequency: VectorLike = 25.0,
        damping_ratio: VectorLike = 0.9,
        integral_frequency: VectorLike = 5.0,
    ) -> TrackingGains:
        """Poles ``(s + p)(s^2 + 2 zeta wn s + wn^2)`` per DOF (rad/s); ``p = 0``: PD only."""
        wn = as_dof_vector(natural_frequency, "tracking natural frequency")
        z = as_dof_vector(damping_ratio, "tracking damping ratio")
        p = as_dof_vector(integral_frequency, "tracking integral frequency")
        return cls(wn * wn + 2.0 * z * wn * p, 2.0 * z * wn + p, p * wn * wn)


@dataclass(frozen=True)
class ContactGains:
    """The in-contact force loop: ``f_c = c K [kp (x_r - x) + ki int (x_r - x) dt]`` on DOFs in contact.

    ``kp`` is dimensionless (a loop gain: the share of the impedance error ``K (x_r - x)`` corrected per
    period), ``ki`` in 1/s; ``c`` ramps from 0 to 1 over ``ramp_time`` s after the contact detector
    flags a DOF, and back to 0 (with the integral) over ``release_time`` s after the contact ends.
    """

    kp: FloatArray
    ki: FloatArray
    ramp_time: float = 0.1
    release_time: float = 0.2

    @classmethod
    def uniform(
        cls, kp: VectorLike = 1.5, ki: VectorLike = 20.0, ramp_time: float = 0.1, release_time: float = 0.2
    ) -> ContactGains:
        """The same gains on every DOF (the defaults: tuned on the simulated Titan on the thesis's plate)."""
        gains = cls(
            as_dof_vector(kp, "contact loop gain"),
            as_dof_vector(ki, "contact integral gain"),
            float(ramp_time),
            float(release_time),
        )
        for name, v in (("ramp time", gains.ramp_time), ("release time", gains.release_time)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"contact loop {name} must be >= 0 s, got {v!r}")
        return gains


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
        contact: ContactGains | None = None,
        detector: ContactDetector | None = None,
        ramp_time: float = 0.5,
        wrench_feedforward: float | None = None,
    ) -> None:
        if law not in LAWS:
            raise ConfigError(f"torque impedance law must be one of {', '.join(LAWS)}, got {law!r}")
        self.law = law
        self.dynamics = dynamics
        lim = as_dof_vector(torque_limits, "joint torque limit")
        for i, v in enumerate(lim):
            if v <= 0.0:
                raise ConfigError(f"joint torque limit of {JOINT_NAMES[i]} must be > 0 N m, got {v}")
        lim.setflags(write=False)  # fixed for the controller's life: the per-cycle clip reads its floats (below)
        self.torque_limits = lim
        self.gains = gains if gains is not None else TrackingGains.from_bandwidth()
        self.contact = contact if contact is not None else ContactGains.uniform()
        if wrench_feedforward is None:
            wrench_feedforward = 0.0 if law == "tirt_tracking" else 1.0
        if not (math.isfinite(wrench_feedforward) and 0.0 <= wrench_feedforward <= 1.0):
            raise ConfigError(f"wrench feedforward must be in [0, 1], got {wrench_feedforward!r}")
        self.wrench_feedforward = float(wrench_feedforward)
        self._tirt = Tirt(params, period, detector=detector, ramp_time=ramp_time)
        self._params = params
        self._period = float(period)
        self._check_law_params(params)
        self._a = np.zeros(N_DOF)
        self._jt = np.zeros(N_DOF)  # J^T (beta wrench - f_c)
        self._tmp = np.zeros(N_DOF)
        # The integrators' state as Python floats (the per-cycle law computes on floats; nothing reads them as arrays).
        self._int = [0.0] * N_DOF  # tracking integral of x_r - x (free DOFs)
        self._cint = [0.0] * N_DOF  # contact integral of x_r - x (DOFs in contact)
        self._cw = [0.0] * N_DOF  # contact weight c in [0, 1]
        self._fc = np.zeros(N_DOF)
        self._tau = np.zeros(N_DOF)
        self._sat = np.zeros(N_DOF, dtype=bool)
        self._clipped = False  # any(self._sat), kept as a bool for the next cycle's anti-windup
        self._cmd = TorqueCommand(self._tau, self._sat, self._a, None)
        self._qdd = np.zeros(N_DOF)  # the joint accelerations J^-1 (a* - J' q')
        # The gains and limits as floats, once: they are fixed for the controller's life.
        self._kp, self._kd, self._ki = self.gains.kp.tolist(), self.gains.kd.tolist(), self.gains.ki.tolist()
        self._limits = lim.tolist()
        c = self.contact
        self._kpc, self._kic = c.kp.tolist(), c.ki.tolist()
        self._stiffness_of: ImpedanceParams | None = None  # the parameters whose stiffness _stiffness holds
        self._stiffness: list[float] = []
        self._cw_up = 1.0 if c.ramp_time <= 0 else period / c.ramp_time
        self._cw_down = 1.0 if c.release_time <= 0 else period / c.release_time
        self._contact_on = law == "tirt_tracking" and bool(c.kp.any() or c.ki.any())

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

    @property
    def contact_force(self) -> FloatArray:
        """The in-contact force loop's output ``f_c`` (N, N m; the internal array)."""
        return self._fc

    def set_params(self, params: ImpedanceParams, ramp_time: float | None = None) -> None:
        """New impedance; ramped in the TIRT (tracking law), immediate for the computed-torque law."""
        self._check_law_params(params)
        self._params = params
        self._tirt.set_params(params, ramp_time)

    def reset(self) -> None:
        self._tirt.reset()
        self._int = [0.0] * N_DOF
        self._cint = [0.0] * N_DOF
        self._cw = [0.0] * N_DOF
        self._fc[:] = 0.0

    def _tracking(
        self, x: FloatArray, xdot: FloatArray, x_v: FloatArray, v_v: FloatArray, a_v: FloatArray, wrench: FloatArray
    ) -> None:
        """a* (and f_c) of the tracking law, on Python floats (the per-cycle call: some thirty numpy calls on
        6-vectors cost more than the arithmetic); the same operations in the same order as array code."""
        r = self._tirt.step(x_v, v_v, a_v, wrench)
        self._cmd.reference = r
        T = self._period
        kp, kd, ki = self._kp, self._kd, self._ki
        rp, rv, ra = r.position.tolist(), r.velocity.tolist(), r.acceleration.tolist()
        xs, xds = x.tolist(), xdot.tolist()
        flags = r.in_contact.tolist()
        integral = self._int
        held = self._clipped  # anti-windup: no integration while a joint torque is clipped
        err = [0.0] * N_DOF
        a = [0.0] * N_DOF
        for i in range(N_DOF):
            e = rp[i] - xs[i]
            err[i] = e
            if not held:
                # the tracking integral runs on the free DOFs and holds its value on those in contact
                integral[i] += e * T * (0.0 if flags[i] else 1.0)
            a[i] = e * kp[i] + (rv[i] - xds[i]) * kd[i] + ra[i] + integral[i] * ki[i]
        self._a[:] = a
        if not self._contact_on:
            return
        up, down = self._cw_up, self._cw_down
        cw = self._cw
        for i in range(N_DOF):
            d = (1.0 if flags[i] else 0.0) - cw[i]
            d = d if d > -down else -down  # np.maximum, then np.minimum (ties give the second, as numpy's)
            d = d if d < up else up
            cw[i] += d
        if not any(cw):
            # Every weight down: the loop's output is 0 (the last f_c would otherwise stay in every free-space
            # torque). Its integral is kept, decayed, for a contact that comes back (a bounce).
            self._fc[:] = 0.0
            return
        kpc, kic = self._kpc, self._kic
        params = self._tirt.params
        if params is not self._stiffness_of:  # a new parameter set (or a ramp's step): its K as floats, once
            self._stiffness_of, self._stiffness = params, params.stiffness.tolist()
        stiffness = self._stiffness
        ci = self._cint
        fc = [0.0] * N_DOF
        for i in range(N_DOF):
            v = ci[i]
            if not held:
                v += err[i] * T * (1.0 if flags[i] else 0.0)
            v *= 1.0 if flags[i] else 1.0 - down
            ci[i] = v
            fc[i] = (v * kic[i] + err[i] * kpc[i]) * stiffness[i] * cw[i]
        self._fc[:] = fc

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
            self._tracking(x, xdot, x_v, v_v, a_v, wrench)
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
            qdd = _solve_jacobian(jacobian, rhs, self._qdd)
        except np.linalg.LinAlgError as exc:
            raise KinematicsError("torque impedance: the Jacobian is singular; cannot resolve accelerations") from exc
        dyn = self.dynamics
        both = getattr(dyn, "mass_and_gravity", None)  # one evaluation of H and g where the model offers it
        if both is not None:
            h, g = both(q)
        else:
            h = dyn.mass_matrix(q)
            g = dyn.gravity_torque(q)
        # The products in numpy, the element-wise rest on Python floats (the same operations in the same order).
        hq = np.dot(h, qdd, out=self._tau).tolist()
        ff = self.wrench_feedforward
        # -J^T (beta wrench - f_c): the wrench feedforward (law-dependent beta) and the in-contact force loop
        tmp[:] = [w * ff - f for w, f in zip(wrench.tolist(), self._fc.tolist(), strict=True)]
        jt = np.dot(jacobian.T, tmp, out=self._jt).tolist()
        tau = [(a + b) - c for a, b, c in zip(hq, g.tolist(), jt, strict=True)]
        if not all(map(math.isfinite, tau)):
            raise KinematicsError("torque impedance: non-finite joint torque (singular Jacobian or bad input)")
        # Clipped to the limits as np.clip would (tau is finite here); |v| > m written as two comparisons.
        sat = [False] * N_DOF
        for i, m in enumerate(self._limits):
            v = tau[i]
            if v > m:
                tau[i], sat[i] = m, True
            elif v < -m:
                tau[i], sat[i] = -m, True
        self._sat[:] = sat
        self._clipped = any(sat)
        self._tau[:] = tau
        return self._cmd
