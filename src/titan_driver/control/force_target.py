"""Placement of the virtual trajectory along one DOF so the steady contact force comes out right.

The surface position ``x_e`` along the DOF is known to the robot (thesis 4.4.1). The arm (target stiffness
``K``) and the environment (``K_e``) are springs in series, so a virtual trajectory at depth ``d`` beyond the
surface gives ``F = d K K_e / (K + K_e)``. For a desired force ``F_d``:

* without an estimate of ``K_e`` (rigid surface assumed): ``d = F_d / K``; the force is ``F_d / (1 + alpha)``;
* with the estimate ``K_e_hat``: ``d = F_d (1/K + 1/K_e_hat)``; the force is ``F_d``.

Signs: ``press_direction`` is the unit direction of pressing along the DOF's base axis, +1 or -1. For a
plate below the tool the tool presses down, ``press_direction = -1``, the plate pushes the tool up (the
wrench on the tool is +Z) and the setpoint ``x_v = x_e - d`` lies below the surface. Generally
``x_v = x_e + press_direction * d`` and the pressing force is ``-press_direction * wrench[dof]``.

Every change (the estimate arriving, a new ``F_d`` or ``K``) moves the setpoint along a cosine ramp, never
in a step.
"""

from __future__ import annotations

import math

from titan_driver.control.impedance import CARTESIAN_DOFS, FloatArray, dof_index, positive_finite
from titan_driver.control.ramp import VectorRamp
from titan_driver.errors import ConfigError


def _positive(value: float, what: str) -> float:
    return positive_finite(value, what, "force target")


class ForceTarget:
    """The contact setpoint of one DOF; call :meth:`step` once per cycle, read :attr:`setpoint`."""

    def __init__(
        self,
        dof: int | str,
        surface_position: float,
        desired_force: float,
        stiffness: float,
        period: float,
        *,
        press_direction: int = -1,
        ramp_time: float = 1.0,
        k_e_tolerance: float = 0.01,
    ) -> None:
        self.dof = dof_index(dof)
        if press_direction not in (-1, 1):
            raise ConfigError(f"force target: press direction must be +1 or -1, got {press_direction!r}")
        if not (isinstance(surface_position, int | float) and math.isfinite(surface_position)):
            raise ConfigError(f"force target: surface position must be finite, got {surface_position!r}")
        self.press_direction = press_direction
        self.surface_position = float(surface_position)
        self.desired_force = _positive(desired_force, "desired force")
        self.stiffness = _positive(stiffness, "target stiffness")
        self.ramp_time = float(ramp_time)
        if not (math.isfinite(self.ramp_time) and self.ramp_time >= 0.0):
            raise ConfigError(f"force target: ramp time must be >= 0 s, got {ramp_time!r}")
        self.k_e_tolerance = float(k_e_tolerance)
        self._k_e: float | None = None
        self._ramp = VectorRamp([self._target_setpoint()], period, what=f"force target of {CARTESIAN_DOFS[self.dof]}")

    @property
    def k_e(self) -> float | None:
        """The environment stiffness in use (None: surface assumed rigid)."""
        return self._k_e

    @property
    def setpoint(self) -> float:
        """The virtual-trajectory position along the DOF now (m or rad)."""
        return float(self._ramp.value[0])

    @property
    def final_setpoint(self) -> float:
        """Where the setpoint is heading (the end of any ramp)."""
        return float(self._ramp.target[0])

    @property
    def ramping(self) -> bool:
        return self._ramp.active

    @property
    def nominal_force(self) -> float:
        """``K d``: what the present placement would give against a rigid surface (for the estimator)."""
        return self.stiffness * (self.surface_position - self.setpoint) * -self.press_direction

    def depth(self) -> float:
        """The target depth ``d`` beyond the surface for the present ``F_d``, ``K`` and ``K_e``."""
        c = 1.0 / self.stiffness + (0.0 if self._k_e is None else 1.0 / self._k_e)
        return self.desired_force * c

    def _target_setpoint(self) -> float:
        return self.surface_position + self.press_direction * self.depth()

    def _retarget(self, ramp_time: float | None) -> None:
        self._ramp.set_target([self._target_setpoint()], self.ramp_time if ramp_time is None else ramp_time)

    def set_k_e(self, k_e: float | None, ramp_time: float | None = None) -> bool:
        """Use an environment stiffness estimate (None: forget it); return True if the setpoint moves.

        A change smaller than ``k_e_tolerance`` (relative) is ignored, so a refining estimate does not
        restart the ramp every cycle.
        """
        if k_e is not None:
            k_e = _positive(k_e, "environment stiffness")
            if self._k_e is not None and abs(k_e - self._k_e) <= self.k_e_tolerance * self._k_e:
                return False
        elif self._k_e is None:
            return False
        self._k_e = k_e
        self._retarget(ramp_time)
        return True

    def set_desired_force(self, force: float, ramp_time: float | None = None) -> None:
        self.desired_force = _positive(force, "desired force")
        self._retarget(ramp_time)

    def set_stiffness(self, stiffness: float, ramp_time: float | None = None) -> None:
        """The DOF's target stiffness changed (keep it equal to the impedance's K)."""
        self.stiffness = _positive(stiffness, "target stiffness")
        self._retarget(ramp_time)

    def set_surface(self, surface_position: float, ramp_time: float | None = None) -> None:
        if not (isinstance(surface_position, int | float) and math.isfinite(surface_position)):
            raise ConfigError(f"force target: surface position must be finite, got {surface_position!r}")
        self.surface_position = float(surface_position)
        self._retarget(ramp_time)

    def step(self) -> float:
        """Advance the ramp one period; return the setpoint."""
        return float(self._ramp.step()[0])

    def pressing_force(self, wrench: FloatArray) -> float:
        """The measured pressing force along the DOF (positive when the environment pushes back)."""
        return -self.press_direction * float(wrench[self.dof])

    def bounds(self) -> tuple[float, float]:
        """(lower, upper) limits for the virtual trajectory along the DOF: no deeper than the setpoint."""
        if self.press_direction < 0:
            return (self.setpoint, math.inf)
        return (-math.inf, self.setpoint)
