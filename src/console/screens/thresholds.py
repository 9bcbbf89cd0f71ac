"""Editing the FMA thresholds: one input per DOF, then a confirmation listing the changes."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Grid, Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Label, Static

from console.display import Units
from console.widgets.panels import DOF_LABELS


class ConfirmScreen(ModalScreen[bool]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "yes"),
        Binding("n,escape", "answer(False)", "no"),
    ]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="confirm-box"):
            yield Static(self.question, id="confirm-question")
            yield Static("[b]y[/b] send    [b]n[/b] cancel")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


class ThresholdScreen(ModalScreen[dict[int, float] | None]):
    """Returns {dof index: new threshold in SI} for the DOFs changed and confirmed, or None."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "cancel")]

    def __init__(self, thresholds_si: list[float | None], units: Units, limits_si: list[float] | None = None) -> None:
        super().__init__()
        self.current = thresholds_si
        self.units = units
        self.limits = limits_si
        """The driver's largest threshold per DOF (SI, from its status), None: not known yet."""

    def compose(self) -> ComposeResult:
        with Vertical(id="thr-box"):
            yield Label("FMA thresholds — Enter to apply, Esc to cancel")
            with Grid(id="thr-grid"):
                for i, label in enumerate(DOF_LABELS):
                    value = self.current[i]
                    shown = "" if value is None else f"{self.units.dof(i, value):.2f}"
                    yield Label(f"{label} ({self.units.dof_unit(i)})")
                    yield Input(shown, id=f"thr-{i}", type="number")
            with Horizontal(id="thr-buttons"):
                yield Button("Apply", id="apply", variant="warning")
                yield Button("Cancel", id="cancel")

    def on_mount(self) -> None:
        self.query_one("#thr-0", Input).focus()

    def _changes(self) -> dict[int, float] | str:
        changes: dict[int, float] = {}
        for i in range(6):
            raw = self.query_one(f"#thr-{i}", Input).value.strip()
            if not raw:
                continue
            try:
                si = self.units.dof_to_si(i, float(raw))
            except ValueError:
                return f"{DOF_LABELS[i]}: {raw!r} is not a number"
            if si < 0:
                return f"{DOF_LABELS[i]}: the threshold must be >= 0 (0 leaves the DOF unsupervised)"
            if self.limits is not None and si > self.limits[i]:
                unit = self.units.dof_unit(i)
                return (
                    f"{DOF_LABELS[i]}: {self.units.dof(i, si):.2f} {unit} exceeds the driver's limit "
                    f"{self.units.dof(i, self.limits[i]):.2f} {unit}"
                )
            old = self.current[i]
            if old is None or abs(si - old) > 1e-6 * max(1.0, abs(old)):
                changes[i] = si
        return changes

    def _apply(self) -> None:
        changes = self._changes()
        if isinstance(changes, str):
            self.notify(changes, severity="error")
            return
        if not changes:
            self.dismiss(None)
            return

        def old(i: int) -> str:
            value = self.current[i]
            return "?" if value is None else f"{self.units.dof(i, value):.2f}"

        lines = [
            f"{DOF_LABELS[i]}: {old(i)} -> {self.units.dof(i, v):.2f} {self.units.dof_unit(i)}"
            for i, v in changes.items()
        ]
        question = "Send new FMA thresholds?\n" + "\n".join(lines)

        def confirmed(yes: bool | None) -> None:
            if yes:
                self.dismiss(changes)

        self.app.push_screen(ConfirmScreen(question), confirmed)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self._apply()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "apply":
            self._apply()
        else:
            self.dismiss(None)

    def action_cancel(self) -> None:
        self.dismiss(None)
