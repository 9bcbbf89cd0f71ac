"""PNG figures, shared by ``titan report --plot`` and ``titan experiment contact --plot``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Axes:
    """One panel: curves, horizontal lines (thresholds, limits) and vertical marks (trips)."""

    ylabel: str
    curves: list[tuple[np.ndarray, np.ndarray, str]] = field(default_factory=list)
    hlines: list[tuple[float, str]] = field(default_factory=list)
    marks: list[tuple[float, str]] = field(default_factory=list)
    title: str = ""


def figure(path: Path, panels: Sequence[Axes], title: str, xlabel: str = "time (s)", columns: int = 1) -> Path:
    """Write one PNG with ``panels`` stacked (or in ``columns``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(8 * columns / (1 if columns == 1 else 1.4), 2.2 + 1.8 * rows),
                             sharex=True, squeeze=False)  # fmt: skip
    for ax, panel in zip(axes.flat, panels, strict=False):
        for x, y, label in panel.curves:
            style = {"color": "tab:red", "linestyle": "--"} if label in ("FMA threshold", "") else {}
            ax.plot(x, y, label=label or None, linewidth=1.0, **style)
        for value, label in panel.hlines:
            ax.axhline(value, color="tab:red", linestyle="--", linewidth=0.8, label=label)
        for at, label in panel.marks:
            ax.axvline(at, color="black", linestyle=":", linewidth=1.0)
            ax.annotate(label, (at, 1.0), xycoords=("data", "axes fraction"), fontsize=7, va="top", rotation=90)
        ax.set_ylabel(panel.ylabel)
        if panel.title:
            ax.set_title(panel.title, fontsize=9)
        ax.grid(True, alpha=0.4)
        if panel.curves or panel.hlines:
            ax.legend(fontsize=7, loc="best")
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel(xlabel)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
