"""`titan bus-budget`, in-process: the table, the JSON, and bad arguments."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from titan_driver.apps.cli.main import main
from titan_driver.apps.cli.subcommands.bus_budget import budget_summary
from titan_driver.config import load_config
from titan_driver.protocol.budget import bus_budget
from titan_driver.transport.network import frame_bits_worst


def run_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict[str, object]:
    assert main(["bus-budget", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_at_50_hz(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, "--rate", "50")
    assert data["rate_hz"] == 50.0
    assert data["bitrate"] == 1_000_000
    assert data["approach"] == "position"  # the configured approach
    frames = data["frames"]
    assert isinstance(frames, list)
    bits = sum(f["per_cycle"] * frame_bits_worst(f["dlc"]) for f in frames)
    assert data["frames_per_cycle"] == pytest.approx(sum(f["per_cycle"] for f in frames), abs=1e-3)
    assert data["bits_per_cycle_worst"] == pytest.approx(bits, abs=0.05)
    assert data["bus_load"] == pytest.approx(bits * 50 / 1e6, abs=1e-4)
    assert data["within_budget"] is True


def test_json_follows_the_configured_node_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "nodes.yaml"
    path.write_text(
        "arm:\n  nodes:\n    - {node_id: 3, joints: [waist_yaw, shoulder_pitch]}\n"
        "    - {node_id: 4, joints: [elbow_pitch, wrist_pitch]}\n"
        "    - {node_id: 5, joints: [wrist_yaw, wrist_rotate]}\njr3:\n  node_id: 9\n"
    )
    data = run_json(capsys, "--rate", "500", "--approach", "torque", "--config", str(path))
    ids = [f["id"] for f in data["frames"]]  # type: ignore[union-attr]
    assert ids == [
        "0x080",
        *[x for n in (3, 4, 5) for x in (f"0x18{n}", f"0x38{n}", f"0x28{n}", f"0x40{n}")],
        "0x609",
        "0x689",
    ]
    expected = bus_budget(500, 1_000_000, [(3, 2), (4, 2), (5, 2)], 9, "torque")
    assert data["bus_load"] == pytest.approx(expected.bus_load, abs=1e-4)


def test_table_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bus-budget", "--rate", "500", "--bitrate", "500000"]) == 0
    out = capsys.readouterr().out
    budget = bus_budget(500, 500_000, [(1, 2), (2, 2), (3, 2)], 8, "position")
    assert "at 500 Hz, 0.5 Mbit/s (position based), with E2E counter and CRC" in out
    assert "POSITION_CMD[3]" in out and "0x203" in out
    assert f"bus load {budget.bus_load:.1%}" in out
    assert "OVER" in out  # 500 Hz does not fit at 500 kbit/s
    assert "Period 2000 us" in out


def test_torque_based_at_500_hz_is_over_with_velocity_every_sync_and_within_without(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["bus-budget", "--rate", "500", "--approach", "torque"]) == 0
    out = capsys.readouterr().out
    assert "velocity every 1. SYNC" in out and "bus load 72.9% (budget 60%: OVER)" in out
    assert main(["bus-budget", "--rate", "500", "--approach", "torque", "--velocity-divisor", "0"]) == 0
    out = capsys.readouterr().out
    assert "no velocity feedback (positions differenced)" in out and "bus load 55.6% (budget 60%: within)" in out
    assert "VELOCITY" not in out
    assert main(["bus-budget", "--rate", "500"]) == 0
    assert "bus load 57.1% (budget 60%: within)" in capsys.readouterr().out


@pytest.mark.parametrize("args", [["--rate", "0"], ["--rate", "50", "--bitrate", "-5"]])
def test_non_positive_rate_or_bitrate(args: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bus-budget", *args]) == 1
    assert "must be positive" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("rate", "position", "torque", "verdict"),
    [
        (50.0, "6%", "7%", "within the 60% budget"),
        (500.0, "57%", "73%", "OVER the 60% budget torque based: little room"),
        (600.0, "69%", "87%", "OVER the 60% budget position based and torque based"),
        (1000.0, "114%", "146%", "OVER: more than a real bus at this bit rate can carry"),
    ],
)
def test_the_drivers_start_up_line_gives_both_approaches_load_and_says_when_a_real_bus_cannot_carry_it(
    rate: float, position: str, torque: str, verdict: str
) -> None:
    config = load_config()
    line = budget_summary(config, rate, 1_000_000)
    nodes = [(n.node_id, len(n.joints)) for n in config.arm.nodes]
    expected = bus_budget(rate, 1_000_000, nodes, config.jr3.node_id, "position").bus_load
    assert f"position based {expected:.0%}" in line
    assert f"position based {position}, torque based {torque};" in line
    assert verdict in line
