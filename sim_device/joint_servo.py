"""The servo processors' inner joint loops: position, torque and hold, vectorised over the joints.

Each tick (fixed inner rate, 1 kHz by default) turns the measured joint angle, speed and actuator
torque ``D (p_A - p_B)`` into a normalised valve command in [-1, 1]:

- POSITION: ``u = kp e + ki int(e) - kv w - kpf tau_hp``: proportional position error (a valve-
  controlled actuator is itself an integrator, so P alone gives a type-1 loop with no steady error
  but leakage's, which is micro-radians), an optional integral and velocity feedback (both off by
  default), and dynamic pressure feedback on the high-passed actuator torque ``tau_hp`` (the
  classic way to damp the oil-column resonance without softening the static stiffness under a
  constant load such as gravity);
- TORQUE: ``u = kt (tau_d - tau) + kti int(tau_d - tau) + kw w sqrt(p_s / (p_s - sign(w) p_L))``:
  the inner torque loop of the torque-based impedance scheme, with flow compensation for the
  actuator's own motion (without it the motion "steals" the pressure the loop builds), corrected
  for the load pressure ``p_L = tau / D`` when the hydraulics are known;
- HOLD: valve closed (``u = 0``); the integrators are cleared.

The integrators are cleared whenever a joint changes mode, and stop integrating while the command
is saturated (anti-windup).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from sim_device.float_state import FloatState
from sim_device.hydraulics import HydraulicParams
from titan_driver.errors import ConfigError


class ServoMode(IntEnum):
    """Per-joint mode of the inner loop (the value is what a command frame carries)."""

    HOLD = 0
    POSITION = 1
    TORQUE = 2


@dataclass(frozen=True)
class ServoGains:
    """One joint's inner-loop gains. The valve command is normalised (1 = full stroke)."""

    kp: float
    """Position gain, per rad."""
    ki: float
    """Position integral gain, per rad s."""
    kv: float
    """Velocity feedback, per rad/s."""
    kpf: float
    """Dynamic pressure feedback on the high-passed actuator torque, per N m."""
    pf_corner_hz: float
    """Corner of the pressure feedback's high-pass, Hz (below it a steady load is not fed back)."""
    kt: float
    """Torque gain, per N m."""
    kti: float
    """Torque integral gain, per N m s."""
    kw: float
    """Torque-mode flow compensation, per rad/s (about 1 / no-load speed)."""
    integral_limit: float = 0.3
    """Largest share of the valve the integrators may hold."""

    def __post_init__(self) -> None:
        for key in ("kp", "ki", "kv", "kpf", "pf_corner_hz", "kt", "kti", "kw", "integral_limit"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"servo gains: {key} must be >= 0, got {value!r}")
        if self.pf_corner_hz <= 0:
            raise ConfigError(f"servo gains: pf_corner_hz must be > 0, got {self.pf_corner_hz!r}")


# Per-joint design numbers, turned into gains for each joint's hydraulics by default_servo_gains.
# Tuned on the default Titan II plant at READY_Q: position steps of 0.5 mrad to 0.1 rad on every
# joint overshoot less than 5 % and settle (2 %) within about 0.2-0.5 s; a torque step on a
# blocked actuator reaches 90 % in about 21 ms with about 6 % overshoot. The waist's oil column
# is the softest (about 44 rad/s on 39 kg m^2), so its position loop is slower. The design is
# continuous-time, so it holds at other inner rates of 1 kHz and above.
_DESIGN = {
    # name: (position crossover rad/s, pressure feedback share, pf corner Hz, torque bandwidth rad/s)
    "waist_yaw": (10.0, 0.5, 5.0, 80.0),
    "shoulder_pitch": (18.0, 0.5, 5.0, 80.0),
    "elbow_pitch": (18.0, 0.3, 5.0, 80.0),
    "wrist_pitch": (22.0, 0.5, 5.0, 80.0),
    "wrist_yaw": (22.0, 0.5, 5.0, 80.0),
    "wrist_rotate": (22.0, 0.5, 5.0, 80.0),
}


def default_servo_gains(params: Sequence[HydraulicParams]) -> tuple[ServoGains, ...]:
    """Gains scaled to each joint's valve and actuator so that every joint has similar dynamics.

    Position: ``kp = wc / Kq`` with ``Kq`` the no-load speed per unit valve, so the position loop's
    crossover is ``wc``; no integral action (the valve-controlled actuator already integrates, and
    a critically lapped valve holds any load at zero opening). Torque: the pressure builds at
    ``2 beta D Q_max / V`` N m/s per unit valve into a blocked actuator, so ``kt = wt / that``
    gives a torque bandwidth ``wt``; the pressure feedback gain is a share of ``kt``.
    """
    gains = []
    for p in params:
        wc, pf_share, pf_corner, wt = _DESIGN.get(p.name, (18.0, 0.5, 5.0, 80.0))
        kq = p.no_load_speed
        q_max = p.valve_cv * math.sqrt(0.5 * p.supply_pressure)
        torque_rate = 2.0 * p.bulk_modulus * p.displacement * q_max / p.chamber_volume
        kt = wt / torque_rate
        gains.append(
            ServoGains(
                kp=wc / kq,
                ki=0.0,
                kv=0.0,
                kpf=pf_share * kt,
                pf_corner_hz=pf_corner,
                kt=kt,
                kti=0.05 * wt * kt,
                kw=1.0 / kq,
            )
        )
    return tuple(gains)


class JointServo:
    """The inner loops of all joints, stepped at a fixed rate."""

    command = FloatState()
    """Last valve command, [-1, 1] (read-only array)."""

    def __init__(
        self,
        gains: Sequence[ServoGains],
        rate_hz: float = 1000.0,
        hydraulics: Sequence[HydraulicParams] | None = None,
    ) -> None:
        if not gains:
            raise ConfigError("servo: at least one joint is needed")
        if not (math.isfinite(rate_hz) and 100.0 <= rate_hz <= 100_000.0):
            raise ConfigError(f"servo: inner rate must be in [100, 100000] Hz, got {rate_hz!r}")
        self.gains = tuple(gains)
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        n = len(self.gains)
        self.n = n

        def col(field: str) -> np.ndarray:
            return np.array([getattr(g, field) for g in self.gains], dtype=float)

        kp, ki, kv = col("kp"), col("ki"), col("kv")
        kpf, kt, kti, kw = col("kpf"), col("kt"), col("kti"), col("kw")
        hp_b = 1.0 - np.exp(-2.0 * math.pi * col("pf_corner_hz") * self.dt)
        # The loop state in Python floats: update runs every inner step and numpy's call overhead on 6-vectors
        # was most of its cost.
        self._int_pos = [0.0] * n
        self._int_tau = [0.0] * n
        self._tau_lp = [0.0] * n
        if hydraulics is not None and len(hydraulics) != n:
            raise ConfigError(f"servo: {n} joints of gains but {len(hydraulics)} of hydraulics")
        # Load-pressure correction of the flow compensation needs D and the supply (None: off).
        self._load_correction = hydraulics is not None
        inv_d = [1.0 / h.displacement for h in hydraulics] if hydraulics is not None else [1.0] * n
        ps = [h.supply_pressure for h in hydraulics] if hydraulics is not None else [1.0] * n
        self._hp_b_list = hp_b.tolist()
        # Per joint: hp_b, kp, kv, kpf, kt, kw, 1 / D, p_s, 0.05 p_s, ki dt, kti dt, integral limit.
        self._joint_constants = list(
            zip(
                self._hp_b_list,
                *(a.tolist() for a in (kp, kv, kpf, kt, kw)),
                inv_d,
                ps,
                [0.05 * p for p in ps],
                (ki * self.dt).tolist(),
                (kti * self.dt).tolist(),
                col("integral_limit").tolist(),
                strict=True,
            )
        )
        self._mode = np.zeros(n, dtype=int)
        self._mode_ref: np.ndarray | None = None
        self._pos_f = [0.0] * n
        self._trq_f = [0.0] * n
        self._any_pos = self._any_trq = self._any_active = False
        self._has_ki = bool(ki.any())
        self._has_kti = bool(kti.any())
        self.command = np.zeros(n)

    def reset(self, tau: np.ndarray | None = None) -> None:
        """Clear the integrators; seed the pressure-feedback filter with the current torque."""
        self._int_pos = [0.0] * self.n
        self._int_tau = [0.0] * self.n
        self._tau_lp = [0.0] * self.n if tau is None else np.broadcast_to(np.asarray(tau, dtype=float), self.n).tolist()
        self.command = np.zeros(self.n)

    def update(
        self, mode: np.ndarray, setpoint: np.ndarray, q: np.ndarray, w: np.ndarray, tau: np.ndarray | Sequence[float]
    ) -> np.ndarray:
        """One tick: valve commands for joint ``mode``s and ``setpoint``s (rad or N m)."""
        self.update_values(mode, setpoint, q, w, tau)
        return self.command

    def update_values(
        self, mode: np.ndarray, setpoint: np.ndarray, q: np.ndarray, w: np.ndarray, tau: np.ndarray | Sequence[float]
    ) -> list[float]:
        """:meth:`update`, the commands as Python floats (for the plant's per-step code).

        Joint by joint on Python floats, with the same IEEE operations in the same order as the former numpy form
        over all joints (``u = 0 + pos_f u_pos + trq_f u_trq``, the inactive mode's term multiplied by 0.0 as there),
        so the same numbers to the bit; for six joints numpy's call overhead was most of the cost.
        """
        n = self.n
        if mode is not self._mode_ref and not np.array_equal(mode, self._mode):
            changed = (mode != self._mode).tolist()
            self._int_pos = [0.0 if c else v for c, v in zip(changed, self._int_pos, strict=True)]
            self._int_tau = [0.0 if c else v for c, v in zip(changed, self._int_tau, strict=True)]
            self._mode = np.array(mode, dtype=int)
            self._pos_f = (self._mode == ServoMode.POSITION).astype(float).tolist()
            self._trq_f = (self._mode == ServoMode.TORQUE).astype(float).tolist()
            self._any_pos = any(self._pos_f)
            self._any_trq = any(self._trq_f)
            self._any_active = self._any_pos or self._any_trq
        self._mode_ref = mode
        # a list is read as it is (the plant's torques, only read here)
        tau_l = tau.tolist() if isinstance(tau, np.ndarray) else tau if type(tau) is list else [float(t) for t in tau]
        if not self._any_active:
            # Dynamic pressure feedback's high-pass, tracked in hold too (so that leaving hold gives no kick).
            self._tau_lp = [lp + b * (t - lp) for lp, b, t in zip(self._tau_lp, self._hp_b_list, tau_l, strict=True)]
            command = [0.0] * n
            self._command_values, self._command_array = command, None
            return command
        any_pos, any_trq = self._any_pos, self._any_trq
        integrate_pos, integrate_trq = any_pos and self._has_ki, any_trq and self._has_kti
        correct = self._load_correction
        tau_lp, int_pos, int_tau, command = [], [], [], []
        for (
            b,
            kp,
            kv,
            kpf,
            kt,
            kw,
            inv_d,
            ps,
            ps_min,
            ki_dt,
            kti_dt,
            lim,
        ), pf, tf, s_i, q_i, w_i, t, lp, ip, it in zip(
            self._joint_constants,
            self._pos_f,
            self._trq_f,
            np.asarray(setpoint, dtype=float).tolist(),
            np.asarray(q, dtype=float).tolist(),
            np.asarray(w, dtype=float).tolist(),
            tau_l,
            self._tau_lp,
            self._int_pos,
            self._int_tau,
            strict=True,
        ):
            # Dynamic pressure feedback: high-pass of the actuator torque, tau_lp += hp_b (tau - tau_lp).
            lp = lp + b * (t - lp)
            u = 0.0
            if any_pos:
                e = s_i - q_i
                u = u + pf * (kp * e + ip - kv * w_i - kpf * (t - lp))
            if any_trq:
                et = s_i - t
                ff = kw * w_i
                if correct:
                    # The metering edges see (p_s - sign(w) p_L) / 2 instead of p_s / 2 at load pressure p_L.
                    p_load = t * inv_d
                    edge = ps - (p_load if w_i >= 0.0 else -p_load)
                    ff = ff * math.sqrt(ps / (ps_min if ps_min > edge else edge))  # max(edge, 0.05 p_s)
                u = u + tf * (kt * et + it + ff)
            # Integrate only where the joint is in that mode and the valve is not saturated; the clips are
            # min(max(x, -limit), limit) written out (two builtin calls cost more than the comparisons).
            if integrate_pos:
                ip = ip + ki_dt * e * (pf * (abs(u) < 1.0))
                ip = -lim if -lim > ip else ip
                ip = lim if lim < ip else ip
                int_pos.append(ip)
            if integrate_trq:
                it = it + kti_dt * et * (tf * (abs(u) < 1.0))
                it = -lim if -lim > it else it
                it = lim if lim < it else it
                int_tau.append(it)
            tau_lp.append(lp)
            u = -1.0 if u < -1.0 else u
            command.append(1.0 if u > 1.0 else u)
        self._tau_lp = tau_lp
        if integrate_pos:  # otherwise the integrators are as they were
            self._int_pos = int_pos
        if integrate_trq:
            self._int_tau = int_tau
        self._command_values, self._command_array = command, None
        return command
