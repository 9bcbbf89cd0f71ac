"""Suite-wide test set-up. The hardware-in-the-loop machinery lives in tests/hil/conftest.py."""

from __future__ import annotations

from pathlib import Path

import pytest

_HIL_DIR = Path(__file__).parent / "hil"


def pytest_runtest_setup(item: pytest.Item) -> None:
    """A `hil` test outside tests/hil would run without vcan0 or the VM: say so instead."""
    if item.get_closest_marker("hil") is not None and _HIL_DIR not in item.path.parents:
        pytest.fail(f"{item.nodeid} is marked hil but HIL tests must live under {_HIL_DIR}", pytrace=False)
