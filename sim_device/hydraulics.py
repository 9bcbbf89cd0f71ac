"""Valve-controlled rotary hydraulic actuators of the six Titan II joints, vectorised over the joints.

Per joint: a servo valve whose normalised spool position ``x_v`` in [-1, 1] follows the command
through a second-order lag (natural frequency ``valve_natural_freq_hz``, damping
``valve_damping``) with a hard stroke limit; four metering edges (P->A, A->T, P->B, B->T) with
turbulent orifice flow ``Q = Cv * x_v * sqrt(dp)`` (sign-aware); two chambers with
``p' = beta / V * (Q - D * w - Q_leak)``; and the actuator torque ``D * (p_A - p_B)``.

Integration (one call of :meth:`HydraulicJoints.step` is one sub-step ``dt``):

- spool: exact zero-order-hold discretisation of the linear second-order lag (precomputed), then
  the stroke limit (position clipped, velocity into the stop zeroed);
- chambers: linearly implicit Euler on each chamber's own pressure (the flow's derivative with
  respect to the chamber pressure is put in the denominator), so the stiff orifice/compressibility
  time constant near ``dp -> 0`` cannot destabilise the step; the orifice law is regularised to a
  laminar slope below ``transition_pressure`` so that derivative stays finite;
- the caller (the plant) then updates the joint velocity from the new torque and the position from
  the new velocity: a symplectic (semi-implicit) Euler of the hydraulic spring and the link inertia,
  stable while ``omega_h * dt < 2``.

Pressures are clamped to [0, supply + margin]: cavitation below, the relief valve above.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_device.float_state import FloatState
from titan_driver.errors import ConfigError

JOINT_NAMES = ("waist_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw", "wrist_rotate")

SUPPLY_PRESSURE = 207e5
"""Titan II hydraulic supply, Pa (about 3000 psi)."""


@dataclass(frozen=True)
class HydraulicParams:
    """One joint's servo valve and rotary actuator (SI units)."""

    name: str
    displacement: float
    """Actuator displacement D, m^3/rad: torque = D * (p_A - p_B), flow = D * w."""
    chamber_volume: float
    """Oil volume V of each chamber, including the line to the valve, m^3 (taken constant)."""
    valve_cv: float
    """Orifice coefficient of each metering edge at full stroke, m^3/s per sqrt(Pa)."""
    leakage: float = 2e-16
    """Cross-port leakage coefficient, m^3/s per Pa of p_A - p_B (piston seals plus valve null)."""
    valve_natural_freq_hz: float = 40.0
    """Natural frequency of the spool's second-order response, Hz."""
    valve_damping: float = 0.7
    """Damping ratio of the spool's second-order response."""
    bulk_modulus: float = 1e9
    """Effective bulk modulus of oil plus hose, Pa."""
    supply_pressure: float = SUPPLY_PRESSURE
    """Supply pressure, Pa."""
    tank_pressure: float = 0.0
    """Return (tank) pressure, Pa."""
    pressure_margin: float = 10e5
    """Relief setting above supply, Pa: chamber pressures stay in [0, supply + margin]."""
    transition_pressure: float = 1e5
    """Pressure drop below which the orifice law turns laminar (keeps dQ/dp finite), Pa."""

    def __post_init__(self) -> None:
        positive = {
            "displacement": self.displacement,
            "chamber_volume": self.chamber_volume,
            "valve_cv": self.valve_cv,
            "valve_natural_freq_hz": self.valve_natural_freq_hz,
            "valve_damping": self.valve_damping,
            "bulk_modulus": self.bulk_modulus,
            "supply_pressure": self.supply_pressure,
            "transition_pressure": self.transition_pressure,
        }
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f'hydraulics of joint "{self.name}": {key} must be > 0, got {value!r}')
        for key, value in {"leakage": self.leakage, "pressure_margin": self.pressure_margin}.items():
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f'hydraulics of joint "{self.name}": {key} must be >= 0, got {value!r}')
        if not (0 <= self.tank_pressure < self.supply_pressure):
            raise ConfigError(
                f'hydraulics of joint "{self.name}": tank_pressure must be in [0, supply_pressure), '
                f"got {self.tank_pressure!r}"
            )

    @property
    def stall_torque(self) -> float:
        """Torque at full supply across the actuator, N m."""
        return self.displacement * (self.supply_pressure - self.tank_pressure)

    @property
    def no_load_speed(self) -> float:
        """Joint speed at full stroke without load (each edge drops half the supply), rad/s."""
        return self.valve_cv * math.sqrt(0.5 * (self.supply_pressure - self.tank_pressure)) / self.displacement

    def hydraulic_stiffness(self) -> float:
        """Oil-column stiffness of the actuator at mid stroke, 2 * beta * D^2 / V, N m/rad."""
        return 2.0 * self.bulk_modulus * self.displacement**2 / self.chamber_volume


def _cv_for_speed(displacement: float, speed: float, supply: float = SUPPLY_PRESSURE) -> float:
    return displacement * speed / math.sqrt(0.5 * supply)


def titan_hydraulic_params() -> tuple[HydraulicParams, ...]:
    """Defaults for the Titan II's six joints.

    Sizing: the shoulder's D = 1.5e-4 m^3/rad gives 3.1 kN m at 207 bar (lift 240 lb at 76 in
    plus the arm's own 175 lb); the wrist's 5e-6 m^3/rad gives about 100 N m (75 ft-lb peak).
    Chamber volumes are half the swept volume plus a short line to a valve mounted near the
    actuator. Valve sizes give no-load speeds of about 0.8-1.5 rad/s (wrist rotate 55 rpm).
    """
    table = (
        # name, D (m^3/rad), V per chamber (m^3), no-load speed (rad/s), leakage (m^3/s/Pa)
        ("waist_yaw", 1.0e-4, 2.6e-4, 1.0, 2e-16),
        ("shoulder_pitch", 1.5e-4, 2.0e-4, 0.8, 2e-16),
        ("elbow_pitch", 1.0e-4, 2.6e-4, 1.0, 2e-16),
        ("wrist_pitch", 5.0e-6, 1.2e-5, 1.5, 1e-15),
        ("wrist_yaw", 5.0e-6, 1.2e-5, 1.5, 1e-15),
        ("wrist_rotate", 3.0e-6, 1.5e-5, 5.76, 1e-15),
    )
    return tuple(
        HydraulicParams(name=name, displacement=d, chamber_volume=v, valve_cv=_cv_for_speed(d, s), leakage=c)
        for name, d, v, s, c in table
    )


def spool_zoh(wn: np.ndarray, zeta: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
    """Exact ZOH discretisation of x'' = wn^2 (u - x) - 2 zeta wn x', elementwise over joints.

    Returns (a11, a12, a21, a22, b1, b2) with x+ = a11 x + a12 v + b1 u, v+ = a21 x + a22 v + b2 u.
    """
    a11 = np.empty_like(wn)
    a12 = np.empty_like(wn)
    a21 = np.empty_like(wn)
    a22 = np.empty_like(wn)
    for i, (w, z) in enumerate(zip(wn, zeta, strict=True)):
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        phi = _expm2(a * dt)
        a11[i], a12[i], a21[i], a22[i] = phi[0, 0], phi[0, 1], phi[1, 0], phi[1, 1]
    # Unit DC gain: a constant u is an equilibrium x = u, v = 0, so b = (1 - a11, -a21).
    return a11, a12, a21, a22, 1.0 - a11, -a21


def _expm2(a: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix by scaling and squaring with a Taylor series."""
    norm = float(np.abs(a).sum(axis=1).max())
    squarings = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.5 else 0
    m = a / (2.0**squarings)
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 20):
        term = term @ m / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def _edge(opening: float, dp: float, dp_t: float) -> tuple[float, float]:
    """One metering edge's regularised orifice flow and its slope -dQ/dp (as :meth:`HydraulicJoints.step_vectorised`).

    f(dp) = dp / sqrt(|dp| + dp_t), f' = (|dp|/2 + dp_t) / (|dp| + dp_t)^1.5.
    """
    ad = abs(dp)
    den = ad + dp_t
    r = 1.0 / math.sqrt(den)
    return opening * dp * r, opening * (den - 0.5 * ad) * r / den


class HydraulicJoints:
    """Six (or n) valve-controlled actuators advanced together in fixed sub-steps of ``dt``."""

    spool = FloatState()
    """Normalised spool positions, [-1, 1] (read-only array; assign a new one to change them)."""
    spool_rate = FloatState()
    """Spool velocities, 1/s (read-only array)."""
    p = FloatState()
    """Chamber pressures, Pa: [p_A of every joint, then p_B of every joint] (read-only array)."""

    def __init__(self, params: Sequence[HydraulicParams], dt: float) -> None:
        if not params:
            raise ConfigError("hydraulics: at least one joint is needed")
        if not (math.isfinite(dt) and 0 < dt <= 0.01):
            raise ConfigError(f"hydraulics: sub-step dt must be in (0, 0.01] s, got {dt!r}")
        self.params = tuple(params)
        self.dt = float(dt)
        n = len(self.params)

        def col(field: str) -> np.ndarray:
            return np.array([getattr(p, field) for p in self.params], dtype=float)

        self.displacement = col("displacement")
        self._displacement_list = self.displacement.tolist()
        self._torque_of: list[float] | None = None
        self._torque: list[float] = []
        self.ps = col("supply_pressure")
        self.pt = col("tank_pressure")
        self.p_max = self.ps + col("pressure_margin")
        self._k2 = np.tile(col("bulk_modulus") / col("chamber_volume"), 2) * self.dt
        self._leak = col("leakage")
        self._leak2 = np.tile(self._leak, 2)
        self._cv4 = np.tile(col("valve_cv"), 4)
        self._dpt4 = np.tile(col("transition_pressure"), 4)
        self._c4 = np.concatenate([np.tile(self.ps, 2), -np.tile(self.pt, 2)])
        self._s4 = np.concatenate([-np.ones(2 * n), np.ones(2 * n)])
        self._pmax2 = np.tile(self.p_max, 2)
        self._dsign = np.concatenate([-self.displacement, self.displacement])
        wn = 2.0 * math.pi * col("valve_natural_freq_hz")
        self._a11, self._a12, self._a21, self._a22, self._b1, self._b2 = spool_zoh(wn, col("valve_damping"), self.dt)
        self.n = n
        # The same constants per joint as Python floats, for :meth:`step` (see there).
        per_joint = (self._a11, self._a12, self._a21, self._a22, self._b1, self._b2, col("valve_cv"))
        per_joint += (
            col("transition_pressure"),
            self.ps,
            self.pt,
            self.displacement,
            self._leak,
            self._k2[:n],
            self.p_max,
        )
        self._joint_constants = list(zip(*(a.tolist() for a in per_joint), strict=True))
        self.spool = np.zeros(n)
        self.spool_rate = np.zeros(n)
        self.set_balanced_pressures(np.zeros(n))

    @property
    def p_a(self) -> np.ndarray:
        return self.p[: self.n]

    @property
    def p_b(self) -> np.ndarray:
        return self.p[self.n :]

    def torque(self) -> np.ndarray:
        """Actuator torque D * (p_A - p_B) of every joint, N m."""
        return self.displacement * (self.p[: self.n] - self.p[self.n :])

    def torque_values(self) -> list[float]:
        """:meth:`torque` as Python floats (the same operations), for the per-step code: do not modify the list.

        Kept until the pressures change (a new list at every step and assignment): the plant reads it after a
        sub-step and again for the next step's joint loops, the station at a SYNC."""
        p = self._p_values
        if self._torque_of is not p:
            n = self.n
            self._torque = [d * (pa - pb) for d, pa, pb in zip(self._displacement_list, p[:n], p[n:], strict=True)]
            self._torque_of = p
        return self._torque

    def set_balanced_pressures(self, torque: np.ndarray) -> None:
        """Set chamber pressures that produce ``torque`` around half supply (a warmed-up hold)."""
        dp = np.asarray(torque, dtype=float) / self.displacement
        mid = 0.5 * (self.ps + self.pt)
        self.p = np.concatenate((np.clip(mid + 0.5 * dp, 0.0, self.p_max), np.clip(mid - 0.5 * dp, 0.0, self.p_max)))

    def step(self, command: np.ndarray | list[float], w: np.ndarray | list[float]) -> None:
        """Advance valves and chambers one sub-step under spool ``command`` at joint speeds ``w``.

        Joint by joint on Python floats: for six joints that costs about 24 us here against 42 us for the
        ~50 numpy calls of :meth:`step_vectorised`, with the same IEEE operations in the same order, so the same
        numbers to the bit (``tests/sim_device/test_hydraulics.py`` checks that). The simulator runs
        this a thousand times per simulated second.

        Only the two metering edges the spool opens are evaluated: a closed edge's flow is a zero and its slope
        +0.0, so leaving them out of the sums changes no pressure (at most the sign of a zero flow, which a
        chamber's ``p + k q / (...)`` does not see).
        """
        n = self.n
        spool, spool_rate, p = self._spool_values, self._spool_rate_values, self._p_values  # spool: in place
        p_new = p[:]
        commands = command if type(command) is list else np.asarray(command, dtype=float).tolist()
        speeds = w if type(w) is list else np.asarray(w, dtype=float).tolist()
        for i, (c, wi, consts) in enumerate(zip(commands, speeds, self._joint_constants, strict=True)):
            a11, a12, a21, a22, b1, b2, cv, dpt, ps, pt, d, leak_c, k, p_max = consts
            x, v = spool[i], spool_rate[i]
            x_new = a11 * x + a12 * v + b1 * c
            v_new = a21 * x + a22 * v + b2 * c
            if x_new > 1.0:  # the stroke limit: position clipped, velocity into the stop zeroed
                x_new, v_new = 1.0, 0.0
            elif x_new < -1.0:
                x_new, v_new = -1.0, 0.0
            spool[i], spool_rate[i] = x_new, v_new
            pa, pb = p[i], p[n + i]
            # Actuator flow and cross-port leakage: chamber A loses D w, B gains it.
            leak = leak_c * (pa - pb)
            # Metering edges: for x > 0, P->A and B->T open; for x < 0, P->B and A->T. Each chamber's flow and its
            # slope -dQ/dp >= 0 (for the linearly implicit Euler on its own pressure).
            if x_new > 0.0:
                f_a, s_a = _edge(x_new * cv, ps - pa, dpt)  # P->A
                f_b, s_b = _edge(x_new * cv, pb - pt, dpt)  # B->T
                q_a = f_a + wi * -d - leak
                q_b = -f_b + wi * d + leak
            elif x_new < 0.0:
                f_b, s_b = _edge(-x_new * cv, ps - pb, dpt)  # P->B
                f_a, s_a = _edge(-x_new * cv, pa - pt, dpt)  # A->T
                q_a = -f_a + wi * -d - leak
                q_b = f_b + wi * d + leak
            else:
                s_a = s_b = 0.0
                q_a = wi * -d - leak
                q_b = wi * d + leak
            pa_new = pa + k * q_a / (1.0 + k * (s_a + leak_c))
            pb_new = pb + k * q_b / (1.0 + k * (s_b + leak_c))
            # The clamps min(max(p, 0), p_max), written out: two builtin calls cost more than the comparisons.
            pa_new = 0.0 if pa_new < 0.0 else pa_new
            pb_new = 0.0 if pb_new < 0.0 else pb_new
            p_new[i] = p_max if pa_new > p_max else pa_new
            p_new[n + i] = p_max if pb_new > p_max else pb_new
        self._spool_values, self._spool_rate_values, self._p_values = spool, spool_rate, p_new
        self._spool_array = self._spool_rate_array = self._p_array = None

    def step_vectorised(self, command: np.ndarray, w: np.ndarray) -> None:
        """:meth:`step` on whole arrays: the reference it is tested against, and the model's clearest statement."""
        # Spool: exact second-order lag, then the stroke limit.
        x, v = self.spool, self.spool_rate
        x_new = self._a11 * x + self._a12 * v + self._b1 * command
        v_new = self._a21 * x + self._a22 * v + self._b2 * command
        if np.abs(x_new).max() > 1.0:
            over = np.abs(x_new) > 1.0
            x_new = np.minimum(np.maximum(x_new, -1.0), 1.0)
            v_new = np.where(over, 0.0, v_new)
        self.spool, self.spool_rate = x_new, v_new

        # Metering edges, stacked: [P->A, P->B, A->T, B->T] x joints. For x > 0, P->A and B->T
        # open; for x < 0, P->B and A->T.
        xc = np.concatenate((x_new, -x_new))
        so = np.maximum(xc, 0.0)
        opening = np.concatenate((so, so - xc)) * self._cv4
        p = self.p
        dp = self._c4 + self._s4 * np.concatenate((p, p))  # supply - p, then p - tank
        # Regularised orifice: f(dp) = dp / sqrt(|dp| + dp_t), f' = (|dp|/2 + dp_t) / (|dp| + dp_t)^1.5.
        ad = np.abs(dp)
        den = ad + self._dpt4
        r = 1.0 / np.sqrt(den)
        flow = opening * dp * r
        slope = opening * (den - 0.5 * ad) * r / den
        n2 = 2 * self.n
        # Actuator flow and cross-port leakage: chamber A loses D w, B gains it.
        leak = self._leak * (p[: self.n] - p[self.n :])
        q = flow[:n2] - flow[n2:] + np.concatenate((w, w)) * self._dsign - np.concatenate((leak, -leak))
        # Linearly implicit Euler on each chamber's own pressure (slope is -dQ/dp >= 0).
        k = self._k2
        p_new = p + k * q / (1.0 + k * (slope[:n2] + slope[n2:] + self._leak2))
        self.p = np.minimum(np.maximum(p_new, 0.0), self._pmax2)
