"""The Titan operator console (``titan console``) and the read-only monitor (``titan monitor``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Protocol

from textual.app import App
from textual.binding import Binding, BindingType
from textual.message import Message

from console.display import Units
from console.messages import DriverLiveliness, EventArrived, TelemetryArrived
from console.screens.main import MainScreen
from console.settings import ConsoleSettings
from titan_driver.wire.commands import Command


class Client(Protocol):
    """What the UI needs from its zenoh client (:class:`console.client.ConsoleClient`)."""

    commanding: bool

    def start(self) -> Any: ...
    def close(self) -> None: ...
    def take_latest(self) -> dict[str, dict[str, Any]]: ...
    def age(self, now: float | None = None) -> float | None: ...
    def send(self, command: Command) -> bool: ...


ClientFactory = Callable[[Callable[[Message], object]], Client]


class TitanConsole(App[None]):
    CSS_PATH = "console.tcss"
    TITLE = "Titan console"
    ENABLE_COMMAND_PALETTE = False
    # Ctrl+C quits (as in every terminal program; Textual's default only hints at Ctrl+Q): `titan demo`
    # then stops its station, and a console that quits is a console gone: the driver freezes.
    BINDINGS: ClassVar[list[BindingType]] = [Binding("ctrl+c", "quit", "quit", show=False, priority=True)]

    def __init__(
        self, settings: ConsoleSettings, client_factory: ClientFactory, read_only: bool = False, hand: Any = None
    ) -> None:
        super().__init__()
        self.hand = hand
        """The evdev hand controller (console.input.device.HandController), if any."""
        self.settings = settings
        self.read_only = read_only
        self.units = Units(settings.imperial)
        self.speed_index = settings.speed_index
        self.client = client_factory(self.post_to_screen)
        self.set_keymap(dict(settings.bindings))

    def post_to_screen(self, message: Message) -> bool:
        """Thread-safe: called from zenoh threads; the main screen handles telemetry messages."""
        return self.post_message(message)

    def _main(self) -> MainScreen | None:
        """The main screen if it can draw: mounted, and the app not shutting down.

        On the way out Textual removes the screen's widgets before the screen's own unmount, while this app
        still takes the zenoh threads' messages: a redraw then found no ``#link`` and the console died with a
        traceback at exit (seen once in the HIL VM's hand-controller test)."""
        if not self.is_running:
            return None
        for screen in self.screen_stack:
            if isinstance(screen, MainScreen) and screen.ready:
                return screen
        return None

    # zenoh messages are posted to the app; the main screen owns the panels, even under a modal
    def on_telemetry_arrived(self, message: TelemetryArrived) -> None:
        if (main := self._main()) is not None:
            main.on_telemetry_arrived(message)

    def on_event_arrived(self, message: EventArrived) -> None:
        if (main := self._main()) is not None:
            main.on_event_arrived(message)

    def on_driver_liveliness(self, message: DriverLiveliness) -> None:
        if (main := self._main()) is not None:
            main.on_driver_liveliness(message)

    def on_mount(self) -> None:
        self.client.start()
        self.push_screen(MainScreen())

    def on_unmount(self) -> None:
        self.client.close()


def make_app(
    settings: ConsoleSettings | None = None,
    client_factory: ClientFactory | None = None,
    read_only: bool = False,
    hand: Any = None,
) -> TitanConsole:
    """The console app; without a factory it connects to the local driver's control socket."""
    settings = settings or ConsoleSettings()
    if client_factory is None:
        from console.client import control_client_factory

        client_factory = control_client_factory(settings.arm)
    return TitanConsole(settings, client_factory, read_only=read_only, hand=hand)
