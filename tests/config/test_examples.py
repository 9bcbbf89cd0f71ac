"""The example configurations shipped in config/examples validate and mean what their names say."""

from __future__ import annotations

from pathlib import Path

import pytest

from titan_driver.config import DEFAULT_CONFIG_DIR, load_config
from titan_driver.units import LBF

EXAMPLES = sorted((DEFAULT_CONFIG_DIR / "examples").glob("*.yaml"))


def test_there_are_examples() -> None:
    assert len(EXAMPLES) >= 3


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_loads_over_the_defaults(path: Path) -> None:
    config = load_config([path])
    thresholds = config.control.fma.thresholds
    if path.stem.startswith("fma-"):
        _, amount, dof = path.stem.split("-")
        index = "xyz".index(dof)
        assert thresholds[index] == pytest.approx(float(amount.removesuffix("lbf")) * LBF)
        assert all(t == 0 for i, t in enumerate(thresholds) if i != index)
