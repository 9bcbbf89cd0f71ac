"""The thesis's contact experiment on the simulated station (lockstep, over the virtual CAN bus)."""

from __future__ import annotations

import pytest

from titan_driver.apps.experiments.contact import ContactResult, run_contact
from titan_driver.config import load_config

RESOLUTION_LBF = 11.8 / 16  # the JR3's rated force resolution


@pytest.fixture(scope="module")
def position_runs() -> dict[bool, ContactResult]:
    cfg = load_config()
    return {est: run_contact(cfg, approach="position", estimate_stiffness=est, record=False) for est in (False, True)}


def test_json_has_exactly_the_issue_keys(position_runs: dict[bool, ContactResult]) -> None:
    assert tuple(position_runs[False].as_json()) == ContactResult.JSON_KEYS
    assert position_runs[False].as_json()["estimated_stiffness_lbf_per_in"] is None


def test_position_without_estimate_sits_at_fd_over_one_plus_alpha(position_runs: dict[bool, ContactResult]) -> None:
    r = position_runs[False]
    expected = 20.0 / 1.02
    assert r.steady_force_lbf == pytest.approx(expected, abs=0.2)
    assert r.contact_time_s == pytest.approx(15.0, abs=0.5)
    assert not r.lost_contact
    assert r.settle_time_s is not None and r.settle_time_s < 1.5
    assert abs(r.steady_force_lbf - 20.0) < 0.1 * r.fma_threshold_lbf


def test_position_with_estimate_reaches_fd_within_resolution(position_runs: dict[bool, ContactResult]) -> None:
    r = position_runs[True]
    assert r.steady_force_lbf == pytest.approx(20.0, abs=RESOLUTION_LBF)
    assert r.estimated_stiffness_lbf_per_in == pytest.approx(r.true_stiffness_lbf_per_in, rel=0.15)
    assert not r.lost_contact
    assert r.settle_time_s is not None and r.settle_time_s < 1.5


def test_free_motion_reads_no_force(position_runs: dict[bool, ContactResult]) -> None:
    # The tared JR3 in free space: noise and drift only, well under the 2 lbf error allowance.
    assert position_runs[False].free_motion_max_abs_force_lbf < 1.0


@pytest.fixture(scope="module")
def torque_runs() -> dict[bool, ContactResult]:
    cfg = load_config()
    return {est: run_contact(cfg, approach="torque", estimate_stiffness=est, record=False) for est in (False, True)}


def test_torque_without_estimate_sits_at_fd_over_one_plus_alpha(torque_runs: dict[bool, ContactResult]) -> None:
    r = torque_runs[False]
    assert r.frozen == ""
    assert r.steady_force_lbf == pytest.approx(20.0 / 1.02, abs=0.2)
    assert r.contact_time_s == pytest.approx(15.0, abs=0.5)
    assert not r.lost_contact
    assert r.settle_time_s is not None and r.settle_time_s < 1.5
    assert abs(r.steady_force_lbf - 20.0) < 0.1 * r.fma_threshold_lbf
    # a soft first touch: no FMA trip (its kept correction would lower the force), small cross-axis forces
    assert r.fma_trips == 0 and r.peak_force_lbf < 0.9 * r.fma_threshold_lbf
    assert r.cross_axis_max_abs_force_lbf < 2.0


def test_torque_with_estimate_reaches_fd_within_resolution(torque_runs: dict[bool, ContactResult]) -> None:
    r = torque_runs[True]
    assert r.steady_force_lbf == pytest.approx(20.0, abs=RESOLUTION_LBF)
    assert r.estimated_stiffness_lbf_per_in == pytest.approx(r.true_stiffness_lbf_per_in, rel=0.1)
    assert not r.lost_contact
    assert r.settle_time_s is not None and r.settle_time_s < 1.5
    assert r.fma_trips == 0
    assert r.cross_axis_max_abs_force_lbf < 2.0


def test_position_estimate_is_close_to_the_true_stiffness(position_runs: dict[bool, ContactResult]) -> None:
    r = position_runs[True]
    assert r.estimated_stiffness_lbf_per_in == pytest.approx(r.true_stiffness_lbf_per_in, rel=0.1)


def test_torque_without_node_velocity_frames_reaches_fd_within_resolution() -> None:
    """The bus budget's fix for 500 Hz (arm.velocity_divisor: 0): the driver differences positions instead."""
    cfg = load_config()
    cfg.arm.velocity_divisor = 0
    r = run_contact(cfg, approach="torque", estimate_stiffness=True, record=False)
    assert r.frozen == ""
    assert r.steady_force_lbf == pytest.approx(20.0, abs=RESOLUTION_LBF)
    assert not r.lost_contact
    assert r.settle_time_s is not None and r.settle_time_s < 1.5
    assert r.fma_trips == 0
    assert r.cross_axis_max_abs_force_lbf < 2.0
