"""Tests of the FMA supervisor: trips, events, hysteresis, freeze/release, accommodation, thresholds."""

import math

import numpy as np
import pytest

from titan_driver.control.fma import PRESETS, FmaSupervisor, thesis_preset
from titan_driver.errors import ConfigError
from titan_driver.units import LBF

T = 0.02


def _w(**kw):
    w = np.zeros(6)
    for k, v in kw.items():
        w[["X", "Y", "Z", "roll", "pitch", "yaw"].index(k)] = v
    return w


def test_presets_are_the_thesis_settings():
    p = thesis_preset(20.0, "X")
    assert p.thresholds == (pytest.approx(20 * LBF), 0.0, 0.0, 0.0, 0.0, 0.0)
    assert PRESETS["10lbf_Z"].thresholds[2] == pytest.approx(44.482, abs=1e-3)
    assert thesis_preset(10.0, "roll").thresholds[3] == pytest.approx(10 * LBF * 0.0254)  # in-lbf


def test_trip_and_release_events_with_hysteresis():
    fma = FmaSupervisor.from_settings(thesis_preset(20.0, "X"), T)
    th = 20 * LBF
    values = [0.0, 0.9 * th, 1.05 * th, 0.95 * th, 1.05 * th, 0.95 * th, 0.85 * th, 0.5 * th]
    all_events = []
    for n, v in enumerate(values):
        state, events = fma.update(n * T, _w(X=v, Y=500.0))  # Y is unsupervised (0)
        all_events += events
    # one trip at 1.05 th, no chatter between 0.95 and 1.05, one release below 0.9 th
    assert [(e.kind, e.dof, e.time) for e in all_events] == [("trip", "X", 2 * T), ("release", "X", 6 * T)]
    trip = all_events[0]
    assert trip.value == pytest.approx(1.05 * th) and trip.threshold == pytest.approx(th)
    assert trip.action == "accommodate"
    assert not state.tripped[1] and not state.tripped[0]


def test_freeze_is_latched_until_released():
    fma = FmaSupervisor([0, 0, 50.0, 0, 0, 0], "freeze", T)
    _, ev = fma.update(1.0, _w(Z=-60.0))  # a pull counts as much as a push
    assert [(e.kind, e.dof, e.action) for e in ev] == [("trip", "Z", "freeze")]
    state, ev = fma.update(1.02, _w(Z=0.0))
    assert state.frozen[2] and ev == []  # stays frozen after the force goes away
    rel = fma.release("Z", t=2.0)
    assert [(e.kind, e.time) for e in rel] == [("release", 2.0)]
    state, ev = fma.update(2.02, _w(Z=0.0))
    assert not state.frozen[2] and ev == []
    # released while still above the threshold: trips again at once
    fma.update(3.0, _w(Z=70.0))
    fma.release()
    state, ev = fma.update(3.02, _w(Z=70.0))
    assert state.frozen[2] and [e.kind for e in ev] == ["trip"]


def test_accommodation_holds_the_force_at_the_threshold():
    # a position-commanded tool pressing into a spring (1e5 N/m): the operator keeps pushing down at
    # 10 mm/s; the accommodation correction stops the motion and backs off until |f| -> threshold
    k_env, th = 1e5, 20 * LBF
    fma = FmaSupervisor([0, 0, th, 0, 0, 0], "accommodate", T, damping=[2e4] * 3 + [200.0] * 3)
    x_v, rate = 0.0, np.array([0, 0, -0.01, 0, 0, 0])
    forces = []
    for n in range(1000):
        x = x_v + fma.state.correction[2]  # the commanded (and, ideally, achieved) position
        f = k_env * max(0.0, -x)  # surface at z = 0 below the tool, pushing +Z
        state, _ = fma.update(n * T, _w(Z=f), commanded_rate=rate)
        x_v += rate[2] * T
        forces.append(f)
    assert max(forces) < 1.2 * th
    assert np.mean(forces[-100:]) == pytest.approx(th, rel=0.02)
    assert state.tripped[2] and state.correction[2] > 0.0  # backed off upward, away from the surface


def test_set_threshold_validates_ramps_and_unsupervises():
    fma = FmaSupervisor(thesis_preset(20.0, "Z").thresholds, "accommodate", T, ramp_time=0.5)
    with pytest.raises(ConfigError, match="FMA threshold of DOF pitch must be >= 0 N m"):
        fma.set_threshold("pitch", -1.0)
    with pytest.raises(ConfigError, match="FMA threshold of DOF Y must be a finite number"):
        fma.set_threshold("Y", math.nan)
    fma.set_threshold("Z", 10 * LBF)  # 20 -> 10 lbf ramps
    seen = []
    for n in range(30):
        s, _ = fma.update(n * T, _w())
        seen.append(s.threshold[2])
    assert seen[-1] == pytest.approx(10 * LBF)
    assert np.abs(np.diff(seen)).max() < 0.1 * 10 * LBF
    fma.set_threshold("X", 5.0)  # from 0 (unsupervised): immediate
    s, _ = fma.update(1.0, _w())
    assert s.threshold[0] == 5.0
    fma.update(1.02, _w(X=6.0))
    ev = fma.set_threshold("X", 0.0)  # stop supervising a tripped DOF: a release event
    assert [(e.kind, e.dof) for e in ev] == [("release", "X")]
    with pytest.raises(ConfigError, match="FMA action of DOF X"):
        FmaSupervisor([1] * 6, ["hold"] + ["freeze"] * 5, T)
