"""Tests of the environment stiffness estimator (thesis 4.3.1, 4.4.1)."""

import numpy as np
import pytest

from titan_driver.control.stiffness_estimator import EstimatorState, StiffnessEstimator
from titan_driver.errors import ConfigError
from titan_driver.units import INCH, LBF

T = 0.02
LBF_PER_IN = LBF / INCH


def _feed(est, f_n, forces):
    rep = None
    for f in forces:
        rep = est.update(f_n, f)
    return rep


def test_series_springs_give_the_thesis_numbers():
    k_e = 1.96e4 * LBF_PER_IN
    k = 0.02 * k_e
    f_d = 20.0 * LBF
    f_e = f_d * k_e / (k + k_e)
    assert f_e / LBF == pytest.approx(19.608, abs=5e-4)  # F_d / (1 + alpha)
    est = StiffnessEstimator(k, T)
    rep = _feed(est, f_d, [f_e] * 200)
    assert rep.state is EstimatorState.ESTIMATED
    assert rep.k_e == pytest.approx(k_e, rel=1e-9)
    assert rep.alpha == pytest.approx(0.02, rel=1e-9)


def test_thesis_measurement_gives_its_estimate():
    # the thesis measured 19.599 lbf for 20 lbf and reported K_e ~ 1.96e4 lbf/in; with K = 400 lbf/in
    est = StiffnessEstimator(400.0 * LBF_PER_IN, T)
    rep = _feed(est, 20.0 * LBF, [19.599 * LBF] * 200)
    assert rep.k_e / LBF_PER_IN == pytest.approx(1.96e4, rel=0.005)


def test_states_through_a_contact():
    k, k_e, f_n = 1e4, 5e5, 100.0
    f_ss = f_n * k_e / (k + k_e)
    est = StiffnessEstimator(k, T, window=1.0)
    assert est.update(f_n, 0.0).state is EstimatorState.NOT_IN_CONTACT
    # an impact transient, then a decaying oscillation
    t = np.arange(0, 3.0, T)
    forces = f_ss + 60.0 * np.exp(-t / 0.3) * np.cos(12 * t)
    states = [est.update(f_n, f).state for f in forces]
    assert states[0] is EstimatorState.SETTLING
    first = states.index(EstimatorState.ESTIMATED)
    assert first * T > 1.0  # not before the transient has died out and a full window is in
    assert est.k_e == pytest.approx(k_e, rel=0.02)
    # contact lost: state resets, the estimate is kept
    rep = est.update(f_n, 0.0)
    assert rep.state is EstimatorState.NOT_IN_CONTACT and rep.k_e == est.k_e


def test_noise_is_averaged():
    k, k_e, f_n = 0.02 * 3.43e6, 3.43e6, 89.0
    f_ss = f_n / 1.02
    rng = np.random.default_rng(3)
    est = StiffnessEstimator(k, T)  # 2 s window
    rep = _feed(est, f_n, f_ss + 0.3 * rng.standard_normal(400))
    assert rep.state is EstimatorState.ESTIMATED
    assert rep.k_e == pytest.approx(k_e, rel=0.05)


def test_guards():
    est = StiffnessEstimator(1e4, T, window=0.5)
    rep = _feed(est, 50.0, [51.0] * 50)  # F_e > F_n: impossible for springs in series
    assert rep.state is EstimatorState.INCONSISTENT and rep.k_e is None
    est.reset()
    rep = _feed(est, 50.0, [49.99] * 50)  # F_e ~ F_n: too stiff to resolve: capped
    assert rep.state is EstimatorState.ESTIMATED and rep.capped and rep.k_e == est.k_e_max
    est.reset()
    rep = _feed(est, 50.0, np.linspace(40.0, 45.0, 50))  # still moving: settling
    assert rep.state is EstimatorState.SETTLING
    est.reset()
    _feed(est, 50.0, [45.0] * 20)
    rep = _feed(est, 51.0, [45.0] * 20)  # the placement moved: the window restarts
    assert rep.state is EstimatorState.SETTLING
    with pytest.raises(ConfigError, match="target stiffness must be a positive"):
        StiffnessEstimator(-1.0, T)
    with pytest.raises(ConfigError, match="at least 3 samples"):
        StiffnessEstimator(1.0, T, window=0.02)
    with pytest.raises(ValueError, match="forces must be finite"):
        est.update(float("nan"), 1.0)
