"""Per-call cost of the controller building blocks, as a ratio to a floor measured in the same run.

These timings used to be unit tests with absolute bounds (``us < 200``) or none at all (``> 0``); a timing
belongs here instead: it prints, never asserts. The floor is one ``np.add`` of two 6-vectors into a third
(the smallest numpy call a 6-DOF step makes), so the ratios compare across machines and loads.

Run: ``python -m benchmarks call_cost``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from titan_driver.arm import READY_Q, TitanDynamics, TitanKinematics
from titan_driver.control.fma import FmaSupervisor
from titan_driver.control.impedance import ImpedanceFilter, ImpedanceParams
from titan_driver.control.position_impedance import PositionImpedanceController
from titan_driver.control.rate_command import RateCommand
from titan_driver.control.tirt import Tirt
from titan_driver.control.torque_impedance import TorqueImpedanceController

T = 0.02
N = 5000
REPEATS = 5


def best_per_call(fn: Callable[[], object], n: int = N) -> float:
    """Seconds per call, the best of ``REPEATS`` runs of ``n`` calls (the least disturbed)."""
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def cases() -> dict[str, Callable[[], object]]:
    kin = TitanKinematics()
    dyn = TitanDynamics(kin, payload_mass=12.0)
    q = READY_Q.copy()
    z, w6 = np.zeros(6), np.array([0.0, 0.0, 80.0, 0.0, 0.0, 0.0])
    params = ImpedanceParams(100.0, 8e4, 6.86e4)
    fma = FmaSupervisor([44.5, 44.5, 44.5, 5.0, 5.0, 5.0], "accommodate", T)
    w_fma = np.array([10.0, -50.0, 30.0, 1.0, 0.0, 6.0])  # Y and yaw tripped, accommodating
    rate = RateCommand([0.1, 0.1, 0.1, 0.5, 0.5, 0.5], T)
    r6 = np.array([0.01, 0.02, 0.03, 0.01, 0.01, 0.01])
    filt = ImpedanceFilter(params, T)
    pos = PositionImpedanceController(params, T)
    tirt = Tirt(ImpedanceParams([2.0] * 6, [30.0] * 6, [400.0] * 6), T)
    jac = kin.jacobian(q)
    torque = TorqueImpedanceController(params, T, dyn, [5e3] * 6)
    x0 = np.concatenate([kin.forward(q).position, np.zeros(3)])
    clock = iter(range(10**9))
    return {
        "FmaSupervisor.update (2 DOF accommodating)": lambda: fma.update(next(clock) * T, w_fma),
        "RateCommand.command + step": lambda: (rate.command(next(clock) * T, r6), rate.step(next(clock) * T)),
        "ImpedanceFilter.step": lambda: filt.step(w6),
        "PositionImpedanceController.step": lambda: pos.step(z, w6),
        "Tirt.step (contact on Z)": lambda: tirt.step(z, z, z, w6),
        "TorqueImpedanceController.step (TIRT tracking, arm model)": lambda: torque.step(q, x0, z, jac, x0, z, z, w6),
        "TitanKinematics.forward_jacobian": lambda: kin.forward_jacobian(q),
        "TitanKinematics.inverse(forward)": lambda: kin.inverse(kin.forward(q), q),
        "TitanDynamics.mass_and_gravity": lambda: dyn.mass_and_gravity(q),
    }


def main() -> None:
    a, b, c = np.ones(6), np.ones(6), np.zeros(6)
    floor = best_per_call(lambda: np.add(a, b, out=c), 20 * N)
    print(f"call_cost: floor np.add(6, 6) {floor * 1e6:.3f} us/call")
    for label, fn in cases().items():
        cost = best_per_call(fn)
        print(f"  {label:<58} {cost * 1e6:8.1f} us/call  {cost / floor:7.0f} x floor")


if __name__ == "__main__":
    main()
