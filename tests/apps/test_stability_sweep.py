"""The stability theory against the simulated contact: one point well inside, one well outside."""

from __future__ import annotations

import math

import numpy as np
import pytest

from titan_driver.apps.experiments.stability_sweep import (
    IdentifiedLoop,
    classify_trace,
    identify_contact_loop,
    run_point,
)
from titan_driver.config import load_config
from titan_driver.control.stability import classify_position


@pytest.fixture(scope="module")
def setup() -> tuple[object, IdentifiedLoop]:
    cfg = load_config()
    return cfg, identify_contact_loop(cfg)


def test_contact_fit_is_the_valve_integration(setup: tuple[object, IdentifiedLoop]) -> None:
    _, loop = setup
    # On the plate the force follows the commanded depth with a time constant b_m / k_m of a few seconds
    # (the valve integrates: k_e k_m / b_m ~ 8.5e5 N/(m s) along Z), far slower than in free space.
    assert 2.0 < loop.bm / loop.km < 8.0
    assert loop.rms < 0.01
    assert loop.mc == pytest.approx(21.8, rel=0.05)


def _theory(cfg: object, loop: IdentifiedLoop, k: float, b: float) -> object:
    model = loop.model(cfg.sim.plate.stiffness, 1.0 / cfg.control.rate)  # type: ignore[attr-defined]
    return classify_position(model, float(cfg.control.impedance.mass[2]), k, b)  # type: ignore[attr-defined]


def test_point_well_inside_is_stable_in_sim_and_theory(setup: tuple[object, IdentifiedLoop]) -> None:
    cfg, loop = setup
    k, b = 5e5, 3162.0
    verdict = _theory(cfg, loop, k, b)
    assert verdict.stable and verdict.phase_margin_deg > 60  # type: ignore[attr-defined]
    run = run_point(cfg, k, b)  # type: ignore[arg-type]
    assert run.stable, run.reason
    # Settled at the two-spring force F_d k_e / (k_e + k) with a small residual.
    fd, ke = cfg.experiment.desired_force, cfg.sim.plate.stiffness  # type: ignore[attr-defined]
    assert np.mean(run.force[run.t > run.t[-1] - 0.5]) == pytest.approx(fd * ke / (ke + k), rel=0.05)


def test_point_well_outside_is_unstable_in_sim_and_theory(setup: tuple[object, IdentifiedLoop]) -> None:
    cfg, loop = setup
    k, b = 5e3, 562.0
    verdict = _theory(cfg, loop, k, b)
    assert not verdict.stable and verdict.phase_margin_deg < -30  # type: ignore[attr-defined]
    run = run_point(cfg, k, b)  # type: ignore[arg-type]
    assert not run.stable
    assert "divergence" in run.reason or "lost contact" in run.reason or "froze" in run.reason


def test_classify_trace_finds_each_kind() -> None:
    t = np.arange(0, 3.0, 0.02)
    fd = 89.0
    settled = 88.0 - 30.0 * np.exp(-t / 0.1)
    assert classify_trace(t, settled, fd)[0]
    sustained = 88.0 + 20.0 * np.sin(2 * math.pi * 3 * t)
    ok, why = classify_trace(t, sustained, fd)
    assert not ok and "oscillation" in why
    decaying = 88.0 + 20.0 * np.exp(-t / 0.3) * np.sin(2 * math.pi * 3 * t)
    assert classify_trace(t, decaying, fd)[0]
    bounce = settled.copy()
    bounce[10] = 0.0
    ok, why = classify_trace(t, bounce, fd)
    assert not ok and "lost contact" in why
    ok, why = classify_trace(t, settled * 20.0, fd)
    assert not ok and "divergence" in why
