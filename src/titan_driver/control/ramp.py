"""Smooth run-time changes: a value that moves to a new target over a configured time, never in a step.

An operator who changes an impedance parameter, an FMA threshold or a force target in contact must not
jolt the arm. :class:`VectorRamp` moves each element from where it is now to its new target along a
cosine (zero slope at both ends), linear or first-order profile. :class:`ImpedanceRamp` drives an
:class:`~titan_driver.control.impedance.ImpedanceFilter` through intermediate parameters; the filter
keeps its state across every re-discretisation, so its output stays continuous (a bumpless transfer)
even with a zero ramp time.
"""

from __future__ import annotations

import math

import numpy as np

from titan_driver.control.impedance import (
    N_DOF,
    FloatArray,
    ImpedanceFilter,
    ImpedanceParams,
    VectorLike,
)
from titan_driver.errors import ConfigError

RAMP_SHAPES = ("cosine", "linear", "first_order")


def _check_duration(duration: float, what: str) -> float:
    if isinstance(duration, bool) or not isinstance(duration, int | float) or not math.isfinite(duration):
        raise ConfigError(f"{what} ramp time must be a number of seconds >= 0, got {duration!r}")
    if duration < 0.0:
        raise ConfigError(f"{what} ramp time must be >= 0 s, got {duration!r}")
    return float(duration)


class VectorRamp:
    """A vector that moves to a target over ``duration`` seconds, advanced one loop period per :meth:`step`.

    Shapes: ``cosine`` (default; ``(1 - cos(pi s)) / 2``, no slope step at either end), ``linear``, and
    ``first_order`` (an exponential approach with time constant ``duration / 5``, snapped to the target
    after ``duration``). A new target set mid-ramp starts from the present value, so there is no step.
    """

    def __init__(self, initial: VectorLike, period: float, *, shape: str = "cosine", what: str = "value") -> None:
        if shape not in RAMP_SHAPES:
            raise ConfigError(f"{what} ramp shape must be one of {', '.join(RAMP_SHAPES)}, got {shape!r}")
        if not (isinstance(period, int | float) and math.isfinite(period) and period > 0.0):
            raise ConfigError(f"loop period must be a positive number of seconds, got {period!r}")
        self.what = what
        self.shape = shape
        self.period = float(period)
        self.value = np.array(initial, dtype=np.float64).reshape(-1).copy()
        n = self.value.size
        self._start = self.value.copy()
        self._end = self.value.copy()
        self._elapsed = np.zeros(n)
        self._duration = np.zeros(n)
        self._active = np.zeros(n, dtype=bool)
        self.active = False

    @property
    def target(self) -> FloatArray:
        return self._end

    def set_target(self, target: VectorLike, duration: float, *, index: int | None = None) -> None:
        """Ramp all elements (or one, ``index``) from their present value to ``target`` in ``duration`` s."""
        d = _check_duration(duration, self.what)
        sel = slice(None) if index is None else slice(index, index + 1)
        tgt = np.broadcast_to(np.asarray(target, dtype=np.float64), self.value[sel].shape)
        if not np.all(np.isfinite(tgt)):
            raise ConfigError(f"{self.what} ramp target must be finite, got {target!r}")
        self._start[sel] = self.value[sel]
        self._end[sel] = tgt
        self._elapsed[sel] = 0.0
        self._duration[sel] = d
        if d == 0.0:
            self.value[sel] = tgt
            self._active[sel] = False
        else:
            self._active[sel] = self._start[sel] != self._end[sel]
        self.active = bool(self._active.any())

    def step(self) -> FloatArray:
        """Advance one period and return the present value (the internal array: copy it to keep it)."""
        if not self.active:
            return self.value
        # On Python floats, written back once (this runs every cycle of a ramp: numpy scalar indexing per element
        # cost more than the ramp itself); the same IEEE operations in the same order as on the arrays' elements.
        active, elapsed, value = self._active.tolist(), self._elapsed.tolist(), self.value.tolist()
        start, end, duration = self._start.tolist(), self._end.tolist(), self._duration.tolist()
        period, shape = self.period, self.shape
        for i, on in enumerate(active):
            if not on:
                continue
            elapsed[i] += period
            s = elapsed[i] / duration[i]
            if s >= 1.0:
                value[i] = end[i]
                active[i] = False
                continue
            if shape == "cosine":
                f = 0.5 * (1.0 - math.cos(math.pi * s))
            elif shape == "linear":
                f = s
            else:
                f = -math.expm1(-5.0 * s)
            value[i] = start[i] + (end[i] - start[i]) * f
        self._elapsed[:] = elapsed
        self.value[:] = value
        self._active[:] = active
        self.active = any(active)
        return self.value


class ImpedanceRamp:
    """Moves an ImpedanceFilter's M, B, K to new values over a ramp time, re-discretising only changing DOFs.

    Call :meth:`step` once per cycle before the filter's own step. Costs nothing when no ramp is active
    and about 5 us per ramping DOF otherwise (a closed-form 2x2 matrix exponential).
    """

    def __init__(self, filt: ImpedanceFilter, *, default_time: float = 0.5, shape: str = "cosine") -> None:
        self.filter = filt
        self.default_time = _check_duration(default_time, "impedance")
        p = filt.params
        self._ramp = VectorRamp(
            np.concatenate([p.mass, p.damping, p.stiffness]), filt.period, shape=shape, what="impedance"
        )
        self._target = p

    @property
    def active(self) -> bool:
        return self._ramp.active

    @property
    def target(self) -> ImpedanceParams:
        return self._target

    def set_target(self, params: ImpedanceParams, ramp_time: float | None = None) -> None:
        """Start moving to ``params`` over ``ramp_time`` (default: the configured time); 0 switches now."""
        if not isinstance(params, ImpedanceParams):
            raise ConfigError(f"impedance parameters must be an ImpedanceParams, got {type(params).__name__}")
        d = self.default_time if ramp_time is None else _check_duration(ramp_time, "impedance")
        self._target = params
        self._ramp.set_target(np.concatenate([params.mass, params.damping, params.stiffness]), d)
        if d == 0.0:
            self.filter.set_params(params)

    def step(self) -> bool:
        """Advance the ramp one period and apply it to the filter; return True while ramping."""
        if not self._ramp.active:
            return False
        changing = np.flatnonzero(self._ramp._active.reshape(3, N_DOF).any(axis=0))
        v = self._ramp.step()
        for i in changing:
            self.filter.set_dof(int(i), float(v[i]), float(v[N_DOF + i]), float(v[2 * N_DOF + i]))
        if not self._ramp.active:
            self.filter.set_params(self._target)
        return True
