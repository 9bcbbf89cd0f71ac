"""Every safety path of the driver, at driver level: lockstep, the shipped settings, setpoints read off the wire.

The simulator runs on python-can's virtual bus in this process; ``WireTap`` decodes what the driver sends
as a servo processor would (setpoints and the enable bit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jr3.protocol import Jr3Frames, Jr3State
from tests.control.driver_harness import Rig, kinds, rig
from titan_driver.config import load_config
from titan_driver.control.driver import Mode
from titan_driver.errors import CommandRejected, StabilityError
from titan_driver.protocol.ids import NMT_ID, Jr3Op
from titan_driver.protocol.nmt import NmtCommand, NodeState
from titan_driver.protocol.servo_frames import EmcyCode, ServoFrames
from titan_driver.units import INCH, LBF

RATE = 2 * INCH  # m/s: the shipped hand-controller limit along X, Y, Z


def down(speed: float = RATE) -> list[float]:
    return [0.0, 0.0, -speed, 0.0, 0.0, 0.0]


def plate_below(mm: float):
    """The shipped configuration with the plate ``mm`` below the ready tool point (0.478 m)."""
    cfg = load_config()
    cfg.sim.plate.point = [1.2, 0.0, 0.478 - mm * 1e-3]
    return cfg


def assert_hold_on_wire(r: Rig, q_expected: np.ndarray, enabled: bool) -> None:
    q, en = r.wire()
    np.testing.assert_allclose(q, q_expected, atol=2e-6)  # the setpoint encoding's resolution
    assert en == [enabled] * len(en), f"enable bits on the wire {en}, expected {enabled}"


# FMA ------------------------------------------------------------------------------------------------------


def test_fma_accommodate_trip_keeps_the_contact_force_at_the_threshold() -> None:
    with rig(plate_below(4.0)) as r:
        d = r.driver
        d.enter_cartesian()
        threshold = d.fma_state.threshold[2]
        assert threshold == pytest.approx(20 * LBF)
        forces = []
        for _ in range(100):  # 2 s at 2 in/s into the plate: 10 cm of commanded motion, about 6.9 kN unbounded
            d.set_cartesian_rate(down())
            d.cycle()
            forces.append(float(d.base_wrench[2]))
        trips = [e for e in d.events if e.kind == "fma_trip"]
        assert trips and trips[0].info["dof"] == "Z" and trips[0].info["action"] == "accommodate"
        assert d.mode == Mode.CARTESIAN
        late = np.abs(forces[-25:])
        assert late.max() < 1.25 * threshold, f"contact force {late.max():.1f} N against a {threshold:.1f} N threshold"
        assert late.min() > 0.75 * threshold  # still pressing: accommodation, not a release


def test_fma_freeze_trip_holds_the_virtual_trajectory_of_that_dof() -> None:
    cfg = plate_below(4.0)
    cfg.control.fma.actions = ["freeze"] * 6
    with rig(cfg) as r:
        d = r.driver
        d.enter_cartesian()
        ctl = d.cartesian_controller
        r.until(lambda d: "fma_trip" in kinds(d), 100, each=lambda d: d.set_cartesian_rate(down()))
        trip = next(e for e in d.events if e.kind == "fma_trip")
        assert trip.info["dof"] == "Z" and trip.info["action"] == "freeze"
        z_v = float(ctl.x_v[2])
        r.cycles(50, each=lambda d: d.set_cartesian_rate(down()))  # the operator keeps pushing for 1 s
        assert float(ctl.x_v[2]) == pytest.approx(z_v, abs=1e-9)
        assert bool(d.fma_state.frozen[2]) and d.mode == Mode.CARTESIAN
        # Held where it tripped: x_v led the arm by the servo lag at 2 in/s, so the force settles at 2.5-3.4 times
        # the threshold (measured); pushing on for 1 s without the freeze would have reached about 3.4 kN.
        assert abs(d.base_wrench[2]) < 5 * 20 * LBF


# JR3 in cartesian mode --------------------------------------------------------------------------------------


def test_jr3_stale_in_cartesian_mode_freezes_on_the_commanded_position() -> None:
    with rig() as r:
        d = r.driver
        d.enter_cartesian()
        r.cycles(10, each=lambda d: d.set_cartesian_rate(down()))
        r.sim.jr3.on_sync = lambda: None  # the sensor's data stops
        n = r.until(lambda d: d.mode == Mode.FROZEN, 20, each=lambda d: d.set_cartesian_rate(down()))
        assert n * d.period == pytest.approx(d.jr3.stale_timeout, abs=2 * d.period)
        assert "jr3_stale" in kinds(d)
        held = d.q_command.copy()
        with pytest.raises(CommandRejected, match="rates need cartesian mode; the arm is frozen"):
            d.set_cartesian_rate(down())
        r.cycles(10)
        assert_hold_on_wire(r, held, enabled=True)


def test_jr3_saturated_in_cartesian_mode_freezes() -> None:
    cfg = plate_below(2.0)
    cfg.jr3.force_full_scale = [150.0, 150.0, 150.0]  # a small sensor: the contact saturates it
    cfg.control.fma.thresholds = [0.0] * 6  # unsupervised, so that the force gets there
    with rig(cfg) as r:
        d = r.driver
        d.enter_cartesian()
        r.until(lambda d: d.mode == Mode.FROZEN, 100, each=lambda d: d.set_cartesian_rate(down(0.5 * INCH)))
        sat = next(e for e in d.events if e.kind == "jr3_saturated" and "reason" in e.info)
        assert sat.info["axes"] == ["Z"] and sat.info["reason"] == "JR3 saturated on Z"
        held = d.q_command.copy()
        r.cycles(20)
        assert_hold_on_wire(r, held, enabled=True)


def test_jr3_reboot_in_cartesian_mode_freezes_and_does_not_zero_the_sensor() -> None:
    with rig() as r:
        d = r.driver
        d.enter_cartesian()
        r.cycles(5)
        zero_id = Jr3Frames(d.config.jr3.node_id).id(Jr3Op.ZERO_OFFSETS)
        r.tap.frames.clear()

        def reboot() -> None:
            r.sim.after_sync = None
            r.sim.jr3.boot()

        r.sim.after_sync = reboot  # in the simulator's thread, as a power glitch of the board would
        r.until(lambda d: d.mode == Mode.FROZEN, 10)
        assert any(e.kind == "freeze" and e.info["reason"] == "JR3 rebooted in cartesian mode" for e in d.events)
        r.until(lambda d: d.jr3.ready, 100)
        r.cycles(5)
        r.wire()
        assert not [m for m in r.tap.frames if m.arbitration_id == zero_id], "the JR3 was zeroed after its reboot"
        assert d.events[-1].kind != "jr3_ready" or d.events[-1].info.get("zeroed") is False


# Cartesian IK ------------------------------------------------------------------------------------------------


def test_unreachable_cartesian_target_freezes_with_the_reason() -> None:
    with rig() as r:
        d = r.driver
        d.enter_cartesian()
        r.cycles(3)
        ctl = d.cartesian_controller
        before = d.q_command.copy()
        ctl.rate.trajectory.position[0] += 2.0  # a controller fault: x_v 2 m further out, beyond the 1.9 m reach
        d.cycle()
        assert d.mode == Mode.FROZEN
        ev = next(e for e in d.events if e.kind == "kinematics_error")
        assert "unreachable" in ev.info["reason"]
        assert_hold_on_wire(r, before, enabled=True)


def test_oversized_ik_joint_step_freezes_naming_the_joint() -> None:
    with rig() as r:
        d = r.driver
        d.enter_cartesian()
        r.cycles(3)
        before = d.q_command.copy()
        # 2 cm in one cycle (1 m/s): reachable, but elbow_pitch would step 1.0 deg where 30 deg/s allows 0.6 deg
        # (the old fixed 0.05 rad bound let it through)
        d.cartesian_controller.rate.trajectory.position[2] -= 0.02
        d.cycle()
        assert d.mode == Mode.FROZEN
        ev = next(e for e in d.events if e.kind == "kinematics_error")
        assert ev.info["joint"] == "elbow_pitch"
        assert "needs joint elbow_pitch to move 1.0" in ev.info["reason"] and "(limit 0.60 deg" in ev.info["reason"]
        assert_hold_on_wire(r, before, enabled=True)


def test_a_rate_at_the_limit_passes_the_step_bound_for_seconds() -> None:
    with rig() as r:
        d = r.driver
        d.enter_cartesian()
        previous, _ = r.wire()
        worst = 0.0
        for _ in range(100):
            d.set_cartesian_rate([RATE, 0.0, -RATE, 0.0, 0.0, math.radians(10)])
            d.cycle()
            q, _en = r.wire()
            worst = max(worst, float(np.max(np.abs(q - previous) / d.max_joint_step)))
            previous = q
        assert d.mode == Mode.CARTESIAN and d.setpoint_limited == 0
        assert 0.0 < worst < 0.5  # the shipped rates use under half the per-cycle bound


# heartbeat loss, recovery, release ----------------------------------------------------------------------------


def test_heartbeat_loss_faults_and_recovery_holds_the_valves_until_release() -> None:
    with rig() as r:
        d = r.driver
        commanded = d.q_command.copy()
        q_true = r.true_q()
        r.pause_sim()
        r.until(lambda d: d.mode == Mode.FAULT, 40)
        assert "heartbeat_lost" in kinds(d) and "servo node" in d.fault_reason and "no heartbeat" in d.fault_reason
        assert_hold_on_wire(r, commanded, enabled=False)
        for refused in (lambda: d.jog_joints(np.full(6, 0.01)), lambda: d.move_joints(commanded)):
            with pytest.raises(CommandRejected, match="the arm is fault"):
                refused()
        r.resume_sim()
        r.until(lambda d: d.mode != Mode.FAULT, 20)
        assert d.mode == Mode.FROZEN and "recovered" in kinds(d)
        r.cycles(100)  # 2 s: no motion by itself
        assert d.mode == Mode.FROZEN
        assert_hold_on_wire(r, commanded, enabled=False)
        assert np.abs(r.true_q() - q_true).max() < 1e-4
        with pytest.raises(CommandRejected, match="the arm is frozen"):
            d.jog_joints(np.full(6, 0.01))
        with pytest.raises(CommandRejected, match="rates need cartesian mode"):
            d.set_cartesian_rate(down())
        d.release()
        r.cycles(2)
        assert d.mode == Mode.HOLD
        assert_hold_on_wire(r, commanded, enabled=True)


def test_node_back_far_from_its_command_is_a_fault_and_release_needs_confirmation() -> None:
    with rig() as r:
        d = r.driver
        commanded = d.q_command.copy()
        r.pause_sim()
        r.until(lambda d: d.mode == Mode.FAULT, 40)
        moved = r.true_q()
        moved[3] += math.radians(5)  # wrist_pitch pushed 5 deg while the valves were closed
        r.sim.plant.reset(moved)
        r.resume_sim()
        r.until(lambda d: "node_far" in kinds(d), 20)
        far = next(e for e in d.events if e.kind == "node_far")
        assert far.info["joint"] == "wrist_pitch" and far.info["distance"] == pytest.approx(math.radians(5), abs=2e-3)
        assert f"servo node {far.info['node']}" in d.fault_reason and "wrist_pitch" in d.fault_reason
        r.cycles(50)
        assert d.mode == Mode.FAULT  # never recovers by itself
        assert_hold_on_wire(r, commanded, enabled=False)
        with pytest.raises(CommandRejected, match=r"wrist_pitch .* is 5\.0 deg from its commanded position .*confirm"):
            d.release()
        assert d.mode == Mode.FAULT
        d.release(confirm=True)
        r.cycles(100)
        assert d.mode == Mode.HOLD
        assert_hold_on_wire(r, commanded, enabled=True)  # driven back to the command, not to the measured
        assert abs(r.true_q()[3] - commanded[3]) < 2e-3


def test_node_state_other_than_operational_counts_as_loss() -> None:
    with rig() as r:
        d = r.driver
        commanded = d.q_command.copy()
        node = d.nodes[-1]
        r.tap.send(*ServoFrames(node.node_id, len(node.joint_indices)).heartbeat(int(NodeState.STOPPED)))
        d.cycle()
        assert d.mode == Mode.FAULT
        assert d.fault_reason == f"servo node {node.node_id} reported state stopped (not operational): counted as lost"
        assert_hold_on_wire(r, commanded, enabled=False)
        r.until(lambda d: d.mode != Mode.FAULT, 20)  # its genuine heartbeat: recovery, valves held
        assert d.mode == Mode.FROZEN
        r.cycles(5)
        assert_hold_on_wire(r, commanded, enabled=False)


def test_node_reboot_freezes_with_valves_held_and_release_needs_confirmation_when_far() -> None:
    with rig() as r:
        d = r.driver
        commanded = d.q_command.copy()
        node = d.nodes[0]
        r.tap.send(NMT_ID, bytes([int(NmtCommand.RESET_NODE), node.node_id]))  # a tool resets node 1
        r.until(lambda d: d.mode == Mode.FROZEN, 5)
        assert "node_boot" in kinds(d)
        r.until(lambda d: all(n.state == NodeState.OPERATIONAL for n in d.nodes), 20)  # restarted
        r.cycles(20)
        assert d.mode == Mode.FROZEN
        assert_hold_on_wire(r, commanded, enabled=False)
        moved = r.true_q()
        moved[node.joint_indices[0]] += math.radians(3)
        r.sim.plant.reset(moved)
        # A 3 deg jump in one period is faster than the joint can move: the E2E gate rejects it as implausible
        # until it counts the stream as lost (10 periods) and re-arms on 3 consistent frames at the new place.
        r.cycles(15)
        with pytest.raises(CommandRejected, match=r"is 3\.0 deg from its commanded position \(limit 2\.0 deg\)"):
            d.release()
        d.release(confirm=True)
        r.cycles(2)
        assert d.mode == Mode.HOLD
        assert_hold_on_wire(r, commanded, enabled=True)


def test_feedback_forger_during_a_fault_never_becomes_the_hold_position() -> None:
    """Valid frames 0.3 rad away, with the next counters, while the simulator is paused long enough for FAULT."""
    with rig() as r:
        d = r.driver
        commanded = d.q_command.copy()
        q_true = r.true_q()
        victim = r.sim.nodes[-1]
        forged = [float(commanded[i]) + 0.3 for i in victim.joint_indices]

        def forge() -> None:  # a third party answers SYNCs instead of the paused simulator: feedback, next counter
            r.tap.send(*victim.frames.position_feedback(forged, victim._next("position")))

        r.pause_sim(forge)
        r.until(lambda d: d.mode == Mode.FAULT, 60)
        r.cycles(20)
        assert np.abs(d.q[list(victim.joint_indices)] - np.array(forged)).max() < 1e-4  # the forgery got in
        assert_hold_on_wire(r, commanded, enabled=False)
        r.resume_sim()
        r.cycles(100)
        assert d.mode in (Mode.FROZEN, Mode.FAULT)
        assert_hold_on_wire(r, commanded, enabled=False)  # the pre-fault positions, valves held
        np.testing.assert_allclose(d.q_command, commanded, atol=1e-12)
        assert np.abs(r.true_q() - q_true).max() < 1e-3


# servo faults, rejected frames --------------------------------------------------------------------------------


def test_emcy_of_a_servo_processor_faults_with_its_reason() -> None:
    with rig() as r:
        d = r.driver
        commanded = d.q_command.copy()
        sim_node = r.sim.nodes[0]
        r.sim.network.send(*sim_node.frames.emergency(EmcyCode.PRESSURE_FAULT, 0x01, 1, 120.0))
        d.cycle()
        assert d.mode == Mode.FAULT
        assert d.fault_reason.startswith(f"servo node {sim_node.node_id}: EMCY pressure fault on joint 1")
        r.cycles(30)
        assert d.mode == Mode.FAULT  # latched: no recovery by itself
        assert_hold_on_wire(r, commanded, enabled=False)
        d.release()  # the operator clears it (the fault is gone)
        r.cycles(2)
        assert d.mode == Mode.HOLD
        assert_hold_on_wire(r, commanded, enabled=True)


def test_status_fault_bit_faults_and_latches_again_while_present() -> None:
    with rig() as r:
        d = r.driver
        r.sim.nodes[-1].fault = True
        r.until(lambda d: d.mode == Mode.FAULT, 15)  # STATUS every 10th SYNC
        assert d.fault_reason == f"servo node {d.nodes[-1].node_id}: STATUS fault bit set"
        d.release()
        r.until(lambda d: d.mode == Mode.FAULT, 15)  # still set: back in FAULT
        r.sim.nodes[-1].fault = False
        d.release()
        r.cycles(30)
        assert d.mode == Mode.HOLD


def test_frames_rejected_in_a_row_freeze_with_the_reason_and_are_counted() -> None:
    limit = load_config().control.rejected_frames_freeze
    with rig() as r:
        d = r.driver
        commanded = d.q_command.copy()
        victim = r.sim.nodes[-1]
        counted = d.status()["bus"]["rejected"]["counter"]
        victim._next = lambda frame: 5  # a babbling node: every frame repeats one counter
        r.until(lambda d: d.mode == Mode.FROZEN, 3 * limit)
        assert d.events[-1].kind == "freeze"
        reason = d.events[-1].info["reason"]
        assert f"servo node {victim.node_id}: {limit + 1} cyclic frames rejected in a row" in reason
        assert d.status()["bus"]["rejected"]["counter"] >= counted + limit + 1
        assert_hold_on_wire(r, commanded, enabled=True)


# joint moves and jogs ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.0, -0.5, 1.5, math.nan, math.inf, True, "1"])
def test_joint_move_speed_fraction_is_validated(fraction) -> None:
    with rig(settle=0) as r:
        d = r.driver
        with pytest.raises(CommandRejected, match=r"speed fraction must be a number in \(0, 1\]"):
            d.move_joints(d.q_command + 0.1, fraction)
        assert d.mode == Mode.HOLD and d.joint_move is None


def test_joint_move_at_full_speed_stays_within_the_per_cycle_bound_and_limits() -> None:
    with rig() as r:
        d = r.driver
        target = d.q_command.copy()
        target[0] += 0.2
        target[3] += 0.3
        with pytest.raises(CommandRejected, match=r"joint wrist_pitch: target -120\.00 deg is beyond its limits"):
            d.move_joints(np.array([*target[:3], math.radians(-120), *target[4:]]), 1.0)
        d.move_joints(target, 1.0)
        previous, _ = r.wire()
        steps = []
        for _ in range(60):
            d.cycle()
            q, _ = r.wire()
            steps.append(np.abs(q - previous))
            previous = q
        steps = np.array(steps)
        assert (steps <= d.max_joint_step + 2e-6).all()  # never beyond max_velocity x period (+ the encoding)
        assert np.max(steps / d.max_joint_step) > 0.95  # at full speed
        np.testing.assert_allclose(previous, target, atol=2e-6)
        assert d.setpoint_limited == 0


def test_jogs_beyond_the_limit_are_refused_and_a_jog_expires() -> None:
    with rig() as r:
        d = r.driver
        limit = d.config.control.joint_jog_limit
        rates = np.zeros(6)
        rates[2] = 1.01 * limit
        with pytest.raises(CommandRejected, match=r"joint jog elbow_pitch: .* exceeds the limit .* \(10\.0 deg/s"):
            d.jog_joints(rates)
        with pytest.raises(CommandRejected, match="6 finite numbers"):
            d.jog_joints([0.0, math.nan, 0, 0, 0, 0])
        rates[2] = limit
        start = d.q_command.copy()
        d.jog_joints(rates)
        r.cycles(50)  # 1 s, the jog expires after rate_expiry
        moved = d.q_command[2] - start[2]
        live = round(d.config.control.rate_expiry / d.period)  # cycles within the expiry (10 at 50 Hz)
        assert moved == pytest.approx(live * limit * d.period, abs=1e-9)
        q, _ = r.wire()
        assert q[2] == pytest.approx(d.q_command[2], abs=2e-6)


def test_the_final_guard_bounds_any_setpoint_and_refuses_nan() -> None:
    with rig() as r:
        d = r.driver
        d.move_joints(d.q_command + 0.01, 0.5)
        start = d.q_command.copy()
        d.joint_move.step = lambda dt: start + 0.3  # a faulty producer: 0.3 rad in one cycle
        r.cycles(3)
        q, _en = r.wire()
        expected = np.minimum(3 * d.max_joint_step, 0.3)  # wrist_rotate (330 deg/s) gets there in 3 cycles
        np.testing.assert_allclose(np.abs(q - start), expected, rtol=1e-5, atol=2e-6)
        assert d.setpoint_limited == 3 and "setpoint_limited" in kinds(d)
        held = q.copy()
        d.joint_move.step = lambda dt: np.full(6, math.nan)
        d.cycle()
        assert d.mode == Mode.FAULT and "cycle_error" in kinds(d) and "not 6 finite angles" in d.fault_reason
        assert_hold_on_wire(r, held, enabled=False)


def test_an_exception_in_a_cycle_holds_with_valves_closed_and_faults() -> None:
    with rig() as r:
        d = r.driver
        d.enter_cartesian()
        r.cycles(3, each=lambda d: d.set_cartesian_rate(down()))
        sent, _ = r.wire()

        def broken(driver) -> None:
            raise RuntimeError("controller bug")

        d.cartesian_controller.cycle = broken
        d.cycle()  # does not raise
        assert d.mode == Mode.FAULT
        assert d.fault_reason == "exception in the control cycle: RuntimeError('controller bug')"
        assert d.events[-2].kind == "cycle_error"
        assert_hold_on_wire(r, sent, enabled=False)
        r.cycles(20)
        assert d.mode == Mode.FAULT  # not a lost node: no recovery by itself
        d.release()
        r.cycles(2)
        assert d.mode == Mode.HOLD
        assert_hold_on_wire(r, sent, enabled=True)


# modes, approaches, operator limits ------------------------------------------------------------------------------


def test_unknown_mode_and_approach_are_refused_and_the_guard_checks_a_switch() -> None:
    cfg = load_config()
    assert cfg.control.torque_impedance is not None
    damping = list(cfg.control.torque_impedance.damping)
    stiffness = list(cfg.control.torque_impedance.stiffness)
    damping[2], stiffness[2] = 100.0, 5000.0  # outside the boundary: only the switch to torque checks it
    cfg.control.torque_impedance.damping = damping
    cfg.control.torque_impedance.stiffness = stiffness
    with rig(cfg) as r:
        d = r.driver
        with pytest.raises(CommandRejected, match="unknown mode 'warp'; modes: joint, cartesian"):
            d.request_mode("warp")
        with pytest.raises(CommandRejected, match="approach 'magnetic' must be 'position' or 'torque'"):
            d.enter_cartesian("magnetic")
        with pytest.raises(StabilityError, match="DOF Z"):
            d.enter_cartesian("torque")
        assert d.mode == Mode.HOLD and d.cartesian_controller.approach == "position"
        d.request_mode("cartesian")
        assert d.mode == Mode.CARTESIAN and d.cartesian_controller.approach == "position"


def test_fma_threshold_beyond_the_operator_limit_is_refused() -> None:
    with rig(settle=0) as r:
        d = r.driver
        with pytest.raises(CommandRejected, match=r"DOF Z: 17792 N exceeds the operator limit 222\.411 N"):
            d.set_fma_threshold("Z", 17792.0)
        with pytest.raises(CommandRejected, match=r"DOF roll: 60 N m exceeds the operator limit 50 N m"):
            d.set_fma_threshold("roll", 60.0)
        d.set_fma_threshold("Z", 40 * LBF)
        assert d.fma_state.threshold[2] == pytest.approx(40 * LBF)


def test_torques_are_clipped_to_max_torque_and_nan_torque_faults() -> None:
    cfg = load_config()
    cfg.control.approach = "torque"
    with rig(cfg) as r:
        d = r.driver
        d.enter_cartesian()
        r.cycles(3)
        ctl = d.cartesian_controller.torque
        real_step = ctl.step

        def huge(*args):
            cmd = real_step(*args)
            cmd.torque[:] = 1e6  # a faulty law
            return cmd

        ctl.step = huge
        d.cycle()
        sent, en = r.wire()  # in torque mode the servo processors' setpoints are the torques
        np.testing.assert_allclose(sent, d.max_torque, rtol=1e-3)
        assert d.torque_limited == 1 and en == [True] * len(en)

        def nan(*args):
            cmd = real_step(*args)
            cmd.torque[1] = math.nan
            return cmd

        ctl.step = nan
        d.cycle()
        assert d.mode == Mode.FAULT and "not 6 finite values" in d.fault_reason
        # The hold with valves closed went out instead. (The servo processor's gate drops the first position
        # frame after torque frames: the client's one command counter jumped on that ID. Next cycle's passes.)
        d.cycle()
        sent, en = r.wire()
        assert en == [False] * len(en) and np.isfinite(sent).all()


def test_a_failing_cycle_hook_of_the_loop_faults_with_valves_closed() -> None:
    with rig() as r:
        d = r.driver
        held = d.q_command.copy()

        def hook(driver) -> None:
            raise KeyError("telemetry bug")

        d.run(duration=0.1, on_cycle=hook)  # returns: the loop survives its hook
        assert d.mode == Mode.FAULT and "KeyError('telemetry bug')" in d.fault_reason
        assert_hold_on_wire(r, held, enabled=False)


def test_status_counts_rejected_frames_by_check() -> None:
    with rig() as r:
        d = r.driver
        node = r.sim.nodes[0]
        before = d.status()["bus"]["rejected"]
        taken = d.status()["bus"]["frames_received"]
        assert set(before) == {"crc", "counter", "implausible", "suspicious"}
        stale = node.frames.position_feedback([0.0] * len(node.joint_indices), 0)  # an old counter
        for _ in range(3):
            r.tap.send(*stale)
            d.cycle()
        after = d.status()["bus"]["rejected"]
        assert after["counter"] - before["counter"] >= 2  # (one may happen to be the next counter)
        # rejected frames are frames taken off the bus too: the floods' settle waits on this count
        assert d.status()["bus"]["frames_received"] >= taken + 3 + 3 * len(d.nodes)
        assert d.status()["bus"]["rejected_in_a_row"][str(node.node_id)] == 0  # genuine frames in between
        assert d.mode == Mode.HOLD


def test_a_garbled_jr3_full_scale_acknowledge_freezes_and_only_the_operators_release_moves_again() -> None:
    """Garbage on the JR3's unprotected acknowledge ID during its handshake (seen in the HIL flood): the wrong
    full scales freeze the arm; once the board has answered with the configured ones, the fault is cleared, the
    arm stays FROZEN, and the operator's release holds (it used to be frozen again at once, forever)."""
    with rig() as r:
        d = r.driver
        board = r.sim.jr3
        answer = board.on_command
        forged: list[bool] = []

        def garbled_first(can_id: int, data: bytes, now: float) -> None:
            if can_id == board.frames.id(Jr3Op.GET_MOMENT_SCALES) and not forged:
                forged.append(True)
                r.tap.send(*board.frames.ack(Jr3State.READY, (4448, 4448, 17793)))  # before the board's answer
            answer(can_id, data, now)

        board.on_command = garbled_first  # type: ignore[method-assign]

        def reboot() -> None:
            r.sim.after_sync = None
            board.boot()

        r.sim.after_sync = reboot  # the board restarts its handshake (as a boot-up frame on the bus would)
        r.until(lambda d: d.mode == Mode.FROZEN, 50)
        assert forged and "JR3 moment full scales 444.8, 444.8, 1779.3 N m differ" in d.events[-1].info["reason"]
        r.until(lambda d: d.jr3.ready and d.jr3.fault_reason is None, 100)
        assert "jr3_fault_cleared" in kinds(d)
        r.cycles(10)
        assert d.mode == Mode.FROZEN  # cleared, but nothing moves until the operator says so
        d.release()
        r.cycles(20)
        assert d.mode == Mode.HOLD
        assert_hold_on_wire(r, d.q_command, enabled=True)


def test_a_loop_that_did_not_run_past_the_command_timeout_says_so_and_the_servo_fault_names_it() -> None:
    # Seen on this VM (realtime benchmark, 2026-12-25 14:39): the hypervisor did not run the loop's CPU for 100 ms,
    # the servo processors held on their command timeout and the driver went to FAULT with only "EMCY command
    # timeout" to go by. Here the driver's clock jumps 120 ms while the simulated servo processors go on.
    with rig() as r:
        d = r.driver
        r.cycles(20)
        assert "loop_stalled" not in kinds(d) and d.loop_stalls == 0  # periods of 20 ms: far below the limit
        ticks = round(0.12 / d.period)
        for _ in range(ticks):
            d.clock.tick()
        r.sim.advance(ticks * d.period)  # the servo processors' own time: their command timeout runs out
        r.until(lambda d: d.mode == Mode.FAULT, 5)
        stall = next(e for e in d.events if e.kind == "loop_stalled")
        assert stall.info["silent_for"] == pytest.approx(0.12, abs=1e-9)
        assert stall.info["command_timeout"] == pytest.approx(0.1)
        assert "did not run for 120.0 ms" in stall.info["reason"]
        assert d.loop_stalls == 1 and d.status()["loop"]["loop_stalls"] == 1
        assert d.fault_reason.startswith(f"servo node {d.nodes[0].node_id}: EMCY command timeout")
        assert d.fault_reason.endswith("(after the control loop did not run for 120.0 ms)")
        _, enabled = r.wire()
        assert not any(enabled)  # the hold with valves closed, as for any servo fault
        r.cycles(60)  # the loop runs again: no second stall, and a later fault would not name this one
        assert d.loop_stalls == 1
        assert d._stall_note() == ""


def test_a_gap_below_half_the_command_timeout_is_no_stall() -> None:
    with rig() as r:
        d = r.driver
        for _ in range(2):  # 40 ms at 50 Hz
            d.clock.tick()
        r.sim.advance(2 * d.period)
        r.cycles(10)
        assert d.loop_stalls == 0 and "loop_stalled" not in kinds(d)
        assert d.mode == Mode.HOLD
