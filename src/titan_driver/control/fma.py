"""Force/moment accommodation (FMA) supervisor: a threshold per Cartesian DOF and an action when exceeded.

Thresholds are magnitudes: N for X, Y, Z and N m for roll, pitch, yaw; 0 means the DOF is not supervised.
``wrench`` is the wrench the environment applies to the tool (base frame). Actions per DOF:

``accommodate``
    comply so that |f| stays at the threshold: while tripped the supervisor integrates a correction of
    the virtual trajectory in the direction of the force (away from the environment),
    ``c' = (f - sign(f) threshold) / damping`` and cancels any commanded rate into the environment; the
    correction never points into the environment. Trips above the threshold, releases (an event) below
    ``threshold (1 - hysteresis)``; the correction is kept (the arm stays backed off) until
    :meth:`clear_correction`.
``freeze``
    hold position: a latched freeze (the caller forces the DOF's rate to zero and holds ``x_v``) that only
    :meth:`release` clears. A release while |f| is still above the threshold re-trips at the next update.

Every trip and release is an :class:`FmaEvent` (time, DOF, kind, value, threshold, action). Threshold
changes between non-zero values ramp (cosine, ``ramp_time``); switching supervision on or off is
immediate (ramping from 0 would trip at once).

The thesis's settings ship as presets: 10 lbf and 20 lbf on one DOF, 0 on the others (:func:`thesis_preset`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
from titan_driver.control.ramp import VectorRamp
from titan_driver.errors import ConfigError
from titan_driver.units import LBF

ACTIONS = ("accommodate", "freeze")
VALUE_UNITS = ("N", "N", "N", "N m", "N m", "N m")


@dataclass(frozen=True)
class FmaEvent:
    """A trip or release: ``kind`` is ``"trip"`` or ``"release"``; value and threshold in N or N m."""

    time: float
    dof: str
    kind: str
    value: float
    threshold: float
    action: str


@dataclass
class FmaState:
    """Per-DOF state after an update (arrays reused by the next update)."""

    threshold: FloatArray
    value: FloatArray
    tripped: FloatArray  # bool
    action: tuple[str, ...]
    correction: FloatArray  # accommodation offset to add to x_v (m or rad)
    frozen: FloatArray  # bool: freeze latched, hold the DOF


@dataclass(frozen=True)
class FmaSettings:
    """Thresholds (6-vector, N / N m) and actions (6 names) for :class:`FmaSupervisor`."""

    thresholds: tuple[float, ...]
    actions: tuple[str, ...]


def thesis_preset(force_lbf: float, dof: int | str = "X", action: str = "accommodate") -> FmaSettings:
    """The thesis's FMA setting: ``force_lbf`` (10 or 20) on one DOF, 0 (unsupervised) on the others."""
    i = dof_index(dof)
    th = [0.0] * N_DOF
    th[i] = float(force_lbf) * (LBF if i < 3 else LBF * 0.0254)  # lbf, or in-lbf for a moment DOF
    return FmaSettings(tuple(th), (action,) * N_DOF)


PRESETS: dict[str, FmaSettings] = {
    f"{lbf}lbf_{name}": thesis_preset(lbf, name) for lbf in (10, 20) for name in ("X", "Y", "Z")
}
"""``"10lbf_X"``, ``"20lbf_Z"``, ...: the thesis's settings (10 lbf was its system check, 20 lbf its test)."""


def _check_threshold(dof: int, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating) or not math.isfinite(value):
        raise ConfigError(f"FMA threshold of DOF {CARTESIAN_DOFS[dof]} must be a finite number, got {value!r}")
    if value < 0.0:
        raise ConfigError(
            f"FMA threshold of DOF {CARTESIAN_DOFS[dof]} must be >= 0 {VALUE_UNITS[dof]} "
            "(0: not supervised), "
            f"got {value!r}"
        )
    return float(value)


class FmaSupervisor:
    """Per-DOF force/moment supervision; ``update(t, wrench, commanded_rate=None) -> (FmaState, events)``.

    ``damping`` (N s/m or N m s/rad, per DOF) sets how fast accommodation backs off per unit excess force;
    ``hysteresis`` is the release band as a fraction of the threshold.
    """

    def __init__(
        self,
        thresholds: VectorLike,
        actions: str | Sequence[str] = "accommodate",
        period: float = 0.02,
        *,
        hysteresis: float = 0.1,
        damping: VectorLike = (2e4, 2e4, 2e4, 200.0, 200.0, 200.0),
        ramp_time: float = 0.5,
    ) -> None:
        th = as_dof_vector(thresholds, "FMA threshold")
        acts = (actions,) * N_DOF if isinstance(actions, str) else tuple(actions)
        if len(acts) != N_DOF:
            raise ConfigError(f"FMA actions: expected 6 ({', '.join(CARTESIAN_DOFS)}), got {len(acts)}")
        for i, a in enumerate(acts):
            if a not in ACTIONS:
                raise ConfigError(
                    f"FMA action of DOF {CARTESIAN_DOFS[i]} must be one of {', '.join(ACTIONS)}, got {a!r}"
                )
        if not (isinstance(hysteresis, int | float) and 0.0 <= hysteresis < 1.0):
            raise ConfigError(f"FMA hysteresis must be a fraction in [0, 1), got {hysteresis!r}")
        self.actions = acts
        self.hysteresis = float(hysteresis)
        self.damping = as_dof_vector(damping, "FMA accommodation damping")
        for i in range(N_DOF):
            if self.damping[i] == 0.0:
                raise ConfigError(f"FMA accommodation damping of DOF {CARTESIAN_DOFS[i]} must be > 0")
        self.period = float(period)
        self.ramp_time = float(ramp_time)
        self._thr = VectorRamp(th, period, what="FMA threshold")
        self._state = FmaState(
            threshold=self._thr.value,
            value=np.zeros(N_DOF),
            tripped=np.zeros(N_DOF, dtype=bool),
            action=acts,
            correction=np.zeros(N_DOF),
            frozen=np.zeros(N_DOF, dtype=bool),
        )
        self._t = 0.0

    @classmethod
    def from_settings(cls, settings: FmaSettings, period: float = 0.02, **kwargs: float) -> FmaSupervisor:
        return cls(settings.thresholds, settings.actions, period, **kwargs)

    @property
    def state(self) -> FmaState:
        return self._state

    def set_threshold(self, dof: int | str, value: float, ramp_time: float | None = None) -> list[FmaEvent]:
        """Change one DOF's threshold (0: unsupervised; between non-zero values it ramps).

        Returns a release event if a tripped DOF stops being supervised.
        """
        i = dof_index(dof)
        v = _check_threshold(i, value)
        old = float(self._thr.target[i])
        d = self.ramp_time if ramp_time is None else ramp_time
        events = []
        if v == 0.0 and self._state.tripped[i]:
            events.append(self._event(self._t, i, "release"))
            self._state.tripped[i] = False
            self._state.frozen[i] = False
        self._thr.set_target(v, d if (old > 0.0 and v > 0.0) else 0.0, index=i)
        return events

    def release(self, dof: int | str | None = None, t: float | None = None) -> list[FmaEvent]:
        """Clear a latched freeze (one DOF or all); returns the release events."""
        idx = range(N_DOF) if dof is None else (dof_index(dof),)
        when = self._t if t is None else float(t)
        out = []
        for i in idx:
            if self._state.frozen[i]:
                self._state.frozen[i] = False
                self._state.tripped[i] = False
                out.append(self._event(when, i, "release"))
        return out

    def clear_correction(self, dof: int | str | None = None) -> None:
        """Drop the accommodation offset (the caller moves x_v by the same amount to avoid a step)."""
        if dof is None:
            self._state.correction[:] = 0.0
        else:
            self._state.correction[dof_index(dof)] = 0.0

    def _event(self, t: float, i: int, kind: str, threshold: float | None = None) -> FmaEvent:
        s = self._state
        thr = float(s.threshold[i]) if threshold is None else threshold
        return FmaEvent(float(t), CARTESIAN_DOFS[i], kind, float(s.value[i]), thr, self.actions[i])

    def update(
        self, t: float, wrench: FloatArray, commanded_rate: FloatArray | None = None
    ) -> tuple[FmaState, list[FmaEvent]]:
        """Check the wrench at time ``t``; returns the state and the events of this update (often none)."""
        self._t = float(t)
        self._thr.step()
        s = self._state
        s.value[:] = wrench
        events: list[FmaEvent] = []
        # Read as Python lists (numpy scalar indexing is the bulk of the cost); each DOF's entries are read
        # before that DOF's own are written, so the snapshots stay valid.
        th = s.threshold.tolist()
        values = s.value.tolist()
        frozen = s.frozen.tolist()
        tripped = s.tripped.tolist()
        for i in range(N_DOF):
            thr = th[i]
            if thr <= 0.0:
                continue
            f = values[i]
            mag = abs(f)
            if self.actions[i] == "freeze":
                if mag > thr and not frozen[i]:
                    s.frozen[i] = True
                    s.tripped[i] = True
                    events.append(self._event(t, i, "trip"))
                continue
            # accommodate
            if not tripped[i]:
                if mag > thr:
                    s.tripped[i] = True
                    events.append(self._event(t, i, "trip"))
                else:
                    continue
            elif mag < thr * (1.0 - self.hysteresis):
                s.tripped[i] = False
                events.append(self._event(t, i, "release"))
                continue
            sign = 1.0 if f > 0.0 else -1.0
            rate = (f - sign * thr) / self.damping[i]
            if commanded_rate is not None and commanded_rate[i] * sign < 0.0:
                rate -= commanded_rate[i]  # cancel the operator's motion into the environment
            c = s.correction[i] + rate * self.period
            s.correction[i] = c if c * sign > 0.0 else 0.0  # never into the environment
        return s, events
