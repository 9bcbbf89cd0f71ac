"""Target impedance per Cartesian DOF and its exact discrete-time filter.

The target impedance (thesis 3.1-3.4, 4.3) is uncoupled: one scalar ``M e'' + B e' + K e = u`` per DOF
(X, Y, Z in N, m; roll, pitch, yaw in N m, rad) with diagonal ``M``, ``B``, ``K`` given as 6-vectors.

:class:`ImpedanceFilter` integrates that equation at the loop period ``T`` with the exact zero-order-hold
discretisation (the matrix exponential of the DOF's 2x2 system, computed in closed form when the
parameters change). It is therefore unconditionally stable for any ``T`` and any non-negative
parameters: a stiff target at 50 Hz cannot make the filter itself diverge, which a forward-Euler
integration would. ``M = 0`` (first order, ``B e' + K e = u``), ``K = 0`` (a free mass or damper) and
``M = B = 0`` (a pure spring, ``e = u / K``) are handled exactly too.

The per-cycle work is a handful of in-place numpy operations on 6-vectors; nothing is allocated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from titan_driver.errors import ConfigError

CARTESIAN_DOFS: tuple[str, ...] = ("X", "Y", "Z", "roll", "pitch", "yaw")
"""Cartesian DOF order everywhere: forces along X, Y, Z then moments about roll, pitch, yaw (base frame)."""

N_DOF = 6

FloatArray = npt.NDArray[np.float64]
VectorLike = float | Sequence[float] | npt.ArrayLike


def positive_finite(value: float, what: str, owner: str) -> float:
    """``value`` as a float, or ConfigError naming ``owner`` and ``what`` when it is not a positive finite number."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{owner}: {what} must be a positive finite number, got {value!r}")
    return float(value)


def dof_index(dof: int | str) -> int:
    """Return the index (0..5) of a Cartesian DOF given by name (``"Z"``, ``"roll"``, any case) or index."""
    if isinstance(dof, bool):
        raise ValueError(f"Cartesian DOF must be one of {', '.join(CARTESIAN_DOFS)} or 0..5, got {dof!r}")
    if isinstance(dof, int | np.integer):
        if 0 <= int(dof) < N_DOF:
            return int(dof)
    elif isinstance(dof, str):
        for i, name in enumerate(CARTESIAN_DOFS):
            if dof.strip().lower() == name.lower():
                return i
    raise ValueError(f"Cartesian DOF must be one of {', '.join(CARTESIAN_DOFS)} or 0..5, got {dof!r}")


def as_dof_vector(value: VectorLike, what: str, *, allow_negative: bool = False) -> FloatArray:
    """Return ``value`` (a scalar, broadcast to all DOFs, or 6 numbers) as a new float 6-vector.

    Raises ConfigError naming ``what`` and the offending DOF when a value is not finite or negative.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{what}: expected a number or 6 numbers ({', '.join(CARTESIAN_DOFS)}), got {value!r}"
        ) from exc
    if arr.ndim == 0:
        arr = np.full(N_DOF, float(arr))
    if arr.shape != (N_DOF,):
        raise ConfigError(
            f"{what}: expected a number or 6 numbers ({', '.join(CARTESIAN_DOFS)}), got shape {arr.shape}"
        )
    for i, v in enumerate(arr):
        if not math.isfinite(v):
            raise ConfigError(f"{what} of DOF {CARTESIAN_DOFS[i]} must be finite, got {v!r}")
        if v < 0.0 and not allow_negative:
            raise ConfigError(f"{what} of DOF {CARTESIAN_DOFS[i]} must be >= 0, got {v!r}")
    return arr


@dataclass(frozen=True, eq=False)
class ImpedanceParams:
    """Diagonal target impedance: mass (kg, kg m^2), damping (N s/m, N m s/rad), stiffness (N/m, N m/rad).

    Each field is a 6-vector in DOF order X, Y, Z, roll, pitch, yaw (a scalar is broadcast). Every DOF
    needs at least one non-zero parameter, and a DOF with ``M = K = 0`` needs ``B > 0`` (a damper).
    """

    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray

    def __init__(self, mass: VectorLike, damping: VectorLike, stiffness: VectorLike) -> None:
        m = as_dof_vector(mass, "impedance mass")
        b = as_dof_vector(damping, "impedance damping")
        k = as_dof_vector(stiffness, "impedance stiffness")
        for i in range(N_DOF):
            if m[i] == 0.0 and b[i] == 0.0 and k[i] == 0.0:
                raise ConfigError(
                    f"impedance of DOF {CARTESIAN_DOFS[i]}: mass, damping and stiffness are all 0; "
                    "give at least one of them a positive value"
                )
        for arr in (m, b, k):
            arr.flags.writeable = False
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "damping", b)
        object.__setattr__(self, "stiffness", k)

    def with_dof(
        self,
        dof: int | str,
        *,
        mass: float | None = None,
        damping: float | None = None,
        stiffness: float | None = None,
    ) -> ImpedanceParams:
        """Return a copy with one DOF's parameters replaced."""
        i = dof_index(dof)
        m, b, k = self.mass.copy(), self.damping.copy(), self.stiffness.copy()
        if mass is not None:
            m[i] = mass
        if damping is not None:
            b[i] = damping
        if stiffness is not None:
            k[i] = stiffness
        return ImpedanceParams(m, b, k)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ImpedanceParams):
            return NotImplemented
        return (
            np.array_equal(self.mass, other.mass)
            and np.array_equal(self.damping, other.damping)
            and np.array_equal(self.stiffness, other.stiffness)
        )

    def __repr__(self) -> str:
        return (
            f"ImpedanceParams(mass={self.mass.tolist()}, damping={self.damping.tolist()}, "
            f"stiffness={self.stiffness.tolist()})"
        )


# Coefficients of one DOF: (a11, a12, a21, a22, b1, b2, ce, cv, cu)
#   e[k+1] = a11 e[k] + a12 v[k] + b1 u[k];  v[k+1] = a21 e[k] + a22 v[k] + b2 u[k]
#   acc[k+1] = ce e[k+1] + cv v[k+1] + cu u[k]
DofCoefficients = tuple[float, float, float, float, float, float, float, float, float]


def discretise_dof(mass: float, damping: float, stiffness: float, period: float) -> DofCoefficients:
    """Exact ZOH discretisation of ``M e'' + B e' + K e = u`` over ``period`` (closed-form exp(A T))."""
    m, b, k, t = float(mass), float(damping), float(stiffness), float(period)
    if not t > 0.0 or not math.isfinite(t):
        raise ConfigError(f"loop period must be a positive number of seconds, got {period!r}")
    if m == 0.0:
        if b == 0.0:  # pure spring: e = u / K, no dynamics
            return (0.0, 0.0, 0.0, 0.0, 1.0 / k, 0.0, 0.0, 0.0, 0.0)
        if k == 0.0:  # pure damper: e' = u / B
            return (1.0, 0.0, 0.0, 0.0, t / b, 1.0 / b, 0.0, 0.0, 0.0)
        # first order: e' = (u - K e) / B, exact; velocity is the algebraic (u - K e)/B at the new state
        p = math.exp(-k * t / b)
        b1 = -math.expm1(-k * t / b) / k
        return (p, 0.0, -k / b * p, 0.0, b1, 1.0 / b - k / b * b1, 0.0, -k / b, 0.0)
    kn, bn = k / m, b / m  # A = [[0, 1], [-kn, -bn]], input vector [0, 1/m]
    s = -0.5 * bn
    disc = s * s - kn
    scale = max(abs(s) * abs(s), kn, 1.0 / (t * t))
    if abs(disc) <= 1e-12 * scale:  # repeated eigenvalue s: exp(At) = e^{st} (I + t (A - sI))
        es = math.exp(s * t)
        a11, a12 = es * (1.0 - s * t), es * t
        a21, a22 = es * (-kn * t), es * (1.0 + (-bn - s) * t)
    elif disc > 0.0:  # two real eigenvalues: Sylvester's formula (no cosh overflow when very overdamped)
        q = math.sqrt(disc)
        l2 = s - q  # the larger-magnitude root is accurate; take the other from the product l1 l2 = kn
        l1 = kn / l2
        e1, e2 = math.exp(l1 * t), math.exp(l2 * t)
        d = l1 - l2
        a11 = (e1 * (0.0 - l2) - e2 * (0.0 - l1)) / d
        a12 = (e1 - e2) / d
        a21 = (e1 - e2) * (-kn) / d
        a22 = (e1 * (-bn - l2) - e2 * (-bn - l1)) / d
    else:  # complex pair s +- jq
        q = math.sqrt(-disc)
        es, c, sq = math.exp(s * t), math.cos(q * t), math.sin(q * t) / q
        a11 = es * (c - s * sq)
        a12 = es * sq
        a21 = es * (-kn * sq)
        a22 = es * (c + (-bn - s) * sq)
    b2 = a12 / m
    if kn * t * t > 1e-9:
        b1 = (1.0 - a11) / k  # from the static gain: a fixed point e = u/K, v = 0
    else:  # K ~ 0: integrate the free mass-damper input response directly
        if bn * t > 1e-9:
            g = -math.expm1(-bn * t) / bn
            b1 = (t - g) / bn / m
        else:
            b1 = t * t / (2.0 * m)
    return (a11, a12, a21, a22, b1, b2, -kn, -bn, 1.0 / m)


class ImpedanceFilter:
    """Six uncoupled exact-ZOH filters ``M e'' + B e' + K e = u``; state ``e`` (position), ``v`` (velocity).

    :meth:`step` takes the input ``u`` held over the coming period and returns the state at its end, with
    the acceleration from the equation itself. Changing the parameters keeps the state (bumpless: the
    output is continuous, only its future course changes). The six filters are one 18x18 matrix product
    per step over a preallocated ``[e, v, u]`` buffer.
    """

    def __init__(self, params: ImpedanceParams, period: float) -> None:
        if not isinstance(params, ImpedanceParams):
            raise ConfigError(f"impedance parameters must be an ImpedanceParams, got {type(params).__name__}")
        if not (isinstance(period, int | float) and math.isfinite(period) and period > 0.0):
            raise ConfigError(f"loop period must be a positive number of seconds, got {period!r}")
        self.period = float(period)
        self._matrix = np.zeros((3 * N_DOF, 3 * N_DOF))
        self._state = np.zeros(3 * N_DOF)  # [e, v, u]
        self._out = np.zeros(3 * N_DOF)  # [e, v, a] after the step
        self.e = self._state[:N_DOF]
        self.v = self._state[N_DOF : 2 * N_DOF]
        self.a = self._out[2 * N_DOF :]
        self.u = self._state[2 * N_DOF :]
        """The input held over the coming period (:meth:`step` writes it, or the caller before ``step()``)."""
        self._state_ev, self._out_ev = self._state[: 2 * N_DOF], self._out[: 2 * N_DOF]  # [e, v] of each, once
        self._mbk = np.zeros((3, N_DOF))
        self._params: ImpedanceParams | None = params
        self.set_params(params)

    @property
    def params(self) -> ImpedanceParams:
        """The parameters in effect now (during a ramp: the intermediate values)."""
        if self._params is None:
            self._params = ImpedanceParams(self._mbk[0], self._mbk[1], self._mbk[2])
        return self._params

    def set_params(self, params: ImpedanceParams) -> None:
        """Adopt new parameters on all DOFs, keeping the state: a bumpless change (see ramp.ImpedanceRamp)."""
        if not isinstance(params, ImpedanceParams):
            raise ConfigError(f"impedance parameters must be an ImpedanceParams, got {type(params).__name__}")
        for i in range(N_DOF):
            self.set_dof(i, params.mass[i], params.damping[i], params.stiffness[i])
        self._params = params

    def set_dof(self, i: int, mass: float, damping: float, stiffness: float) -> None:
        """Re-discretise one DOF (index ``i``) for already-validated parameters; the state is kept."""
        a11, a12, a21, a22, b1, b2, ce, cv, cu = discretise_dof(mass, damping, stiffness, self.period)
        self._mbk[0, i], self._mbk[1, i], self._mbk[2, i] = mass, damping, stiffness
        mat, n = self._matrix, N_DOF
        ie, iv, iu = i, n + i, 2 * n + i
        mat[ie, ie], mat[ie, iv], mat[ie, iu] = a11, a12, b1
        mat[iv, ie], mat[iv, iv], mat[iv, iu] = a21, a22, b2
        # acceleration at the new state, written in terms of the old state and the input
        mat[iu, ie] = ce * a11 + cv * a21
        mat[iu, iv] = ce * a12 + cv * a22
        mat[iu, iu] = ce * b1 + cv * b2 + cu
        self._params = None

    def reset(self, e: VectorLike = 0.0, v: VectorLike = 0.0) -> None:
        """Set the state (default: at rest at zero)."""
        self.e[:] = as_dof_vector(e, "filter position", allow_negative=True)
        self.v[:] = as_dof_vector(v, "filter velocity", allow_negative=True)
        self.a[:] = 0.0

    def step(self, u: FloatArray | None = None) -> None:
        """Advance one period with input ``u`` (6-vector, held; None: the one already written into :attr:`u`);
        updates ``e``, ``v``, ``a`` in place."""
        if u is not None:
            self.u[:] = u
        np.dot(self._matrix, self._state, out=self._out)
        self._state_ev[:] = self._out_ev
