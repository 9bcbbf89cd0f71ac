"""Suite-wide test set-up. The hardware-in-the-loop machinery lives in tests/hil/conftest.py."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

_HIL_DIR = Path(__file__).parent / "hil"


def pytest_runtest_setup(item: pytest.Item) -> None:
    """A `hil` test outside tests/hil would run without vcan0 or the VM: say so instead."""
    if item.get_closest_marker("hil") is not None and _HIL_DIR not in item.path.parents:
        pytest.fail(f"{item.nodeid} is marked hil but HIL tests must live under {_HIL_DIR}", pytrace=False)


@pytest.fixture(scope="session", autouse=True)
def _suite_tmpdir() -> Iterator[Path]:
    """Every temporary file of the suite, and of the processes it starts (stations, demos, hubs), in one directory
    of the run's own, removed when the run ends. The demo keeps its logs after it exits, and a test that kills a
    station outright on purpose gives it no chance to clean up: in /tmp both stayed for good (16 entries a run).
    In the machine's own temporary directory, not under pytest's base directory: in the VM that one is the
    host's, shared, where a unix socket cannot be created."""
    path = Path(tempfile.mkdtemp(prefix="titan-tests-"))
    patch = pytest.MonkeyPatch()
    patch.setenv("TMPDIR", str(path))
    patch.setattr(tempfile, "tempdir", str(path))
    yield path
    patch.undo()
    shutil.rmtree(path, ignore_errors=True)
