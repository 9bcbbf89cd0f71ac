"""Stability boundaries and phase-margin verdicts, checked against two independent methods.

* ``_rhp_roots``: the argument principle on the closed loop's characteristic quasi-polynomial
  ``D(s)`` (position: ``P(s) Z(s) + k_m k_e e^{-s T_d}``; torque: ``m s^2 + Z(s) e^{-s T_d}``), which
  counts right-half-plane roots without any phase-margin reasoning;
* ``_simulate_*``: the closed loop in the time domain with a true delay (RK4 on a grid that divides
  T_d, the delayed signal read from a history buffer with cubic Hermite interpolation at half steps).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from titan_driver.control.stability import (
    PositionLoopModel,
    TorqueLoopModel,
    boundary,
    classify,
    classify_position,
    classify_torque,
    loop_transfer_position,
    loop_transfer_torque,
    position_boundary,
    position_branch,
    torque_boundary,
    torque_branch,
)
from titan_driver.errors import StabilityError

# The thesis-scale example: a stiff hydraulic joint loop on the steel plate (1.96e4 lbf/in ~ 3.43e6 N/m).
POS = PositionLoopModel(km=1e6, bm=2e4, mc=100.0, ke=3.43e6, td=0.02)
TRQ = TorqueLoopModel(m=100.0, td=0.02)


# --- independent checks ------------------------------------------------------------------------------


def _char_position(model: PositionLoopModel, j: float, k: float, b: float, s: np.ndarray) -> np.ndarray:
    p = model.mc * s**2 + model.bm * s + model.km
    return p * (j * s**2 + b * s + k) + model.km * model.ke * np.exp(-s * model.td)


def _char_torque(model: TorqueLoopModel, j: float, k: float, b: float, s: np.ndarray) -> np.ndarray:
    return model.m * s**2 + (j * s**2 + b * s + k) * np.exp(-s * model.td)


def _rhp_roots(char, degree: int, w_dense: float) -> int:
    """Right-half-plane roots of a retarded (or mildly neutral) quasi-polynomial with D(0) > 0.

    N = n/2 - (change of arg D(iw), w: 0 -> inf) / pi; the far semicircle contributes n pi.
    """
    w = np.concatenate([np.linspace(0.0, w_dense, 100_001), np.geomspace(w_dense, 1e6 * w_dense, 5_001)[1:]])
    d = char(1j * w)
    assert d[0].real > 0 and abs(d[0].imag) < 1e-9 * abs(d[0])
    phase = np.unwrap(np.angle(d))
    n = degree / 2 - (phase[-1] - phase[0]) / math.pi
    assert abs(n - round(n)) < 0.25, f"argument principle gave a non-integer count {n}"
    return round(n)


def _rhp_position(model: PositionLoopModel, j: float, k: float, b: float) -> int:
    degree = 2 + (2 if j else 1 if b else 0)
    return _rhp_roots(lambda s: _char_position(model, j, k, b, s), degree, 50.0 / max(model.td, 1e-3))


def _rhp_torque(model: TorqueLoopModel, j: float, k: float, b: float) -> int:
    return _rhp_roots(lambda s: _char_torque(model, j, k, b, s), 2, 50.0 / max(model.td, 1e-3))


def _hermite_mid(y0: np.ndarray, y1: np.ndarray, dy0: np.ndarray, dy1: np.ndarray, h: float) -> np.ndarray:
    return 0.5 * (y0 + y1) + h * (dy0 - dy1) / 8.0


def _rk4_delayed(deriv, state0: np.ndarray, delayed_of, td: float, t_end: float, per_delay: int):
    """Integrate ``state' = deriv(state, u)``, ``u`` the delayed signal, returning the first state row.

    ``delayed_of(states, derivs, n, half)`` gives u at grid step n (plus half a step) T_d back.
    """
    h = td / per_delay
    steps = round(t_end / h)
    states = np.zeros((steps + 1, *state0.shape))
    derivs = np.zeros_like(states)
    states[0] = state0
    for n in range(steps):
        y = states[n]
        u0 = delayed_of(states, derivs, n, False)
        um = delayed_of(states, derivs, n, True)
        u1 = delayed_of(states, derivs, n + 1, False)
        k1 = deriv(y, u0)
        derivs[n] = k1
        k2 = deriv(y + 0.5 * h * k1, um)
        k3 = deriv(y + 0.5 * h * k2, um)
        k4 = deriv(y + h * k3, u1)
        states[n + 1] = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return states[:, 0]


def _simulate_position(model: PositionLoopModel, j: float, k: np.ndarray, b: np.ndarray, t_end: float):
    """x(t) of the position based loop (j = 0), batch over points; rest history, x(0) = 1 mm.

    m_c x'' + b_m x' + k_m x = k_m x_a,   b x_a' + k x_a = f(t - T_d),   f = -k_e x.
    """
    assert j == 0
    per_delay = 100
    lag = per_delay
    h = model.td / per_delay

    def deriv(y, xd):
        x, v, xa = y
        return np.array([v, (model.km * (xa - x) - model.bm * v) / model.mc, (-model.ke * xd - k * xa) / b])

    def delayed_x(states, derivs, n, half):
        i = n - lag
        if i < 0:
            return np.zeros_like(k)
        if not half:
            return states[i, 0]
        return _hermite_mid(states[i, 0], states[i + 1, 0], states[i, 1], states[i + 1, 1], h)

    y0 = np.array([np.full_like(k, 1e-3), np.zeros_like(k), np.zeros_like(k)])
    return _rk4_delayed(deriv, y0, delayed_x, model.td, t_end, per_delay)


def _simulate_torque(model: TorqueLoopModel, k: np.ndarray, b: np.ndarray, t_end: float):
    """x(t) of the torque based loop (j = 0): m x'' = -(b x'(t - T_d) + k x(t - T_d)); x(0) = 1 mm."""
    per_delay = 100
    lag = per_delay
    h = model.td / per_delay

    def deriv(y, d):
        _, v = y
        xd, vd = d
        return np.array([v, -(b * vd + k * xd) / model.m])

    def delayed(states, derivs, n, half):
        i = n - lag
        if i < 0:
            return np.zeros((2, *k.shape))
        if not half:
            return states[i]
        acc0 = derivs[i, 1]
        acc1 = derivs[i + 1, 1] if i + 1 < n else -(b * states[i + 1, 1] + k * states[i + 1, 0]) / model.m
        return np.array(
            [
                _hermite_mid(states[i, 0], states[i + 1, 0], states[i, 1], states[i + 1, 1], h),
                _hermite_mid(states[i, 1], states[i + 1, 1], acc0, acc1, h),
            ]
        )

    y0 = np.array([np.full_like(k, 1e-3), np.zeros_like(k)])
    return _rk4_delayed(deriv, y0, delayed, model.td, t_end, per_delay)


def _frequency(x: np.ndarray, t_end: float) -> float:
    """Angular frequency of a growing oscillation from its zero crossings over the last half of the run."""
    tail = x[len(x) // 2 :]
    crossings = np.flatnonzero(np.sign(tail[:-1]) != np.sign(tail[1:]))
    dt = t_end / (len(x) - 1)
    return math.pi * (len(crossings) - 1) / ((crossings[-1] - crossings[0]) * dt)


def _growth(x: np.ndarray) -> np.ndarray:
    """Peak |x| over the last quarter of the run divided by the peak over the second quarter."""
    n = len(x)
    return np.max(np.abs(x[3 * n // 4 :]), axis=0) / np.max(np.abs(x[n // 4 : n // 2]), axis=0)


# --- boundaries ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("j", [0.0, 20.0])
def test_position_boundary_points_are_marginal(j):
    pts = position_boundary(POS, j, points=50)
    assert len(pts) == 50
    for p in pts:
        assert p.k > 0 and p.b > 0
        loop = loop_transfer_position(POS, j, p.k, p.b, p.omega)
        assert abs(loop) == pytest.approx(1.0, abs=1e-9)
        assert abs(cmath.phase(-loop)) < 1e-9  # arg L = -pi (mod 2 pi)


@pytest.mark.parametrize("j", [0.0, 30.0])
def test_torque_boundary_points_are_marginal_and_closed_form(j):
    pts = torque_boundary(TRQ, j, points=50)
    assert len(pts) == 50
    for p in pts:
        loop = loop_transfer_torque(TRQ, j, p.k, p.b, p.omega)
        assert abs(loop) == pytest.approx(1.0, abs=1e-9)
        assert abs(cmath.phase(-loop)) < 1e-9
        wt = p.omega * TRQ.td
        assert p.k == pytest.approx((TRQ.m * math.cos(wt) + j) * p.omega**2, rel=1e-12)
        assert p.b == pytest.approx(TRQ.m * p.omega * math.sin(wt), rel=1e-12)


def test_corrected_phase_equations_hold_on_the_boundary():
    """The phase conditions as corrected in the module doc (four-quadrant angles), not as printed."""
    for p in position_boundary(POS, 0.0, points=20):
        phi_m = math.atan2(POS.bm * p.omega, POS.km - POS.mc * p.omega**2)
        phi_z = math.atan2(p.b * p.omega, p.k)
        assert phi_m + phi_z + p.omega * POS.td == pytest.approx(math.pi, abs=1e-9)
        mag = math.sqrt(
            ((POS.km - p.omega**2 * POS.mc) ** 2 + (POS.bm * p.omega) ** 2) * (p.k**2 + (p.b * p.omega) ** 2)
        )
        assert mag == pytest.approx(POS.km * POS.ke, rel=1e-9)  # (3.24) magnitude, as printed
    for p in torque_boundary(TRQ, 0.0, points=20):
        assert math.atan2(p.b * p.omega, p.k) - p.omega * TRQ.td == pytest.approx(0.0, abs=1e-9)
        assert TRQ.m * p.omega**2 == pytest.approx(math.hypot(p.k, p.b * p.omega), rel=1e-9)  # (3.30)


def test_position_branch_edges_are_where_k_or_b_vanish():
    lo, hi = position_branch(POS, 0.0)
    z_lo = -POS.km * POS.ke * cmath.exp(-1j * lo * POS.td) / (POS.km - POS.mc * lo**2 + 1j * POS.bm * lo)
    z_hi = -POS.km * POS.ke * cmath.exp(-1j * hi * POS.td) / (POS.km - POS.mc * hi**2 + 1j * POS.bm * hi)
    assert abs(z_lo.real) < 1e-6 * abs(z_lo)  # k = 0 at the low end (j = 0)
    assert abs(z_hi.imag) < 1e-6 * abs(z_hi)  # b = 0 at the high end
    # b > 0 ends where phi_m + w T_d = pi
    assert math.atan2(POS.bm * hi, POS.km - POS.mc * hi**2) + hi * POS.td == pytest.approx(math.pi, abs=1e-9)


def test_torque_branch_closed_form():
    assert torque_branch(TRQ, 0.0)[1] == pytest.approx(math.pi / 2 / TRQ.td)
    assert torque_branch(TRQ, 50.0)[1] == pytest.approx(math.acos(-0.5) / TRQ.td)
    assert torque_branch(TorqueLoopModel(100.0, 0.0), 0.0) is None
    assert torque_boundary(TorqueLoopModel(100.0, 0.0), 0.0) == []


def test_given_omegas_off_the_branch_are_dropped():
    lo, hi = position_branch(POS, 0.0)
    pts = position_boundary(POS, 0.0, omegas=[0.5 * lo, 0.5 * (lo + hi), 2 * hi])
    assert [p.omega for p in pts] == [0.5 * (lo + hi)]
    with pytest.raises(StabilityError, match="omegas"):
        position_boundary(POS, 0.0, omegas=[-1.0])


def test_longer_delay_shrinks_the_position_stable_region():
    """Lawrence's figure: more delay pushes the position boundary out (to stiffer, more damped)."""
    peaks = []
    for td in (0.01, 0.02, 0.04):
        model = PositionLoopModel(POS.km, POS.bm, POS.mc, POS.ke, td)
        peaks.append(max(p.b for p in position_boundary(model, 0.0)))
    assert peaks[0] < peaks[1] < peaks[2]


def test_no_delay_position_boundary_exists_and_torque_is_always_stable():
    model = PositionLoopModel(POS.km, POS.bm, POS.mc, POS.ke, 0.0)
    pts = position_boundary(model, 0.0, points=30)
    assert pts and all(p.omega > model.omega_n for p in pts)  # k > 0 needs k_m - m_c w^2 < 0
    # without delay the loop is a polynomial: check against its roots
    for p in pts[::6]:
        for scale, unstable in ((0.8, True), (1.25, False)):
            k, b = p.k * scale, p.b * scale
            poly = np.polymul([model.mc, model.bm, model.km], [b, k])
            poly[-1] += model.km * model.ke
            assert bool(np.roots(poly).real.max() > 0) is unstable
            assert classify_position(model, 0.0, k, b).stable is not unstable
    v = classify_torque(TorqueLoopModel(100.0, 0.0), 0.0, 1e9, 1.0)
    assert v.stable and 0 < v.phase_margin_deg < 90


# --- verdicts against the argument principle --------------------------------------------------------


@pytest.mark.parametrize("j", [0.0, 20.0])
def test_position_verdicts_agree_with_root_count(j):
    ks = np.geomspace(1e3, 1e8, 9)
    bs = np.geomspace(1e2, 1e6, 7)
    for k in ks:
        for b in bs:
            verdict = classify_position(POS, j, k, b)
            assert verdict.stable is (_rhp_position(POS, j, k, b) == 0), (k, b, verdict)


@pytest.mark.parametrize("j", [0.0, 30.0])
def test_torque_verdicts_agree_with_root_count(j):
    ks = np.geomspace(1e1, 1e6, 9)
    bs = np.geomspace(1e0, 3e4, 7)
    for k in ks:
        for b in bs:
            verdict = classify_torque(TRQ, j, k, b)
            assert verdict.stable is (_rhp_torque(TRQ, j, k, b) == 0), (k, b, verdict)


def test_lightly_damped_joint_loop_agrees_with_root_count():
    model = PositionLoopModel(km=1e6, bm=500.0, mc=100.0, ke=3.43e6, td=0.005)
    for k in np.geomspace(1e4, 1e8, 7):
        for b in np.geomspace(1e3, 1e6, 5):
            assert classify_position(model, 0.0, k, b).stable is (_rhp_position(model, 0.0, k, b) == 0), (
                k,
                b,
            )


def test_neutral_torque_loop_with_j_above_m_is_unstable():
    """With j > m the roots of m s^2 + Z e^{-s T_d} tend to e^{-s T_d} = -m/j: Re s -> ln(j/m)/T_d > 0."""
    j, k, b = 150.0, 10.0, 50.0
    assert not classify_torque(TRQ, j, k, b).stable
    assert not classify_torque(TRQ, 100.0, k, b).stable  # j = m: the roots approach the axis
    s = (math.log(j / TRQ.m) + 21j * math.pi) / TRQ.td  # asymptotic guess, branch n = 10
    for _ in range(50):  # Newton on the characteristic function itself
        e = cmath.exp(-s * TRQ.td)
        d = TRQ.m * s**2 + (j * s**2 + b * s + k) * e
        dd = 2 * TRQ.m * s + ((2 * j * s + b) - TRQ.td * (j * s**2 + b * s + k)) * e
        s -= d / dd
    assert abs(TRQ.m * s**2 + (j * s**2 + b * s + k) * cmath.exp(-s * TRQ.td)) < 1e-6 * abs(TRQ.m * s**2)
    assert s.real > 0.5 * math.log(j / TRQ.m) / TRQ.td
    assert classify_torque(TorqueLoopModel(100.0, 0.0), j, k, b).stable  # no delay: (m + j) s^2 + b s + k


def test_margin_sides_of_the_boundary():
    """Just outside the boundary the margin is slightly negative, just inside slightly positive."""
    mid = position_boundary(POS, 0.0, points=11)[5]
    inside, outside = (
        classify_position(POS, 0.0, mid.k * 0.97, mid.b),
        classify_position(POS, 0.0, mid.k * 1.03, mid.b),
    )
    assert not inside.stable and -10 < inside.phase_margin_deg < 0
    assert outside.stable and 0 < outside.phase_margin_deg < 10
    assert inside.crossover_omega == pytest.approx(mid.omega, rel=0.1)
    mid = torque_boundary(TRQ, 0.0, points=11)[5]
    below, above = (
        classify_torque(TRQ, 0.0, mid.k * 0.97, mid.b),
        classify_torque(TRQ, 0.0, mid.k * 1.03, mid.b),
    )
    assert below.stable and 0 < below.phase_margin_deg < 10
    assert not above.stable and -10 < above.phase_margin_deg < 0


def test_marginal_point_has_zero_margin():
    p = position_boundary(POS, 0.0, points=7)[3]
    v = classify_position(POS, 0.0, p.k, p.b)
    assert v.phase_margin_deg == pytest.approx(0.0, abs=1e-6)
    assert v.crossover_omega == pytest.approx(p.omega, rel=1e-9)
    p = torque_boundary(TRQ, 0.0, points=7)[3]
    v = classify_torque(TRQ, 0.0, p.k, p.b)
    assert v.phase_margin_deg == pytest.approx(0.0, abs=1e-6)
    assert v.crossover_omega == pytest.approx(p.omega, rel=1e-9)


def test_no_crossover_gives_none_and_stable():
    v = classify_position(POS, 0.0, 1e8, 1e3)  # |L| <= k_e / k < 1 with a well damped joint loop
    assert v.stable and v.phase_margin_deg is None and v.crossover_omega is None
    v = classify_torque(TRQ, 30.0, 0.0, 0.0)
    assert v.stable and v.phase_margin_deg is None and v.crossover_omega is None


# --- verdicts against the time domain ----------------------------------------------------------------


def test_position_time_domain_well_inside_outside_and_either_side():
    mid = position_boundary(POS, 0.0, points=11)[5]
    k = np.array([3e6, 1e5, mid.k * 1.05, mid.k * 0.95])
    b = np.array([1e5, 1e4, mid.b, mid.b])
    x = _simulate_position(POS, 0.0, k, b, t_end=3.0)
    growth = _growth(x)
    expected = [classify_position(POS, 0.0, ki, bi).stable for ki, bi in zip(k, b, strict=True)]
    assert expected == [True, False, True, False]
    assert growth[0] < 0.05 and growth[1] > 20
    assert growth[2] < 0.9 and growth[3] > 1.1
    assert _frequency(x[:, 3], 3.0) == pytest.approx(mid.omega, rel=0.03)  # it oscillates at the boundary's w


def test_torque_time_domain_well_inside_outside_and_either_side():
    (mid,) = torque_boundary(TRQ, 0.0, omegas=[40.0])  # a point where the oscillation is fast enough to see
    k = np.array([1e4, 1e5, mid.k * 0.95, mid.k * 1.05])
    b = np.array([3e3, 1e3, mid.b, mid.b])
    x = _simulate_torque(TRQ, k, b, t_end=3.0)
    growth = _growth(x)
    expected = [classify_torque(TRQ, 0.0, ki, bi).stable for ki, bi in zip(k, b, strict=True)]
    assert expected == [True, False, True, False]
    assert growth[0] < 0.05 and growth[1] > 20
    assert growth[2] < 0.9 and growth[3] > 1.1
    assert _frequency(x[:, 3], 3.0) == pytest.approx(mid.omega, rel=0.03)  # it oscillates at the boundary's w


# --- input checks ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: PositionLoopModel(0.0, 2e4, 100.0, 3e6, 0.02), "km"),
        (lambda: PositionLoopModel(1e6, 2e4, -1.0, 3e6, 0.02), "mc"),
        (lambda: PositionLoopModel(1e6, 2e4, 100.0, 3e6, math.nan), "td"),
        (lambda: TorqueLoopModel(-5.0, 0.02), "m"),
        (lambda: classify_position(POS, 0.0, -1.0, 1.0), "impedance k"),
        (lambda: classify_torque(TRQ, -1.0, 1.0, 1.0), "impedance j"),
        (lambda: classify_position(POS, 0.0, 0.0, 0.0), "undefined"),
        (lambda: position_boundary(POS, 0.0, points=1), "points"),
    ],
)
def test_bad_input_raises_stability_error(make, match):
    with pytest.raises(StabilityError, match=match):
        make()


def test_dispatch_by_model_type():
    assert boundary(TRQ, 0.0, points=5) == torque_boundary(TRQ, 0.0, points=5)
    assert classify(POS, 0.0, 3e6, 1e5) == classify_position(POS, 0.0, 3e6, 1e5)
