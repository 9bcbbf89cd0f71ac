"""Stability boundaries of impedance control along one Cartesian DOF (thesis 3.2.1, 3.2.2; Lawrence 1988).

Both loops close with negative feedback, characteristic equation ``1 + L(s) = 0``:

* position based (3.22, Fig. 3-1)::

      L(s) = k_m k_e e^{-s T_d} / ((m_c s^2 + b_m s + k_m)(j s^2 + b s + k))

* torque based (3.28, Fig. 3-2)::

      L(s) = (j s^2 + b s + k) e^{-s T_d} / (m s^2)

Marginal stability is ``L(jw) = -1``: ``|L(jw)| = 1`` and ``arg L(jw) = -pi``. With the four-quadrant
angles ``phi_m = atan2(b_m w, k_m - m_c w^2)`` and ``phi_z = atan2(b w, k - j w^2)`` (both in [0, pi]
for w > 0) the phase conditions read, correcting the sign slips printed in (3.24) and (3.30)::

      position:  phi_m + phi_z + w T_d = pi          (3.24, thesis prints  pi = -... - ... - w t_d)
      torque:    phi_z - w T_d = 0                   (3.30, thesis prints  0 = -atan(...) - w T_d)

Because ``Z(jw) = k - j w^2 + i b w`` enters linearly, ``L(jw) = -1`` solves for (k, b) in closed
form at each w, so a boundary is a curve parametrised by w (see ``required_impedance_*``). We keep the
first branch with k > 0 and b > 0; later branches (w T_d beyond another 2 pi) lie in the unstable
region already.

Which side is stable: position based, the soft impedances near the origin of the (k, b) plane are
unstable, the outside of the curve is stable. Torque based, the region between the curve and the
b axis is stable: large stiffness (and, with delay, large damping) is unstable.

A point is classified by its phase margin ``PM = 180 deg + phi(w_c)`` at each gain crossover
``|L(jw_c)| = 1``, where ``phi`` is the *unwrapped* phase (continuous from w = 0+, so delay lag is
never folded back into a spurious positive margin). Stable iff every crossover has PM > 0; with no
crossover the margin is None and the loop is stable iff ``|L| < 1`` everywhere (small gain; the open
loops here have no right-half-plane poles).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from titan_driver.control.roots import brentq
from titan_driver.errors import StabilityError

__all__ = [
    "BoundaryPoint",
    "LoopModel",
    "PointVerdict",
    "PositionLoopModel",
    "TorqueLoopModel",
    "boundary",
    "classify",
    "classify_position",
    "classify_torque",
    "loop_transfer_position",
    "loop_transfer_torque",
    "position_boundary",
    "position_branch",
    "required_impedance_position",
    "required_impedance_torque",
    "torque_boundary",
    "torque_branch",
]

DEFAULT_POINTS = 200
"""Boundary points returned when no frequencies are given."""
_SCAN_PER_DECADE = 200
_TD_ZERO_SPAN = 1e3
"""Without delay a position boundary runs to w -> infinity; it is cut at this many times w_n."""


def _check(name: str, value: float, *, positive: bool) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        need = "> 0" if positive else ">= 0"
        raise StabilityError(f"{name} = {value!r} must be finite and {need}")
    return value


@dataclass(frozen=True)
class PositionLoopModel:
    """Joint position loop ``k_m x_c = (m_c s^2 + b_m s + k_m) x`` on a stiff environment ``k_e``."""

    km: float
    """Joint loop stiffness seen along the DOF (N/m)."""
    bm: float
    """Joint loop damping (N s/m); 0 allowed."""
    mc: float
    """Effective mass (kg)."""
    ke: float
    """Environment stiffness (N/m)."""
    td: float = 0.0
    """Delay of the impedance loop (s)."""

    def __post_init__(self) -> None:
        for name, positive in (("km", True), ("bm", False), ("mc", True), ("ke", True), ("td", False)):
            object.__setattr__(self, name, _check(f"position loop {name}", getattr(self, name), positive=positive))

    @property
    def omega_n(self) -> float:
        """Natural frequency of the joint loop (rad/s)."""
        return math.sqrt(self.km / self.mc)


@dataclass(frozen=True)
class TorqueLoopModel:
    """Computed-torque inner loop ``f_c = m x''`` (3.27), delayed by ``td``."""

    m: float
    """Mass of the decoupled loop (kg)."""
    td: float = 0.0
    """Delay of the impedance loop (s)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "m", _check("torque loop m", self.m, positive=True))
        object.__setattr__(self, "td", _check("torque loop td", self.td, positive=False))


LoopModel = PositionLoopModel | TorqueLoopModel


@dataclass(frozen=True)
class BoundaryPoint:
    """A marginal impedance: at ``omega`` (rad/s), ``L(j omega) = -1`` with this k (N/m) and b (N s/m)."""

    omega: float
    k: float
    b: float


@dataclass(frozen=True)
class PointVerdict:
    """Stability of one impedance; the margin is the smallest over the gain crossovers (None: none)."""

    stable: bool
    phase_margin_deg: float | None
    crossover_omega: float | None


def _check_impedance(j: float, k: float, b: float) -> tuple[float, float, float]:
    return (
        _check("impedance j", j, positive=False),
        _check("impedance k", k, positive=False),
        _check("impedance b", b, positive=False),
    )


# --- loop transfer functions -------------------------------------------------------------------------


def _joint(model: PositionLoopModel, w: np.ndarray | float) -> np.ndarray | complex:
    return model.km - model.mc * np.square(w) + 1j * model.bm * np.asarray(w)


def _impedance(j: float, k: float, b: float, w: np.ndarray | float) -> np.ndarray | complex:
    return k - j * np.square(w) + 1j * b * np.asarray(w)


def loop_transfer_position(model: PositionLoopModel, j: float, k: float, b: float, omega: float) -> complex:
    """``L(j omega)`` of the position based loop (3.23, sign of the negative feedback taken out)."""
    j, k, b = _check_impedance(j, k, b)
    w = float(omega)
    den = complex(_joint(model, w)) * complex(_impedance(j, k, b, w))
    return model.km * model.ke * complex(np.exp(-1j * w * model.td)) / den


def loop_transfer_torque(model: TorqueLoopModel, j: float, k: float, b: float, omega: float) -> complex:
    """``L(j omega)`` of the torque based loop (3.29, sign of the negative feedback taken out)."""
    j, k, b = _check_impedance(j, k, b)
    w = float(omega)
    return complex(_impedance(j, k, b, w)) * complex(np.exp(-1j * w * model.td)) / (-model.m * w * w)


def _phase_position(model: PositionLoopModel, j: float, k: float, b: float, w: float) -> float:
    """Unwrapped ``arg L(jw)``: ``-(phi_m + phi_z + w T_d)``."""
    phi_m = math.atan2(model.bm * w, model.km - model.mc * w * w)
    phi_z = math.atan2(b * w, k - j * w * w)
    return -(phi_m + phi_z + w * model.td)


def _phase_torque(model: TorqueLoopModel, j: float, k: float, b: float, w: float) -> float:
    """Unwrapped ``arg L(jw)``: ``-pi + phi_z - w T_d`` (the double integrator gives -pi at w = 0+)."""
    return -math.pi + math.atan2(b * w, k - j * w * w) - w * model.td


# --- boundaries --------------------------------------------------------------------------------------


def required_impedance_position(model: PositionLoopModel, omega: np.ndarray | float) -> np.ndarray:
    """``Z(jw)`` that makes ``L(jw) = -1``: ``-k_m k_e e^{-jw T_d} / (k_m - m_c w^2 + j b_m w)``."""
    w = np.asarray(omega, dtype=float)
    return -model.km * model.ke * np.exp(-1j * w * model.td) / _joint(model, w)


def required_impedance_torque(model: TorqueLoopModel, omega: np.ndarray | float) -> np.ndarray:
    """``Z(jw)`` that makes ``L(jw) = -1``: ``m w^2 e^{+jw T_d}``."""
    w = np.asarray(omega, dtype=float)
    return model.m * w * w * np.exp(1j * w * model.td)


def _kb(zreq: np.ndarray, j: float, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """k and b from ``Z = k - j w^2 + i b w``."""
    return zreq.real + j * w * w, zreq.imag / w


def _first_branch(
    zreq: Callable[[np.ndarray], np.ndarray], j: float, w_lo: float, w_hi: float
) -> tuple[float, float] | None:
    """The first w interval in (w_lo, w_hi) where the boundary has k > 0 and b > 0, edges refined."""
    n = max(int(_SCAN_PER_DECADE * math.log10(w_hi / w_lo)), 50)
    grid = np.geomspace(w_lo, w_hi, n)
    k, b = _kb(zreq(grid), j, grid)
    ok = (k > 0) & (b > 0)
    if not ok.any():
        return None
    first = int(np.argmax(ok))
    rest = ~ok[first:]
    last = first + (int(np.argmax(rest)) - 1 if rest.any() else len(rest) - 1)

    def k_of(w: float) -> float:
        return float(_kb(zreq(np.array([w])), j, np.array([w]))[0][0])

    def b_of(w: float) -> float:
        return float(_kb(zreq(np.array([w])), j, np.array([w]))[1][0])

    def edge(inside: float, outside: float) -> float:
        fn = k_of if k_of(outside) <= 0 else b_of
        return float(brentq(fn, min(inside, outside), max(inside, outside), xtol=1e-14, rtol=1e-14))

    lo = grid[first] if first == 0 else edge(grid[first], grid[first - 1])
    hi = grid[last] if last == len(grid) - 1 else edge(grid[last], grid[last + 1])
    return float(lo), float(hi)


def _sample(lo: float, hi: float, points: int) -> np.ndarray:
    """Frequencies strictly inside (lo, hi), denser towards both ends (where the curve bends in log-log)."""
    t = (1.0 - np.cos(np.pi * (np.arange(points) + 0.5) / points)) / 2.0
    return lo * (hi / lo) ** t


def _points(
    zreq: Callable[[np.ndarray], np.ndarray],
    j: float,
    branch: tuple[float, float] | None,
    omegas: Iterable[float] | None,
    points: int,
) -> list[BoundaryPoint]:
    if branch is None:
        return []
    lo, hi = branch
    if omegas is None:
        if points < 2:
            raise StabilityError(f"boundary points = {points} must be >= 2")
        w = _sample(lo, hi, points)
    else:
        w = np.asarray(list(omegas), dtype=float)
        if w.size and (not np.all(np.isfinite(w)) or np.any(w <= 0)):
            raise StabilityError("boundary omegas must be finite and > 0 (rad/s)")
        w = w[(w >= lo) & (w <= hi)]
    k, b = _kb(zreq(w), j, w)
    keep = (k > 0) & (b > 0)
    return [
        BoundaryPoint(float(wi), float(ki), float(bi)) for wi, ki, bi in zip(w[keep], k[keep], b[keep], strict=True)
    ]


def position_branch(model: PositionLoopModel, j: float) -> tuple[float, float] | None:
    """Frequency interval (rad/s) of the physical branch of the position boundary; None if there is none.

    b > 0 needs ``phi_m + w T_d < pi``, so the branch ends by ``pi / T_d``; without delay it runs to
    infinity (k, b -> 0 for j = 0) and is cut at ``_TD_ZERO_SPAN`` times w_n.
    """
    j = _check("impedance j", j, positive=False)
    wn = model.omega_n
    scales = [wn] + ([1.0 / model.td] if model.td > 0 else [])
    w_lo = 1e-4 * min(scales)
    w_hi = math.pi / model.td if model.td > 0 else _TD_ZERO_SPAN * wn
    return _first_branch(lambda w: required_impedance_position(model, w), j, w_lo, w_hi)


def torque_branch(model: TorqueLoopModel, j: float) -> tuple[float, float] | None:
    """Frequency interval of the torque boundary's physical branch: b > 0 needs ``w T_d < pi`` and
    k > 0 needs ``cos(w T_d) > -j/m``; it starts at w = 0 (cut at 1e-3 of its end). None without delay:
    then every k >= 0, b > 0 is stable and the boundary is the axis b = 0."""
    j = _check("impedance j", j, positive=False)
    if model.td == 0:
        return None
    end = math.pi if j >= model.m else math.acos(-j / model.m)
    hi = end / model.td
    return 1e-3 * hi, hi


def position_boundary(
    model: PositionLoopModel, j: float, omegas: Iterable[float] | None = None, points: int = DEFAULT_POINTS
) -> list[BoundaryPoint]:
    """Marginal (k, b) of the position based loop for target mass j, along the physical branch.

    Without ``omegas``, ``points`` frequencies spread over the branch; given ``omegas`` (rad/s), those on
    the branch. Soft impedances inside the curve (towards k = b = 0) are unstable.
    """
    j = _check("impedance j", j, positive=False)
    return _points(lambda w: required_impedance_position(model, w), j, position_branch(model, j), omegas, points)


def torque_boundary(
    model: TorqueLoopModel, j: float, omegas: Iterable[float] | None = None, points: int = DEFAULT_POINTS
) -> list[BoundaryPoint]:
    """Marginal (k, b) of the torque based loop: ``k = (m cos(w T_d) + j) w^2``, ``b = m w sin(w T_d)``.

    Impedances between the curve and the b axis are stable; larger k is unstable. Empty for T_d = 0.
    """
    j = _check("impedance j", j, positive=False)
    return _points(lambda w: required_impedance_torque(model, w), j, torque_branch(model, j), omegas, points)


def boundary(
    model: LoopModel, j: float, omegas: Iterable[float] | None = None, points: int = DEFAULT_POINTS
) -> list[BoundaryPoint]:
    """``position_boundary`` or ``torque_boundary`` by the type of ``model``."""
    if isinstance(model, PositionLoopModel):
        return position_boundary(model, j, omegas, points)
    return torque_boundary(model, j, omegas, points)


# --- classification ----------------------------------------------------------------------------------


def _verdict(crossings: Sequence[tuple[float, float]], stable_without: bool) -> PointVerdict:
    """From (w_c, unwrapped phase) pairs: the smallest margin decides."""
    if not crossings:
        return PointVerdict(stable_without, None, None)
    margins = [(math.degrees(math.pi + phase), w) for w, phase in crossings]
    pm, wc = min(margins)
    return PointVerdict(pm > 0, pm, wc)


def classify_position(model: PositionLoopModel, j: float, k: float, b: float) -> PointVerdict:
    """Phase margin of the position based loop with target impedance (j, k, b); see the module doc."""
    j, k, b = _check_impedance(j, k, b)
    if j == k == b == 0:
        raise StabilityError("impedance j = b = k = 0: the position based filter x_a = f / Z is undefined")
    km, ke = model.km, model.ke

    def log_gain(w: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return np.log(km * ke) - np.log(np.abs(_joint(model, w))) - np.log(np.abs(_impedance(j, k, b, w)))

    scales = [model.omega_n, model.km / model.bm if model.bm else model.omega_n]
    if model.bm:
        scales.append(model.bm / model.mc)
    if model.td:
        scales.append(1.0 / model.td)
    for num, den in ((k, j), (ke, j), (km * ke / model.mc, k)):
        if num and den:
            scales.append(math.sqrt(num / den))
    if k and b:
        scales.append(k / b)
    if j and b:
        scales.append(b / j)
    if b:
        scales.extend([ke / b, (km * ke / (model.mc * b)) ** (1.0 / 3.0)])
    if j:
        scales.append((km * ke / (model.mc * j)) ** 0.25)
    w_lo, w_hi = 1e-3 * min(scales), 1e3 * max(scales)
    while log_gain(np.array([w_hi]))[0] >= 0 and w_hi < 1e12:
        w_hi *= 10.0
    grid = np.geomspace(w_lo, w_hi, int(_SCAN_PER_DECADE * math.log10(w_hi / w_lo)))
    resonances = [model.omega_n] + ([math.sqrt(k / j)] if j and k else [])
    grid = np.unique(np.concatenate([grid, *(r * (1.0 + np.linspace(-0.05, 0.05, 201)) for r in resonances)]))
    g = log_gain(grid)
    crossings = []
    for i in np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:])):
        if not (np.isfinite(g[i]) and np.isfinite(g[i + 1])):
            continue
        wc = float(brentq(lambda w: float(log_gain(np.array([w]))[0]), grid[i], grid[i + 1], xtol=1e-13, rtol=1e-13))
        crossings.append((wc, _phase_position(model, j, k, b, wc)))
    return _verdict(crossings, stable_without=bool(np.all(g < 0)))


def classify_torque(model: TorqueLoopModel, j: float, k: float, b: float) -> PointVerdict:
    """Phase margin of the torque based loop with target impedance (j, k, b); see the module doc.

    Crossovers solve ``(m^2 - j^2) w^4 + (2 j k - b^2) w^2 - k^2 = 0``. With delay, ``j >= m`` is
    unstable whatever the margin: ``|L| -> j/m >= 1`` as w grows while the delay turns the phase without
    end (a neutral loop). k = 0 leaves the closed loop a root at s = 0 (position drifts, as for any
    pure damper); the verdict then concerns the velocity loop.
    """
    j, k, b = _check_impedance(j, k, b)
    m = model.m
    a2, a1, a0 = m * m - j * j, 2 * j * k - b * b, -k * k
    if a2 == 0:
        roots = [-a0 / a1] if a1 else []
    else:
        roots = [r.real for r in np.roots([a2, a1, a0]) if abs(r.imag) <= 1e-12 * abs(r)]
    crossings = [(math.sqrt(x), _phase_torque(model, j, k, b, math.sqrt(x))) for x in roots if x > 0]
    if model.td > 0 and j >= m:
        verdict = _verdict(crossings, stable_without=False)
        return PointVerdict(False, verdict.phase_margin_deg, verdict.crossover_omega)
    return _verdict(crossings, stable_without=j < m or (model.td == 0 and b > 0))


def classify(model: LoopModel, j: float, k: float, b: float) -> PointVerdict:
    """``classify_position`` or ``classify_torque`` by the type of ``model``."""
    if isinstance(model, PositionLoopModel):
        return classify_position(model, j, k, b)
    return classify_torque(model, j, k, b)
