"""``titan experiment``, run in-process: the contact experiment's JSON, the sweep's help, bad input."""

from __future__ import annotations

import json

import pytest

from titan_driver.apps.cli.main import main
from titan_driver.apps.experiments.contact import ContactResult

TYPES = {
    "approach": str,
    "estimate_stiffness": bool,
    "rate_hz": float,
    "desired_force_lbf": float,
    "contact_time_s": float,
    "peak_force_lbf": float,
    "steady_force_lbf": float,
    "settle_time_s": float,
    "estimated_stiffness_lbf_per_in": type(None),
    "free_motion_max_abs_force_lbf": float,
    "cross_axis_max_abs_force_lbf": float,
    "fma_trips": int,
    "deadline_misses": int,
}


def test_contact_json_has_the_issue_keys_with_their_types(capsys: pytest.CaptureFixture[str]) -> None:
    # One short run: no slide (the approach, the touch and the hold are all there).
    assert main(["experiment", "contact", "--json", "--slide-time", "0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert tuple(out) == ContactResult.JSON_KEYS
    for key, kind in TYPES.items():
        assert type(out[key]) is kind, f"{key}: {out[key]!r} is not {kind.__name__}"
    assert out["approach"] == "position" and out["estimate_stiffness"] is False
    assert out["rate_hz"] == 50.0
    assert out["desired_force_lbf"] == pytest.approx(20.0)
    assert out["steady_force_lbf"] == pytest.approx(20.0 / 1.02, abs=0.2)
    assert out["contact_time_s"] == pytest.approx(15.0, abs=0.5)


def test_stability_sweep_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "stability-sweep", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "--json" in text and "--plot" in text and "FILE.png" in text


def test_bad_slide_time_is_refused_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "contact", "--slide-time", "-1"])
    assert exc.value.code == 2
    assert "--slide-time '-1' must be within 0..600 s" in capsys.readouterr().err
