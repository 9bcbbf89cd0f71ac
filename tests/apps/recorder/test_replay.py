"""``titan replay`` into the real console (Pilot): replayed joints and wrench appear, commands are refused."""

from __future__ import annotations

from pathlib import Path

import pytest
from telemetry_source import free_port

from console.app import make_app
from console.client import control_client_factory
from console.settings import ConsoleSettings
from console.widgets.panels import EventLog, StatusPanel
from titan_driver.apps.experiments.contact import run_contact
from titan_driver.apps.recorder.reading import read_mcap
from titan_driver.apps.recorder.replay import ReplayServer
from titan_driver.config import load_config


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("replay-source")
    run_contact(load_config(), slide_time=0.5, record_dir=folder)
    return next(folder.glob("*.mcap"))


async def wait_until(pilot, pred, timeout=10.0) -> bool:
    for _ in range(int(timeout / 0.05)):
        try:
            if pred():
                return True
        except (KeyError, TypeError, IndexError):
            pass
        await pilot.pause(0.05)
    return False


async def test_replay_drives_the_console_and_refuses_its_commands(recording: Path, tmp_path: Path) -> None:
    rec = read_mcap(recording)
    recorded_z = {m.payload()["wrench"]["force"]["z"] for m in rec.of("wrench")}
    recorded_q = {tuple(m.payload()["position"]) for m in rec.of("joints")}
    sock = tmp_path / "run" / "titan-arm0.sock"
    server = ReplayServer(rec, listen=[f"tcp/127.0.0.1:{free_port()}"], control_socket=sock, start=16.0, loop=True)
    server.start()
    try:
        app = make_app(ConsoleSettings(arm="arm0"), control_client_factory("arm0", str(sock)))
        async with app.run_test(size=(100, 30)) as pilot:
            latest = app.client.take_latest
            assert await wait_until(pilot, lambda: latest()["wrench"] and latest()["joints"])
            # the replayed payloads, verbatim: in contact, pressing on the plate
            z = latest()["wrench"]["wrench"]["force"]["z"]
            assert z in recorded_z and z < -50.0
            assert tuple(latest()["joints"]["position"]) in recorded_q
            assert await wait_until(pilot, lambda: "replay" in latest()["status"])
            await pilot.pause(0.2)
            panel = app.screen.query_one(StatusPanel)
            text = panel.render_text(app.screen.data, app.units).plain
            assert f"REPLAY {recording.name}" in text
            # a command key: the replay refuses it, and the console shows why
            await pilot.press("x")
            assert await wait_until(
                pilot,
                lambda: any(
                    "command_rejected" in line and "replay" in line for line in app.screen.query_one(EventLog).lines
                ),
            )
            assert server.rejected >= 1
            # pause and speed from the console
            await pilot.press("p")
            assert await wait_until(pilot, lambda: server.paused)
            await pilot.press("full_stop")
            assert await wait_until(pilot, lambda: server.speed == 2.0)
            await pilot.press("p")
            assert await wait_until(pilot, lambda: not server.paused)
    finally:
        server.close()


def test_seek_and_speed_are_bounded(recording: Path, tmp_path: Path) -> None:
    from titan_driver.errors import CommandRejected

    rec = read_mcap(recording)
    server = ReplayServer(rec, listen=[], control_socket=None)
    with pytest.raises(CommandRejected, match=r"outside 0.25x..10x"):
        server.set_speed(20.0)
    server.seek(1e6)
    assert server.position == pytest.approx(rec.duration)
    with pytest.raises(CommandRejected, match="outside the recording"):
        ReplayServer(rec, listen=[], control_socket=None, start=rec.duration + 5)


def test_to_bus_plays_the_log_with_its_timing(tmp_path: Path) -> None:
    import can

    from titan_driver.apps.recorder.replay import play_to_bus

    frames = [
        can.Message(timestamp=100.0 + 0.01 * i, arbitration_id=0x181 + (i % 2), data=bytes([i]), is_extended_id=False)
        for i in range(30)
    ]
    tx = can.Bus(interface="virtual", channel="titan-to-bus-test")
    rx = can.Bus(interface="virtual", channel="titan-to-bus-test")
    try:
        assert play_to_bus(frames, tx, speed=4.0, skip=0.1) == 20
        got = [rx.recv(1.0) for _ in range(20)]
    finally:
        tx.shutdown()
        rx.shutdown()
    assert [(m.arbitration_id, m.data[0]) for m in got] == [(f.arbitration_id, f.data[0]) for f in frames[10:]]
    span = got[-1].timestamp - got[0].timestamp
    assert span == pytest.approx(0.19 / 4.0, abs=0.03)  # the recorded 190 ms at 4x


def test_to_bus_cli_plays_the_device_side_only(tmp_path: Path) -> None:
    import can

    from titan_driver.apps.cli.main import main
    from titan_driver.apps.recorder.regression import driver_ids

    log = tmp_path / "s.log"
    lines = [f"({100 + i * 0.001:.6f}) can0 {'080#' if i % 3 == 0 else '181#0102'} R" for i in range(30)]
    log.write_text("\n".join(lines) + "\n")
    rx = can.Bus(interface="virtual", channel="titan-cli-to-bus")  # stands for the driver under test
    try:
        assert main(["replay", str(log), "--to-bus", "virtual:titan-cli-to-bus", "--speed", "10"]) == 0
        got = []
        while (m := rx.recv(0.2)) is not None:
            got.append(m)
    finally:
        rx.shutdown()
    assert 0x080 in driver_ids()  # SYNC is the driver's: not played
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x181, b"\x01\x02")] * 20
