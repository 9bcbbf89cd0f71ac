"""``titan calibrate tool --sim --json``: the issue's JSON keys, the fit near the simulated tool, arm.tool written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from titan_driver.apps.cli.main import main
from titan_driver.config import load_config


def test_calibrate_tool_sim_json_writes_the_tool_section(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sim = tmp_path / "sim-tool.yaml"
    sim.write_text("sim:\n  tool: {mass: 12 kg, center_of_mass: [2 cm, 0 m, 15 cm]}\n")
    out = tmp_path / "tool.yaml"
    assert main(["calibrate", "tool", "--sim", "--json", "--config", str(sim), "--write", str(out)]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    for key in ("mass_kg", "center_of_mass_m", "force_offset_n", "torque_offset_nm", "residual_force_n", "poses"):
        assert key in data
    assert data["mass_kg"] == pytest.approx(12.0, rel=0.02)
    assert data["poses"] >= 6
    assert "pose 13" in captured.err and f"wrote arm.tool to {out}" in captured.err
    cfg = load_config([out])
    assert cfg.arm.tool.mass == pytest.approx(data["mass_kg"], abs=1e-4)
    assert cfg.arm.tool.weight_matrix is not None


def test_calibrate_tool_refuses_sim_and_bus_together(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate", "tool", "--sim", "--bus", "virtual:x"]) == 2
    assert "--sim and --bus exclude each other" in capsys.readouterr().err
