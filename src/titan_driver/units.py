"""Units: configuration values may carry a unit (``20 lbf``, ``1.96e4 lbf/in``); inside everything is SI.

Parsing goes through pint (the shipped files' units through :data:`FAST_UNITS`, pint's own factors); a bare
number is taken as SI. ``Kind`` names the physical quantity a value must have, so that ``20 lbf`` where a
length is expected is an error that says so.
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


# The units of the shipped configuration, converted without pint: importing pint and parsing a value's unit
# with it took 0.2-0.4 s of every process's start-up here (the driver, the simulator, each CLI call), some
# 15x that in the emulated test VM. Each entry is (SI factor, the pint unit of its dimension); a kind takes it
# only where its own pint unit is that same string, so the dimensions agree exactly, and any other text or
# pairing goes to pint as before (its conversions and its error messages). The factors are pint's own, to the
# last bit (the pound-force ones differ from LBF above in the last place: pint derives them from the pound and
# standard gravity), so a value converts the same on either path; tests/test_units.py checks every entry.
FAST_UNITS: dict[str, tuple[float, str]] = {
    "m": (1.0, "m"),
    "mm": (1e-3, "m"),
    "cm": (1e-2, "m"),
    "in": (INCH, "m"),
    "rad": (1.0, "rad"),
    "deg": (math.pi / 180.0, "rad"),
    "N": (1.0, "N"),
    "lbf": (4.4482216152605005, "N"),
    "ozf": (0.2780138509537813, "N"),
    "N*m": (1.0, "N*m"),
    "lbf*in": (0.11298482902761671, "N*m"),
    "N/m": (1.0, "N/m"),
    "lbf/in": (175.12683524647645, "N/m"),
    "N*s/m": (1.0, "N*s/m"),
    "N*m*s": (1.0, "N*m*s"),
    "kg": (1.0, "kg"),
    "kg*m": (1.0, "kg*m"),
    "kg*m^2": (1.0, "kg*m^2"),
    "s": (1.0, "s"),
    "ms": (1e-3, "s"),
    "min": (60.0, "s"),
    "Hz": (1.0, "Hz"),
    "kHz": (1e3, "Hz"),
    "m/s": (1.0, "m/s"),
    "mm/s": (1e-3, "m/s"),
    "in/s": (INCH, "m/s"),
    "rad/s": (1.0, "rad/s"),
    "deg/s": (math.pi / 180.0, "rad/s"),
}


def _fast_si(text: str, kind: Kind) -> float | None:
    """``text`` in SI where it is a number and one of :data:`FAST_UNITS` that ``kind`` takes, else None."""
    number, _, unit = text.partition(" ")
    entry = FAST_UNITS.get(unit.strip())
    if entry is None or entry[1] != kind.pint_unit or "_" in number:  # 1_000: Python's float takes it, pint need not
        return None
    try:
        value = float(number)
    except ValueError:
        return None
    return value * entry[0]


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
    fast = _fast_si(text, kind)
    if fast is not None:
        return _finite(fast, value, kind)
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
