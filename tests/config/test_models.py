"""The rules of each section: units per field, ranges, the node-to-joint map, joint limits, node IDs."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from titan_driver.config import DEFAULT_CONFIG_DIR, load_config
from titan_driver.config.models import JOINT_NAMES, BusConfig, JointConfig, Jr3Config
from titan_driver.errors import ConfigError

LBF = 4.4482216152605
INCH = 0.0254
NODES = "\n".join(
    [
        "arm:",
        "  nodes:",
        "    - {{node_id: {a}, joints: [{ja}]}}",
        "    - {{node_id: {b}, joints: [{jb}]}}",
        "    - {{node_id: {c}, joints: [{jc}]}}",
    ]
)


def overlay(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "overlay.yaml"
    path.write_text(text)
    return path


def problems(tmp_path: Path, text: str) -> list[str]:
    path = overlay(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config([path])
    lines = str(info.value).splitlines()
    assert lines[0] == "invalid configuration:"
    return [line.strip() for line in lines[1:]]


def nodes(
    tmp_path: Path, ja: str, jb: str, jc: str = "wrist_yaw, wrist_rotate", a: int = 1, b: int = 2, c: int = 3
) -> list[str]:
    return problems(tmp_path, NODES.format(a=a, b=b, c=c, ja=ja, jb=jb, jc=jc))


# units per field ---------------------------------------------------------------------------------
def test_values_with_units_are_stored_in_si(tmp_path: Path) -> None:
    path = overlay(
        tmp_path,
        "experiment:\n  desired_force: 5 lbf\n  approach_speed: 1 in/s\n"
        "jr3:\n  stale_timeout: 40 ms\n  filter_cutoff: 0.1 kHz\n"
        "sim:\n  plate:\n    point: [40 in, 0 in, 10 in]\n    stiffness: 1.0e4 lbf/in\n",
    )
    config = load_config([path])
    assert config.experiment.desired_force == pytest.approx(5 * LBF)
    assert config.experiment.approach_speed == pytest.approx(INCH)
    assert config.jr3.stale_timeout == pytest.approx(0.040)
    assert config.jr3.filter_cutoff == pytest.approx(100.0)
    assert config.sim.plate.point == pytest.approx([40 * INCH, 0.0, 10 * INCH])
    assert config.sim.plate.stiffness == pytest.approx(1.0e4 * LBF / INCH)


def test_bare_numbers_are_taken_as_si(tmp_path: Path) -> None:
    path = overlay(
        tmp_path, "experiment:\n  desired_force: 50\n  approach_speed: 0.01\narm:\n  command_timeout: 0.05\n"
    )
    config = load_config([path])
    assert config.experiment.desired_force == 50.0
    assert config.experiment.approach_speed == 0.01
    assert config.arm.command_timeout == 0.05


def test_wrong_unit_for_a_rate(tmp_path: Path) -> None:
    path = tmp_path / "overlay.yaml"
    assert problems(tmp_path, "experiment:\n  approach_speed: 20 lbf\n") == [
        f"{path}: experiment.approach_speed: '20 lbf' is not a velocity: expected a unit like '0.0127 m/s' "
        "or '0.5 in/s', got dimension [length] * [mass] / [time] ** 2"
    ]


def test_wrong_unit_in_a_per_dof_list(tmp_path: Path) -> None:
    (line,) = problems(tmp_path, "control:\n  rate_limits: [2 in/s, 2 in/s, 2 lbf, 10 deg/s, 10 deg/s, 10 deg/s]\n")
    assert ": control.rate_limits: '2 lbf' is not a velocity" in line


def test_per_dof_list_needs_six_values(tmp_path: Path) -> None:
    (line,) = problems(tmp_path, "control:\n  rate_limits: [2 in/s, 2 in/s]\n")
    assert "control.rate_limits: expected a list of 6 values for X, Y, Z, roll, pitch, yaw" in line


def test_junk_value(tmp_path: Path) -> None:
    (line,) = problems(tmp_path, "jr3:\n  stale_timeout: soon\n")
    assert "jr3.stale_timeout: cannot read 'soon' as a time ('0.2 s' or '200 ms')" in line


# ranges ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "key", "expected"),
    [
        (
            "arm:\n  heartbeat_timeout: -300 ms\n",
            "arm.heartbeat_timeout",
            "Input should be greater than 0 (got -0.3)",
        ),
        ("bus:\n  bitrate: 2 Mbit/s\n", "bus.bitrate", "less than or equal to 1000000 (got 2000000.0)"),
        ("bus:\n  bitrate: 0\n", "bus.bitrate", "Input should be greater than 0 (got 0.0)"),
        ("jr3:\n  filter_cutoff: 700 Hz\n", "jr3.filter_cutoff", "less than or equal to 655.35 (got 700.0)"),
        ("jr3:\n  node_id: 128\n", "jr3.node_id", "less than or equal to 127 (got 128)"),
        ("control:\n  rate: 0.5 Hz\n", "control.rate", "greater than or equal to 1 (got 0.5)"),
        ("experiment:\n  alpha: 1.5\n", "experiment.alpha", "less than 1 (got 1.5)"),
        ("control:\n  approach: torq\n", "control.approach", "'position' or 'torque' (got 'torq')"),
        ("experiment:\n  desired_force: .nan\n", "experiment.desired_force", "nan is not a finite force"),
    ],
)
def test_out_of_range_values(tmp_path: Path, text: str, key: str, expected: str) -> None:
    (line,) = problems(tmp_path, text)
    assert line.startswith(f"{tmp_path / 'overlay.yaml'}: {key}: ")
    assert expected in line


def test_negative_impedance_names_the_dof(tmp_path: Path) -> None:
    (line,) = problems(
        tmp_path,
        "control:\n  impedance:\n    mass: [50, 50, 50, 5, -5, 5]\n    damping: [1, 1, 1, 1, 1, 1]\n"
        "    stiffness: [1, 1, 1, 1, 1, 1]\n",
    )
    assert "control.impedance.mass: DOF pitch: -5.0 must be finite and >= 0" in line


def test_plate_normal_is_normalised_and_not_zero(tmp_path: Path) -> None:
    config = load_config([overlay(tmp_path, "sim:\n  plate:\n    point: [1, 0, 0.3]\n    normal: [0, 3, 4]\n")])
    assert config.sim.plate.normal == pytest.approx([0.0, 0.6, 0.8])
    (line,) = problems(tmp_path, "sim:\n  plate:\n    point: [1, 0, 0.3]\n    normal: [0, 0, 0]\n")
    assert "sim.plate.normal: normal must not be the zero vector" in line


# node-to-joint map -------------------------------------------------------------------------------
def test_joint_on_two_nodes(tmp_path: Path) -> None:
    assert nodes(tmp_path, "waist_yaw, shoulder_pitch", "elbow_pitch, wrist_pitch", "elbow_pitch, wrist_rotate") == [
        f"{tmp_path / 'overlay.yaml'}: arm.nodes: joints ['elbow_pitch'] are mapped to more than one node"
    ]


def test_unknown_joint(tmp_path: Path) -> None:
    (line,) = nodes(tmp_path, "waist_yaw, shoulder_pitch", "elbow, wrist_pitch")
    assert line.startswith(f"{tmp_path / 'overlay.yaml'}: arm.nodes: unknown joints ['elbow']; known: ")
    assert str(list(JOINT_NAMES)) in line


def test_unmapped_joint(tmp_path: Path) -> None:
    assert nodes(tmp_path, "waist_yaw, shoulder_pitch", "wrist_pitch") == [
        f"{tmp_path / 'overlay.yaml'}: arm.nodes: joints ['elbow_pitch'] are mapped to no servo node"
    ]


def test_duplicate_node_id(tmp_path: Path) -> None:
    lines = nodes(tmp_path, "waist_yaw, shoulder_pitch", "elbow_pitch, wrist_pitch", a=2, b=2)
    assert lines == [f"{tmp_path / 'overlay.yaml'}: arm.nodes: servo node IDs must be unique, got [2, 2, 3]"]


def test_too_many_joints_on_one_node(tmp_path: Path) -> None:
    (line,) = nodes(tmp_path, "waist_yaw, shoulder_pitch, elbow_pitch", "wrist_pitch")
    assert "arm.nodes.0.joints: List should have at most 2 items" in line


def test_jr3_node_id_equal_to_a_servo_node_id(tmp_path: Path) -> None:
    # Both files are named: the one that set jr3.node_id and the one that set arm.nodes.
    assert problems(tmp_path, "jr3:\n  node_id: 2\n") == [
        f"{tmp_path / 'overlay.yaml'}, {DEFAULT_CONFIG_DIR / 'arm.yaml'}: jr3.node_id: "
        "JR3 node ID 2 is also a servo node ID (arm.nodes: [1, 2, 3])"
    ]


def test_servo_node_moved_onto_the_jr3_id_names_both_files(tmp_path: Path) -> None:
    assert nodes(tmp_path, "waist_yaw, shoulder_pitch", "elbow_pitch, wrist_pitch", a=1, b=8) == [
        f"{DEFAULT_CONFIG_DIR / 'jr3.yaml'}, {tmp_path / 'overlay.yaml'}: jr3.node_id: "
        "JR3 node ID 8 is also a servo node ID (arm.nodes: [1, 8, 3])"
    ]


def test_joints_in_wrong_order(tmp_path: Path) -> None:
    arm = (DEFAULT_CONFIG_DIR / "arm.yaml").read_text().replace("name: waist_yaw,", "name: waist,")
    (line,) = problems(tmp_path, arm)
    assert "arm.joints: must be ['waist_yaw', 'shoulder_pitch'," in line
    assert "got ['waist', 'shoulder_pitch'," in line


# joint limits ------------------------------------------------------------------------------------
@pytest.mark.parametrize(("lower", "upper"), [("100 deg", "-20 deg"), ("30 deg", "30 deg")])
def test_lower_limit_must_be_below_upper(tmp_path: Path, lower: str, upper: str) -> None:
    arm = (DEFAULT_CONFIG_DIR / "arm.yaml").read_text()
    arm = arm.replace("lower: -20 deg,  upper: 100 deg", f"lower: {lower}, upper: {upper}")
    (line,) = problems(tmp_path, arm)
    lo, hi = (math.radians(float(v.split()[0])) for v in (lower, upper))
    assert line == (
        f"{tmp_path / 'overlay.yaml'}: arm.joints.1.lower: joint 'shoulder_pitch': lower limit {lo:.6g} rad "
        f"must be below upper {hi:.6g} rad"
    )


def test_models_work_without_the_loader() -> None:
    joint = JointConfig(name="j", lower="-10 deg", upper="10 deg", max_velocity="1 rad/s", max_torque="5 N*m")
    assert joint.upper == pytest.approx(math.radians(10))
    with pytest.raises(ValueError, match="lower limit"):
        JointConfig(name="j", lower=1, upper=0, max_velocity=1, max_torque=1)
    assert BusConfig().bitrate == 1_000_000
    assert Jr3Config().force_full_scale == pytest.approx([1000 * LBF, 1000 * LBF, 4000 * LBF], rel=1e-7)
    assert Jr3Config().moment_full_scale == pytest.approx([4000 * LBF * INCH] * 3, rel=1e-7)


def test_assignment_is_validated() -> None:
    bus = BusConfig()
    bus.bitrate = "500 kHz"  # type: ignore[assignment]
    assert bus.bitrate == 500_000
    with pytest.raises(ValueError, match="less than or equal to 1000000"):
        bus.bitrate = 2e6


def test_operator_limits_with_units_and_thresholds_within_them(tmp_path: Path) -> None:
    cfg = load_config([overlay(tmp_path, "control:\n  limits:\n    release_confirm_distance: 3 deg\n")])
    assert cfg.control.limits.release_confirm_distance == pytest.approx(math.radians(3))
    assert cfg.control.limits.fma_max[2] == pytest.approx(50 * 4.4482216152605)  # shipped: 50 lbf
    assert cfg.control.fma.thresholds[2] <= cfg.control.limits.fma_max[2]
    found = problems(tmp_path, "control:\n  fma:\n    thresholds: [0 N, 0 N, 300 lbf, 0 N*m, 0 N*m, 0 N*m]\n")
    assert any("control.fma: DOF Z: threshold 1334.47 N is above the operator limit 222.411 N" in p for p in found), (
        found
    )
    found = problems(tmp_path, "control:\n  limits:\n    max_move_speed_fraction: 1.5\n")
    assert any("max_move_speed_fraction" in p for p in found), found


def test_record_section_sizes_durations_and_budget() -> None:
    from titan_driver.config import load_config
    from titan_driver.config.models import RecordConfig

    cfg = load_config()
    assert cfg.record.rotate_size == 100_000_000 and cfg.record.rotate_duration == 600.0
    assert cfg.record.flush_interval == pytest.approx(0.05)
    r = RecordConfig(rotate_size="1 GiB", budget="4 GiB", rotate_duration="90 s")
    assert r.rotate_size == 2**30 and r.budget == 2**32 and r.rotate_duration == 90.0
    with pytest.raises(ValueError, match="cannot read '12 parsecs' as a size"):
        RecordConfig(rotate_size="12 parsecs")
    with pytest.raises(ValueError, match="must hold at least two segments"):
        RecordConfig(rotate_size="100 MB", budget="150 MB")
    with pytest.raises(ValueError, match=r"less than or equal to 0\.1"):
        RecordConfig(flush_interval="200 ms")  # more than 100 ms could be lost after a kill -9
