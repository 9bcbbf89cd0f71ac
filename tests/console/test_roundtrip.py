"""Pilot tests against real zenoh sessions: console -> control socket -> the source applies -> telemetry."""

import asyncio
import json
import threading

from console.app import make_app
from console.client import control_client_factory
from console.screens.thresholds import ConfirmScreen, ThresholdScreen
from console.settings import ConsoleSettings
from titan_driver.apps.telemetry import FmaThresholdCommand, FreezeCommand


async def wait_until(pilot, pred, timeout=3.0):
    for _ in range(int(timeout / 0.05)):
        if pred():
            return True
        await pilot.pause(0.05)
    return pred()


def console_for(settings):
    return make_app(ConsoleSettings(arm=settings.arm), control_client_factory(settings.arm, settings.control_socket))


async def test_keys_send_rate_commands_seen_on_the_control_session(source, telemetry_settings):
    keys = telemetry_settings.keys
    seen: list[tuple[str, dict]] = []
    lock = threading.Lock()

    def capture(sample):
        with lock:
            seen.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())))

    sub = source.service.control.declare_subscriber(keys.cmd_all, capture)
    app = console_for(telemetry_settings)
    async with app.run_test(size=(80, 24)) as pilot:
        assert await wait_until(pilot, lambda: app.screen.link_state == "OK"), "no telemetry in the console"
        await pilot.press("r", "r", "f")
        assert await wait_until(pilot, lambda: len([k for k, _ in seen if k == keys.cmd("rate")]) == 3)
    sub.undeclare()
    rate = [body for k, body in seen if k == keys.cmd("rate")]
    top = ConsoleSettings().max_linear_rate * ConsoleSettings().speed_levels[ConsoleSettings().speed_index]
    assert [b["rate"][2] for b in rate] == [top, top, -top]
    assert [b["space"] for b in rate] == ["cartesian"] * 3
    assert [b["seq"] for b in rate] == [1, 2, 3]


async def test_freeze_reaches_the_driver(source, telemetry_settings):
    app = console_for(telemetry_settings)
    async with app.run_test(size=(80, 24)) as pilot:
        assert await wait_until(pilot, lambda: app.screen.link_state == "OK")
        assert source.snapshot.frozen is False
        await pilot.press("space")
        assert await wait_until(pilot, lambda: source.snapshot.frozen)
        assert await wait_until(pilot, lambda: app.client.take_latest()["status"]["frozen"] is True)
    assert any(isinstance(c, FreezeCommand) and c.reason == "operator" for c in source.applied)


async def test_threshold_edit_round_trips_over_zenoh(source, telemetry_settings):
    app = console_for(telemetry_settings)
    async with app.run_test(size=(80, 24)) as pilot:
        assert await wait_until(pilot, lambda: "fma" in app.client.take_latest())
        await pilot.press("t")
        assert isinstance(app.screen, ThresholdScreen)
        field = app.screen.query_one("#thr-2")
        field.value = ""
        field.focus()
        await pilot.press(*"120.5", "enter")
        assert isinstance(app.screen, ConfirmScreen)
        assert "Fz: 88.96 -> 120.50 N" in app.screen.question
        await pilot.press("y")
        assert await wait_until(pilot, lambda: app.client.take_latest()["fma"]["dofs"][2]["threshold"] == 120.5), (
            "the next fma sample did not show the new threshold"
        )
    edits = [c for c in source.applied if isinstance(c, FmaThresholdCommand)]
    assert [(c.dof, c.threshold) for c in edits] == [(2, 120.5)]


async def test_threshold_edit_cancelled_sends_nothing(source, telemetry_settings):
    app = console_for(telemetry_settings)
    async with app.run_test(size=(80, 24)) as pilot:
        assert await wait_until(pilot, lambda: "fma" in app.client.take_latest())
        await pilot.press("t")
        field = app.screen.query_one("#thr-0")
        field.value = "50"
        await pilot.press("enter", "n", "escape")
        await asyncio.sleep(0.3)
    assert not [c for c in source.applied if isinstance(c, FmaThresholdCommand)]


async def test_driver_death_freezes_the_console(source, telemetry_settings):
    app = console_for(telemetry_settings)
    async with app.run_test(size=(80, 24)) as pilot:
        assert await wait_until(pilot, lambda: app.screen.link_state == "OK")
        source.close()
        assert await wait_until(pilot, lambda: app.screen.link_frozen, timeout=3.0)
        assert app.screen.link_state in ("GONE", "STALE")
        await pilot.press("r")
        assert "DISABLED" in str(app.screen.query_one("#jog").render())
