"""Units: configuration values may carry a unit (``20 lbf``, ``1.96e4 lbf/in``); inside everything is SI.

Parsing goes through pint; a bare number is taken as SI. ``Kind`` names the physical quantity a value
must have, so that ``20 lbf`` where a length is expected is an error that says so.
Display helpers convert SI to the units Titan operators think in (lbf, in, in-lbf).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

LBF = 4.4482216152605  # N per pound-force
INCH = 0.0254  # m per inch
LBF_IN = LBF * INCH  # N m per inch-pound-force
LBF_PER_IN = LBF / INCH  # N/m per lbf/in


@dataclass(frozen=True)
class Kind:
    """A physical quantity: its name, the SI unit shown to people, and a pint unit of that dimension."""

    name: str
    si_unit: str
    pint_unit: str


LENGTH = Kind("length", "m", "m")
ANGLE = Kind("angle", "rad", "rad")
FORCE = Kind("force", "N", "N")
MOMENT = Kind("moment", "N m", "N*m")
STIFFNESS = Kind("stiffness", "N/m", "N/m")
DAMPING = Kind("damping", "N s/m", "N*s/m")
MASS = Kind("mass", "kg", "kg")
INERTIA = Kind("moment of inertia", "kg m^2", "kg*m^2")
TIME = Kind("time", "s", "s")
FREQUENCY = Kind("frequency", "Hz", "Hz")
VELOCITY = Kind("velocity", "m/s", "m/s")
ANGULAR_VELOCITY = Kind("angular velocity", "rad/s", "rad/s")
PRESSURE = Kind("pressure", "Pa", "Pa")
BITRATE = Kind("bit rate", "bit/s", "1/s")
DIMENSIONLESS = Kind("dimensionless number", "", "")


@functools.cache
def _registry() -> Any:
    import pint

    try:  # the parsed definitions cached on disk: ten times faster start-up (slow machines, the test VM)
        return pint.UnitRegistry(cache_folder=":auto:")
    except OSError:
        return pint.UnitRegistry()


def to_si(value: object, kind: Kind) -> float:
    """Return ``value`` in the SI unit of ``kind``; raise ValueError saying what was expected.

    ``value`` is a bare number (already SI) or a string with a unit such as ``"0.5 in/s"``.
    """
    if isinstance(value, bool):
        raise ValueError(f"expected {_a(kind.name)} ({_example(kind)}), got {value!r}")
    if isinstance(value, int | float):
        return _finite(float(value), value, kind)
    if not isinstance(value, str):
        raise ValueError(f"expected {_a(kind.name)} ({_example(kind)}), got {value!r}")
    text = value.strip()
    try:
        number: float | None = float(text)
    except ValueError:
        number = None
    if number is not None:
        return _finite(number, value, kind)
    ureg = _registry()
    try:
        quantity = ureg.Quantity(text)
    except Exception as exc:  # pint raises several unrelated types for bad text
        raise ValueError(f"cannot read {value!r} as {_a(kind.name)} ({_example(kind)}): {exc}") from exc
    target = ureg.Quantity(1, kind.pint_unit) if kind.pint_unit else ureg.Quantity(1)
    if quantity.dimensionality != target.dimensionality:
        raise ValueError(
            f"{value!r} is not {_a(kind.name)}: expected a unit like {_example(kind)}, "
            f"got dimension {quantity.dimensionality}"
        )
    return _finite(float(quantity.to(target.units).magnitude), value, kind)


def _a(name: str) -> str:
    return f"an {name}" if name[0] in "aeiou" else f"a {name}"


def _finite(number: float, value: object, kind: Kind) -> float:
    """NaN and infinity are never a valid setting (a limit of inf would disable a check silently)."""
    if not math.isfinite(number):
        raise ValueError(f"{value!r} is not a finite {kind.name} ({_example(kind)})")
    return number


def _example(kind: Kind) -> str:
    examples = {
        "length": "'0.5 m' or '20 in'",
        "angle": "'1.2 rad' or '135 deg'",
        "force": "'89 N' or '20 lbf'",
        "moment": "'10 N*m' or '4000 lbf*in'",
        "stiffness": "'3.4e6 N/m' or '1.96e4 lbf/in'",
        "damping": "'2000 N*s/m' or '10 lbf*s/in'",
        "time": "'0.2 s' or '200 ms'",
        "frequency": "'50 Hz'",
        "velocity": "'0.0127 m/s' or '0.5 in/s'",
        "angular velocity": "'0.5 rad/s' or '30 deg/s'",
        "pressure": "'207 bar' or '3000 psi'",
    }
    return examples.get(kind.name, f"a number in {kind.si_unit or 'no unit'}")


# Display conversions (SI -> operator units)
def newton_to_lbf(value: float) -> float:
    return value / LBF


def metre_to_inch(value: float) -> float:
    return value / INCH


def newton_metre_to_lbf_in(value: float) -> float:
    return value / LBF_IN


def stiffness_to_lbf_per_in(value: float) -> float:
    return value / LBF_PER_IN
