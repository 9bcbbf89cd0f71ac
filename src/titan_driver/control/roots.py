"""Brent's root finder for a bracketed scalar function, without scipy.

The stability guard finds the edges of the stable region and the gain crossover with a bracketed root
search when the driver starts. ``scipy.optimize`` was the only reason the driver imported scipy: 0.6 s of
every start-up on this machine and about 40 s in the emulated HIL VM. :func:`brentq` is a line-by-line port
of scipy's ``brentq.c`` (Brent 1973, with Chandrupatla's extrapolation test as scipy has it), so it takes the
same steps and returns the same root for the same ``xtol``, ``rtol`` and function (tests/control/test_roots.py
compares the two).
"""

from __future__ import annotations

import math
from collections.abc import Callable

DEFAULT_XTOL = 2e-12
DEFAULT_RTOL = 4 * 2.220446049250313e-16  # scipy's default: four machine epsilons
DEFAULT_MAXITER = 100


class RootNotBracketed(ValueError):
    """``f(a)`` and ``f(b)`` have the same sign: there is no root to find between them."""


class RootNotConverged(RuntimeError):
    """The search did not reach the tolerance within ``maxiter`` steps."""


def brentq(
    f: Callable[[float], float],
    a: float,
    b: float,
    *,
    xtol: float = DEFAULT_XTOL,
    rtol: float = DEFAULT_RTOL,
    maxiter: int = DEFAULT_MAXITER,
) -> float:
    """A root of ``f`` in ``[a, b]`` (``f(a)`` and ``f(b)`` of opposite signs), to ``xtol + rtol * |x|``."""
    if not xtol > 0.0:
        raise ValueError(f"xtol must be > 0, got {xtol!r}")
    if not rtol >= DEFAULT_RTOL:
        raise ValueError(f"rtol must be at least {DEFAULT_RTOL!r}, got {rtol!r}")
    xpre, xcur = float(a), float(b)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = float(f(xpre)), float(f(xcur))
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise RootNotBracketed(f"f({xpre!r}) = {fpre!r} and f({xcur!r}) = {fcur!r} have the same sign")
    for _ in range(maxiter):
        if fpre != 0.0 and fcur != 0.0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):  # a good short step
                spre, scur = scur, stry
            else:  # bisect
                spre = scur = sbis
        else:  # bisect
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = float(f(xcur))
    raise RootNotConverged(f"no root within {xtol!r} + {rtol!r} |x| after {maxiter} steps (last x {xcur!r})")
