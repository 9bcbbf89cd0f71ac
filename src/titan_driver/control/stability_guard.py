"""The stability guard: refuse a target impedance whose loop would be unstable, or stable by too little.

Each Cartesian DOF (X, Y, Z, roll, pitch, yaw) is checked on its own, as the thesis does (diagonal
M, B, K; decoupled loops, 3.21), with the phase margin of ``titan_driver.control.stability``. The
rotational DOFs use the same formulas in their own units (kg m^2, N m s/rad, N m/rad); give the guard
one loop model per DOF when their loop parameters differ from the translational ones.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from titan_driver.control.stability import (
    LoopModel,
    PointVerdict,
    PositionLoopModel,
    TorqueLoopModel,
    classify,
)
from titan_driver.errors import ConfigError, StabilityError

__all__ = ["DOF_NAMES", "DofVerdict", "StabilityGuard"]

DOF_NAMES = ("X", "Y", "Z", "roll", "pitch", "yaw")
_UNITS = {
    "translation": ("kg", "N s/m", "N/m"),
    "rotation": ("kg m^2", "N m s/rad", "N m/rad"),
}
Approach = Literal["position", "torque"]


def _units(index: int) -> tuple[str, str, str]:
    return _UNITS["translation" if index < 3 else "rotation"]


@dataclass(frozen=True)
class DofVerdict:
    """The guard's finding for one DOF; ``verdict`` is None when the DOF is not impedance-controlled."""

    dof: str
    j: float
    b: float
    k: float
    verdict: PointVerdict | None
    required_margin_deg: float

    @property
    def skipped(self) -> bool:
        return self.verdict is None

    @property
    def ok(self) -> bool:
        """Skipped, or stable with at least the required margin (no crossover counts as infinite)."""
        v = self.verdict
        if v is None:
            return True
        return v.stable and (v.phase_margin_deg is None or v.phase_margin_deg >= self.required_margin_deg)

    def describe(self) -> str:
        """One line for people: the DOF, its impedance with units, the margin found and required."""
        if self.verdict is None:
            return f"DOF {self.dof}: not impedance-controlled (j = b = k = 0), not checked"
        mu, bu, ku = _units(DOF_NAMES.index(self.dof))
        values = f"j = {self.j:.6g} {mu}, b = {self.b:.6g} {bu}, k = {self.k:.6g} {ku}"
        v = self.verdict
        if v.phase_margin_deg is None:
            margin = "no gain crossover"
        else:
            margin = f"phase margin {v.phase_margin_deg:.2f} deg at {v.crossover_omega:.4g} rad/s"
        state = "stable" if v.stable else "UNSTABLE"
        verdict = "ok" if self.ok else "REFUSED"
        required = f"required {self.required_margin_deg:g} deg"
        return f"DOF {self.dof}: {values}: {state}, {margin}; {required}: {verdict}"


def _axis_values(impedance: Any, name: str) -> np.ndarray:
    if isinstance(impedance, Mapping):
        if name not in impedance:
            raise StabilityError(f"impedance has no '{name}' (needs mass, damping, stiffness per DOF)")
        raw = impedance[name]
    else:
        if not hasattr(impedance, name):
            raise StabilityError(f"impedance has no '{name}' (needs mass, damping, stiffness per DOF)")
        raw = getattr(impedance, name)
    values = np.asarray(raw, dtype=float)
    if values.shape == (6, 6):
        if np.any(values - np.diag(np.diag(values))):
            raise StabilityError(f"impedance {name} is not diagonal: the guard checks decoupled DOFs only")
        values = np.diag(values).copy()
    if values.shape != (6,):
        raise StabilityError(f"impedance {name} must have 6 values (X..yaw) or be 6x6 diagonal, got {values.shape}")
    for dof, v in zip(DOF_NAMES, values, strict=True):
        if not math.isfinite(v) or v < 0:
            raise StabilityError(f"DOF {dof}: impedance {name} = {v!r} must be finite and >= 0")
    return values


class StabilityGuard:
    """Checks a target impedance, DOF by DOF, against the loop model of the chosen approach."""

    def __init__(
        self,
        approach: Approach,
        model: LoopModel | Sequence[LoopModel],
        phase_margin_deg: float = 30.0,
    ) -> None:
        kind = {"position": PositionLoopModel, "torque": TorqueLoopModel}.get(approach)
        if kind is None:
            raise ConfigError(f"stability guard approach {approach!r} must be 'position' or 'torque'")
        models = tuple(model) if isinstance(model, Sequence) else (model,) * 6
        if len(models) != 6:
            raise ConfigError(f"stability guard needs one loop model or 6 (X..yaw), got {len(models)}")
        for dof, m in zip(DOF_NAMES, models, strict=True):
            if not isinstance(m, kind):
                raise ConfigError(f"DOF {dof}: the {approach} based guard needs a {kind.__name__}, got {m!r}")
        if not (math.isfinite(phase_margin_deg) and 0 <= phase_margin_deg < 180):
            raise ConfigError(f"required phase margin {phase_margin_deg!r} deg must be in [0, 180)")
        self.approach: Approach = approach
        self.models: tuple[LoopModel, ...] = models
        self.phase_margin_deg = float(phase_margin_deg)

    @classmethod
    def from_config(cls, stability: Any, approach: Approach, control_period: float) -> StabilityGuard:
        """From a ``StabilityConfig`` (joint loop, environment, delay, torque loop mass, margin).

        A delay of None there means one control period.
        """
        td = control_period if stability.delay is None else stability.delay
        model: LoopModel
        if approach == "position":
            loop = stability.joint_loop
            model = PositionLoopModel(loop.km, loop.bm, loop.mc, stability.environment_stiffness, td)
        else:
            model = TorqueLoopModel(stability.torque_loop_mass, td)
        return cls(approach, model, stability.phase_margin_deg)

    def verdicts(self, impedance: Any) -> tuple[DofVerdict, ...]:
        """Per-DOF findings for display; ``impedance`` has ``mass``, ``damping``, ``stiffness`` (6 each)."""
        j6, b6, k6 = (_axis_values(impedance, n) for n in ("mass", "damping", "stiffness"))
        out = []
        for i, dof in enumerate(DOF_NAMES):
            j, b, k = float(j6[i]), float(b6[i]), float(k6[i])
            verdict = None if j == b == k == 0 else classify(self.models[i], j, k, b)
            out.append(DofVerdict(dof, j, b, k, verdict, self.phase_margin_deg))
        return tuple(out)

    def check(self, impedance: Any) -> tuple[DofVerdict, ...]:
        """The verdicts, or StabilityError naming every DOF that is unstable or inside the margin."""
        verdicts = self.verdicts(impedance)
        bad = [v for v in verdicts if not v.ok]
        if bad:
            lines = "; ".join(v.describe() for v in bad)
            raise StabilityError(f"{self.approach} based impedance refused by the stability guard: {lines}")
        return verdicts
