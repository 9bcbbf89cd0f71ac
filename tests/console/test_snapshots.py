"""Snapshots of the main screen (80x24) with deterministic data, through make_app()."""

from console_fixtures import StaticClient

from console.app import make_app
from console.settings import ConsoleSettings


def _app(**kw):
    return make_app(ConsoleSettings(**kw), lambda sink: StaticClient(sink))


def test_main_screen(snap_compare):
    assert snap_compare(_app(), terminal_size=(80, 24))


def test_main_screen_imperial_after_a_jog(snap_compare):
    assert snap_compare(_app(imperial=True), press=["r"], terminal_size=(80, 24))


def test_help_screen(snap_compare):
    assert snap_compare(_app(), press=["question_mark"], terminal_size=(80, 24))
