"""The thesis's contact experiment (4.4): free motion onto the plate, then F_d along Z while sliding on X.

The driver and the simulated device run in lockstep on a private python-can virtual channel (every
command and every reading goes over the bus as CAN frames). One constant hand-controller rate along -Z
(``experiment.approach_speed``) carries the arm through free motion and into contact: the force
target's contact setpoint bounds the virtual trajectory, there is no switching of modes (4.4.2). Once
in contact a rate along +X slides the ball roller on the plate (``slide_speed`` for ``slide_time``).

Target stiffness on Z: ``K = alpha K_e`` with the plate's true ``K_e`` (``sim.plate.stiffness``), so
without the estimate the steady force is ``F_d / (1 + alpha)``; with ``estimate_stiffness`` the online
``K_e`` estimate places the setpoint so that it is ``F_d``. Forces are the JR3 readings (tared in free
space), as in the thesis's figures.
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from titan_driver.config.models import TitanConfig
from titan_driver.errors import TitanError
from titan_driver.transport.bus import BusSpec
from titan_driver.units import LBF, LBF_PER_IN

CONTACT_FORCE = 10.0
"""Pressing force (N) that marks the first touch: the TIRT contact detector's entry level."""
LOSS_FORCE = 2.0
"""Below this (N) after the first touch the roller has lost contact."""
SETTLE_AFTER_CONTACT = 5.0
"""Seconds between the first touch and the start of the slide (time for the stiffness estimate)."""
HOLD_AFTER_SLIDE = 3.0
"""Seconds at rest after the slide; the steady force is the mean over the last STEADY_WINDOW of them."""
STEADY_WINDOW = 2.0
START_TIMEOUT = 5.0
FMA_MARGIN = 1.5
"""The experiment's FMA threshold on Z: at least this times F_d. At F_d itself the impact of the first
touch (about 22 lbf at 0.5 in/s) trips accommodation, whose correction the supervisor keeps after the
release (by design: the arm stays backed off), which lowers the steady force for the rest of the run."""


@dataclass
class Trace:
    """Per-cycle record (driver clock, s, from the start of the approach)."""

    t: list[float] = field(default_factory=list)
    x: list[list[float]] = field(default_factory=list)
    x_v: list[list[float]] = field(default_factory=list)
    x_c: list[list[float]] = field(default_factory=list)
    wrench: list[list[float]] = field(default_factory=list)
    rate: list[list[float]] = field(default_factory=list)
    true_force: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(getattr(self, k)) for k in ("t", "x", "x_v", "x_c", "wrench", "rate", "true_force")}


@dataclass
class ContactResult:
    approach: str
    estimate_stiffness: bool
    rate_hz: float
    desired_force_lbf: float
    contact_time_s: float | None
    peak_force_lbf: float | None
    steady_force_lbf: float | None
    settle_time_s: float | None
    estimated_stiffness_lbf_per_in: float | None
    free_motion_max_abs_force_lbf: float
    cross_axis_max_abs_force_lbf: float | None
    fma_trips: int
    deadline_misses: int
    # not part of the JSON: analysis aids
    lost_contact: bool = False
    fma_threshold_lbf: float = 0.0
    true_stiffness_lbf_per_in: float = 0.0
    wall_time_s: float = 0.0
    frozen: str = ""
    trace: Trace | None = None
    recording: Any = None
    cycles: int = 0
    frames_sent_driver: int = 0
    frames_sent_device: int = 0

    JSON_KEYS = (
        "approach",
        "estimate_stiffness",
        "rate_hz",
        "desired_force_lbf",
        "contact_time_s",
        "peak_force_lbf",
        "steady_force_lbf",
        "settle_time_s",
        "estimated_stiffness_lbf_per_in",
        "free_motion_max_abs_force_lbf",
        "cross_axis_max_abs_force_lbf",
        "fma_trips",
        "deadline_misses",
    )

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key in self.JSON_KEYS:
            v = getattr(self, key)
            out[key] = round(v, 4) if isinstance(v, float) else v
        return out


def experiment_config(config: TitanConfig, approach: str, rate: float | None) -> TitanConfig:
    """A copy of ``config`` with the approach, the loop rate and ``K_z = alpha K_e`` on the contact DOF."""
    cfg = config.model_copy(deep=True)
    cfg.control.approach = approach  # type: ignore[assignment]
    if rate is not None:
        cfg.control.rate = rate
    thresholds = list(cfg.control.fma.thresholds)
    thresholds[2] = max(thresholds[2], FMA_MARGIN * cfg.experiment.desired_force)
    cfg.control.fma.thresholds = thresholds
    k_z = cfg.experiment.alpha * cfg.sim.plate.stiffness
    for section in (cfg.control.impedance, cfg.control.torque_impedance):
        if section is not None:
            stiffness = list(section.stiffness)
            stiffness[2] = k_z
            section.stiffness = stiffness
    return cfg


def run_contact(
    config: TitanConfig,
    *,
    approach: str = "position",
    estimate_stiffness: bool = False,
    rate: float | None = None,
    record: bool = True,
    slide_time: float | None = None,
    record_dir: Path | None = None,
    device: Callable[[BusSpec], Any] | None = None,
    black_box: bool = False,
) -> ContactResult:
    """Run the experiment in lockstep and measure it (see the module docstring).

    ``record_dir``: record the run (candump .log + MCAP) there, with the black box when ``black_box``
    (incident files in ``record.incident_directory``). ``device``: instead of the simulator,
    something that answers on the bus it is given (a recording played back frame for frame); it must
    have ``close()``.
    """
    from titan_driver.apps.station import Station

    if approach not in ("position", "torque"):
        raise TitanError(f"experiment approach {approach!r} must be 'position' or 'torque'")
    cfg = experiment_config(config, approach, rate)
    exp = cfg.experiment
    slide = exp.slide_time if slide_time is None else slide_time
    wall0 = time.perf_counter()
    taps: list[Any] = []

    def on_bus(spec: BusSpec) -> None:
        if record_dir is not None:
            from titan_driver.apps.recorder.local import LocalRecording

            taps.append(LocalRecording.before_start(cfg, spec, Path(record_dir), black_box=black_box))
        if device is not None:
            taps.append(device(spec))

    bus_argument = None if device is None else f"virtual:titan-replay-{uuid.uuid4().hex[:8]}"
    station = Station.create(
        cfg, in_process_sim=device is None, bus_argument=bus_argument, lockstep=True, zenoh=False, on_bus=on_bus
    )
    for tap in taps:
        if hasattr(tap, "start"):
            tap.start()
    recording = next((t for t in taps if hasattr(t, "attach")), None)
    if recording is not None:
        recording.attach(station)
    try:
        driver = station.driver
        if recording is not None:
            driver.cycle = _recorded_cycle(driver, recording)  # type: ignore[method-assign]
        _start(driver)
        surface = float(cfg.sim.plate.point[2])
        driver.enter_cartesian(approach)
        driver.set_force_target("Z", surface, exp.desired_force, estimate=estimate_stiffness)
        trace = Trace()
        t0 = driver.clock.now()
        contact_at: float | None = None
        end = exp.free_motion_time * 1.5 + SETTLE_AFTER_CONTACT + slide + HOLD_AFTER_SLIDE
        rates = np.zeros(6)
        frozen = ""
        while driver.clock.now() - t0 < end - 1e-9:
            t = driver.clock.now() - t0
            rates[:] = 0.0
            rates[2] = -exp.approach_speed
            slide_from = math.inf if contact_at is None else contact_at + SETTLE_AFTER_CONTACT
            if slide_from <= t < slide_from + slide:
                rates[0] = exp.slide_speed
            if driver.mode.value != "cartesian":
                frozen = next(
                    (e.info.get("reason", "") for e in reversed(driver.events) if e.kind == "freeze"), driver.mode.value
                )
                break
            driver.set_cartesian_rate(rates)
            driver.cycle()
            ctl = driver.cartesian_controller
            t = driver.clock.now() - t0
            pressing = float(ctl.wrench[2])
            if contact_at is None and pressing > CONTACT_FORCE:
                contact_at = t
            if contact_at is not None and t >= contact_at + SETTLE_AFTER_CONTACT + slide + HOLD_AFTER_SLIDE:
                break
            if True:  # the analysis needs the trace; it is dropped afterwards unless recorded
                trace.t.append(t)
                trace.x.append(ctl.x.tolist())
                trace.x_v.append(ctl.x_v.tolist())
                trace.x_c.append(ctl.x_c.tolist())
                trace.wrench.append(ctl.wrench.tolist())
                trace.rate.append(rates.tolist())
                trace.true_force.append(
                    float(station.sim.plant.contact_wrench_base[2]) if station.sim is not None else math.nan
                )
        result = _analyse(cfg, approach, estimate_stiffness, trace, contact_at, driver, slide)
        result.frozen = frozen
        result.trace = trace if record else None
        result.cycles = driver.stats.cycles
        result.frames_sent_driver = driver.network.frames_sent
        result.frames_sent_device = station.sim.network.frames_sent if station.sim is not None else 0
    finally:
        station.close()
        for tap in taps:
            tap.close()
        if recording is not None:
            result.recording = recording.recorder
    result.wall_time_s = time.perf_counter() - wall0
    return result


def _recorded_cycle(driver: Any, recording: Any) -> Callable[[], None]:
    """The driver's cycle followed by the recorder's (telemetry at its rate, in cycles)."""
    cycle = driver.cycle

    def recorded() -> None:
        cycle()
        recording.on_cycle(driver)

    return recorded


def _start(driver: Any) -> None:
    """Cycle until every node is operational and the JR3 runs, then fill the tare window in HOLD."""
    limit = round(START_TIMEOUT / driver.period)
    for _ in range(limit):
        driver.cycle()
        if driver.mode.value == "hold":
            break
    else:
        raise TitanError(f"the simulated station did not start within {START_TIMEOUT} s: {driver.status()}")
    for _ in range(round(0.6 / driver.period)):
        driver.cycle()


def _analyse(
    cfg: TitanConfig, approach: str, estimate: bool, trace: Trace, contact_at: float | None, driver: Any, slide: float
) -> ContactResult:
    exp = cfg.experiment
    a = trace.arrays()
    t, w = a["t"], a["wrench"]
    fz = w[:, 2] if len(w) else np.zeros(0)
    threshold = float(cfg.control.fma.thresholds[2])
    band = 0.1 * threshold if threshold > 0 else 0.1 * exp.desired_force
    ctl = driver.cartesian_controller
    ft = ctl.force_target
    k_e = None if (ft is None or ft.k_e is None) else ft.k_e / LBF_PER_IN
    free = t < (contact_at - 0.2 if contact_at is not None else math.inf)
    free_max = float(np.max(np.abs(w[free, :3]))) if free.any() else 0.0
    result = ContactResult(
        approach=approach,
        estimate_stiffness=estimate,
        rate_hz=float(cfg.control.rate),
        desired_force_lbf=exp.desired_force / LBF,
        contact_time_s=contact_at,
        peak_force_lbf=None,
        steady_force_lbf=None,
        settle_time_s=None,
        estimated_stiffness_lbf_per_in=k_e,
        free_motion_max_abs_force_lbf=free_max / LBF,
        cross_axis_max_abs_force_lbf=None,
        fma_trips=int(ctl.fma_trips),
        deadline_misses=int(driver.stats.deadline_misses),
        fma_threshold_lbf=threshold / LBF,
        true_stiffness_lbf_per_in=cfg.sim.plate.stiffness / LBF_PER_IN,
    )
    if contact_at is None:
        return result
    after = t >= contact_at
    result.peak_force_lbf = float(np.max(fz[after])) / LBF
    steady = t >= t[-1] - STEADY_WINDOW
    result.steady_force_lbf = float(np.mean(fz[steady])) / LBF
    result.cross_axis_max_abs_force_lbf = float(np.max(np.abs(w[after, :2]))) / LBF
    result.lost_contact = bool(np.any(fz[after] < LOSS_FORCE))
    outside = np.flatnonzero(after & (np.abs(fz - exp.desired_force) > band))
    if len(outside) == 0:
        result.settle_time_s = 0.0
    elif outside[-1] + 1 < len(t):
        result.settle_time_s = float(t[outside[-1] + 1] - contact_at)
    return result
