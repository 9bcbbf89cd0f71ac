"""Tool calibration: turn the wrist through static poses, average the JR3 at each, fit the tool.

Used by ``titan calibrate tool``. The driver must be holding (HOLD mode); the routine drives it with joint
moves only (the tool must be in free space), and the caller supplies ``step``: one control cycle, on wall
time or in lockstep. A pose counts only when the move settled, the arm rested and the JR3 gave fresh,
unsaturated readings throughout its averaging window; fewer than six usable poses is an error.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import yaml

from titan_driver.control.driver import ArmDriver, Mode
from titan_driver.control.tool_load import MIN_POSES, ToolFit, fit_tool_load
from titan_driver.errors import CommandRejected, ConfigError

WRIST_POSES_DEG: tuple[tuple[float, float, float], ...] = (
    (-80.0, 0.0, 0.0),
    (-40.0, 0.0, 0.0),
    (0.0, 0.0, 0.0),
    (45.0, 0.0, 0.0),
    (80.0, 0.0, 0.0),
    (0.0, 0.0, 90.0),
    (0.0, 0.0, -90.0),
    (45.0, 0.0, 125.0),
    (45.0, 0.0, -125.0),
    (-40.0, 75.0, 125.0),
    (-40.0, -75.0, -125.0),
    (45.0, 60.0, -60.0),
    (-80.0, 0.0, 0.0),
)
"""(wrist_pitch, wrist_yaw, wrist_rotate) in deg: the tool from pointing down to near horizontal and turned
about its axis both ways, to pointing up, over the wrist's range (+-90, +-90, +-135 deg) with a margin; the first
pose again at the end, so that the fit separates drift from weight."""
SETTLE = 1.0
"""Seconds held after a move settled, before averaging (the tool's swing and the JR3 filter die out)."""
AVERAGE = 0.5
"""Seconds of JR3 readings averaged per pose."""
SPEED_FRACTION = 0.5
"""Fraction of each joint's max velocity for the moves between poses."""


@dataclass
class PoseSample:
    """One static pose: joint angles (rad), mean reading (N, N m, sensor frame), time (s)."""

    q: list[float]
    wrench: list[float]
    time: float
    usable: bool
    reason: str = ""


def wrist_targets(driver: ArmDriver, poses_deg: Sequence[Sequence[float]] = WRIST_POSES_DEG) -> list[np.ndarray]:
    """Joint targets: the present arm joints with each wrist pose, clipped into the limits (1 deg margin)."""
    q0 = np.array(driver.q_command, dtype=float)
    lo = driver.limits.lower + math.radians(1.0)
    hi = driver.limits.upper - math.radians(1.0)
    targets = []
    for pose in poses_deg:
        q = q0.copy()
        q[3:6] = np.radians(np.asarray(pose, dtype=float))
        targets.append(np.clip(q, lo, hi))
    return targets


def _run(step: Callable[[], None], driver: ArmDriver, seconds: float) -> None:
    for _ in range(max(1, round(seconds / driver.period))):
        step()


def collect_pose(driver: ArmDriver, step: Callable[[], None], target: np.ndarray) -> PoseSample:
    """Move to ``target``, settle, average the JR3 for AVERAGE s."""
    driver.move_joints(target, SPEED_FRACTION)
    limit = 4.0 * SETTLE + float(np.max(np.abs(target - driver.q_command) / (driver.max_joint_speed * SPEED_FRACTION)))
    waited = 0.0
    while (driver.joint_move is not None or not driver.at_rest) and waited < limit:
        step()
        waited += driver.period
        if driver.mode in (Mode.FAULT, Mode.FROZEN):
            raise CommandRejected(f"tool calibration stopped: the arm is {driver.mode.value}")
    _run(step, driver, SETTLE)
    readings, counters, fresh = [], set(), True
    for _ in range(max(1, round(AVERAGE / driver.period))):
        step()
        w = driver.jr3.wrench
        if w is None or driver.jr3.stale() or w.any_saturated:
            fresh = False
            continue
        if w.counter not in counters:
            counters.add(w.counter)
            readings.append((*w.force, *w.torque))
    q = driver.q.tolist()
    t = driver.clock.now()
    if not readings:
        return PoseSample(q, [0.0] * 6, t, False, "no JR3 readings")
    mean = np.mean(np.array(readings), axis=0).tolist()
    if not fresh:
        return PoseSample(q, mean, t, False, "JR3 stale or saturated")
    if not driver.at_rest:
        return PoseSample(q, mean, t, False, "the arm did not come to rest")
    return PoseSample(q, mean, t, True)


def calibrate_tool(
    driver: ArmDriver,
    step: Callable[[], None],
    poses_deg: Sequence[Sequence[float]] = WRIST_POSES_DEG,
    progress: Callable[[int, PoseSample], None] | None = None,
) -> tuple[ToolFit, list[PoseSample]]:
    """Visit the poses, fit mass, centre of mass and offsets (ConfigError with fewer than 6 usable poses)."""
    if driver.mode != Mode.HOLD:
        raise CommandRejected(f"tool calibration needs the arm holding (hold mode); it is {driver.mode.value}")
    start = np.array(driver.q_command, dtype=float)
    samples: list[PoseSample] = []
    try:
        for i, target in enumerate(wrist_targets(driver, poses_deg)):
            sample = collect_pose(driver, step, target)
            samples.append(sample)
            if progress is not None:
                progress(i, sample)
    finally:
        if driver.mode in (Mode.HOLD, Mode.JOINT):
            driver.move_joints(start, SPEED_FRACTION)
            while driver.joint_move is not None:
                step()
    usable = [s for s in samples if s.usable]
    if len(usable) < MIN_POSES:
        reasons = sorted({s.reason for s in samples if not s.usable})
        raise ConfigError(
            f"tool calibration: only {len(usable)} usable poses of {len(samples)} (needs {MIN_POSES})"
            + (f": {'; '.join(reasons)}" if reasons else "")
        )
    rotations = [driver.kinematics.forward(s.q).rotation for s in usable]
    fit = fit_tool_load(rotations, [s.wrench for s in usable], [s.time for s in usable])
    return fit, samples


def write_tool_section(path: str, fit: ToolFit) -> None:
    """Put ``arm.tool.mass`` / ``arm.tool.center_of_mass`` (with units) into the YAML file ``path``.

    Other keys of an existing file are kept; the file is a configuration overlay (``--config FILE``).
    """
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
    except FileNotFoundError:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a YAML mapping; will not overwrite it")
    arm = data.setdefault("arm", {})
    if not isinstance(arm, dict):
        raise ConfigError(f"{path}: 'arm' is not a mapping; will not overwrite it")
    tool = arm.setdefault("tool", {})
    tool["mass"] = f"{fit.mass:.4f} kg"
    tool["center_of_mass"] = [f"{v:.5f} m" for v in fit.center_of_mass]
    if fit.weight_matrix:
        tool["weight_matrix"] = [
            [f"{v:.5f} {'kg' if i < 3 else 'kg*m'}" for v in row] for i, row in enumerate(fit.weight_matrix)
        ]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f"# arm.tool from `titan calibrate tool`: {fit.poses} poses, residual {fit.residual_force:.2f} N\n")
        yaml.safe_dump(data, fh, sort_keys=False)
