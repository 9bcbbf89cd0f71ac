"""End to end: `titan demo` in tmux (80x24), jog +Z with the keys, read the screen, freeze; and stop it.

This drives the real program the way an operator does: keys in, characters out, with the shipped
watchdogs. It observes the arm too: the driver's status and the simulator's true joints (``--report-dir``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.station_fixture import alive, fifo_permitted, free_port, wait_for
from titan_driver.wire.endpoints import RECEIVE_PRIORITY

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


def read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def start_demo(reports: Path, *extra: str) -> None:
    subprocess.run(["tmux", "kill-session", "-t", SESSION], capture_output=True)
    command = (
        f"{sys.executable} -m titan_driver.apps.cli.main demo --listen tcp/127.0.0.1:{free_port()} "
        f"--report-dir {reports} {' '.join(extra)}"
    )
    tmux("new-session", "-d", "-s", SESSION, "-x", "80", "-y", "24", command)


def station_pids(reports: Path) -> dict[str, int]:
    """Every process of the station: demo, hub, sim, driver and the driver's telemetry side."""
    own = wait_for(lambda: read(reports / "demo.json"), timeout=90, what="the demo's pids")
    side = wait_for(lambda: (read(reports / "driver.json").get("pids") or {}).get("telemetry"), what="the side")
    return {**own, "telemetry": side}


def zenoh_receive_levels(pid: int) -> set[tuple[int, int]]:
    """(policy, priority) of the process's zenoh receive threads (named rx-N)."""
    levels = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        if Path(f"/proc/{pid}/task/{tid}/comm").read_text().startswith("rx-"):
            levels.add((os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority))
    return levels


@pytest.fixture
def demo(tmp_path):
    reports = tmp_path / "reports"
    start_demo(reports)
    yield reports
    subprocess.run(["tmux", "send-keys", "-t", SESSION, "C-q"], capture_output=True)
    time.sleep(1.0)
    subprocess.run(["tmux", "kill-session", "-t", SESSION], capture_output=True)


def test_jog_plus_z_with_the_keys_then_freeze(demo) -> None:
    wait_screen(r"LINK OK")
    wait_screen(r"mode\s+cartesian")
    pids = station_pids(demo)
    assert len(set(pids.values())) == len(pids) >= 4, f"sim, driver, telemetry side, console: {pids}"
    if fifo_permitted():  # the console takes telemetry in ahead of ordinary processes, its UI stays one of them
        assert zenoh_receive_levels(pids["demo"]) == {(os.SCHED_FIFO, RECEIVE_PRIORITY)}
        assert os.sched_getscheduler(pids["demo"]) == os.SCHED_OTHER
    time.sleep(1.0)
    z0 = tool_z(screen())
    end = time.monotonic() + 3.0
    while time.monotonic() < end:  # holding the key: the terminal repeats it
        tmux("send-keys", "-t", SESSION, "r")
        time.sleep(0.05)
    time.sleep(0.5)
    z1 = tool_z(screen())
    driver = read(demo / "driver.json")
    assert z1 > z0 + 0.005, (
        f"+Z jog moved the tool from z={z0} to z={z1} m; driver {driver.get('mode')} {driver.get('fault')}, "
        f"telemetry side {driver.get('telemetry_side')}, screen:\n{screen()}"
    )
    tmux("send-keys", "-t", SESSION, "Space")
    wait_screen(r"FROZEN|frozen", timeout=10)
    driver = wait_for(lambda: (r := read(demo / "driver.json")).get("mode") == "frozen" and r, what="driver frozen")
    time.sleep(0.6)  # reports are refreshed every 0.25 s
    z_frozen = tool_z(screen())
    command = read(demo / "driver.json")["joints"]["command"]
    q_arm = read(demo / "sim.json")["q"]
    for _ in range(20):
        tmux("send-keys", "-t", SESSION, "r")
        time.sleep(0.05)
    time.sleep(1.0)
    assert abs(tool_z(screen()) - z_frozen) < 0.002, "the console shows the arm moving while frozen"
    driver = read(demo / "driver.json")
    assert driver["mode"] == "frozen", f"the driver left the freeze: {driver['mode']}"
    assert driver["joints"]["command"] == command, "the driver's commanded positions changed while frozen"
    moved = max(abs(a - b) for a, b in zip(read(demo / "sim.json")["q"], q_arm, strict=True))
    assert moved < 1e-3, f"the arm moved {moved:.4f} rad while frozen"
    assert driver["fault"] in (None, ""), f"no FAULT expected: {driver['fault']}"


@pytest.mark.parametrize("how", ["tmux kill-session (SIGHUP)", "SIGTERM", "Ctrl+C", "tmux kill-session again"])
def test_closing_the_demo_stops_every_station_process_within_3_s(tmp_path, how) -> None:
    reports = tmp_path / "reports"
    start_demo(reports)
    try:
        wait_screen(r"LINK OK")
        pids = station_pids(reports)
        assert all(alive(p) for p in pids.values())
        t0 = time.monotonic()
        if how.startswith("tmux"):
            tmux("kill-session", "-t", SESSION)
        elif how == "SIGTERM":
            os.kill(pids["demo"], signal.SIGTERM)
        else:
            tmux("send-keys", "-t", SESSION, "C-c")
        deadline = t0 + 3.0
        while any(alive(p) for p in pids.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = {name: p for name, p in pids.items() if alive(p)}
        assert not left, f"still running 3 s after {how}: {left}"
        assert time.monotonic() - t0 <= 3.0
    finally:
        subprocess.run(["tmux", "kill-session", "-t", SESSION], capture_output=True)
