"""The console applies the driver's operator limits (from its status) and asks before a confirmed release."""

import pytest
from console_fixtures import StaticClient, demo_payloads

from console.app import make_app
from console.messages import EventArrived
from console.screens.thresholds import ConfirmScreen, ThresholdScreen
from console.settings import ConsoleSettings
from titan_driver.apps.telemetry import FmaThresholdCommand, RateCommand, ReleaseCommand
from titan_driver.config import load_config
from titan_driver.wire.commands import CommandLimits


def app_with_limits(limits: dict) -> object:
    data = demo_payloads()
    data["status"]["limits"] = limits
    return make_app(ConsoleSettings(), lambda sink: StaticClient(sink, data=data))


async def test_jog_rates_never_exceed_the_drivers_limits():
    limits = CommandLimits.from_config(load_config()).as_dict()
    limits["rate"] = [0.01, 0.01, 0.02, 0.05, 0.05, 0.05]
    limits["joint_rate"] = 0.03
    app = app_with_limits(limits)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("plus", "plus", "r", "w", "j", "r")  # speed 100 %: the console's own 0.05 m/s, 0.1 rad/s
        sent = [c for c in app.client.sent if isinstance(c, RateCommand)]
        assert sent[0].rate[2] == pytest.approx(0.02) and sent[1].rate[0] == pytest.approx(0.01)
        assert sent[2].space == "joint" and sent[2].rate[2] == pytest.approx(0.03)


async def test_threshold_above_the_drivers_limit_is_refused_in_the_console():
    app = app_with_limits(CommandLimits.from_config(load_config()).as_dict())  # 222.4 N on forces
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("t")
        assert isinstance(app.screen, ThresholdScreen)
        field = app.screen.query_one("#thr-2")
        field.value = ""
        field.focus()
        await pilot.press(*"300", "enter")
        await pilot.pause()
        assert isinstance(app.screen, ThresholdScreen)  # no confirmation offered
        assert any("Fz: 300.00 N exceeds the driver's limit 222.41 N" in n.message for n in app._notifications)
        field.value = "200"
        await pilot.press("enter", "y")
        await pilot.pause()
    assert [(c.dof, c.threshold) for c in app.client.sent if isinstance(c, FmaThresholdCommand)] == [(2, 200.0)]


async def test_release_refused_for_distance_asks_and_sends_a_confirmed_release():
    app = app_with_limits({})
    reason = (
        "cannot release without confirmation: joint wrist_pitch (servo node 2) is 5.0 deg from its commanded "
        "position (limit 2.0 deg); release with confirm to drive it back to the command"
    )
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("x")
        assert [c.confirm for c in app.client.sent if isinstance(c, ReleaseCommand)] == [False]
        event = {"kind": "command_rejected", "source": "console", "command": "release", "reason": reason}
        app.post_to_screen(EventArrived(event))
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen) and "wrist_pitch" in app.screen.question
        await pilot.press("y")
        await pilot.pause()
    assert [c.confirm for c in app.client.sent if isinstance(c, ReleaseCommand)] == [False, True]
