"""The real console against the real driver over zenoh, one process per role (``titan driver --sim``: the
simulator and the telemetry side are its children), with the shipped watchdogs. The tests observe the arm
too: the driver's status (its ``--report``) and the simulator's true joints, not only the console."""

from __future__ import annotations

from pathlib import Path

from console.app import make_app
from console.client import control_client_factory
from console.screens.thresholds import ConfirmScreen, ThresholdScreen
from console.settings import ConsoleSettings
from tests.station_fixture import station_process


async def wait_until(pilot, pred, timeout=10.0) -> bool:
    for _ in range(int(timeout / 0.05)):
        try:
            if pred():
                return True
        except (KeyError, TypeError, IndexError):
            pass
        await pilot.pause(0.05)
    return False


def console_for(sock: Path):
    return make_app(ConsoleSettings(arm="arm0"), control_client_factory("arm0", str(sock)))


def latest(app, topic: str) -> dict:
    return app.client.take_latest()[topic]


async def test_threshold_edit_round_trips_to_the_driver(tmp_path: Path) -> None:
    with station_process(tmp_path) as st:
        app = console_for(st.socket)
        async with app.run_test(size=(80, 24)) as pilot:
            assert await wait_until(pilot, lambda: latest(app, "fma"))
            await pilot.press("t")
            assert isinstance(app.screen, ThresholdScreen)
            field = app.screen.query_one("#thr-2")
            field.value = ""
            field.focus()
            await pilot.press(*"120.5", "enter")
            assert isinstance(app.screen, ConfirmScreen)
            assert "Fz: 88.96 -> 120.50 N" in app.screen.question
            await pilot.press("y")
            # The driver applies it (ramped) and publishes it back on titan/arm0/fma.
            assert await wait_until(pilot, lambda: abs(latest(app, "fma")["dofs"][2]["threshold"] - 120.5) < 1e-6), (
                "the driver's fma samples did not show the new threshold"
            )
    assert '"kind": "fma_threshold", "dof": "Z", "threshold": 120.5' in (tmp_path / "driver.log").read_text()


async def test_plus_z_key_moves_the_arm_up_and_freeze_stops_it(tmp_path: Path) -> None:
    with station_process(tmp_path) as st:
        app = console_for(st.socket)
        async with app.run_test(size=(80, 24)) as pilot:
            assert await wait_until(pilot, lambda: app.screen.link_state == "OK")
            assert await wait_until(pilot, lambda: latest(app, "pose"))
            z0 = latest(app, "pose")["pose"]["position"]["z"]
            for _ in range(30):
                await pilot.press("r")
                await pilot.pause(0.03)
            assert await wait_until(pilot, lambda: latest(app, "pose")["pose"]["position"]["z"] > z0 + 0.003)
            await pilot.press("space")
            assert await wait_until(pilot, lambda: latest(app, "status")["frozen"] is True)
            assert await wait_until(pilot, lambda: st.report()["mode"] == "frozen"), "the driver is not frozen"
            await pilot.pause(0.5)  # the driver reports every 0.25 s
            z_frozen = latest(app, "pose")["pose"]["position"]["z"]
            command = st.report()["joints"]["command"]
            q_arm = st.sim_report()["q"]
            for _ in range(10):
                await pilot.press("r")
                await pilot.pause(0.03)
            await pilot.pause(0.6)
            assert abs(latest(app, "pose")["pose"]["position"]["z"] - z_frozen) < 0.001, "moved while frozen"
            report = st.report()
            assert report["mode"] == "frozen"
            assert report["joints"]["command"] == command, "the driver's commanded positions changed while frozen"
            moved = max(abs(a - b) for a, b in zip(st.sim_report()["q"], q_arm, strict=True))
            assert moved < 1e-3, f"the arm moved {moved:.4f} rad while frozen"
