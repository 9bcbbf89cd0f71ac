"""The simulated tool on the JR3: a rigid mass whose weight the sensor reads in every orientation.

Kept apart from the driver's ``control.tool_load`` on purpose: the simulator is the truth the driver's
compensation and fit are tested against, so it does not share their code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from titan_driver.errors import ConfigError

G = np.array([0.0, 0.0, -9.80665])
"""Gravity in the base frame (+Z up), m/s^2."""


class SimTool:
    """``mass`` kg at ``center_of_mass`` (sensor frame, m)."""

    def __init__(self, mass: float = 0.0, center_of_mass: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        if not (math.isfinite(mass) and mass >= 0):
            raise ConfigError(f"sim tool: mass must be >= 0 kg, got {mass!r}")
        self.mass = float(mass)
        self.center_of_mass = np.asarray(center_of_mass, dtype=float)
        if self.center_of_mass.shape != (3,) or not np.isfinite(self.center_of_mass).all():
            raise ConfigError(f"sim tool: centre of mass must be 3 finite lengths, got {center_of_mass!r}")

    def wrench(self, rotation: np.ndarray) -> np.ndarray:
        """The weight's wrench at the sensor, sensor axes [F; M] (``rotation``: base<-sensor)."""
        if self.mass == 0.0:
            return np.zeros(6)
        f = self.mass * (np.asarray(rotation).T @ G)
        return np.concatenate((f, np.cross(self.center_of_mass, f)))
