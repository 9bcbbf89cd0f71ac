"""Online estimate of the environment's stiffness from the desired and the measured force (4.3.1, 4.4.1).

The arm under impedance control (target stiffness ``K`` on the DOF) and the environment (``K_e``) act as
two springs in series. With the virtual trajectory a depth ``d`` beyond the known surface, the steady force
is ``F_e = d K K_e / (K + K_e)``. Writing ``F_n = K d`` (the *nominal* force: what the placement would give
against a rigid surface) this is ``F_e = F_n / (1 + alpha)``, ``alpha = K / K_e``, and so, without
measuring any deformation::

    K_e_hat = K F_e / (F_n - F_e)

Without the estimate the placement is ``d = F_d / K`` and ``F_n = F_d`` (thesis: F_d = 20 lbf, alpha = 0.02
gives 19.608 lbf; measured 19.599). Once the estimate is used the placement is deeper and ``F_n`` is larger
(:class:`~titan_driver.control.force_target.ForceTarget` reports it), so the estimate stays well posed
while it is refined.

The estimate is taken only once the force has settled under an unchanged placement: over a sliding
window (default 2 s) during which ``F_n`` has not changed, the standard deviation and the slope of ``F_e``
must be below thresholds; a moving placement (a ramp) restarts the window. Guards: ``F_e`` within
``resolution`` of ``F_n`` means an environment too stiff to resolve, reported at the cap ``k_e_max``;
``F_e > F_n`` cannot happen with two springs (a disturbance, friction, a moving surface): no estimate,
state ``inconsistent``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from titan_driver.control.impedance import positive_finite
from titan_driver.errors import ConfigError

_sum = np.add.reduce


class EstimatorState(StrEnum):
    NOT_IN_CONTACT = "not_in_contact"
    SETTLING = "settling"
    ESTIMATED = "estimated"
    INCONSISTENT = "inconsistent"


@dataclass(frozen=True)
class StiffnessEstimate:
    """The estimator's report: state, latest ``K_e`` estimate (N/m or N m/rad; None before the first),
    ``alpha = K / K_e``, the window's mean force and standard deviation, and whether ``K_e`` hit the cap."""

    state: EstimatorState
    k_e: float | None
    alpha: float | None
    force_mean: float
    force_std: float
    capped: bool


def _positive(value: float, what: str) -> float:
    return positive_finite(value, what, "stiffness estimator")


class StiffnessEstimator:
    """Estimates ``K_e`` along one DOF from ``update(nominal_force, measured_force)`` once per cycle.

    Forces are magnitudes along the pressing direction (positive when pressing). ``stiffness`` is the
    target stiffness ``K`` of that DOF. ``min_force``: below it the DOF is not in contact. ``max_std``
    (N) and ``max_slope`` (N/s) are the settling thresholds over ``window`` seconds.
    """

    def __init__(
        self,
        stiffness: float,
        period: float,
        *,
        window: float = 2.0,
        min_force: float = 10.0,
        max_std: float = 2.0,
        max_slope: float = 0.5,
        resolution: float = 0.05,
        k_e_max: float = 1e9,
    ) -> None:
        self.stiffness = _positive(stiffness, "target stiffness")
        self.period = _positive(period, "loop period")
        self.min_force = _positive(min_force, "contact force threshold")
        self.max_std = _positive(max_std, "settling standard deviation")
        self.max_slope = _positive(max_slope, "settling slope")
        self.resolution = _positive(resolution, "force resolution")
        self.k_e_max = _positive(k_e_max, "stiffness cap")
        n = round(_positive(window, "settling window") / self.period)
        if n < 3:
            raise ConfigError(f"stiffness estimator: settling window must span at least 3 samples, got {n}")
        self._n = n
        self._buf = np.zeros(n)
        # centred sample times for the least-squares slope: sum(t) = 0
        self._tc = (np.arange(n) - (n - 1) / 2.0) * self.period
        self._stt = float(np.dot(self._tc, self._tc))
        self._order = np.zeros(n)
        self._dev = np.zeros(n)
        self.reset()

    def reset(self) -> None:
        """Forget everything, including the last estimate."""
        self._buf[:] = 0.0
        self._count = 0
        self._head = 0
        self._f_n_last = math.nan
        self._k_e: float | None = None
        self._capped = False
        self._report = StiffnessEstimate(EstimatorState.NOT_IN_CONTACT, None, None, 0.0, 0.0, False)

    @property
    def report(self) -> StiffnessEstimate:
        return self._report

    @property
    def k_e(self) -> float | None:
        """The latest estimate (kept after contact ends), or None."""
        return self._k_e

    def set_stiffness(self, stiffness: float) -> None:
        """The target stiffness changed: previous samples no longer describe the same springs."""
        self.stiffness = _positive(stiffness, "target stiffness")
        self._count = 0

    def update(self, nominal_force: float, measured_force: float) -> StiffnessEstimate:
        """Add one sample; return the report (state and estimate)."""
        f_n, f_e = float(nominal_force), float(measured_force)
        if not (math.isfinite(f_n) and math.isfinite(f_e)):
            raise ValueError(f"stiffness estimator: forces must be finite, got {nominal_force!r}, {measured_force!r}")
        if f_e < self.min_force or f_n < self.min_force:
            self._count = 0
            self._report = StiffnessEstimate(EstimatorState.NOT_IN_CONTACT, self._k_e, self._alpha(), f_e, 0.0, False)
            return self._report
        if abs(f_n - self._f_n_last) > 1e-9 * abs(f_n):
            self._count = 0  # the placement moved: the springs are settling to a new force; refill the window
        self._f_n_last = f_n
        n = self._n
        self._buf[self._head] = f_e
        self._head = (self._head + 1) % n
        self._count = min(self._count + 1, n)
        if self._count < n:
            self._report = StiffnessEstimate(EstimatorState.SETTLING, self._k_e, self._alpha(), f_e, 0.0, False)
            return self._report
        # window in time order: oldest at head
        o = self._order
        h = self._head
        o[: n - h] = self._buf[h:]
        o[n - h :] = self._buf[:h]
        # o.mean() and o.std() written out as the ufunc reductions numpy runs for them (the same sums in the same
        # order, so bit-identical results) without their Python wrappers: this runs every cycle in contact.
        mean = float(_sum(o)) / n
        dev = self._dev
        np.subtract(o, mean, out=dev)
        np.multiply(dev, dev, out=dev)
        std = math.sqrt(float(_sum(dev)) / n)
        slope = float(np.dot(self._tc, o)) / self._stt
        if std > self.max_std or abs(slope) > self.max_slope:
            self._report = StiffnessEstimate(EstimatorState.SETTLING, self._k_e, self._alpha(), mean, std, False)
            return self._report
        gap = f_n - mean
        if gap < -self.resolution:
            self._report = StiffnessEstimate(EstimatorState.INCONSISTENT, self._k_e, self._alpha(), mean, std, False)
            return self._report
        capped = gap <= self.resolution or self.stiffness * mean / gap > self.k_e_max
        self._k_e = self.k_e_max if capped else self.stiffness * mean / gap
        self._capped = capped
        self._report = StiffnessEstimate(EstimatorState.ESTIMATED, self._k_e, self._alpha(), mean, std, capped)
        return self._report

    def _alpha(self) -> float | None:
        return None if self._k_e is None else self.stiffness / self._k_e
