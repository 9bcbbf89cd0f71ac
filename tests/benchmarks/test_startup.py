"""The start-up benchmark's clock: lines timed from the exec, in order, and the process stopped after."""

from __future__ import annotations

import sys
import time

import pytest

from benchmarks.startup import _time_to_lines

CHILD = """
import sys, time
print("first line", file=sys.stderr, flush=True)
time.sleep(0.3)
print("second line", file=sys.stderr, flush=True)
time.sleep(60)
"""


def test_each_line_is_timed_from_the_exec_and_the_process_is_stopped_after_the_last() -> None:
    t0 = time.monotonic()
    first, second = _time_to_lines([sys.executable, "-c", CHILD], ("first", "second"))
    # The child prints the second line at least 0.3 s after its exec; the gap between the two readings can be
    # shorter (the first line may be read late: 0.2997 s once, in CI), the second reading never earlier.
    assert 0.0 < first < second and second >= 0.3
    assert time.monotonic() - t0 < 20.0, "the child was not stopped after its last awaited line"


def test_a_line_that_never_comes_is_an_error_naming_it() -> None:
    with pytest.raises(RuntimeError, match="third"):
        _time_to_lines([sys.executable, "-c", "import sys; print('first', file=sys.stderr)"], ("first", "third"))
