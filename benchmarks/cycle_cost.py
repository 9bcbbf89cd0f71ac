"""Per-cycle CPU work of the driver in cartesian mode (6 DOF), both approaches, in lockstep with the sim.

Measured by the driver's own loop statistics: from the moment the cycle's feedback has arrived to the
moment the command frames are sent (state read, watchdogs, kinematics, JR3 tare and base-frame wrench,
FMA, force target, impedance control, IK or torques, frame encoding and send). Frame decoding happens
in the bus poll while the cycle waits for its replies and is not in this figure.
"""

from __future__ import annotations

import numpy as np

from titan_driver.apps.station import Station
from titan_driver.config import load_config

SECONDS = 10.0


def measure(approach: str) -> tuple[float, float]:
    cfg = load_config()
    cfg.control.approach = approach  # type: ignore[assignment]
    station = Station.create(cfg, in_process_sim=True, lockstep=True, zenoh=False)
    try:
        d = station.driver
        while d.mode.value != "hold":
            d.cycle()
        for _ in range(30):
            d.cycle()
        d.enter_cartesian(approach)
        d.stats.recent_work.clear()
        rates = [0.005, 0.0, -0.005, 0.0, 0.0, 0.0]
        for _ in range(int(SECONDS * d.rate)):
            d.set_cartesian_rate(rates)
            d.cycle()
        work = np.array(d.stats.recent_work) * 1e6
    finally:
        station.close()
    return float(np.median(work)), float(np.percentile(work, 99))


def main() -> None:
    print("cycle_cost: driver work per cycle in cartesian mode (6 DOF, 50 Hz, lockstep)")
    for approach in ("position", "torque"):
        median, p99 = measure(approach)
        print(f"  {approach:8} based: median {median:7.1f} us, p99 {p99:7.1f} us (target <= 200 us)")


if __name__ == "__main__":
    main()
