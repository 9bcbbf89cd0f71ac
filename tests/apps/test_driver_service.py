"""The real driver (with the simulator in-process) on zenoh: telemetry, who may command, liveliness.

Real zenoh sessions on tcp/127.0.0.1:<free port> with scouting off, and the control endpoint on a
unix socket in the test's temporary directory.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from tests.station_fixture import free_port, running_station, wait_for
from titan_driver.apps.station import Station
from titan_driver.apps.telemetry import ArmKeys, FreezeCommand, ReleaseCommand
from titan_driver.wire.commands import command_payload
from titan_driver.wire.endpoints import open_control_client, open_session

KEYS = ArmKeys("arm0")


@pytest.fixture
def station(tmp_path: Path) -> Iterator[tuple[Station, str, Path]]:
    with running_station(tmp_path) as st:
        yield st.station, st.endpoint, st.socket


def collect(session: zenoh.Session, key: str) -> list[tuple[float, dict]]:
    got: list[tuple[float, dict]] = []
    session.declare_subscriber(key, lambda s: got.append((time.monotonic(), json.loads(s.payload.to_bytes()))))
    return got


def test_telemetry_rate_and_ros_shaped_fields(station) -> None:
    st, endpoint, _ = station
    monitor = open_session(connect=[endpoint])
    try:
        joints = collect(monitor, KEYS.joints)
        wrench = collect(monitor, KEYS.wrench)
        status = collect(monitor, KEYS.status)
        time.sleep(2.5)
    finally:
        monitor.close()
    window = [t for t, _ in joints if t > joints[0][0] + 0.5] if joints else []
    assert len(window) >= 2
    rate = (len(window) - 1) / (window[-1] - window[0])
    assert 35.0 <= rate <= 60.0, f"joints at {rate:.1f} Hz, configured 50 Hz"
    sample = joints[-1][1]
    assert sample["name"][1] == "shoulder_pitch" and len(sample["position"]) == 6
    assert {"stamp", "frame_id"} <= sample["header"].keys()
    assert abs(sample["position"][1] - float(st.driver.q[1])) < 0.01
    w = wrench[-1][1]
    assert w["header"]["frame_id"] == "tool" and set(w["wrench"]["force"]) == {"x", "y", "z"}
    assert status and status[-1][1]["mode"] == "hold"


def test_remote_command_moves_nothing_and_is_recorded(station) -> None:
    st, endpoint, _ = station
    remote = open_session(connect=[endpoint])
    try:
        events = collect(remote, KEYS.events)
        time.sleep(0.5)
        kind, body = command_payload(FreezeCommand())
        remote.put(KEYS.cmd(kind), body)
        rejected = wait_for(
            lambda: [e for _, e in events if e.get("kind") == "command_rejected"], what="a command_rejected event"
        )
    finally:
        remote.close()
    assert rejected[0]["source"] == "remote"
    assert st.driver.mode.value == "hold", "a remote freeze must not reach the driver"


def test_local_console_freezes_and_releases(station) -> None:
    st, _, sock = station
    console = open_control_client(sock)
    try:
        time.sleep(0.5)
        kind, body = command_payload(FreezeCommand())
        console.put(KEYS.cmd(kind), body)
        wait_for(lambda: st.driver.mode.value == "frozen", what="the freeze")
        kind, body = command_payload(ReleaseCommand())
        console.put(KEYS.cmd(kind), body)
        wait_for(lambda: st.driver.mode.value == "hold", what="the release")
    finally:
        console.close()


def test_liveliness_is_lost_when_the_driver_process_dies(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "titan_driver.apps.cli.main",
            "driver",
            "--sim",
            "--listen",
            endpoint,
            "--control-socket",
            str(tmp_path / "titan.sock"),
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    watcher = open_session(connect=[endpoint])
    try:
        changes: list[tuple[float, str]] = []
        watcher.liveliness().declare_subscriber(
            KEYS.alive, lambda s: changes.append((time.monotonic(), str(s.kind))), history=True
        )
        wait_for(lambda: any("PUT" in k for _, k in changes), timeout=60, what="the driver's alive token")
        proc.kill()
        killed = time.monotonic()
        gone = wait_for(lambda: [t for t, k in changes if "DELETE" in k], timeout=30, what="the token to vanish")
        assert gone[0] - killed < 15.0
    finally:
        proc.kill()
        proc.wait()
        watcher.close()
