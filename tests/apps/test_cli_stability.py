"""``titan stability``, run in-process: JSON numbers, the table, the plot, bad input."""

from __future__ import annotations

import cmath
import json
import math

import pytest

from titan_driver.apps.cli.main import main

POS_ARGS = [
    "stability",
    "position",
    "--km",
    "1e6",
    "--bm",
    "2e4",
    "--mc",
    "100",
    "--ke",
    "3.43e6",
    "--td",
    "0.02",
]
TRQ_ARGS = ["stability", "torque", "--m", "100", "--td", "0.02"]


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def _loop_position(p, j, k, b, w):
    joint = p["km"] - p["mc"] * w * w + 1j * p["bm"] * w
    return p["km"] * p["ke"] * cmath.exp(-1j * w * p["td"]) / (joint * (k - j * w * w + 1j * b * w))


def _loop_torque(p, j, k, b, w):
    return (k - j * w * w + 1j * b * w) * cmath.exp(-1j * w * p["td"]) / (-p["m"] * w * w)


@pytest.mark.parametrize("j", ["0", "20"])
def test_position_json_boundary_is_marginal(capsys, j):
    out = _json(capsys, [*POS_ARGS, "--j", j, "--points", "30", "--json"])
    assert out["approach"] == "position" and "point" not in out
    p = out["params"]
    assert p == {"km": 1e6, "bm": 2e4, "mc": 100.0, "ke": 3.43e6, "td": 0.02, "j": float(j)}
    assert len(out["boundary"]) == 30
    for pt in out["boundary"]:
        assert pt["k"] > 0 and pt["b"] > 0
        loop = _loop_position(p, p["j"], pt["k"], pt["b"], pt["omega"])
        assert abs(abs(loop) - 1.0) < 1e-6
        assert abs(cmath.phase(-loop)) < 1e-6  # arg L = -pi


def test_torque_json_boundary_is_marginal(capsys):
    out = _json(capsys, [*TRQ_ARGS, "--json"])
    p = out["params"]
    assert out["approach"] == "torque" and p == {"m": 100.0, "td": 0.02, "j": 0.0}
    assert len(out["boundary"]) == 20
    for pt in out["boundary"]:
        loop = _loop_torque(p, 0.0, pt["k"], pt["b"], pt["omega"])
        assert abs(abs(loop) - 1.0) < 1e-6
        assert abs(cmath.phase(-loop)) < 1e-6
        assert pt["omega"] * p["td"] < math.pi / 2  # the physical branch for j = 0


def _margin_from_loop(loop_fn, p, j, k, b, wc):
    """Phase margin computed here from the loop itself (unwrapping the delay by hand)."""
    rational = loop_fn({**p, "td": 0.0}, j, k, b, wc)
    return math.degrees(math.pi + cmath.phase(rational) - wc * p["td"])


def test_position_point_stable_with_its_margin(capsys):
    out = _json(capsys, [*POS_ARGS, "--k", "3e6", "--b", "1e5", "--json"])
    pt = out["point"]
    assert pt["k"] == 3e6 and pt["b"] == 1e5 and pt["stable"] is True
    wc = pt["crossover_omega"]
    assert abs(abs(_loop_position(out["params"], 0.0, 3e6, 1e5, wc)) - 1) < 1e-9
    assert pt["phase_margin_deg"] == pytest.approx(_margin_from_loop(_loop_position, out["params"], 0, 3e6, 1e5, wc))
    assert pt["phase_margin_deg"] > 0


def test_position_soft_point_is_unstable(capsys):
    out = _json(capsys, [*POS_ARGS, "--k", "1e5", "--b", "1e4", "--json"])
    assert out["point"]["stable"] is False and out["point"]["phase_margin_deg"] < 0


def test_torque_points_either_side(capsys):
    bnd = _json(capsys, [*TRQ_ARGS, "--points", "9", "--json"])["boundary"][6]
    k, b = bnd["k"], bnd["b"]
    soft = _json(capsys, [*TRQ_ARGS, "--k", str(0.9 * k), "--b", str(b), "--json"])["point"]
    stiff = _json(capsys, [*TRQ_ARGS, "--k", str(1.1 * k), "--b", str(b), "--json"])["point"]
    assert soft["stable"] is True and soft["phase_margin_deg"] > 0
    assert stiff["stable"] is False and stiff["phase_margin_deg"] < 0


def test_no_crossover_point_gives_null_margin(capsys):
    out = _json(capsys, [*POS_ARGS, "--k", "1e8", "--b", "1e3", "--json"])
    assert out["point"]["stable"] is True and out["point"]["phase_margin_deg"] is None


def test_human_table_has_units_and_verdict(capsys):
    assert main([*POS_ARGS, "--k", "1e5", "--b", "1e4", "--points", "5"]) == 0
    out = capsys.readouterr().out
    assert "omega (rad/s)" in out and "k (N/m)" in out and "b (N s/m)" in out
    rows = [line.split() for line in out.splitlines() if line[:1] == " " and line.split()[0][0].isdigit()]
    assert len(rows) == 5 and all(len(r) == 3 for r in rows)
    assert "UNSTABLE" in out and "phase margin -" in out and "deg" in out


def test_torque_without_delay_has_no_boundary(capsys):
    out = _json(capsys, ["stability", "torque", "--m", "100", "--td", "0", "--k", "1e6", "--b", "10", "--json"])
    assert out["boundary"] == [] and out["point"]["stable"] is True
    assert main(["stability", "torque", "--m", "100", "--td", "0"]) == 0
    assert "no stability boundary" in capsys.readouterr().out


def test_plot_writes_a_png(tmp_path, capsys):
    path = tmp_path / "boundary.png"
    assert main([*POS_ARGS, "--k", "1e6", "--b", "1e5", "--plot", str(path)]) == 0
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    path2 = tmp_path / "torque.png"
    assert main([*TRQ_ARGS, "--plot", str(path2)]) == 0
    assert path2.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (
            [
                "stability",
                "position",
                "--km",
                "0",
                "--bm",
                "2e4",
                "--mc",
                "100",
                "--ke",
                "3e6",
                "--td",
                "0.02",
            ],
            "km",
        ),
        (["stability", "torque", "--m", "-100", "--td", "0.02"], "m = -100"),
        (["stability", "torque", "--m", "100", "--td", "-0.01"], "td"),
        ([*TRQ_ARGS, "--k", "-5", "--b", "1"], "impedance k"),
    ],
)
def test_bad_values_exit_1_with_a_clear_message(capsys, argv, match):
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and match in err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        ([*TRQ_ARGS, "--k", "5"], "--k and --b go together"),
        ([*TRQ_ARGS, "--points", "1"], "--points"),
        (["stability", "torque", "--td", "0.02"], "--m"),
        ([*TRQ_ARGS, "--j", "nan"], "finite"),
        ([*TRQ_ARGS, "--j", "heavy"], "not a number"),
        (["stability"], "APPROACH"),
    ],
)
def test_argparse_errors(capsys, argv, match):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert match in capsys.readouterr().err
