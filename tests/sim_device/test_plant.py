"""The whole arm: hold drift, position and torque steps, pressures, contact, limits, speed, model fit."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sim_device.environment import DEFAULT_STIFFNESS, PlateParams
from sim_device.joint_servo import ServoMode
from sim_device.plant import (
    ArmPlant,
    JointCommands,
    PlantConfig,
    cartesian_joint_step,
    cartesian_mass,
    cartesian_step_response,
    identify_cartesian_loop,
    second_order_step,
)
from titan_driver.arm import JOINT_NAMES, READY_Q, TitanKinematics
from titan_driver.errors import ConfigError

FREE = PlantConfig(plate=PlateParams(enabled=False))
Z_READY = TitanKinematics().forward(READY_Q).position[2]


def _plate_below(gap: float = 0.002) -> PlateParams:
    return PlateParams(point=(1.2, 0.0, Z_READY - gap))


def test_hold_drift_of_a_gravity_loaded_shoulder_is_the_leakage_bound():
    # Design bound: with the valves closed, the joint sinks only by cross-port leakage,
    # w = C_l * (tau_g / D) / D. With a 100 kg payload at READY_Q (shoulder load about 1.4 kN m)
    # that is about 0.06 mrad in 5 s; we assert < 0.5 mrad, and that it is the leakage that does it.
    plant = ArmPlant(PlantConfig(plate=PlateParams(enabled=False), payload_mass=100.0))
    q0 = plant.q.copy()
    tau_g = plant.gravity_torque[1]
    hyd = plant.config.hydraulics[1]
    predicted = hyd.leakage * tau_g / hyd.displacement**2 * 5.0
    plant.advance(5.0, JointCommands.hold())
    drift = q0[1] - plant.q[1]
    print(f"\nshoulder hold drift over 5 s: {drift * 1e3:.4f} mrad (leakage prediction {predicted * 1e3:.4f})")
    assert tau_g > 1000.0
    assert 0.0 < drift < 0.5e-3
    assert drift == pytest.approx(predicted, rel=0.2)
    assert np.all(np.abs(plant.w) < 1e-4)


def test_hold_without_leakage_does_not_move():
    import dataclasses

    from sim_device.hydraulics import titan_hydraulic_params

    tight = tuple(dataclasses.replace(p, leakage=0.0) for p in titan_hydraulic_params())
    plant = ArmPlant(PlantConfig(plate=PlateParams(enabled=False), hydraulics=tight, payload_mass=100.0))
    q0 = plant.q.copy()
    plant.advance(2.0, JointCommands.hold())
    assert np.abs(plant.q - q0).max() < 1e-6


@pytest.mark.parametrize("step", [0.02, 0.002])
@pytest.mark.parametrize("joint", range(6), ids=JOINT_NAMES)
def test_position_step_is_well_damped_on_every_joint(joint, step):
    plant = ArmPlant(FREE)
    q0 = plant.q.copy()
    target = q0.copy()
    target[joint] += step
    cmd = JointCommands.position(target)
    y = np.empty(800)
    for i in range(800):
        plant.advance(plant.inner_dt, cmd)
        y[i] = (plant.q[joint] - q0[joint]) / step
    overshoot = y.max() - 1.0
    t90 = (np.argmax(y > 0.9) + 1) * plant.inner_dt
    assert overshoot < 0.10
    assert t90 < 0.25
    assert np.all(np.abs(y[600:] - 1.0) < 0.02)  # settled within 2 % by 0.6 s
    assert np.abs(np.delete(plant.q - target, joint)).max() < 1e-4  # the others held


def test_torque_mode_follows_a_step_on_the_shoulder():
    plant = ArmPlant(FREE)
    q0 = plant.q.copy()
    plant.advance(0.05, JointCommands.position(q0))
    tau0 = plant.actuator_torque[1]
    mode = np.full(6, ServoMode.POSITION)
    mode[1] = ServoMode.TORQUE
    setpoint = q0.copy()
    setpoint[1] = tau0 + 100.0
    cmd = JointCommands(mode, setpoint)
    y = np.empty(150)
    for i in range(150):
        plant.advance(plant.inner_dt, cmd)
        y[i] = (plant.actuator_torque[1] - tau0) / 100.0
    t90 = (np.argmax(y > 0.9) + 1) * plant.inner_dt
    print(f"\nshoulder torque step (joint moving): 90 % in {t90 * 1e3:.0f} ms")
    assert t90 < 0.05
    assert np.all(np.abs(y[60:] - 1.0) < 0.1)
    assert plant.q[1] > q0[1] + 1e-3  # net torque above gravity: the shoulder rises


def test_torque_mode_presses_the_plate_with_the_commanded_force():
    # The torque-based scheme's use of the inner loop: tau = G(q) + J^T F on the three pitch
    # joints (waist and wrist yaw/rotate held in position), F = 20 lbf down, updated at 50 Hz.
    plant = ArmPlant(PlantConfig(plate=_plate_below(0.0005)))
    q_hold = np.array(READY_Q)
    mode = np.full(6, ServoMode.POSITION)
    pitch = [1, 2, 3]
    mode[pitch] = ServoMode.TORQUE
    push = np.array([0.0, 0.0, -89.0, 0.0, 0.0, 0.0])
    for _ in range(100):
        tau = plant.gravity_torque + plant.kinematics.jacobian(plant.q).T @ push - 50.0 * plant.w
        setpoint = q_hold.copy()
        setpoint[pitch] = tau[pitch]
        plant.advance(0.02, JointCommands(mode, setpoint))
    assert plant.contact.force[2] == pytest.approx(89.0, rel=0.01)
    assert plant.penetration == pytest.approx(89.0 / DEFAULT_STIFFNESS, rel=0.01)
    assert np.abs(plant.w).max() < 1e-4


def test_pressures_stay_in_range_during_violent_motion():
    plant = ArmPlant(FREE)
    lo, hi = np.inf, -np.inf
    p_max = np.array([p.supply_pressure + p.pressure_margin for p in plant.config.hydraulics])
    for k in range(8):
        cmd = JointCommands.position(np.array(READY_Q) + (0.4 if k % 2 else -0.4))
        for _ in range(150):
            plant.advance(plant.inner_dt, cmd)
            p = plant.pressures
            lo, hi = min(lo, p.min()), max(hi, (p - p_max).max())
    assert lo >= 0.0
    assert hi <= 0.0
    assert lo < 5e5  # it did get violent: some chamber near tank pressure


def test_pressing_on_the_plate_in_position_mode_gives_k_times_penetration():
    plant = ArmPlant(PlantConfig(plate=_plate_below(0.002)))
    q_c = cartesian_joint_step(plant.kinematics, np.array(READY_Q), 2, -0.002 - 1e-4)
    plant.advance(3.0, JointCommands.position(q_c))
    c = plant.contact
    depth = -(plant.tool_pose().position[2] - (Z_READY - 0.002))
    print(f"\ncontact: penetration {c.penetration * 1e6:.1f} um, Fz {c.force[2]:.1f} N")
    assert c.penetration == pytest.approx(depth, rel=1e-3, abs=1e-8)
    assert c.penetration > 5e-5
    assert c.force[2] == pytest.approx(DEFAULT_STIFFNESS * c.penetration, rel=0.01)
    assert abs(c.force[0]) < 1e-3 * c.force[2] and abs(c.force[1]) < 1e-3 * c.force[2]
    # Tool pointing down: the push up the base z is -z in tool axes.
    wt = plant.contact_wrench_tool
    assert wt[2] == pytest.approx(-c.force[2], rel=1e-6)
    assert plant.sensor_wrench() == pytest.approx(wt)
    assert np.all(np.abs(plant.valve_command) < 0.01) and np.all(np.abs(plant.spool_position) < 0.01)


def test_sensor_wrench_moves_the_moment_to_the_sensing_point():
    offset = (0.05, 0.0, -0.1)  # sensor 10 cm up the approach axis, 5 cm off it (tool axes)
    plant = ArmPlant(PlantConfig(plate=_plate_below(0.001), sensor_offset=offset))
    q_c = cartesian_joint_step(plant.kinematics, np.array(READY_Q), 2, -0.00105)
    plant.advance(0.5, JointCommands.position(q_c))
    wt = plant.contact_wrench_tool
    ws = plant.sensor_wrench()
    assert wt[2] < -10.0
    assert ws[:3] == pytest.approx(wt[:3])
    assert ws[3:] == pytest.approx(np.cross(-np.array(offset), wt[:3]), abs=1e-9)
    assert ws[4] == pytest.approx(-0.05 * -wt[2], rel=1e-3)


def test_plate_only_pushes_when_the_arm_lifts_off():
    plant = ArmPlant(PlantConfig(plate=_plate_below(0.001)))
    down = cartesian_joint_step(plant.kinematics, np.array(READY_Q), 2, -0.0012)
    plant.advance(1.0, JointCommands.position(down))
    assert plant.contact.normal_force > 0.0
    up = cartesian_joint_step(plant.kinematics, np.array(READY_Q), 2, 0.005)
    forces = []
    for _ in range(100):
        plant.advance(0.01, JointCommands.position(up))
        forces.append(plant.contact_wrench_base[2])
    assert min(forces) >= 0.0
    assert forces[-1] == 0.0 and plant.penetration < 0.0


def test_end_stop_holds_a_joint_at_its_limit():
    plant = ArmPlant(FREE)
    target = np.array(READY_Q)
    target[4] = np.radians(120.0)  # wrist yaw limit is 90 deg
    plant.advance(3.0, JointCommands.position(target))
    upper = plant.config.limits.upper[4]
    assert plant.q[4] > upper
    assert plant.q[4] - upper < np.radians(1.0)  # stall torque on a 50 Hz stop: about 0.5 deg
    assert abs(plant.w[4]) < 1e-3


def test_default_step_agrees_with_finer_substeps_and_model_updates():
    # The integration choice (one sub-step per 1 kHz inner step, H^-1 and G every 5 steps) against
    # 8 sub-steps with the model refreshed every step: free motion and a press on the plate.
    results = []
    for substeps, every in ((1, 5), (8, 1)):
        plant = ArmPlant(PlantConfig(plate=_plate_below(0.001), substeps=substeps, model_update_every=every))
        plant.advance(0.3, JointCommands.position(np.array(READY_Q) + 0.03))
        q_free = plant.q.copy()
        plant.reset(np.array(READY_Q))
        plant.advance(0.5, JointCommands.position(cartesian_joint_step(plant.kinematics, plant.q, 2, -0.0011)))
        results.append((q_free, plant.contact.normal_force))
    (q1, f1), (q8, f8) = results
    assert np.abs(q1 - q8).max() < 0.01 * 0.03  # within 1 % of the 0.03 rad step, mid-motion
    assert f8 > 20.0
    assert f1 == pytest.approx(f8, rel=0.03)


def test_deterministic_per_seed():
    cfg = PlantConfig(plate=PlateParams(enabled=False), joint_sensor_noise=1e-5)
    runs = []
    for seed in (1, 1, 2):
        plant = ArmPlant(cfg, seed=seed)
        target = np.array(READY_Q) + 0.01
        plant.advance(0.3, JointCommands.position(target))
        runs.append(plant.q.copy())
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_advance_carries_the_remainder_of_an_inner_step():
    plant = ArmPlant(FREE)
    assert plant.advance(0.0004) == 0
    assert plant.advance(0.0004) == 0
    assert plant.advance(0.0004) == 1
    assert plant.advance(0.02) == 20
    assert plant.time == pytest.approx(0.021)


def test_bad_commands_and_config_are_named():
    with pytest.raises(ConfigError, match="mode"):
        JointCommands(np.full(6, 7), np.zeros(6))
    with pytest.raises(ConfigError, match="6 entries"):
        JointCommands(np.full(6, 1), np.zeros(5))
    with pytest.raises(ConfigError, match="substeps"):
        PlantConfig(substeps=0)
    with pytest.raises(ConfigError, match="duration"):
        ArmPlant(FREE).advance(-1.0)


def test_lockstep_speed_with_contact():
    plant = ArmPlant(PlantConfig(plate=_plate_below(0.001)))
    cmd = JointCommands.position(cartesian_joint_step(plant.kinematics, np.array(READY_Q), 2, -0.00105))
    plant.advance(0.5, cmd)
    assert plant.contact.normal_force > 0.0
    start = time.perf_counter()
    plant.advance(1.0, cmd)  # one call: how a period of SYNC-driven lockstep runs, in bulk
    wall_bulk = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(50):  # 50 Hz lockstep: one advance per control period
        plant.advance(0.02, cmd)
    wall_50 = time.perf_counter() - start
    print(
        f"\nlockstep speed, full plant in contact: {1.0 / wall_bulk:.1f}x real time (bulk), "
        f"{1.0 / wall_50:.1f}x (50 Hz periods)"
    )
    assert plant.contact.normal_force > 0.0


def test_identified_cartesian_z_loop_at_ready():
    km, bm, mc = identify_cartesian_loop(axis=2, step=1e-3)
    print(
        f"\nidentified Cartesian Z joint loop at READY_Q: k_m = {km:.4g} N/m, b_m = {bm:.4g} N s/m, "
        f"m_c = {mc:.4g} kg (wn = {np.sqrt(km / mc):.2f} rad/s, zeta = {bm / (2 * np.sqrt(km * mc)):.3f})"
    )
    plant = ArmPlant(FREE)
    assert mc == pytest.approx(cartesian_mass(plant, 2), rel=1e-6)
    assert 5.0 < mc < 100.0
    # The fitted model reproduces the measured step (that is what "identified" means here).
    t, y = cartesian_step_response(ArmPlant(FREE), 2, 1e-3, 1.0)
    model = second_order_step(t, np.sqrt(km / mc), bm / (2 * np.sqrt(km * mc)))
    assert np.sqrt(np.mean((model - y) ** 2)) < 0.03
    assert y[-1] == pytest.approx(1.0, abs=0.02)


def test_the_float_sub_steps_give_the_vectorised_model_to_the_bit():
    """_substeps (floats, products in numpy) and _substeps_vectorised from the same states: in free space, pressing
    the plate and driven beyond an end stop, the same q and w to the bit."""
    rng = np.random.default_rng(11)
    lower = np.array(PlantConfig().limits.lower)
    seen = {"contact": 0, "stop": 0}
    for trial in range(30):
        fast, reference = (ArmPlant(PlantConfig(plate=_plate_below(0.002))) for _ in range(2))
        q = np.array(READY_Q) + rng.normal(0.0, 0.02, 6)
        if trial % 3 == 2:
            q[0] = lower[0] - 0.01  # 10 mrad beyond the base joint's stop
        w = rng.normal(0.0, 0.05, 6)
        for plant in (fast, reference):
            plant.q, plant.w = q.copy(), w.copy()
            plant._refresh_model()
            plant._refresh_pose()
        for _ in range(20):
            u = rng.uniform(-0.3, 0.3, 6)
            fast._substeps(u)
            reference._substeps_vectorised(u)
            assert fast.q.tolist() == reference.q.tolist(), trial
            assert fast.w.tolist() == reference.w.tolist(), trial
            assert fast.hydraulics.p.tolist() == reference.hydraulics.p.tolist(), trial
            seen["contact"] += fast.contact.normal_force > 0.0
            seen["stop"] += bool(fast.q[0] < lower[0])
    assert seen["contact"] > 0 and seen["stop"] > 0, seen  # both branches were exercised
