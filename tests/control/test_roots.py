"""The driver's own Brent root finder takes scipy's steps: the same roots, to the bit, on the guard's kind of
function, and the same refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq as scipy_brentq

from titan_driver.control.roots import RootNotBracketed, RootNotConverged, brentq

CASES = [  # (f, a, b, the root)
    (lambda x: x**3 - 2.0 * x - 5.0, 2.0, 3.0, 2.0945514815423265),
    (math.cos, 0.0, 3.0, math.pi / 2),
    (lambda x: math.exp(x) - 10.0, -5.0, 10.0, math.log(10.0)),
    (lambda x: math.atan(x - 1.234567), -50.0, 100.0, 1.234567),  # flat far from the root: bisection steps
    (lambda x: math.tanh(80.0 * (x - 0.3)), 0.0, 1.0, 0.3),  # steep at the root, flat elsewhere
    (lambda x: math.log10(x) - 2.5, 1.0, 1e4, 10**2.5),  # a gain crossover in log scale, as the guard searches
]


@pytest.mark.parametrize("case", range(len(CASES)))
@pytest.mark.parametrize("tol", [1e-13, 1e-14, 1e-6])
def test_the_same_root_as_scipy_to_the_bit(case: int, tol: float) -> None:
    f, a, b, root = CASES[case]
    ours = brentq(f, a, b, xtol=tol, rtol=tol)
    assert ours == scipy_brentq(f, a, b, xtol=tol, rtol=tol)
    assert abs(ours - root) <= 2 * (tol + tol * abs(root)) + 1e-15 * abs(root)


def test_the_same_root_on_random_polynomials() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        coefficients = rng.normal(size=4)
        f = np.polynomial.Polynomial(coefficients)
        a, b = -10.0, 10.0
        if math.copysign(1.0, f(a)) == math.copysign(1.0, f(b)):
            continue
        assert brentq(f, a, b, xtol=1e-13, rtol=1e-13) == scipy_brentq(f, a, b, xtol=1e-13, rtol=1e-13)


def test_an_end_that_is_a_root_is_returned() -> None:
    assert brentq(lambda x: x - 1.0, 1.0, 2.0) == 1.0
    assert brentq(lambda x: x - 2.0, 1.0, 2.0) == 2.0


def test_no_sign_change_is_refused_with_both_values() -> None:
    with pytest.raises(RootNotBracketed, match="same sign"):
        brentq(lambda x: x * x + 1.0, -1.0, 1.0)


def test_too_few_steps_is_an_error_not_a_wrong_root() -> None:
    with pytest.raises(RootNotConverged):
        brentq(math.cos, 0.0, 3.0, xtol=1e-15, rtol=1e-15, maxiter=2)
    # a root of multiplicity five to 1e-13: scipy gives up after its 100 steps, and so does this one
    with pytest.raises(RuntimeError):
        scipy_brentq(lambda x: (x - 0.3) ** 5, 0.0, 1.0, xtol=1e-13, rtol=1e-13)
    with pytest.raises(RootNotConverged):
        brentq(lambda x: (x - 0.3) ** 5, 0.0, 1.0, xtol=1e-13, rtol=1e-13)


@pytest.mark.parametrize("kwargs", [{"xtol": 0.0}, {"rtol": 1e-17}])
def test_tolerances_below_what_floats_hold_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="tol"):
        brentq(math.cos, 0.0, 3.0, **kwargs)
