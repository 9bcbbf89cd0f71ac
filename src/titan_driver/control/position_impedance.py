"""Position-based impedance control (thesis 3.3-3.5): filter the sensed force into a position adjustment.

``x_a = [M s^2 + B s + K]^-1 f`` (3.4) and ``x_c = x_o + x_a`` (3.5), per Cartesian DOF, where ``f`` is the
wrench the environment applies to the tool (base frame; N along X, Y, Z and N m about roll, pitch, yaw).

Sign convention: a force of the environment pushing on the tool gives an adjustment in the direction of
that force, i.e. away from the environment. A plate below the tool pushes it up (+Z), so ``x_a`` along Z
is positive and the command ``x_c`` sits above the nominal ``x_o``; in steady contact ``x_a = f / K``.

The orientation components of ``x_o``, ``x_a``, ``x_c`` are small rotations about the base axes; for the
small adjustments of contact the sum of 3.5 is adequate. The caller (who owns the pose representation)
composes the orientation part with the nominal orientation; see DESIGN.md and thesis 3.2.1 on this.

This controller relies on stiff inner joint position loops that enforce ``x ~ x_c`` (3.6).
"""

from __future__ import annotations

import numpy as np

from titan_driver.control.impedance import N_DOF, FloatArray, ImpedanceFilter, ImpedanceParams
from titan_driver.control.ramp import ImpedanceRamp


class PositionImpedanceController:
    """Per-cycle position-based impedance: ``step(x_o, wrench) -> x_c``.

    ``period`` is the loop period (s); ``ramp_time`` the default time over which :meth:`set_params` moves
    the impedance (the filter state is kept, so ``x_a`` never jumps, even with ``ramp_time=0``).
    """

    def __init__(self, params: ImpedanceParams, period: float, *, ramp_time: float = 0.5) -> None:
        self._filter = ImpedanceFilter(params, period)
        self._ramp = ImpedanceRamp(self._filter, default_time=ramp_time)
        self._x_c = np.zeros(N_DOF)
        self._x_c_view = self._x_c.view()
        self._x_c_view.flags.writeable = False
        self._x_a_view = self._filter.e.view()
        self._x_a_view.flags.writeable = False

    @property
    def params(self) -> ImpedanceParams:
        """The impedance in effect now (intermediate values while a ramp runs)."""
        return self._filter.params

    @property
    def period(self) -> float:
        return self._filter.period

    @property
    def x_a(self) -> FloatArray:
        """The position adjustment (read-only view, updated by each step)."""
        return self._x_a_view

    @property
    def x_a_velocity(self) -> FloatArray:
        return self._filter.v

    def set_params(self, params: ImpedanceParams, ramp_time: float | None = None) -> None:
        """Move to new impedance parameters over ``ramp_time`` s (default: the configured ramp time)."""
        self._ramp.set_target(params, ramp_time)

    def reset(self) -> None:
        """Forget the adjustment (x_a = 0, at rest): only when out of contact, or x_c jumps by -x_a."""
        self._filter.reset()

    def step(self, x_o: FloatArray, wrench: FloatArray) -> FloatArray:
        """One period: filter ``wrench`` (environment on tool); return ``x_c = x_o + x_a`` (read-only view).

        The returned array is reused by the next call; copy it to keep it.
        """
        self._ramp.step()
        self._filter.step(wrench)
        np.add(x_o, self._filter.e, out=self._x_c)
        return self._x_c_view
