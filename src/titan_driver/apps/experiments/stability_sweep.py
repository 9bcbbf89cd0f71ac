"""The stability theory checked against the simulation (issue 3 section 8).

A grid of target impedances (damping b, stiffness k on the contact DOF Z; the target mass j and the
other DOFs as configured) runs the simulated contact, position based, in lockstep over the bus: the
plate is moved to ``GAP`` below the ready tool point, one constant rate along -Z carries the arm onto it
with the force target's setpoint bounding the virtual trajectory (as in ``contact.run_contact``), and
the run ends ``HOLD`` s after the first touch. Each run is classified stable or unstable from the
plate's force on the tool (:func:`classify_trace`). The impedance is set on the controller directly:
the driver's stability guard, which would refuse the points outside the boundary, is bypassed on
purpose, and the FMA on Z is off (the sweep measures the impedance loop alone).

Theory: ``stability.classify_position`` and ``position_boundary`` for the sim's own joint loop in the
form of 3.22, ``k_m x_c = (m_c s^2 + b_m s + k_m) x`` with ``f = k_e x``, identified two ways
(:func:`identify_contact_loop`, :func:`identify_free_loop`); the loop delay is the control period.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from titan_driver.apps.experiments.contact import CONTACT_FORCE, LOSS_FORCE, _start, experiment_config
from titan_driver.config.models import TitanConfig
from titan_driver.control.stability import BoundaryPoint, PositionLoopModel, classify_position, position_boundary

GAP = 0.001
"""Height (m) of the ready tool point above the plate at the start of a run."""
HOLD = 2.5
"""Seconds a run lasts after the virtual trajectory has reached its contact setpoint (and touched)."""
MAX_APPROACH = 1.0
"""Seconds allowed to reach the plate."""
WINDOW = 0.8
"""Length (s) of the two last windows compared for a sustained oscillation."""
OSCILLATION = 0.05
"""A residual oscillation (half peak to peak, after the trend) above this fraction of the mean force
in the last window, not decaying against the window before, is unstable."""
DIVERGENCE = 10.0
"""A force beyond this many times F_d is a divergence."""
STEP = 2e-4
"""Joint-loop identification: Cartesian step of the commanded position (m)."""
STEP_TIME = 3.0
"""Joint-loop identification: length (s) of the recorded step response."""

DEFAULT_K = tuple(float(v) for v in np.geomspace(5e3, 5e5, 5))
DEFAULT_B = tuple(float(v) for v in np.geomspace(1e2, 1e5, 5))


# --- one simulated run -------------------------------------------------------------------------------


@dataclass
class SweepRun:
    """One grid point in the simulation: the verdict, why, and the force traces (N, s from the touch)."""

    k: float
    b: float
    stable: bool
    reason: str
    contact_time_s: float | None
    t: np.ndarray = field(repr=False)
    force: np.ndarray = field(repr=False)
    """The plate's true normal force on the tool (the classification uses it: no sensor noise)."""
    sensed: np.ndarray = field(repr=False)
    """The JR3's Z force in the base frame (tared), for the record."""
    wall_time_s: float = 0.0


def classify_trace(t: np.ndarray, force: np.ndarray, desired: float) -> tuple[bool, str]:
    """Stable or not from a contact force trace starting at the first touch (``t[0] = 0``).

    Unstable: a force beyond ``DIVERGENCE * desired`` or not finite; a loss of contact (below
    ``LOSS_FORCE``) after the first touch; or an oscillation in the last ``WINDOW`` s whose amplitude
    about the linear trend exceeds ``OSCILLATION`` of the mean force and has not decayed to below 70 %
    of that in the window before (sustained or growing).
    """
    if len(t) == 0:
        return False, "no contact"
    if not np.all(np.isfinite(force)) or np.max(np.abs(force)) > DIVERGENCE * desired:
        return False, f"divergence (peak {float(np.nanmax(np.abs(force))):.1f} N)"
    lost = np.flatnonzero(force < LOSS_FORCE)
    if len(lost):
        return False, f"lost contact at {float(t[lost[0]]):.2f} s after the touch"
    end = float(t[-1])
    amps = []
    for lo, hi in ((end - 2 * WINDOW, end - WINDOW), (end - WINDOW, end + 1e-9)):
        sel = (t >= lo) & (t <= hi)
        if sel.sum() < 5:
            return True, "too short to judge"
        tt, ff = t[sel], force[sel]
        residual = ff - np.polyval(np.polyfit(tt, ff, 1), tt)
        amps.append(0.5 * float(np.ptp(residual)))
    mean = float(np.mean(force[t >= end - WINDOW]))
    if amps[1] > OSCILLATION * mean and amps[1] > 0.7 * amps[0]:
        kind = "growing" if amps[1] > 1.1 * amps[0] else "sustained"
        return False, f"{kind} oscillation ({amps[1]:.1f} N about {mean:.1f} N)"
    return True, f"settled (residual {amps[1]:.2f} N about {mean:.1f} N)"


def sweep_config(config: TitanConfig) -> tuple[TitanConfig, float]:
    """The experiment's config with the plate ``GAP`` below the ready tool point and no FMA on Z;
    returns it and the plate's height."""
    from sim_device.plant import ArmPlant
    from sim_device.station import plant_config_from

    cfg = experiment_config(config, "position", None)
    thresholds = list(cfg.control.fma.thresholds)
    thresholds[2] = 0.0
    cfg.control.fma.thresholds = thresholds
    q0 = np.array(cfg.arm.ready_position) if cfg.arm.ready_position else None
    plant = ArmPlant(plant_config_from(cfg), q0=q0)
    top = float(plant.tool_pose().position[2]) - GAP
    point = list(cfg.sim.plate.point)
    point[2] = top
    cfg.sim.plate.point = point
    return cfg, top


def run_point(config: TitanConfig, k: float, b: float, *, hold: float = HOLD) -> SweepRun:
    """Run the simulated contact with target damping ``b`` (N s/m) and stiffness ``k`` (N/m) on Z."""
    from titan_driver.apps.station import Station

    wall0 = time.perf_counter()
    cfg, surface = sweep_config(config)
    desired = float(cfg.experiment.desired_force)
    station = Station.create(cfg, in_process_sim=True, lockstep=True, zenoh=False)
    times: list[float] = []
    force: list[float] = []
    sensed: list[float] = []
    reason = ""
    try:
        driver = station.driver
        _start(driver)
        ctl = driver.cartesian_controller
        # Deliberately past the guard (driver.set_impedance would refuse the unstable points).
        ctl.set_params(ctl.params.with_dof("Z", damping=b, stiffness=k), ramp_time=0.0)
        driver.enter_cartesian("position")
        driver.set_force_target("Z", surface, desired)
        ctl = driver.cartesian_controller
        rates = np.zeros(6)
        rates[2] = -float(cfg.experiment.approach_speed)
        t0 = driver.clock.now()
        touch: float | None = None
        arrived: float | None = None
        while True:
            t = driver.clock.now() - t0
            if touch is None and t > MAX_APPROACH:
                break
            if touch is not None and arrived is not None and t >= max(touch, arrived) + hold - 1e-9:
                break
            if driver.mode.value != "cartesian":
                reason = next((e.info.get("reason", "") for e in reversed(driver.events) if e.kind == "freeze"), "")
                break
            driver.set_cartesian_rate(rates)
            driver.cycle()
            t = driver.clock.now() - t0
            f_true = float(station.sim.plant.contact_wrench_base[2])
            if arrived is None and not ctl.rate.trajectory.velocity[2]:
                arrived = t
            if touch is None and f_true > CONTACT_FORCE:
                touch = t
            if touch is not None:
                times.append(t - touch)
                force.append(f_true)
                sensed.append(float(driver.cartesian_controller.wrench[2]))
    finally:
        station.close()
    ta, fa = np.array(times), np.array(force)
    if reason:
        stable, why = False, f"the driver froze: {reason}"
    elif touch is None:
        stable, why = False, "no contact within the approach time"
    else:
        stable, why = classify_trace(ta, fa, desired)
    return SweepRun(k, b, stable, why, touch, ta, fa, np.array(sensed), time.perf_counter() - wall0)


# --- identification of the joint loop ----------------------------------------------------------------


@dataclass(frozen=True)
class IdentifiedLoop:
    """A fit of 3.22 to the sim: ``k_m``, ``b_m``, ``m_c`` (SI), how, and the fit's RMS error."""

    name: str
    km: float
    bm: float
    mc: float
    method: str
    rms: float

    def model(self, ke: float, td: float) -> PositionLoopModel:
        return PositionLoopModel(self.km, self.bm, self.mc, ke, td)

    def as_json(self) -> dict[str, Any]:
        return {
            "km": self.km,
            "bm": self.bm,
            "mc": self.mc,
            "omega_n": math.sqrt(self.km / self.mc),
            "zeta": self.bm / (2.0 * math.sqrt(self.km * self.mc)),
            "method": self.method,
            "rms_error": self.rms,
        }


def _second_order_response(t: np.ndarray, a: float, c: float) -> np.ndarray:
    """Unit step response of ``1 / (a s^2 + c s + 1)`` (a, c > 0), from its two poles."""
    disc = complex(c * c - 4.0 * a)
    root = disc**0.5
    p1, p2 = (-c + root) / (2.0 * a), (-c - root) / (2.0 * a)
    if abs(p1 - p2) < 1e-9 * abs(p1):
        return 1.0 - np.exp(p1.real * t) * (1.0 - p1.real * t)
    y = 1.0 + (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p1 - p2)
    return np.asarray(y.real)


def identify_contact_loop(config: TitanConfig) -> IdentifiedLoop:
    """3.22 fitted to the joint loops' response on the plate, where the impedance loop lives.

    The plant rests on the plate in position mode at the ready orientation (pressing with about F_d,
    commanded ``F_d / k_e`` below the surface), then every joint gets the angles that move the tool
    point ``STEP`` further down (orientation kept, ``plant.cartesian_joint_step``). 3.22 predicts the
    normal force ``f = k_e x`` to follow ``k_e k_m / (m_c s^2 + b_m s + k_m)`` of that step; the force
    change over ``STEP_TIME`` is fitted (least squares on ``m_c / k_m`` and ``b_m / k_m``, the only
    ratios a response with the static gain of 3.22 fixes), and ``m_c`` is set to the arm's effective
    Cartesian mass along Z (``plant.cartesian_mass``).
    """
    from sim_device.plant import ArmPlant, JointCommands, cartesian_joint_step, cartesian_mass
    from sim_device.station import plant_config_from

    cfg, _ = sweep_config(config)
    ke = float(cfg.sim.plate.stiffness)
    q0 = np.array(cfg.arm.ready_position) if cfg.arm.ready_position else None
    plant = ArmPlant(plant_config_from(cfg), q0=q0)
    press = GAP + float(cfg.experiment.desired_force) / ke
    q_press = cartesian_joint_step(plant.kinematics, plant.q.copy(), 2, -press)
    plant.advance(2.0, JointCommands.position(q_press))
    for _ in range(40):  # settle on the plate: until the force stops moving
        f0 = float(plant.contact_wrench_base[2])
        plant.advance(0.5)
        if abs(float(plant.contact_wrench_base[2]) - f0) < 0.05:
            break
    f_start = float(plant.contact_wrench_base[2])
    cmd = JointCommands.position(cartesian_joint_step(plant.kinematics, q_press, 2, -STEP))
    n = round(STEP_TIME / plant.inner_dt)
    t = np.arange(1, n + 1) * plant.inner_dt
    y = np.empty(n)
    for i in range(n):
        plant.advance(plant.inner_dt, cmd)
        y[i] = (float(plant.contact_wrench_base[2]) - f_start) / (ke * STEP)
    m_c = cartesian_mass(plant, 2)

    def residual(p: np.ndarray) -> np.ndarray:
        return _second_order_response(t, math.exp(p[0]), math.exp(p[1])) - y

    best = min(
        (
            least_squares(residual, np.log([a0, c0]), bounds=([-25.0, -15.0], [5.0, 8.0]))
            for a0 in (1e-4, 1e-2)
            for c0 in (0.1, 1.0, 10.0)
        ),
        key=lambda r: float(np.sum(r.fun**2)),
    )
    a, c = (math.exp(v) for v in best.x)
    km = m_c / a
    rms = float(np.sqrt(np.mean(best.fun**2)))
    method = (
        f"force step response on the plate: tool commanded {STEP * 1e3:g} mm further into the plate "
        f"(pressing {f_start:.1f} N), f(t) / (k_e step) over {STEP_TIME:g} s fitted with "
        "k_m / (m_c s^2 + b_m s + k_m); m_c = effective Cartesian mass along Z"
    )
    return IdentifiedLoop("contact", km, c * km, m_c, method, rms)


def identify_free_loop(config: TitanConfig) -> IdentifiedLoop:
    """3.22 fitted to the free-space Cartesian step response (``plant.identify_cartesian_loop``)."""
    from sim_device.environment import PlateParams
    from sim_device.plant import (
        ArmPlant,
        cartesian_step_response,
        fit_second_order,
        identify_cartesian_loop,
        second_order_step,
    )
    from sim_device.station import plant_config_from

    pc = plant_config_from(config)
    q0 = np.array(config.arm.ready_position) if config.arm.ready_position else None

    def fresh() -> ArmPlant:
        return ArmPlant(dataclasses.replace(pc, plate=PlateParams(enabled=False)), q0=q0)

    km, bm, mc = identify_cartesian_loop(fresh(), axis=2)
    t, y = cartesian_step_response(fresh(), 2)
    wn, zeta = fit_second_order(t, y)
    rms = float(np.sqrt(np.mean((second_order_step(t, wn, zeta) - y) ** 2)))
    method = (
        "free-space position step response (plate removed): 1 mm Cartesian step along Z through the joint "
        "loops, tool motion fitted with a second-order step (sim_device.plant.identify_cartesian_loop); "
        "m_c = effective Cartesian mass along Z"
    )
    return IdentifiedLoop("free_space", km, bm, mc, method, rms)


# --- the sweep ---------------------------------------------------------------------------------------


@dataclass
class SweepResult:
    """The grid in sim and in theory, both identified loops, their boundaries and the agreement."""

    j: float
    ke: float
    td: float
    loops: dict[str, IdentifiedLoop]
    runs: list[SweepRun]
    verdicts: dict[str, list[Any]]
    """Per loop name: ``stability.PointVerdict`` of each run's (k, b), in the order of ``runs``."""
    boundaries: dict[str, list[BoundaryPoint]]
    margin_deg: float = 30.0
    """The stability guard's required phase margin (``control.stability.phase_margin_deg``)."""
    wall_time_s: float = 0.0

    def agreement(self, name: str, margin_deg: float | None = None) -> float:
        """Fraction of grid points the sim and the ``name`` loop's theory classify the same; with
        ``margin_deg`` the theory counts a point stable only with at least that phase margin (as the
        stability guard does)."""

        def predicted(v: Any) -> bool:
            if margin_deg is None or v.phase_margin_deg is None:
                return bool(v.stable)
            return bool(v.stable and v.phase_margin_deg >= margin_deg)

        same = [r.stable == predicted(v) for r, v in zip(self.runs, self.verdicts[name], strict=True)]
        return sum(same) / len(same)

    def critical(self, name: str, along: str) -> list[dict[str, Any]]:
        """How far apart the two boundaries are, line by line of the grid.

        ``along="k"``: for each grid b, the smallest stable k in theory (bisection) and in the sim (the
        geometric mean of the grid's last unstable and first stable k when the row changes once, from
        unstable to stable), and their ratio sim / theory. ``along="b"``: the same per grid k.
        """
        model = self.loops[name].model(self.ke, self.td)
        fixed = "b" if along == "k" else "k"
        out = []
        for value in sorted({getattr(r, fixed) for r in self.runs}):
            line = sorted((r for r in self.runs if getattr(r, fixed) == value), key=lambda r: getattr(r, along))
            xs = [getattr(r, along) for r in line]
            flags = [r.stable for r in line]
            sim_x: float | None = None
            if flags[0]:
                note = f"stable over the whole line (critical {along} < {xs[0]:.4g})"
            elif not any(flags):
                note = f"unstable over the whole line (critical {along} > {xs[-1]:.4g})"
            elif flags == sorted(flags):
                i = flags.index(True)
                sim_x = math.sqrt(xs[i - 1] * xs[i])
                note = f"between {xs[i - 1]:.4g} and {xs[i]:.4g}"
            else:
                note = "more than one change along the line"

            def stable_at(x: float, value: float = value) -> bool:
                k, b = (x, value) if along == "k" else (value, x)
                return bool(classify_position(model, self.j, k, b).stable)

            theory_x = _critical(stable_at, xs[0] / 100.0, xs[-1] * 100.0)
            ratio = None if sim_x is None or theory_x is None else sim_x / theory_x
            out.append({fixed: value, f"sim_{along}": sim_x, "sim": note, f"theory_{along}": theory_x, "ratio": ratio})
        return out

    def boundary_distance(self, name: str) -> float | None:
        """Geometric mean of the sim / theory ratios of critical k over the rows where both exist."""
        ratios = [row["ratio"] for row in self.critical(name, "k") if row["ratio"] is not None]
        if not ratios:
            return None
        return float(math.exp(sum(math.log(r) for r in ratios) / len(ratios)))

    def as_json(self) -> dict[str, Any]:
        names = list(self.loops)
        grid = []
        for i, r in enumerate(self.runs):
            item: dict[str, Any] = {"k": r.k, "b": r.b, "sim_stable": r.stable, "sim_reason": r.reason}
            for n in names:
                v = self.verdicts[n][i]
                suffix = "" if n == names[0] else f"_{n}"
                item[f"theory_stable{suffix}"] = v.stable
                item[f"phase_margin_deg{suffix}"] = None if v.phase_margin_deg is None else round(v.phase_margin_deg, 3)
            grid.append(item)
        return {
            "identified": {
                "j": self.j,
                "ke": self.ke,
                "td": self.td,
                "primary": names[0],
                **{n: loop.as_json() for n, loop in self.loops.items()},
            },
            "grid": grid,
            "agreement": {
                **{n: self.agreement(n) for n in names},
                "with_guard_margin": {n: self.agreement(n, self.margin_deg) for n in names},
                "guard_margin_deg": self.margin_deg,
                "critical_k_ratio_geomean": {n: self.boundary_distance(n) for n in names},
                "critical_k": {n: self.critical(n, "k") for n in names},
                "critical_b": {n: self.critical(n, "b") for n in names},
            },
            "boundary": [{"omega": p.omega, "k": p.k, "b": p.b} for p in self.boundaries[names[0]]],
            "boundaries": {
                n: [{"omega": p.omega, "k": p.k, "b": p.b} for p in bd] for n, bd in self.boundaries.items()
            },
        }


def _critical(stable_at: Any, lo: float, hi: float) -> float | None:
    """Where ``stable_at`` turns from False (small values) to True in [lo, hi] (log bisection); None if
    stable at ``lo`` or unstable at ``hi``."""
    if stable_at(lo) or not stable_at(hi):
        return None
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        if stable_at(mid):
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi)


def run_sweep(
    config: TitanConfig,
    ks: tuple[float, ...] = DEFAULT_K,
    bs: tuple[float, ...] = DEFAULT_B,
    *,
    progress: Any = None,
) -> SweepResult:
    """Every (k, b) of the grid in the sim, both identified loops in theory (see the module doc)."""
    wall0 = time.perf_counter()
    loops = {loop.name: loop for loop in (identify_contact_loop(config), identify_free_loop(config))}
    j = float(config.control.impedance.mass[2])
    ke = float(config.sim.plate.stiffness)
    td = 1.0 / float(config.control.rate)
    runs = []
    for k in ks:
        for b in bs:
            run = run_point(config, k, b)
            runs.append(run)
            if progress is not None:
                progress(run)
    verdicts = {n: [classify_position(loop.model(ke, td), j, r.k, r.b) for r in runs] for n, loop in loops.items()}
    boundaries = {n: position_boundary(loop.model(ke, td), j, points=120) for n, loop in loops.items()}
    margin = float(config.control.stability.phase_margin_deg)
    return SweepResult(j, ke, td, loops, runs, verdicts, boundaries, margin, time.perf_counter() - wall0)


def plot_sweep(result: SweepResult, path: Any) -> None:
    """The computed boundaries in the (k, b) plane with the grid points as the sim found them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 7))
    styles = {"contact": ("C0", "-"), "free_space": ("C1", "--")}
    for name, bd in result.boundaries.items():
        color, line = styles.get(name, ("C2", ":"))
        loop = result.loops[name]
        label = f"boundary, {name} fit (k_m {loop.km:.3g}, b_m {loop.bm:.3g}, m_c {loop.mc:.3g})"
        ax.plot([p.k for p in bd], [p.b for p in bd], line, color=color, label=label)
    for stable, marker, color, label in ((True, "o", "green", "sim stable"), (False, "x", "red", "sim unstable")):
        pts = [r for r in result.runs if r.stable == stable]
        ax.scatter([r.k for r in pts], [r.b for r in pts], marker=marker, color=color, s=70, label=label, zorder=3)
    ks = [r.k for r in result.runs]
    bs = [r.b for r in result.runs]
    ax.set_xlim(min(ks) / 3, max(ks) * 3)
    ax.set_ylim(min(bs) / 3, max(bs) * 3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("target stiffness k on Z (N/m)")
    ax.set_ylabel("target damping b on Z (N s/m)")
    names = list(result.loops)
    agree = ", ".join(f"{n} {result.agreement(n):.0%}" for n in names)
    ax.set_title(
        f"Position-based stability on the plate (j = {result.j:g} kg, k_e = {result.ke:.3g} N/m, "
        f"T_d = {result.td:g} s)\nsim vs theory agreement: {agree}",
        fontsize=10,
    )
    ax.text(0.02, 0.02, "theory: unstable inside (towards small k, b)", transform=ax.transAxes, fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
