"""Pure formatting for the panels: units, bars, sparklines. No Textual here, so it is easy to test."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from titan_driver.units import INCH, LBF, LBF_IN

SPARK = "▁▂▃▄▅▆▇█"


@dataclass(frozen=True)
class Units:
    """Display units: SI (N, m, N m) or the Titan operators' lbf, in, in-lbf. Angles in degrees."""

    imperial: bool = False

    @property
    def force_unit(self) -> str:
        return "lbf" if self.imperial else "N"

    @property
    def length_unit(self) -> str:
        return "in" if self.imperial else "m"

    @property
    def moment_unit(self) -> str:
        return "in-lbf" if self.imperial else "N m"

    def force(self, newtons: float) -> float:
        return newtons / LBF if self.imperial else newtons

    def length(self, metres: float) -> float:
        return metres / INCH if self.imperial else metres

    def moment(self, newton_metres: float) -> float:
        return newton_metres / LBF_IN if self.imperial else newton_metres

    def dof(self, index: int, si_value: float) -> float:
        """A Cartesian DOF value (force for 0..2, moment for 3..5) in display units."""
        return self.force(si_value) if index < 3 else self.moment(si_value)

    def dof_to_si(self, index: int, value: float) -> float:
        if not self.imperial:
            return value
        return value * LBF if index < 3 else value * LBF_IN

    def dof_unit(self, index: int) -> str:
        return self.force_unit if index < 3 else self.moment_unit


def num(value: float | None, fmt: str = "{:7.2f}", width: int = 7) -> str:
    """A number, or dashes for a missing (null) value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-" * (width - 2) + "  "[: max(0, width - (width - 2))]
    return fmt.format(value)


def limit_bar(value: float | None, lower: float | None, upper: float | None, width: int = 12) -> str:
    """``[----|-----]`` with the marker at the value's place between the limits."""
    inner = width - 2
    if value is None or lower is None or upper is None or upper <= lower:
        return "[" + "?" * inner + "]"
    frac = min(max((value - lower) / (upper - lower), 0.0), 1.0)
    pos = min(int(frac * inner), inner - 1)
    return "[" + "─" * pos + "●" + "─" * (inner - pos - 1) + "]"


def fill_bar(value: float | None, threshold: float | None, width: int = 10) -> str:
    """|value| against a threshold: full at the threshold, ``!`` marks beyond it."""
    if value is None or not threshold:
        return "·" * width
    frac = abs(value) / threshold
    filled = min(round(frac * width), width)
    bar = "█" * filled + "·" * (width - filled)
    return bar[:-1] + "!" if frac > 1.0 else bar


def sparkline(values: Sequence[float], width: int) -> str:
    """The last ``width`` values, scaled between their min and max."""
    vals = list(values)[-width:]
    if not vals:
        return ""
    lo, hi = min(vals), max(vals)
    span = hi - lo
    if span <= 1e-12:
        return SPARK[0] * len(vals)
    return "".join(SPARK[min(int((v - lo) / span * (len(SPARK) - 1) + 0.5), len(SPARK) - 1)] for v in vals)
