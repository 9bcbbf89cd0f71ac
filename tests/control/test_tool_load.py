"""The tool's weight on the JR3: calibration against the simulator's truth, compensation over the wrist's range,
FMA with and without compensation, refusal of cartesian mode with a wrong tool, and bad input.

All on the in-process simulator in lockstep (deterministic, no timing)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from titan_driver.apps.station import Station
from titan_driver.apps.tool_calibration import calibrate_tool, collect_pose, wrist_targets, write_tool_section
from titan_driver.config import load_config
from titan_driver.config.models import TitanConfig
from titan_driver.control.driver import ArmDriver
from titan_driver.control.tool_load import ToolFit, ToolLoad, fit_tool_load
from titan_driver.errors import CommandRejected, ConfigError

LBF = 4.4482216152605
RESOLUTION = 11.8 / 16 * LBF  # the JR3's rated force resolution, N (11.8 ozf)
TOOL_A = (12.0, [0.02, 0.0, 0.15])  # 12 kg, CoM 0.15 m along the tool axis and 0.02 m off it
TOOL_B = (5.0, [-0.03, 0.04, 0.08])
SWEEP_DEG = [
    (p, y, r)
    for p in (-85.0, -40.0, 0.0, 45.0, 85.0)
    for y, r in ((0.0, 0.0), (80.0, 130.0), (-80.0, -130.0), (40.0, -60.0), (-40.0, 60.0))
]
"""(wrist_pitch, wrist_yaw, wrist_rotate), deg: the wrist's range (+-90, +-90, +-135) out to 5 deg of its ends."""


def _config(sim_tool: tuple[float, list[float]], arm_tool: ToolFit | tuple[float, list[float]] | None) -> TitanConfig:
    cfg = load_config()
    cfg.sim.tool.mass, cfg.sim.tool.center_of_mass = sim_tool[0], list(sim_tool[1])
    if isinstance(arm_tool, ToolFit):
        cfg.arm.tool.mass, cfg.arm.tool.center_of_mass = arm_tool.mass, list(arm_tool.center_of_mass)
        cfg.arm.tool.weight_matrix = [list(r) for r in arm_tool.weight_matrix]
    elif arm_tool is not None:
        cfg.arm.tool.mass, cfg.arm.tool.center_of_mass = arm_tool[0], list(arm_tool[1])
    return cfg


def _station(cfg: TitanConfig) -> Iterator[tuple[Station, ArmDriver]]:
    station = Station.create(cfg, in_process_sim=True, lockstep=True, zenoh=False)
    d = station.driver
    try:
        for _ in range(500):
            d.cycle()
            if d.mode.value == "hold" and d.tool_offset is not None:
                break
        assert d.mode.value == "hold" and d.tool_offset is not None, "the driver never came up holding and tared"
        yield station, d
    finally:
        station.close()


def _calibrate(tool: tuple[float, list[float]]) -> ToolFit:
    for _, d in _station(_config(tool, None)):
        fit, samples = calibrate_tool(d, d.cycle)
        assert all(s.usable for s in samples)
        return fit
    raise AssertionError("unreachable")


@pytest.fixture(scope="module")
def fit_a() -> ToolFit:
    return _calibrate(TOOL_A)


@pytest.mark.parametrize("tool", [TOOL_A, TOOL_B], ids=["12kg", "5kg"])
def test_calibration_finds_the_configured_tool(tool: tuple[float, list[float]], fit_a: ToolFit) -> None:
    fit = fit_a if tool is TOOL_A else _calibrate(tool)
    mass, com = tool
    com_error = float(np.linalg.norm(np.array(fit.center_of_mass) - com))
    print(
        f"tool {mass} kg at {com} m: fitted {fit.mass:.3f} kg ({100 * (fit.mass / mass - 1):+.2f} %), "
        f"CoM error {1000 * com_error:.2f} mm, residual {fit.residual_force:.2f} N (mass+CoM), "
        f"{fit.residual_force_matrix:.2f} N (weight matrix), {fit.poses} poses"
    )
    assert fit.mass == pytest.approx(mass, rel=0.02)
    assert com_error < 0.005
    assert fit.poses >= 6


def _sweep(d: ArmDriver) -> tuple[list[float], list[float]]:
    """|force| at rest over SWEEP_DEG, each after a tare at the start pose (the JR3 drifts about 0.1 N/s, so
    one tare for a 100 s sweep would measure the drift): (compensated, tare-only)."""
    home = np.array(d.q_command)
    compensated, tare_only = [], []
    for target in wrist_targets(d, SWEEP_DEG):
        s0 = collect_pose(d, d.cycle, home)
        d.tare()
        s = collect_pose(d, d.cycle, target)
        assert s0.usable and s.usable, s.reason
        raw = np.array(s.wrench)
        f = d.tool.compensate(raw, d.kinematics.forward(s.q).rotation, d.tool_offset)[:3]
        compensated.append(float(np.linalg.norm(f)))
        tare_only.append(float(np.linalg.norm((raw - np.array(s0.wrench))[:3])))
    return compensated, tare_only


def test_compensated_free_space_force_over_the_wrist_range(fit_a: ToolFit) -> None:
    for _, d in _station(_config(TOOL_A, fit_a)):
        compensated, tare_only = _sweep(d)
    print(
        f"free-space |F| over {len(SWEEP_DEG)} wrist poses, 12 kg tool: compensated max {max(compensated):.2f} N "
        f"(rms {math.sqrt(np.mean(np.square(compensated))):.2f} N), tare-only max {max(tare_only):.1f} N "
        f"(rms {math.sqrt(np.mean(np.square(tare_only))):.1f} N); limit 2 x {RESOLUTION:.2f} N"
    )
    assert max(compensated) < 2 * RESOLUTION
    assert max(tare_only) > 100.0  # the weight (118 N) swinging through the sensor frame


def _rotate_in_cartesian(d: ArmDriver, seconds: float) -> list[str]:
    """Pitch the tool at 9 deg/s about base -Y (tool from pointing down towards up) in cartesian mode with a
    20 lbf FMA on X, Y, Z."""
    for dof in ("X", "Y", "Z"):
        d.set_fma_threshold(dof, 20 * LBF)
    d.enter_cartesian()
    kinds = []
    n0 = len(d.events)
    for _ in range(round(seconds / d.period)):
        if d.mode.value == "cartesian":
            d.set_cartesian_rate([0.0, 0.0, 0.0, 0.0, -math.radians(9.0), 0.0])
        d.cycle()
    kinds = [e.kind for e in d.events[n0:]]
    return kinds


def test_wrist_rotation_trips_fma_with_tare_only_and_not_with_compensation(fit_a: ToolFit) -> None:
    for _, d in _station(_config(TOOL_A, None)):
        kinds = _rotate_in_cartesian(d, 9.0)
        trips_tare_only = kinds.count("fma_trip")
    for _, d in _station(_config(TOOL_A, fit_a)):
        kinds = _rotate_in_cartesian(d, 9.0)
        assert d.mode.value == "cartesian" and d.q[3] > 0.3  # the wrist turned about 80 deg, nothing froze
        trips_compensated = kinds.count("fma_trip")
        peak = float(np.max(np.abs(d.base_wrench[:3])))
    print(f"81 deg wrist pitch in cartesian mode: FMA trips tare-only {trips_tare_only}, compensated "
          f"{trips_compensated} (|F| at the end {peak:.1f} N)")  # fmt: skip
    assert trips_tare_only >= 1
    assert trips_compensated == 0


def test_cartesian_mode_refused_with_a_wrong_tool() -> None:
    for _, d in _station(_config(TOOL_A, (6.0, [0.0, 0.0, 0.15]))):  # half the mass configured
        q = np.array(d.q_command)
        q[3] += math.radians(60.0)
        d.move_joints(q)
        while d.joint_move is not None or not d.at_rest:
            d.cycle()
        with pytest.raises(CommandRejected, match=r"compensated force at rest is \d+\.\d N, more than 25\.0 N"):
            d.enter_cartesian()
        assert d.mode.value == "joint" and d.events[-1].kind == "cartesian_refused"
        d.tare()  # the operator tares at rest: the offsets absorb the error at this pose
        d.enter_cartesian()
        assert d.mode.value == "cartesian"


def test_tare_only_at_rest_and_outside_cartesian_mode() -> None:
    for _, d in _station(_config(TOOL_A, (12.0, [0.02, 0.0, 0.15]))):
        q = np.array(d.q_command)
        q[5] += math.radians(90.0)
        d.move_joints(q)
        for _ in range(5):
            d.cycle()
        with pytest.raises(CommandRejected, match="at rest"):
            d.tare()
        while d.joint_move is not None or not d.at_rest:
            d.cycle()
        d.tare()
        d.enter_cartesian()
        with pytest.raises(CommandRejected, match="leave cartesian mode"):
            d.tare()


# bad input ---------------------------------------------------------------------------------------


def test_negative_mass_and_a_centre_of_mass_that_is_not_a_length_are_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("arm: {tool: {mass: -2 kg}}\n")
    with pytest.raises(ConfigError, match=r"arm\.tool\.mass") as info:
        load_config([bad])
    assert "greater than or equal to 0" in str(info.value)
    bad.write_text("sim: {tool: {center_of_mass: [0 m, 0 m, 3 kg]}}\n")
    with pytest.raises(ConfigError, match=r"sim\.tool\.center_of_mass") as info:
        load_config([bad])
    assert "length" in str(info.value)
    with pytest.raises(ConfigError, match="mass must be"):
        ToolLoad(-1.0, [0.0, 0.0, 0.0])


def _synthetic(n: int, mass: float = 3.0, com: tuple[float, float, float] = (0.01, 0.02, 0.1)) -> tuple[list, list]:
    """n rotations about a tilted axis and the exact readings of the tool plus an offset."""
    tool = ToolLoad(mass, com)
    rots, wrenches = [], []
    for i in range(n):
        a, b = 2.0 * math.pi * i / n, 0.9 * math.sin(1.3 * i)
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        r = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]]) @ np.array(
            [[1.0, 0.0, 0.0], [0.0, cb, -sb], [0.0, sb, cb]]
        )
        rots.append(r)
        wrenches.append(tool.weight(r) + np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3]))
    return rots, wrenches


def test_fit_recovers_an_exact_tool_and_refuses_too_few_or_too_similar_poses() -> None:
    rots, wrenches = _synthetic(8)
    fit = fit_tool_load(rots, wrenches)
    assert fit.mass == pytest.approx(3.0, rel=1e-9)
    assert fit.center_of_mass == pytest.approx((0.01, 0.02, 0.1), abs=1e-9)
    assert fit.force_offset == pytest.approx((1.0, -2.0, 3.0), abs=1e-9)
    with pytest.raises(ConfigError, match="needs at least 6 usable static poses, got 5"):
        fit_tool_load(rots[:5], wrenches[:5])
    same = [rots[0]] * 8
    with pytest.raises(ConfigError, match="do not separate"):
        fit_tool_load(same, [wrenches[0]] * 8)


def test_calibration_with_fewer_than_six_usable_poses_is_one_clear_error() -> None:
    for _, d in _station(_config(TOOL_A, None)):
        with pytest.raises(ConfigError, match=r"only 4 usable poses of 4 \(needs 6\)|needs at least 6"):
            calibrate_tool(d, d.cycle, poses_deg=[(-75.0, 0.0, 0.0), (-30.0, 0.0, 0.0), (10.0, 0.0, 90.0),
                                                  (-75.0, 0.0, 0.0)])  # fmt: skip


def test_tool_section_is_written_with_units_and_read_back(tmp_path: Path, fit_a: ToolFit) -> None:
    path = tmp_path / "tool.yaml"
    path.write_text("control: {rate: 50 Hz}\n")
    write_tool_section(str(path), fit_a)
    text = path.read_text()
    assert " kg" in text and " m" in text and "rate: 50 Hz" in text
    cfg = load_config([path])
    assert cfg.arm.tool.mass == pytest.approx(fit_a.mass, abs=1e-4)
    assert cfg.arm.tool.center_of_mass == pytest.approx(list(fit_a.center_of_mass), abs=1e-5)
