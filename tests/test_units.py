"""Units: values with units in, SI out; wrong dimensions and junk text say what was expected."""

from __future__ import annotations

import math

import pytest

from titan_driver import units

LBF = 4.4482216152605
INCH = 0.0254


@pytest.mark.parametrize(
    ("text", "kind", "expected"),
    [
        ("20 lbf", units.FORCE, 20 * LBF),  # 88.964 N: the thesis's desired force
        ("1.96e4 lbf/in", units.STIFFNESS, 1.96e4 * LBF / INCH),  # 3.4325e6 N/m: the steel plate
        ("0.5 in/s", units.VELOCITY, 0.5 * INCH),
        ("11.8 ozf", units.FORCE, 11.8 / 16 * LBF),  # JR3 force resolution
        ("135 deg", units.ANGLE, 135 * math.pi / 180),
        ("30 deg/s", units.ANGULAR_VELOCITY, math.pi / 6),
        ("4000 lbf*in", units.MOMENT, 4000 * LBF * INCH),
        ("200 ms", units.TIME, 0.2),
        ("3000 psi", units.PRESSURE, 3000 * LBF / INCH**2),
        ("  2 in  ", units.LENGTH, 2 * INCH),
    ],
)
def test_to_si_converts_units(text: str, kind: units.Kind, expected: float) -> None:
    assert units.to_si(text, kind) == pytest.approx(expected, rel=1e-12)


def test_thesis_numbers() -> None:
    assert units.to_si("20 lbf", units.FORCE) == pytest.approx(88.964, abs=5e-4)
    assert units.to_si("1.96e4 lbf/in", units.STIFFNESS) == pytest.approx(3.4325e6, rel=1e-4)
    assert units.to_si("11.8 ozf", units.FORCE) == pytest.approx(3.2806, abs=1e-4)


@pytest.mark.parametrize("value", [3, 2.5, -0.25, "7.5", " 1e3 "])
def test_bare_numbers_are_si(value: object) -> None:
    assert units.to_si(value, units.FORCE) == float(value)  # type: ignore[arg-type]
    assert units.to_si(value, units.STIFFNESS) == float(value)  # type: ignore[arg-type]


def test_wrong_dimension_names_value_and_expected_kind() -> None:
    with pytest.raises(ValueError) as info:
        units.to_si("20 lbf", units.VELOCITY)
    text = str(info.value)
    assert "'20 lbf' is not a velocity" in text
    assert "in/s" in text  # the example of what would be right


def test_wrong_dimension_for_angle_uses_an() -> None:
    with pytest.raises(ValueError, match=r"'2 m' is not an angle: expected a unit like '1.2 rad' or '135 deg'"):
        units.to_si("2 m", units.ANGLE)


@pytest.mark.parametrize("text", ["abc xyz", "20 lbz", "", "12 N ("])
def test_junk_text_is_a_clear_error(text: str) -> None:
    with pytest.raises(ValueError, match=r"cannot read .* as a force \('89 N' or '20 lbf'\)"):
        units.to_si(text, units.FORCE)


@pytest.mark.parametrize("value", [True, None, [1, 2], {"a": 1}])
def test_non_numbers_are_rejected(value: object) -> None:
    with pytest.raises(ValueError, match=r"expected a force"):
        units.to_si(value, units.FORCE)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "nan", "-inf", "inf N"])
def test_non_finite_values_are_rejected(value: object) -> None:
    with pytest.raises(ValueError, match=r"not a finite force"):
        units.to_si(value, units.FORCE)


def test_display_conversions_invert_si() -> None:
    assert units.newton_to_lbf(88.96443230521) == pytest.approx(20.0, rel=1e-12)
    assert units.metre_to_inch(0.0127) == pytest.approx(0.5, rel=1e-12)
    assert units.newton_metre_to_lbf_in(451.93932) == pytest.approx(4000.0, rel=1e-6)
    assert units.stiffness_to_lbf_per_in(3432485.97) == pytest.approx(1.96e4, rel=1e-8)


SAMPLES = [1, 20, 0.5, 1.96e4, -3, 135, 11.8, 4000, 0.0127, 1e-9, 2.5e6, 0.2]


@pytest.mark.parametrize("unit", sorted(units.FAST_UNITS))
def test_every_unit_converted_without_pint_gives_pints_value_to_the_bit(unit: str) -> None:
    ureg = units._registry()
    dimension = units.FAST_UNITS[unit][1]
    kind = units.Kind("checked", dimension, dimension)
    for x in SAMPLES:
        slow = float(ureg.Quantity(f"{x!r} {unit}").to(ureg.Quantity(1, dimension).units).magnitude)
        assert units._fast_si(f"{x!r} {unit}", kind) == slow, (x, unit)
        assert units.to_si(f"{x!r} {unit}", kind) == slow


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("20 lbf", units.LENGTH),  # a force where a length is expected: pint's dimension error, as before
        ("2 in", units.FORCE),
        ("135 deg", units.DIMENSIONLESS),  # pint takes it (an angle is dimensionless there); the table does not
        ("20lbf", units.FORCE),  # no space: pint parses it
        ("20 lbf ", units.FORCE),
        ("1e3 N*m", units.Kind("rotational stiffness", "N m/rad", "N*m")),
    ],
)
def test_text_outside_the_table_goes_to_pint_with_the_same_outcome(text: str, kind: units.Kind) -> None:
    ureg = units._registry()
    try:
        quantity = ureg.Quantity(text.strip())
        target = ureg.Quantity(1, kind.pint_unit) if kind.pint_unit else ureg.Quantity(1)
        expected: float | None = (
            float(quantity.to(target.units).magnitude) if quantity.dimensionality == target.dimensionality else None
        )
    except Exception:
        expected = None
    if expected is None:
        with pytest.raises(ValueError, match=r"not|cannot read"):
            units.to_si(text, kind)
    else:
        assert units.to_si(text, kind) == expected


def test_the_shipped_configuration_loads_without_importing_pint() -> None:
    """Start-up: every unit in config/*.yaml is in the table (pint's import and parsing cost 0.3-0.4 s)."""
    import subprocess
    import sys

    probe = "import sys; from titan_driver.config import load_config; load_config(); print('pint' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
