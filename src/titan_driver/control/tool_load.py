"""The tool's weight on the JR3: compensation of every sample, and the least-squares fit of the tool.

The JR3 sits between the wrist and the tool, so it reads the tool's weight as well as any contact. In
the sensor (tool) frame, with ``R`` the base<-tool rotation, ``m`` the tool mass and ``c`` its centre
of mass in the sensor frame:

    F_w = m R^T g,    M_w = c x F_w,    g = (0, 0, -9.80665) m/s^2 (base frame, +Z up)

and the sensor reads ``W_raw = W_contact + W_w(R) + W_offset``. The compensated wrench is
``W_raw - W_w(R) - W_offset``; ``W_offset`` (the JR3's own offset plus whatever its zero-offsets
removed, the weight in the pose it zeroed in) is what a tare re-estimates at rest.

Acceleration: the tool's inertial force ``-m a`` is not compensated. The torque-based approach slews the
hand-controller rate at 0.05 m/s^2 (``control.cartesian.TORQUE_RATE_ACCEL``), i.e. 0.6 N on a 12 kg tool,
a fifth of the JR3's rated resolution; the position-based approach moves slower still.

Fit (``fit_tool_load``): force and moment are linear in the unknowns, so two linear least-squares
problems, each with an optional linear drift of the offsets in time (the sensor drifts during a
calibration of tens of seconds):

    F_i = m g_i + f_0 + f_1 t_i               (g_i = R_i^T g)
    M_i = -[g_i]x (m c) + t_0 + t_1 t_i

Besides the physical model the fit gives a *weight matrix* ``K`` (6 x 3, kg and kg m): the best linear map
from ``g_i`` to the reading, ``W_i = K g_i + o + d t_i``, per axis. It holds ``m`` and ``m [c]x`` plus the
part of the JR3's cross-coupling that the tool's weight excites (0.5..1 % of full scale per full scale, in
counts: with Fz's full scale four times Fx's, 2..4 % of a sideways weight shows on Fz, 5 N for 12 kg).
Compensating with ``K`` removes that too; without it the compensation uses ``m`` and ``c``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from titan_driver.errors import ConfigError

GRAVITY = 9.80665
"""Standard gravity, m/s^2."""
MIN_POSES = 6
"""Fewest usable static poses a fit accepts."""
MIN_SPREAD = 0.05
"""Smallest accepted relative singular value of the fit's design matrices: below it the poses do not
turn the gravity vector through enough directions in the sensor frame to separate mass, centre of mass
and offsets."""


class ToolLoad:
    """A tool of ``mass`` kg with its centre of mass at ``center_of_mass`` (sensor frame, m)."""

    def __init__(
        self,
        mass: float,
        center_of_mass: Sequence[float],
        gravity: float = GRAVITY,
        weight_matrix: Sequence[Sequence[float]] | None = None,
    ) -> None:
        if not (isinstance(mass, int | float) and math.isfinite(mass) and mass >= 0):
            raise ConfigError(f"tool: mass must be a finite number of kg >= 0, got {mass!r}")
        com = [float(v) for v in center_of_mass]
        if len(com) != 3 or not all(math.isfinite(v) for v in com):
            raise ConfigError(f"tool: centre of mass must be 3 finite lengths in m, got {center_of_mass!r}")
        self.mass = float(mass)
        self.center_of_mass = com
        self._mg = self.mass * gravity
        self._g = gravity
        self._w = np.zeros(6)
        self.weight_matrix: np.ndarray | None = None
        if weight_matrix is not None:
            k = np.asarray(weight_matrix, dtype=float)
            if k.shape != (6, 3) or not np.isfinite(k).all():
                raise ConfigError(f"tool: weight matrix must be 6 rows of 3 finite numbers, got {weight_matrix!r}")
            self.weight_matrix = k

    @classmethod
    def from_config(cls, tool: object) -> ToolLoad:
        """From an ``arm.tool`` / ``sim.tool`` section (mass, center_of_mass)."""
        return cls(tool.mass, tool.center_of_mass, weight_matrix=getattr(tool, "weight_matrix", None))  # type: ignore[attr-defined]

    def weight(self, rotation: np.ndarray) -> np.ndarray:
        """The tool's weight as the sensor reads it, sensor frame [F (N); M (N m)] (a view reused per call).

        Per cycle: plain float math (``R^T (0, 0, -m g)`` is minus m g times R's third row).
        """
        w = self._w
        if self._mg == 0.0:
            w[:] = 0.0
            return w
        r2 = rotation[2]
        if self.weight_matrix is not None:
            np.dot(self.weight_matrix, -self._g * np.asarray(r2, dtype=float), out=w)
            return w
        fx, fy, fz = -self._mg * float(r2[0]), -self._mg * float(r2[1]), -self._mg * float(r2[2])
        cx, cy, cz = self.center_of_mass
        w[0], w[1], w[2] = fx, fy, fz
        w[3], w[4], w[5] = cy * fz - cz * fy, cz * fx - cx * fz, cx * fy - cy * fx
        return w

    def compensate(self, raw: Sequence[float], rotation: np.ndarray, offset: Sequence[float] | None) -> np.ndarray:
        """``raw - weight(R) - offset``, sensor frame (a new array)."""
        out = np.asarray(raw, dtype=float) - self.weight(rotation)
        if offset is not None:
            out -= np.asarray(offset, dtype=float)
        return out


@dataclass(frozen=True)
class ToolFit:
    """Result of :func:`fit_tool_load` (SI; vectors in the sensor frame)."""

    mass: float
    center_of_mass: tuple[float, float, float]
    force_offset: tuple[float, float, float]
    """Force offset at the last pose's time, N."""
    torque_offset: tuple[float, float, float]
    """Moment offset at the last pose's time, N m."""
    drift: tuple[float, ...]
    """Fitted offset drift (N/s x3, N m/s x3); zeros when not fitted."""
    residual_force: float
    """RMS over the poses of the force residual's magnitude, N."""
    residual_torque: float
    """RMS over the poses of the moment residual's magnitude, N m."""
    poses: int
    weight_matrix: tuple[tuple[float, float, float], ...] = ()
    """``K`` (6 x 3; kg for the force rows, kg m for the moment rows), see the module docstring."""
    residual_force_matrix: float = 0.0
    """RMS force residual of the weight-matrix fit, N."""

    def as_json(self) -> dict[str, object]:
        """The ``titan calibrate tool --json`` keys."""
        return {
            "mass_kg": self.mass,
            "center_of_mass_m": list(self.center_of_mass),
            "force_offset_n": list(self.force_offset),
            "torque_offset_nm": list(self.torque_offset),
            "drift": list(self.drift),
            "residual_force_n": self.residual_force,
            "residual_torque_nm": self.residual_torque,
            "poses": self.poses,
            "weight_matrix": [list(r) for r in self.weight_matrix],
            "residual_force_matrix_n": self.residual_force_matrix,
        }


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _solve(a: np.ndarray, b: np.ndarray, what: str) -> np.ndarray:
    # Columns scaled to unit norm, so that the spread test does not depend on the units of the unknowns.
    norms = np.linalg.norm(a, axis=0)
    norms[norms == 0.0] = 1.0
    s = np.linalg.svd(a / norms, compute_uv=False)
    if s[-1] < MIN_SPREAD * s[0]:
        raise ConfigError(
            f"tool fit: the poses do not separate the {what} (relative singular value {s[-1] / s[0]:.3g} < "
            f"{MIN_SPREAD}); turn the wrist through more different orientations"
        )
    x, *_ = np.linalg.lstsq(a / norms, b, rcond=None)
    return x / norms


def fit_tool_load(
    rotations: Sequence[np.ndarray],
    wrenches: Sequence[Sequence[float]],
    times: Sequence[float] | None = None,
    *,
    gravity: float = GRAVITY,
) -> ToolFit:
    """Least-squares mass, centre of mass and offsets from static poses (see the module docstring).

    ``rotations``: base<-sensor rotation per pose; ``wrenches``: the sensor's mean reading there (N, N m);
    ``times`` (s): when each was taken; given, a linear offset drift is fitted too. ConfigError with the
    reason for fewer than ``MIN_POSES`` poses or poses that do not turn gravity through enough directions.
    """
    n = len(rotations)
    if n != len(wrenches) or (times is not None and len(times) != n):
        raise ConfigError(f"tool fit: {n} rotations but {len(wrenches)} wrenches / times")
    if n < MIN_POSES:
        raise ConfigError(f"tool fit: needs at least {MIN_POSES} usable static poses, got {n}")
    w = np.asarray(wrenches, dtype=float)
    if w.shape != (n, 6) or not np.isfinite(w).all():
        raise ConfigError("tool fit: every wrench must be 6 finite numbers (N, N m)")
    g = np.array([np.asarray(r, dtype=float).T @ (0.0, 0.0, -gravity) for r in rotations])
    eye = np.eye(3)
    drift = times is not None
    t = np.zeros(n) if times is None else np.asarray(times, dtype=float) - float(times[-1])
    cols_f, cols_m = [], []
    for i in range(n):
        rows_f = [g[i][:, None], eye]
        rows_m = [-_skew(g[i]), eye]
        if drift:
            rows_f.append(eye * t[i])
            rows_m.append(eye * t[i])
        cols_f.append(np.hstack(rows_f))
        cols_m.append(np.hstack(rows_m))
    af, am = np.vstack(cols_f), np.vstack(cols_m)
    xf = _solve(af, w[:, :3].reshape(-1), "mass from the force offsets")
    xm = _solve(am, w[:, 3:].reshape(-1), "centre of mass from the moment offsets")
    mass = float(xf[0])
    if mass <= 0:
        raise ConfigError(f"tool fit: the fitted mass {mass:.3f} kg is not positive; is a tool mounted?")
    com = xm[:3] / mass
    # The weight matrix: per axis j, W_ij = g_i . K_j + o_j (+ d_j t_i).
    ak = np.hstack([g, np.ones((n, 1))] + ([t[:, None]] if drift else []))
    try:  # only where the poses turn gravity through all three sensor axes; else mass and CoM alone
        xk = np.column_stack([_solve(ak, w[:, j], "weight matrix from the offsets") for j in range(6)])
        k, rk = xk[:3].T, w - ak @ xk
    except ConfigError:
        k, rk = np.zeros((0, 3)), np.full((n, 6), np.nan)
    rf = (w[:, :3].reshape(-1) - af @ xf).reshape(n, 3)
    rm = (w[:, 3:].reshape(-1) - am @ xm).reshape(n, 3)
    return ToolFit(
        mass=mass,
        center_of_mass=tuple(float(v) for v in com),  # type: ignore[arg-type]
        force_offset=tuple(float(v) for v in xf[1:4]),  # type: ignore[arg-type]
        torque_offset=tuple(float(v) for v in xm[3:6]),  # type: ignore[arg-type]
        drift=tuple(float(v) for v in np.concatenate((xf[4:7], xm[6:9]))) if drift else (0.0,) * 6,
        residual_force=float(np.sqrt(np.mean(np.sum(rf * rf, axis=1)))),
        residual_torque=float(np.sqrt(np.mean(np.sum(rm * rm, axis=1)))),
        poses=n,
        weight_matrix=tuple(tuple(float(v) for v in row) for row in k),  # type: ignore[arg-type]
        residual_force_matrix=float(np.sqrt(np.mean(np.sum(rk[:, :3] ** 2, axis=1)))),
    )
