"""`titan config check`, in-process: SI values and exit 0; a bad file: `error:` with file and key, exit 1."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from titan_driver.apps.cli.main import main
from titan_driver.config import DEFAULT_CONFIG_DIR

LBF = 4.4482216152605
INCH = 0.0254


@pytest.fixture
def no_bus(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    """Any attempt to open a CAN bus is recorded and fails the command."""
    import can

    opened: list[object] = []

    def refuse(*args: object, **kwargs: object) -> None:
        opened.append((args, kwargs))
        raise AssertionError("config check must not open a bus")

    monkeypatch.setattr(can, "Bus", refuse)
    return opened


def test_check_defaults_prints_si_and_exits_0(capsys: pytest.CaptureFixture[str], no_bus: list[object]) -> None:
    assert main(["config", "check"]) == 0
    out = capsys.readouterr().out
    header, units_line, *_ = out.splitlines()
    assert header.startswith("# valid: ")
    assert str(DEFAULT_CONFIG_DIR / "arm.yaml") in header
    assert "all values in SI" in units_line
    data = yaml.safe_load(out)
    assert data["experiment"]["desired_force"] == pytest.approx(20 * LBF)
    assert data["experiment"]["approach_speed"] == pytest.approx(0.5 * INCH)
    assert data["arm"]["joints"][0]["lower"] == pytest.approx(math.radians(-135))
    assert data["arm"]["heartbeat_timeout"] == pytest.approx(0.3)
    assert data["jr3"]["force_resolution"] == pytest.approx(11.8 / 16 * LBF)
    assert data["sim"]["plate"]["stiffness"] == pytest.approx(1.96e4 * LBF / INCH)
    assert no_bus == []


def test_check_overlay_json(tmp_path: Path, capsys: pytest.CaptureFixture[str], no_bus: list[object]) -> None:
    path = tmp_path / "fast.yaml"
    path.write_text("control:\n  rate: 0.5 kHz\njr3:\n  filter_cutoff: 125 Hz\n")
    assert main(["config", "check", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["files"][-1] == str(path)
    assert len(doc["files"]) == 9  # eight shipped defaults (record.yaml too), then the overlay
    assert doc["config"]["control"]["rate"] == 500.0
    assert doc["config"]["jr3"]["filter_cutoff"] == 125.0
    assert doc["config"]["jr3"]["node_id"] == 8  # untouched default


def test_check_bad_file_exits_1_naming_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_bus: list[object]
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("experiment:\n  approach_speed: 20 lbf\n")
    assert main(["config", "check", str(path)]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("error: invalid configuration:")
    assert f"{path}: experiment.approach_speed: '20 lbf' is not a velocity" in captured.err
    assert "Traceback" not in captured.err
    assert no_bus == []


def test_check_bad_yaml_exits_1_with_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("jr3:\n  node_id: [8\n  zero_delay: 1 s\n")
    assert main(["config", "check", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: line ")
    assert "not valid YAML" in err


def test_no_defaults_validates_the_file_alone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bus.yaml"
    path.write_text("bus:\n  bitrate: 500000\n")
    assert main(["config", "check", "--no-defaults", str(path)]) == 1
    err = capsys.readouterr().err
    assert f"{path}: arm: missing value (required)" in err


def test_debug_raises_the_error(tmp_path: Path) -> None:
    from titan_driver.errors import ConfigError

    path = tmp_path / "bad.yaml"
    path.write_text("bus:\n  bitrate: -1\n")
    with pytest.raises(ConfigError, match=r"bus\.bitrate"):
        main(["--debug", "config", "check", str(path)])


@pytest.mark.parametrize(
    "command", [["sim", "--bus", "virtual:cfgtest", "--duration", "0.1"], ["bus-budget", "--rate", "50"]]
)
def test_bus_command_with_bad_config_fails_before_opening_a_bus(
    command: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str], no_bus: list[object]
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("arm:\n  heartbeat_timeout: -1 s\n")
    assert main([*command, "--config", str(path)]) == 1
    err = capsys.readouterr().err
    assert f"error: invalid configuration:\n  {path}: arm.heartbeat_timeout: Input should be greater than 0" in err
    assert no_bus == []
