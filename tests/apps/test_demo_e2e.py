"""End to end: `titan demo` in tmux (80x24), jog +Z with the keys, read the screen, freeze.

This drives the real program the way an operator does: keys in, characters out.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time

import pytest

from tests.station_fixture import free_port

pytestmark = pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (./run test installs it)")

SESSION = "titan-demo-e2e"


def tmux(*args: str) -> str:
    return subprocess.run(["tmux", *args], check=True, capture_output=True, text=True).stdout


def screen() -> str:
    return tmux("capture-pane", "-p", "-t", SESSION)


def wait_screen(pattern: str, timeout: float = 90.0) -> re.Match[str]:
    deadline = time.monotonic() + timeout
    text = ""
    while time.monotonic() < deadline:
        text = screen()
        match = re.search(pattern, text)
        if match:
            return match
        time.sleep(0.3)
    raise AssertionError(f"{pattern!r} never appeared; the screen:\n{text}")


def tool_z(text: str) -> float:
    match = re.search(r"\bz\s+(-?\d+\.\d+)", text)
    assert match, f"no tool z on the screen:\n{text}"
    return float(match.group(1))


@pytest.fixture
def demo(tmp_path):
    subprocess.run(["tmux", "kill-session", "-t", SESSION], capture_output=True)
    # On a loaded 2-core machine tmux, the console and the station share the cores: wider watchdogs
    # keep a late heartbeat from freezing the arm in the middle of the test.
    overlay = tmp_path / "loaded-machine.yaml"
    overlay.write_text("arm: {heartbeat_timeout: 1.5 s}\njr3: {stale_timeout: 1 s}\n")
    command = (
        f"{sys.executable} -m titan_driver.apps.cli.main demo --listen tcp/127.0.0.1:{free_port()} --config {overlay}"
    )
    tmux("new-session", "-d", "-s", SESSION, "-x", "80", "-y", "24", command)
    yield
    subprocess.run(["tmux", "send-keys", "-t", SESSION, "C-q"], capture_output=True)
    time.sleep(1.0)
    subprocess.run(["tmux", "kill-session", "-t", SESSION], capture_output=True)


def test_jog_plus_z_with_the_keys_then_freeze(demo) -> None:
    wait_screen(r"LINK OK")
    wait_screen(r"mode\s+cartesian")
    time.sleep(1.0)
    z0 = tool_z(screen())
    end = time.monotonic() + 3.0
    while time.monotonic() < end:  # holding the key: the terminal repeats it
        tmux("send-keys", "-t", SESSION, "r")
        time.sleep(0.05)
    time.sleep(0.5)
    z1 = tool_z(screen())
    assert z1 > z0 + 0.005, f"+Z jog moved the tool from z={z0} to z={z1} m"
    tmux("send-keys", "-t", SESSION, "Space")
    wait_screen(r"FROZEN|frozen", timeout=10)
    z_frozen = tool_z(screen())
    for _ in range(20):
        tmux("send-keys", "-t", SESSION, "r")
        time.sleep(0.05)
    time.sleep(1.0)
    assert abs(tool_z(screen()) - z_frozen) < 0.002, "the arm moved while frozen"
