"""The thesis's contact experiment with a 12 kg tool on the JR3 (simulated weight, driver compensation)."""

from __future__ import annotations

import numpy as np
import pytest

from titan_driver.apps.experiments.contact import ContactResult, run_contact
from titan_driver.config import load_config

RESOLUTION_LBF = 11.8 / 16  # the JR3's rated force resolution
LBF = 4.4482216152605


@pytest.fixture(scope="module")
def runs() -> dict[bool, ContactResult]:
    cfg = load_config()
    cfg.sim.tool.mass, cfg.sim.tool.center_of_mass = 12.0, [0.02, 0.0, 0.15]
    cfg.arm.tool.mass, cfg.arm.tool.center_of_mass = 12.0, [0.02, 0.0, 0.15]
    return {est: run_contact(cfg, approach="position", estimate_stiffness=est, record=not est) for est in (False, True)}


def test_with_a_tool_the_force_still_sits_at_fd_over_one_plus_alpha(runs: dict[bool, ContactResult]) -> None:
    r = runs[False]
    print(f"12 kg tool: steady {r.steady_force_lbf:.3f} lbf, contact at {r.contact_time_s:.2f} s, "
          f"free motion max {r.free_motion_max_abs_force_lbf:.3f} lbf")  # fmt: skip
    assert r.steady_force_lbf == pytest.approx(20.0 / 1.02, abs=0.2)
    assert r.contact_time_s == pytest.approx(15.0, abs=0.5)
    assert not r.lost_contact
    assert r.free_motion_max_abs_force_lbf < 1.0
    # The 12 kg on the tool point (the plant carries it too) makes the slide's start and stop (a rate step on X)
    # push the contact force out of the +-10 % band for a moment: settled within 1.5 s of contact, and outside
    # the band for less than 0.25 s in all after that (without a tool it never leaves it: settle 0.1 s).
    assert r.trace is not None
    a = r.trace.arrays()
    t, fz = a["t"], a["wrench"][:, 2] / LBF
    outside = (t >= r.contact_time_s) & (np.abs(fz - 20.0) > 0.1 * r.fma_threshold_lbf)
    first_in = t[(t >= r.contact_time_s) & ~outside][0] - r.contact_time_s
    later = outside & (t > r.contact_time_s + first_in)
    dt = float(np.median(np.diff(t)))
    print(f"settled {first_in:.2f} s after contact; later outside the band for {later.sum() * dt:.2f} s "
          f"(force {fz[later].min():.1f}..{fz[later].max():.1f} lbf at the slide's start and stop)")  # fmt: skip
    assert first_in < 1.5
    assert later.sum() * dt < 0.25


def test_with_a_tool_the_estimate_reaches_fd_within_resolution(runs: dict[bool, ContactResult]) -> None:
    r = runs[True]
    print(f"12 kg tool, estimate: steady {r.steady_force_lbf:.3f} lbf, K_e {r.estimated_stiffness_lbf_per_in} "
          f"vs {r.true_stiffness_lbf_per_in} lbf/in")  # fmt: skip
    assert r.steady_force_lbf == pytest.approx(20.0, abs=RESOLUTION_LBF)
    assert r.estimated_stiffness_lbf_per_in == pytest.approx(r.true_stiffness_lbf_per_in, rel=0.15)
    assert not r.lost_contact
