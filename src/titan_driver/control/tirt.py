"""Target Impedance Reference Trajectory (TIRT, thesis 4.3.2, eq. 4.10) and its contact detector.

Thesis 4.10: ``M x_r'' + B x_r' + K x_r = -f_ext + M x_v'' + B x_v' + K x_v``, ``x_r(0) = x_v(0)``,
``x_r'(0) = x_v'(0)``. The thesis's ``f_ext`` is the force the robot exerts on the environment (4.1); here
``wrench`` is the wrench the environment exerts on the tool, ``wrench = -f_ext``. With the error
``e = x_r - x_v`` the equation is linear in ``e`` alone::

    M e'' + B e' + K e = wrench          (equivalently -f_ext)

so :class:`Tirt` integrates ``e`` with the exact ZOH filter of :mod:`impedance` (no error from the shape
of ``x_v`` between samples, unconditionally stable) and returns ``x_r = x_v + e`` and its derivatives.
A plate below the tool pushes it up (+Z): ``e_z > 0`` and the reference sits above the virtual trajectory,
``F_d / K`` above it in steady contact.

Out of contact the input is zero, so ``e`` stays exactly 0 and ``x_r = x_v``. When contact ends, the
input drops to zero and ``e`` returns to zero along the target dynamics: a smooth return, no step.
Once below ``1e-12`` (m or rad, and per second) the residue is cleared (checked every 16 samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from titan_driver.control.impedance import (
    CARTESIAN_DOFS,
    N_DOF,
    FloatArray,
    ImpedanceFilter,
    ImpedanceParams,
    VectorLike,
    as_dof_vector,
)
from titan_driver.control.ramp import ImpedanceRamp
from titan_driver.errors import ConfigError

DEFAULT_ENTER = np.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0])
"""Contact begins when |wrench| exceeds this (N, N m): about 3x the JR3's rated resolution (11.8 oz =
3.3 N, 1.5 in-lbf = 0.17 N m), so sensor noise alone does not start a contact."""
DEFAULT_EXIT = np.array([5.0, 5.0, 5.0, 0.5, 0.5, 0.5])
"""Contact ends when |wrench| falls below this (N, N m): half the entry level, the hysteresis band."""

_SNAP = 1e-12


class ContactDetector:
    """Per-DOF contact flag with hysteresis on |wrench|: enters above ``enter``, leaves below ``exit``.

    ``exit_hold`` (s) is how long |wrench| must stay below ``exit`` before the contact ends, so one quiet
    sample during an impact bounce does not end it.
    """

    def __init__(
        self,
        enter: VectorLike = DEFAULT_ENTER,
        exit: VectorLike = DEFAULT_EXIT,
        *,
        period: float,
        exit_hold: float = 0.1,
    ) -> None:
        self.enter = as_dof_vector(enter, "contact entry threshold")
        self.exit = as_dof_vector(exit, "contact exit threshold")
        for i in range(N_DOF):
            if self.exit[i] > self.enter[i]:
                raise ConfigError(
                    f"contact exit threshold of DOF {CARTESIAN_DOFS[i]} ({self.exit[i]}) must not exceed "
                    f"its entry threshold ({self.enter[i]})"
                )
            if self.enter[i] == 0.0:
                raise ConfigError(f"contact entry threshold of DOF {CARTESIAN_DOFS[i]} must be > 0")
        if not exit_hold >= 0.0:
            raise ConfigError(f"contact exit hold time must be >= 0 s, got {exit_hold!r}")
        self._hold_steps = round(exit_hold / period)
        self._enter, self._exit = self.enter.tolist(), self.exit.tolist()  # the per-cycle update's floats
        self.enter.setflags(write=False)  # fixed for the detector's life (the update reads the floats above)
        self.exit.setflags(write=False)
        self.in_contact = np.zeros(N_DOF, dtype=bool)
        self._quiet = [0] * N_DOF  # consecutive quiet samples in contact, per DOF

    @property
    def any_contact(self) -> bool:
        return bool(self.in_contact.any())

    def reset(self) -> None:
        self.in_contact[:] = False
        self._quiet = [0] * N_DOF

    def update(self, wrench: FloatArray) -> FloatArray:
        """Update and return the per-DOF contact flags (the internal bool array).

        On Python floats and ints (the per-cycle call: a dozen numpy calls on 6-vectors cost more)."""
        enter, exit_, hold = self._enter, self._exit, self._hold_steps
        contact, quiet = self.in_contact.tolist(), self._quiet
        for i, w in enumerate(wrench.tolist()):
            mag = w if w >= 0.0 else -w  # abs(w) for what the comparisons below see (NaN compares false)
            c = contact[i]
            # count consecutive quiet samples while in contact; a non-quiet sample restarts the count
            n = quiet[i] + 1 if mag < exit_[i] and c else 0
            c = (c or mag > enter[i]) and n <= hold
            contact[i] = c
            quiet[i] = n if c else 0
        self.in_contact[:] = contact
        return self.in_contact


@dataclass
class TirtReference:
    """The TIRT at the end of the coming period: position, velocity, acceleration (6-vectors) and contact."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    in_contact: FloatArray


class Tirt:
    """Integrates the TIRT (4.10) each sample; ``step(x_v, v_v, a_v, wrench) -> TirtReference``.

    The returned reference's arrays are reused by the next call.
    """

    def __init__(
        self,
        params: ImpedanceParams,
        period: float,
        *,
        detector: ContactDetector | None = None,
        ramp_time: float = 0.5,
    ) -> None:
        self._filter = ImpedanceFilter(params, period)
        self._ramp = ImpedanceRamp(self._filter, default_time=ramp_time)
        self.detector = detector if detector is not None else ContactDetector(period=period)
        self._ref = TirtReference(np.zeros(N_DOF), np.zeros(N_DOF), np.zeros(N_DOF), self.detector.in_contact)
        self._small = np.zeros(N_DOF, dtype=bool)
        self._small2 = np.zeros(N_DOF, dtype=bool)
        self._buf = np.zeros(N_DOF)
        self._tail = False  # True while e or e' may be non-zero
        self._count = 0

    @property
    def params(self) -> ImpedanceParams:
        return self._filter.params

    @property
    def period(self) -> float:
        return self._filter.period

    @property
    def error(self) -> FloatArray:
        """``e = x_r - x_v`` (the internal array)."""
        return self._filter.e

    def set_params(self, params: ImpedanceParams, ramp_time: float | None = None) -> None:
        """Move to new impedance parameters over ``ramp_time`` s; the reference stays continuous."""
        self._ramp.set_target(params, ramp_time)

    def reset(self) -> None:
        """x_r = x_v again (e = 0, e' = 0) and no contact: the initial condition of 4.10."""
        self._filter.reset()
        self.detector.reset()
        self._tail = False

    def step(self, x_v: FloatArray, v_v: FloatArray, a_v: FloatArray, wrench: FloatArray) -> TirtReference:
        """Advance one period with the virtual trajectory at its end and the wrench measured now."""
        contact = self.detector.update(wrench)
        f = self._filter
        np.multiply(wrench, contact, out=f.u)  # the input: the wrench on the DOFs in contact, written in place
        self._ramp.step()
        f.step()
        self._count += 1
        if self._tail and self._count % 16 == 0:  # now and then, clear a finished contact's negligible tail
            small, buf = self._small, self._buf
            np.less(np.abs(f.e, out=buf), _SNAP, out=small)
            small &= np.less(np.abs(f.v, out=buf), _SNAP, out=self._small2)
            small &= ~contact
            if small.any():
                f.e[small] = 0.0
                f.v[small] = 0.0
                f.a[small] = 0.0
            self._tail = bool(f.e.any() or f.v.any())
        elif not self._tail and any(contact.tolist()):
            self._tail = True
        r = self._ref
        np.add(x_v, f.e, out=r.position)
        np.add(v_v, f.v, out=r.velocity)
        np.add(a_v, f.a, out=r.acceleration)
        return r
