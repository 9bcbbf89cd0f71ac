"""Pilot tests on a static client: which keys send which commands."""

import pytest
from console_fixtures import StaticClient

from console.app import make_app
from console.screens.main import MainScreen
from console.settings import ConsoleSettings
from titan_driver.apps.telemetry import FreezeCommand, RateCommand, ReleaseCommand
from titan_driver.errors import ConfigError


def app_with(settings=None, **client_kw):
    return make_app(settings or ConsoleSettings(), lambda sink: StaticClient(sink, **client_kw))


def rates(app):
    return [c for c in app.client.sent if isinstance(c, RateCommand)]


async def test_r_and_f_jog_plus_and_minus_z_at_the_selected_speed():
    app = app_with()
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("r", "r", "f")
        s = app.settings
        expected = s.speed_levels[s.speed_index] * s.max_linear_rate
        assert [c.rate for c in rates(app)] == [
            (0.0, 0.0, expected, 0.0, 0.0, 0.0),
            (0.0, 0.0, expected, 0.0, 0.0, 0.0),
            (0.0, 0.0, -expected, 0.0, 0.0, 0.0),
        ]
        assert [c.seq for c in rates(app)] == [1, 2, 3]
        assert all(c.space == "cartesian" for c in rates(app))


async def test_every_cartesian_key_moves_its_own_dof():
    app = app_with()
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("w", "s", "a", "d", "i", "k", "o", "l", "q", "e")
        nonzero = [(next(i for i, v in enumerate(c.rate) if v), c.rate) for c in rates(app)]
        assert [dof for dof, _ in nonzero] == [0, 0, 1, 1, 3, 3, 4, 4, 5, 5]
        assert [1 if r[d] > 0 else -1 for d, r in nonzero] == [1, -1] * 5
        angular = app.settings.max_angular_rate * app.settings.speed_levels[app.settings.speed_index]
        assert nonzero[4][1][3] == pytest.approx(angular)


async def test_speed_keys_scale_and_joint_mode_jogs_joints():
    app = app_with()
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("plus", "r", "minus", "minus", "r", "j", "r")
        levels, top = app.settings.speed_levels, app.settings.max_linear_rate
        i0 = app.settings.speed_index
        sent = rates(app)
        assert sent[0].rate[2] == pytest.approx(levels[i0 + 1] * top)
        assert sent[1].rate[2] == pytest.approx(levels[i0 - 1] * top)
        assert sent[2].space == "joint"
        assert sent[2].rate[2] == pytest.approx(levels[i0 - 1] * app.settings.max_joint_rate)


async def test_freeze_stops_rates_until_release():
    app = app_with()
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("r", "space", "r", "r")
        assert isinstance(app.client.sent[1], FreezeCommand)
        assert len(rates(app)) == 1, "a rate was sent while frozen"
        await pilot.press("x", "r")
        assert isinstance(app.client.sent[2], ReleaseCommand)
        assert len(rates(app)) == 2


async def test_stale_telemetry_freezes_the_console_and_sends_freeze():
    app = app_with()
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("r")
        app.client.fixed_age = app.settings.stale_timeout + 0.3
        screen = app.screen
        assert isinstance(screen, MainScreen)
        screen.check_link()
        await pilot.press("r")
        assert screen.link_state == "STALE" and screen.link_frozen
        assert any(isinstance(c, FreezeCommand) for c in app.client.sent)
        assert len(rates(app)) == 1
        # the link comes back: still frozen until the operator releases
        app.client.fixed_age = 0.0
        screen.check_link()
        await pilot.press("r")
        assert len(rates(app)) == 1
        await pilot.press("x", "r")
        assert len(rates(app)) == 2


async def test_bindings_are_configurable():
    app = app_with(ConsoleSettings(bindings={"jog_z_pos": "z", "freeze": "b"}))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("r", "z", "b")
        assert len(rates(app)) == 1 and rates(app)[0].rate[2] > 0
        assert isinstance(app.client.sent[-1], FreezeCommand)


def test_unknown_binding_id_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"unknown binding id\(s\) \['jog_w'\]"):
        ConsoleSettings(bindings={"jog_w": "z"})


async def test_monitor_sends_nothing():
    app = make_app(ConsoleSettings(), lambda sink: StaticClient(sink, commanding=False), read_only=True)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("r", "space", "x", "t")
        assert app.client.sent == []
        assert isinstance(app.screen, MainScreen)


async def test_units_toggle_shows_lbf():
    app = app_with()
    async with app.run_test(size=(80, 24)) as pilot:
        wrench = app.screen.query_one("#wrench")
        assert " N\n" in str(wrench.render())
        await pilot.press("u")
        text = str(wrench.render())
        assert "lbf" in text and "in-lbf" in text
        assert "20.0 lbf" in text  # the 88.96 N Z threshold


async def test_help_opens_and_closes_and_lists_rebound_keys():
    from console.screens.help import HelpScreen

    app = app_with(ConsoleSettings(bindings={"release": "ctrl+r"}))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("question_mark")
        assert isinstance(app.screen, HelpScreen)
        body = str(app.screen.query_one("#help-body Static").render())
        assert "ctrl+r" in body and "release the freeze" in body
        await pilot.press("escape")
        assert isinstance(app.screen, MainScreen)


async def test_telemetry_that_arrives_while_the_console_closes_is_dropped_not_drawn(monkeypatch):
    """Closing, Textual removes the main screen's widgets first while zenoh's messages still come in: such a
    message must not redraw (it raised NoMatches for ``#link`` and the console died at exit). The closing is
    simulated here: the link line removed, the app no longer running (as in Textual's shutdown)."""
    from console.app import TitanConsole
    from console.messages import TelemetryArrived

    app = app_with()
    async with app.run_test(size=(80, 24)) as pilot:
        main = app.screen
        assert isinstance(main, MainScreen) and main.ready
        await main.query_one("#link").remove()
        await pilot.pause()
        monkeypatch.setattr(TitanConsole, "is_running", property(lambda self: False))
        app.on_telemetry_arrived(TelemetryArrived())  # raised NoMatches before
        monkeypatch.undo()
