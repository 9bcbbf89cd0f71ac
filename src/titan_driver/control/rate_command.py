"""The hand controller's Cartesian rate command, integrated into the virtual trajectory ``x_v``.

The operator commands a rate per DOF (m/s along X, Y, Z; rad/s about roll, pitch, yaw, base frame). A
rate beyond the configured maximum is rejected (CommandRejected naming the DOF, value and limit): the arm
keeps its previous command rather than moving at a clamped rate the operator did not ask for. A command
older than ``expiry`` (default 200 ms) counts for nothing: the rate is zero until a fresh one arrives, so a
lost console stops the arm. The rate integrates into ``x_v`` (position, velocity, acceleration) at the loop
period; ``max_accel`` optionally slews the velocity so ``x_v''`` stays bounded. ``freeze`` forces the rate
of some or all DOFs to zero and holds their ``x_v`` until :meth:`release`. Per-DOF bounds stop ``x_v``
(without wind-up) at a limit such as a force target's contact setpoint.

Orientation rates integrate additively (a small-rotation vector about the base axes); the caller composes
it with the pose representation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from titan_driver.control.impedance import (
    CARTESIAN_DOFS,
    N_DOF,
    FloatArray,
    VectorLike,
    as_dof_vector,
    dof_index,
)
from titan_driver.errors import CommandRejected, ConfigError

RATE_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")


@dataclass
class VirtualTrajectory:
    """``x_v`` and its first two derivatives (6-vectors) at the end of the coming period."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray


class RateCommand:
    """Hand-controller rate -> virtual trajectory: ``command(t, rate)`` on arrival, ``step(t)`` per cycle."""

    def __init__(
        self,
        max_rate: VectorLike,
        period: float,
        *,
        expiry: float = 0.2,
        max_accel: VectorLike | None = None,
        initial_position: VectorLike = 0.0,
    ) -> None:
        self.max_rate = as_dof_vector(max_rate, "maximum rate")
        if not (isinstance(period, int | float) and math.isfinite(period) and period > 0.0):
            raise ConfigError(f"loop period must be a positive number of seconds, got {period!r}")
        if not (isinstance(expiry, int | float) and math.isfinite(expiry) and expiry > 0.0):
            raise ConfigError(f"rate command expiry must be a positive number of seconds, got {expiry!r}")
        self.period = float(period)
        self.expiry = float(expiry)
        self.max_accel = None if max_accel is None else as_dof_vector(max_accel, "maximum acceleration")
        # the velocity change allowed per period, as floats (max_accel * period, as the array form computes it)
        self._accel_step = None if self.max_accel is None else (self.max_accel * self.period).tolist()
        for i in range(N_DOF):
            if self.max_accel is not None and self.max_accel[i] == 0.0:
                raise ConfigError(f"maximum acceleration of DOF {CARTESIAN_DOFS[i]} must be > 0")
        self._max_rate = self.max_rate.tolist()  # the per-command check on floats
        self.max_rate.setflags(write=False)  # fixed for the command's life: the check reads the floats above
        self._rate = [0.0] * N_DOF  # the accepted command (floats: the per-cycle step computes on them)
        self._t_cmd = -math.inf
        # The three as Python lists for the per-cycle step, kept equal by their only writers (freeze, release,
        # set_bounds), which are rare: converting them every cycle cost more than keeping them. The arrays are
        # read-only, so that a write past those methods (which the step would not see) fails loudly.
        self._frozen = [False] * N_DOF
        self._lower, self._upper = [-math.inf] * N_DOF, [math.inf] * N_DOF
        self._publish()
        self._traj = VirtualTrajectory(np.zeros(N_DOF), np.zeros(N_DOF), np.zeros(N_DOF))
        self.expired = True
        self.reset(initial_position)

    @property
    def trajectory(self) -> VirtualTrajectory:
        return self._traj

    @property
    def command_time(self) -> float:
        """When (s, the ``t`` given) the last accepted command arrived; -inf before any or after a reset."""
        return self._t_cmd

    def reset(self, position: VectorLike = 0.0) -> None:
        """Place ``x_v`` at ``position`` at rest (e.g. the measured pose at start-up) and drop the command."""
        self._traj.position[:] = as_dof_vector(position, "virtual trajectory position", allow_negative=True)
        self._traj.velocity[:] = 0.0
        self._traj.acceleration[:] = 0.0
        self._rate = [0.0] * N_DOF
        self._t_cmd = -math.inf

    def command(self, t: float, rate: VectorLike) -> None:
        """Accept a rate command at time ``t`` (s); raise CommandRejected if any DOF is beyond its limit."""
        try:
            r = np.array(rate, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise CommandRejected(
                f"rate command must be 6 numbers ({', '.join(CARTESIAN_DOFS)}), got {rate!r}"
            ) from exc
        if r.shape != (N_DOF,):
            raise CommandRejected(f"rate command must be 6 numbers ({', '.join(CARTESIAN_DOFS)}), got shape {r.shape}")
        if not math.isfinite(t):
            raise CommandRejected(f"rate command time must be finite, got {t!r}")
        values = r.tolist()  # checked on floats (indexing the array gives numpy scalars, at a cost each)
        for i, (v, top) in enumerate(zip(values, self._max_rate, strict=True)):
            if not math.isfinite(v):
                raise CommandRejected(f"rate command for DOF {CARTESIAN_DOFS[i]} is not a finite number: {r[i]!r}")
            if v > top or v < -top:  # |v| > top (v is finite)
                raise CommandRejected(
                    f"rate command for DOF {CARTESIAN_DOFS[i]}: {v:g} {RATE_UNITS[i]} exceeds the limit "
                    f"{top:g} {RATE_UNITS[i]}"
                )
        self._rate = values
        self._t_cmd = float(t)

    def _publish(self) -> None:
        """``frozen``, ``lower`` and ``upper``: read-only arrays of the lists the per-cycle step reads."""
        self.frozen = np.array(self._frozen, dtype=bool)
        self.lower = np.array(self._lower, dtype=float)
        self.upper = np.array(self._upper, dtype=float)
        for array in (self.frozen, self.lower, self.upper):
            array.setflags(write=False)

    def freeze(self, dof: int | str | None = None) -> None:
        """Force the rate of one DOF (or all) to zero and hold its ``x_v`` until :meth:`release`."""
        self._set_frozen(dof, True)
        self._traj.velocity[self.frozen] = 0.0  # hold x_v from now: no half-step of the old rate

    def release(self, dof: int | str | None = None) -> None:
        self._set_frozen(dof, False)

    def _set_frozen(self, dof: int | str | None, frozen: bool) -> None:
        if dof is None:
            self._frozen = [frozen] * N_DOF
        else:
            self._frozen[dof_index(dof)] = frozen
        self._publish()

    def set_bounds(self, dof: int | str, lower: float = -math.inf, upper: float = math.inf) -> None:
        """Keep ``x_v`` of a DOF within [lower, upper]; integration stops at a bound (no wind-up)."""
        i = dof_index(dof)
        if math.isnan(lower) or math.isnan(upper) or lower > upper:
            raise ConfigError(f"bounds of DOF {CARTESIAN_DOFS[i]} must satisfy lower <= upper, got {lower}, {upper}")
        self._lower[i] = float(lower)
        self._upper[i] = float(upper)
        self._publish()

    def step(self, t: float) -> VirtualTrajectory:
        """Advance ``x_v`` one period at time ``t``; the returned arrays are reused by the next call."""
        if self._accel_step is None:
            return self._step_unlimited(t)
        return self._step_slewed(t, self._accel_step)

    def _step_slewed(self, t: float, accel_step: list[float]) -> VirtualTrajectory:
        """:meth:`step` with the acceleration limit, on Python floats (the per-cycle call of the torque-based
        approach); the same operations in the same order, clips written as numpy's (``x if x > lo else lo``)."""
        tr = self._traj
        self.expired = expired = (t - self._t_cmd) > self.expiry
        rate = self._rate
        frozen, lower, upper = self._frozen, self._lower, self._upper
        pos, vel = tr.position.tolist(), tr.velocity.tolist()
        half, period = 0.5 * self.period, self.period
        acc = [0.0] * N_DOF
        for i in range(N_DOF):
            v = vel[i]
            w = 0.0 if expired or frozen[i] else rate[i]
            top = accel_step[i]
            dv = w - v
            dv = dv if dv > -top else -top
            dv = dv if dv < top else top
            w = 0.0 if frozen[i] else v + dv
            # trapezoidal position update with the velocity at both ends of the period
            p = pos[i] + (v + w) * half
            p = p if p > lower[i] else lower[i]
            p = p if p < upper[i] else upper[i]
            pos[i] = p
            if p == lower[i] or p == upper[i]:  # a bound stopped the motion
                vel[i] = 0.0
                acc[i] = 0.0 / period
            else:
                vel[i] = w
                acc[i] = (w - v) / period
        tr.position[:] = pos
        tr.velocity[:] = vel
        tr.acceleration[:] = acc
        return tr

    def _step_unlimited(self, t: float) -> VirtualTrajectory:
        """:meth:`step` without an acceleration limit, on Python floats (the per-cycle call: a dozen
        numpy calls on 6-vectors cost more than the arithmetic); the same operations in the same order."""
        tr = self._traj
        self.expired = expired = (t - self._t_cmd) > self.expiry
        want = [0.0] * N_DOF if expired else self._rate.copy()  # a copy: the loop writes it
        frozen, lower, upper = self._frozen, self._lower, self._upper
        pos, vel = tr.position.tolist(), tr.velocity.tolist()
        half, period = 0.5 * self.period, self.period
        acc = [0.0] * N_DOF
        for i in range(N_DOF):
            w = 0.0 if frozen[i] else want[i]
            # trapezoidal position update with the velocity at both ends of the period
            p = pos[i] + (vel[i] + w) * half
            lo, hi = lower[i], upper[i]
            p = lo if lo > p else p  # min(max(p, lo), hi) as the builtins decide it, without calling them
            p = hi if hi < p else p
            pos[i] = p
            if p == lower[i] or p == upper[i]:  # a bound stopped the motion
                want[i] = 0.0
            else:
                want[i] = w
                acc[i] = (w - vel[i]) / period
        tr.position[:] = pos
        tr.velocity[:] = want
        tr.acceleration[:] = acc
        return tr
