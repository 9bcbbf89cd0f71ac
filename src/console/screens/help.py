"""Help: every binding with its key, and what freezing and releasing do."""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

from console.settings import BINDING_DEFAULTS, ConsoleSettings

HELP_TAIL = """
FREEZE stops the arm at once; the driver also freezes when this console
disappears. The console freezes by itself when telemetry is older than
the stale timeout or the driver's liveliness token is gone; jog keys then
do nothing until the link is back and you press the release key.
Holding a jog key repeats rate commands; letting go stops them and the
driver's commanded rate expires to zero (200 ms by default).
Keys are configurable: titan console --bind ID=KEY (IDs shown left)."""


class HelpScreen(ModalScreen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape,q,question_mark,f1", "dismiss", "close help")]

    def __init__(self, settings: ConsoleSettings, read_only: bool = False) -> None:
        super().__init__()
        self.settings = settings
        self.read_only = read_only

    def compose(self) -> ComposeResult:
        text = Text()
        text.append("Titan console — keys\n", style="bold")
        for binding_id, (_, description) in BINDING_DEFAULTS.items():
            if self.read_only and binding_id not in ("units", "help", "quit"):
                continue
            key = self.settings.key_for(binding_id)
            text.append(f"{key:<18}", style="bold cyan")
            text.append(f"{description:<30}")
            text.append(f"{binding_id}\n", style="dim")
        if not self.read_only:
            text.append(HELP_TAIL)
        else:
            text.append("\nRead-only monitor: no commands are sent from here.")
        with VerticalScroll(id="help-body"):
            yield Static(text)
