"""Loading, overlaying, reporting: each problem is one line naming the file, the dotted key, the expectation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from titan_driver.config import DEFAULT_CONFIG_DIR, default_config_files, load_config, resolved_dict
from titan_driver.errors import ConfigError

LBF = 4.4482216152605
INCH = 0.0254


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def error_lines(files: list[Path], **kwargs: object) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(files, **kwargs)  # type: ignore[arg-type]
    return str(info.value).splitlines()


def test_shipped_defaults_load_in_si() -> None:
    names = [p.stem for p in default_config_files()]
    assert names == ["bus", "arm", "jr3", "control", "telemetry", "sim", "experiment", "record"]
    config = load_config()
    assert config.bus.bitrate == 1_000_000
    assert config.arm.heartbeat_timeout == pytest.approx(0.3)
    assert config.arm.joints[0].lower == pytest.approx(-135 * math.pi / 180)
    assert config.arm.joints[5].max_velocity == pytest.approx(330 * math.pi / 180)
    assert [n.node_id for n in config.arm.nodes] == [1, 2, 3]
    assert config.jr3.force_full_scale == pytest.approx([1000 * LBF, 1000 * LBF, 4000 * LBF])
    assert config.jr3.moment_full_scale == pytest.approx([4000 * LBF * INCH] * 3)
    assert config.jr3.force_resolution == pytest.approx(11.8 / 16 * LBF)
    assert config.control.impedance.stiffness[2] == pytest.approx(392 * LBF / INCH)
    assert config.control.fma.thresholds[2] == pytest.approx(20 * LBF)
    assert config.sim.plate.stiffness == pytest.approx(1.96e4 * LBF / INCH)
    assert config.experiment.desired_force == pytest.approx(88.964, abs=1e-3)
    assert config.experiment.approach_speed == pytest.approx(0.0127)


def test_resolved_dict_is_plain_si_data() -> None:
    data = resolved_dict(load_config())
    assert data["experiment"]["desired_force"] == pytest.approx(20 * LBF)
    assert data["arm"]["joints"][1]["upper"] == pytest.approx(100 * math.pi / 180)
    assert isinstance(data["arm"]["nodes"][0]["joints"], list)


def test_bad_yaml_names_file_and_line(tmp_path: Path) -> None:
    path = write(tmp_path, "bad.yaml", "arm:\n  name: arm0\n   heartbeat_period: 1 s\n")
    with pytest.raises(ConfigError) as info:
        load_config([path])
    text = str(info.value)
    assert text.startswith(f"{path}: line 3: not valid YAML")


def test_yaml_not_a_mapping(tmp_path: Path) -> None:
    path = write(tmp_path, "list.yaml", "- 1\n- 2\n")
    with pytest.raises(ConfigError, match=r"list\.yaml: expected a mapping of sections at the top level, got list"):
        load_config([path])


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nowhere\.yaml: cannot read"):
        load_config([tmp_path / "nowhere.yaml"])


def test_empty_file_changes_nothing(tmp_path: Path) -> None:
    path = write(tmp_path, "empty.yaml", "# nothing\n")
    assert load_config([path]) == load_config()


def test_unknown_key_lists_the_known_ones(tmp_path: Path) -> None:
    path = write(tmp_path, "typo.yaml", "jr3:\n  node_idd: 9\n")
    assert error_lines([path]) == [
        "invalid configuration:",
        f"  {path}: jr3.node_idd: unknown key; expected one of node_id, force_full_scale, moment_full_scale, "
        "force_resolution, moment_resolution, filter_cutoff, stale_timeout, zero_delay, mounting",
    ]


def test_unknown_section(tmp_path: Path) -> None:
    path = write(tmp_path, "typo.yaml", "armm:\n  name: x\n")
    (line,) = error_lines([path])[1:]
    assert line.startswith(f"  {path}: armm: unknown key; expected one of bus, arm, jr3, control")


def test_unknown_key_inside_a_list_item(tmp_path: Path) -> None:
    arm = (DEFAULT_CONFIG_DIR / "arm.yaml").read_text().replace("max_torque: 2500 N*m", "max_torq: 2500 N*m")
    path = write(tmp_path, "arm.yaml", arm)
    lines = error_lines([path])
    assert (
        f"  {path}: arm.joints.0.max_torq: unknown key; expected one of name, lower, upper, max_velocity, "
        "max_torque" in lines
    )


def test_missing_value_names_the_key_and_what_it_is(tmp_path: Path) -> None:
    arm = (DEFAULT_CONFIG_DIR / "arm.yaml").read_text()
    arm = arm.replace("upper: 100 deg, max_velocity: 30 deg/s,", "upper: 100 deg,")
    path = write(tmp_path, "arm.yaml", arm)
    assert error_lines([path])[1:] == [
        f"  {path}: arm.joints.1.max_velocity: missing value (required): Largest commanded joint rate (rad/s)."
    ]


def test_missing_section_without_defaults(tmp_path: Path) -> None:
    path = write(tmp_path, "bus.yaml", "bus:\n  bitrate: 500000\n")
    lines = error_lines([path], defaults=False)
    assert any(line.endswith("arm: missing value (required)") for line in lines)
    assert any(": control: missing value" in line for line in lines)
    assert any(": sim: missing value" in line for line in lines)


def test_every_problem_gets_its_own_line(tmp_path: Path) -> None:
    path = write(tmp_path, "many.yaml", "arm:\n  heartbeat_timeout: -1 s\nbus:\n  bitrate: 2 Mbit/s\n")
    lines = error_lines([path])
    assert len(lines) == 3
    assert f"  {path}: arm.heartbeat_timeout: Input should be greater than 0 (got -1.0)" in lines
    assert f"  {path}: bus.bitrate: Input should be less than or equal to 1000000 (got 2000000.0)" in lines


def test_error_names_the_file_that_set_the_key(tmp_path: Path) -> None:
    good = write(tmp_path, "good.yaml", "jr3:\n  stale_timeout: 50 ms\n")
    bad = write(tmp_path, "bad.yaml", "experiment:\n  approach_speed: 20 lbf\n")
    (line,) = error_lines([good, bad])[1:]
    assert line.startswith(f"  {bad}: experiment.approach_speed: '20 lbf' is not a velocity")
    assert str(good) not in line


def test_cross_key_check_names_both_keys_and_the_file_of_the_one_it_is_about(tmp_path: Path) -> None:
    path = write(tmp_path, "arm.yaml", "arm:\n  heartbeat_period: 1 s\n")
    assert error_lines([path])[1:] == [
        f"  {DEFAULT_CONFIG_DIR / 'arm.yaml'}: arm.heartbeat_timeout: 0.3 s must exceed heartbeat_period (1.0 s)"
    ]


def test_overlay_later_file_wins(tmp_path: Path) -> None:
    first = write(tmp_path, "a.yaml", "jr3:\n  stale_timeout: 50 ms\n  zero_delay: 0.2 s\n")
    second = write(tmp_path, "b.yaml", "jr3:\n  stale_timeout: 20 ms\n")
    config = load_config([first, second])
    assert config.jr3.stale_timeout == pytest.approx(0.020)
    assert config.jr3.zero_delay == pytest.approx(0.2)  # deep merge: a's other key stays
    assert config.jr3.filter_cutoff == pytest.approx(31.25)  # the default's other keys stay


def test_overlay_lists_replace(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "nodes.yaml",
        "arm:\n  nodes:\n    - {node_id: 3, joints: [waist_yaw, shoulder_pitch]}\n"
        "    - {node_id: 4, joints: [elbow_pitch, wrist_pitch]}\n"
        "    - {node_id: 5, joints: [wrist_yaw, wrist_rotate]}\n"
        "telemetry:\n  listen: [tcp/127.0.0.1:9000]\n",
    )
    config = load_config([path])
    assert [(n.node_id, n.joints) for n in config.arm.nodes] == [
        (3, ["waist_yaw", "shoulder_pitch"]),
        (4, ["elbow_pitch", "wrist_pitch"]),
        (5, ["wrist_yaw", "wrist_rotate"]),
    ]
    assert config.telemetry.listen == ["tcp/127.0.0.1:9000"]


def test_overlay_does_not_touch_defaults_between_loads(tmp_path: Path) -> None:
    path = write(tmp_path, "x.yaml", "jr3:\n  node_id: 9\n")
    assert load_config([path]).jr3.node_id == 9
    assert load_config().jr3.node_id == 8
