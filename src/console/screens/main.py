"""The main screen: the panels, the connection banner, and the keyboard hand controller."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.screen import Screen
from textual.widgets import Footer, Static

from console.display import Units
from console.messages import DriverLiveliness, EventArrived, TelemetryArrived
from console.screens.help import HelpScreen
from console.screens.thresholds import ConfirmScreen, ThresholdScreen
from console.settings import BINDING_DEFAULTS, REPLAY_BINDINGS, REPLAY_SPEEDS
from console.widgets.panels import (
    DOF_LABELS,
    EventLog,
    JogPanel,
    JointsPanel,
    PosePanel,
    StatusPanel,
    WrenchPanel,
    format_event,
)
from titan_driver.wire.commands import (
    FmaThresholdCommand,
    FreezeCommand,
    ModeCommand,
    RateCommand,
    ReleaseCommand,
    TareCommand,
)

if TYPE_CHECKING:
    from console.app import TitanConsole

_JOG = {  # binding id -> (DOF index, sign)
    "jog_x_pos": (0, 1), "jog_x_neg": (0, -1), "jog_y_pos": (1, 1), "jog_y_neg": (1, -1),
    "jog_z_pos": (2, 1), "jog_z_neg": (2, -1), "jog_roll_pos": (3, 1), "jog_roll_neg": (3, -1),
    "jog_pitch_pos": (4, 1), "jog_pitch_neg": (4, -1), "jog_yaw_pos": (5, 1), "jog_yaw_neg": (5, -1),
}  # fmt: skip
_GROUPS = {i: Binding.Group(label) for i, label in enumerate(("X", "Y", "Z", "Rx", "Ry", "Rz"))}
_FOOTER_SHOWN = {"freeze", "release", "help"}
_COMMAND_ACTIONS = {"jog", "freeze", "release", "thresholds", "mode", "joint_mode", "faster", "slower", "tare"}


def _bindings() -> list[Binding]:
    out = []
    for binding_id, (key, description) in BINDING_DEFAULTS.items():
        if binding_id in _JOG:
            dof, sign = _JOG[binding_id]
            out.append(Binding(key, f"jog({dof},{sign})", description, id=binding_id, group=_GROUPS[dof]))
        else:
            label = {"freeze": "FREEZE", "release": "release", "help": "help"}.get(binding_id, description)
            out.append(
                Binding(key, binding_id, label, id=binding_id, show=binding_id in _FOOTER_SHOWN,
                        priority=binding_id == "freeze")
            )  # fmt: skip
    for binding_id, (key, description) in REPLAY_BINDINGS.items():
        out.append(Binding(key, binding_id, description, id=binding_id, show=False))
    return out


class MainScreen(Screen[None]):
    BINDINGS = _bindings()
    REDRAW_PERIOD = 0.05

    def __init__(self) -> None:
        super().__init__()
        self.data: dict[str, dict[str, Any]] = {}
        self.driver_alive: bool | None = None
        self.link_ok_once = False
        self.link_frozen = False
        self.operator_frozen = False
        self.link_state = "WAITING"
        self.joint_mode = False
        self.last_jog = ""
        self.seq = 0
        self._dirty = False
        self._last_draw = 0.0
        self._last_freeze_sent = 0.0
        self._hand_rate_sent = False
        self.ready = False
        """True once the panels are mounted (telemetry before that is only stored)."""

    @property
    def console(self) -> TitanConsole:
        return self.app  # type: ignore[return-value]

    # --- layout ----------------------------------------------------------------------------------

    def compose(self) -> ComposeResult:
        yield Static(id="link")
        with Horizontal(id="top"):
            yield JointsPanel(id="joints")
            yield WrenchPanel(id="wrench")
        with Horizontal(id="mid"):
            with Vertical(id="mid-left"):
                yield PosePanel(id="pose")
                yield JogPanel(id="jog")
                if self.console.hand is not None:
                    yield Static(id="hand")
            yield StatusPanel(id="status")
        yield EventLog(id="events")
        yield Footer()

    def on_mount(self) -> None:
        self.set_interval(0.1, self.check_link)
        self.set_interval(self.REDRAW_PERIOD, self._redraw_if_dirty)
        if self.console.hand is not None:
            self.console.hand.on_change = self._hand_changed
            self.set_interval(1.0 / self.console.settings.input_rate, self.hand_tick)
            self._hand_changed("input", f"hand controller: {self.console.hand.description}")
        self.ready = True
        self.redraw()
        self.check_link()

    def on_unmount(self) -> None:
        self.ready = False

    # --- incoming ----------------------------------------------------------------------------------

    def on_telemetry_arrived(self, message: TelemetryArrived) -> None:
        self._dirty = True
        if self.app.screen is self and time.monotonic() - self._last_draw >= self.REDRAW_PERIOD:
            self.redraw()

    def on_screen_resume(self) -> None:
        if self.ready:
            self.redraw()

    def on_event_arrived(self, message: EventArrived) -> None:
        event = message.event
        self.query_one(EventLog).add(format_event(event))
        reason = str(event.get("reason", ""))
        if (
            event.get("kind") == "command_rejected"
            and event.get("command") == "release"
            and event.get("source") == "console"
            and "confirm" in reason
            and not self.console.read_only
        ):
            question = f"{reason}\n\nRelease and let the servos drive the arm back to its command?"
            self.app.push_screen(ConfirmScreen(question), self._release_confirmed)

    def _release_confirmed(self, yes: bool | None) -> None:
        if yes:
            self.console.client.send(ReleaseCommand(confirm=True))
            self.query_one(EventLog).add("release (confirmed) sent")

    def on_driver_liveliness(self, message: DriverLiveliness) -> None:
        self.driver_alive = message.alive
        self.query_one(EventLog).add("driver alive" if message.alive else "DRIVER GONE (liveliness token lost)")
        self.check_link()

    def _redraw_if_dirty(self) -> None:
        if self._dirty and self.app.screen is self:  # under a modal the panels wait
            self.redraw()

    def redraw(self) -> None:
        if not self.ready:
            return  # telemetry can arrive while the screen is being torn down
        self._dirty = False
        self._last_draw = time.monotonic()
        self.data = self.console.client.take_latest()
        units = self.console.units
        try:
            wrench = self.query_one(WrenchPanel)
        except NoMatches:
            return  # not composed (yet, or any more)
        wrench.record(self.data)
        for panel in (
            self.query_one(JointsPanel),
            wrench,
            self.query_one(PosePanel),
            self.query_one(StatusPanel),
        ):
            panel.show(self.data, units)
        self._draw_jog()
        self._draw_link()

    # --- the link and freezing ------------------------------------------------------------------

    @property
    def driver_frozen(self) -> bool:
        return bool(self.data.get("status", {}).get("frozen", False))

    @property
    def can_jog(self) -> bool:
        return (
            self.console.client.commanding
            and self.link_state == "OK"
            and not (self.link_frozen or self.operator_frozen or self.driver_frozen)
        )

    def check_link(self) -> None:
        age = self.console.client.age()
        timeout = self.console.settings.stale_timeout
        if self.driver_alive is False:
            state = "GONE"
        elif age is None:
            state = "WAITING"
        elif age > timeout:
            state = "STALE"
        else:
            state = "OK"
        if state == "OK":
            self.link_ok_once = True
        elif self.link_ok_once and not self.link_frozen and state in ("GONE", "STALE"):
            self.link_frozen = True
            self.query_one(EventLog).add(f"LINK {state}: console frozen, rates stopped")
        if self.link_frozen and self.console.client.commanding:
            now = time.monotonic()
            if now - self._last_freeze_sent >= self.console.settings.freeze_repeat:
                self._last_freeze_sent = now
                self.console.client.send(FreezeCommand("console: link lost"))
        if state != self.link_state:
            self.link_state = state
            self._draw_link()
            self._draw_jog()

    def _draw_link(self) -> None:
        c = self.console
        age = c.client.age()
        text = Text()
        text.append(f" TITAN {c.settings.arm} ", style="bold reverse")
        if c.read_only:
            text.append(" MONITOR ", style="bold blue")
        style = {"OK": "bold green", "WAITING": "bold yellow"}.get(self.link_state, "bold white on red")
        if self.link_state == "STALE" and age is not None:
            text.append(f" TELEMETRY STALE {age:.1f} s ", style=style)
        elif self.link_state == "GONE":
            text.append(" DRIVER GONE ", style=style)
        else:
            text.append(f" {'LINK OK' if self.link_state == 'OK' else 'WAITING FOR DRIVER'} ", style=style)
        frozen = self.link_frozen or self.operator_frozen or self.driver_frozen
        if frozen and not c.read_only:
            key = c.settings.key_for("release")
            text.append(f" FROZEN — {key} releases ", style="bold white on red")
        elif frozen:
            text.append(" FROZEN ", style="bold white on red")
        text.append(f" {c.units.force_unit},{c.units.length_unit}")
        self.query_one("#link", Static).update(text)

    def _draw_jog(self) -> None:
        speed = self.console.settings.speed_levels[self.console.speed_index]
        self.query_one(JogPanel).render_jog(self.joint_mode, speed, self.last_jog, self.can_jog)

    # --- actions (the hand controller) -------------------------------------------------------------

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if self.console.read_only and action in _COMMAND_ACTIONS:
            return None
        return True

    def rate_vector(self, dof: int, sign: int) -> tuple[float, ...]:
        s = self.console.settings
        speed = s.speed_levels[self.console.speed_index]
        linear_or_angular = s.max_linear_rate if dof < 3 else s.max_angular_rate
        top = s.max_joint_rate if self.joint_mode else linear_or_angular
        # the driver's own limits (status "limits"): the console never asks for more than it would accept
        limits = self.data.get("status", {}).get("limits") or {}
        driver_top = limits.get("joint_rate") if self.joint_mode else (limits.get("rate") or [None] * 6)[dof]
        if driver_top is not None:
            top = min(top, float(driver_top))
        rate = [0.0] * 6
        rate[dof] = sign * speed * top
        return tuple(rate)

    def action_jog(self, dof: int, sign: int) -> None:
        if not self.can_jog:
            self.last_jog = "jog ignored"
            self._draw_jog()
            return
        rate = self.rate_vector(dof, sign)
        self.seq += 1
        space = "joint" if self.joint_mode else "cartesian"
        self.console.client.send(RateCommand(space, rate, seq=self.seq))
        if self.joint_mode:
            self.last_jog = f"joint {dof + 1} {rate[dof]:+.3f} rad/s"
        else:
            unit = "m/s" if dof < 3 else "rad/s"
            value = rate[dof]
            if dof < 3 and self.console.units.imperial:
                value, unit = self.console.units.length(value), "in/s"
            self.last_jog = f"{('X', 'Y', 'Z', 'roll', 'pitch', 'yaw')[dof]} {value:+.3f} {unit}"
        self._draw_jog()

    def action_freeze(self) -> None:
        self.operator_frozen = True
        self.console.client.send(FreezeCommand("operator"))
        self.query_one(EventLog).add("FREEZE sent")
        self._draw_link()
        self._draw_jog()

    def action_release(self) -> None:
        if self.link_state != "OK":
            self.notify("cannot release: no live telemetry from the driver", severity="error")
            return
        self.console.client.send(ReleaseCommand())
        self.operator_frozen = self.link_frozen = False
        self.query_one(EventLog).add("release sent")
        self._draw_link()
        self._draw_jog()

    def action_tare(self) -> None:
        self.console.client.send(TareCommand())
        self.query_one(EventLog).add("tare requested (the driver accepts it only at rest)")

    # --- the evdev hand controller (console.input) ---------------------------------------------------

    def _hand_changed(self, kind: str, text: str) -> None:
        if kind == "input_lost" and self._hand_rate_sent:
            self._send_hand_rate((0.0,) * 6)  # zero at once; the driver's rate expiry would stop it anyway
        self.query_one(EventLog).add(text.upper() if kind == "input_lost" else text)
        if kind == "input_lost":
            self.notify(text, severity="error")

    def _send_hand_rate(self, rate: tuple[float, ...]) -> None:
        self.seq += 1
        self.console.client.send(RateCommand("cartesian", rate, seq=self.seq))
        self._hand_rate_sent = any(rate)

    def hand_tick(self) -> None:
        """At the telemetry rate: read the device, act on its buttons, send its rate (expiring like any)."""
        hand = self.console.hand
        assert hand is not None
        hand.poll()
        state = hand.state
        rate: tuple[float, ...] = (0.0,) * 6
        if state is not None:
            for action in state.take_actions():
                if action == "freeze":
                    self.action_freeze()
                elif action == "release":
                    self.action_release()
                elif action == "confirm_release":
                    self.notify("press the release button again within 2 s to release", severity="warning")
            speed = self.console.settings.speed_levels[self.console.speed_index]
            rate = state.command(speed)
        if self.can_jog and not self.console.read_only and (any(rate) or self._hand_rate_sent):
            self._send_hand_rate(rate)
        self._draw_hand(rate)

    def _draw_hand(self, rate: tuple[float, ...]) -> None:
        hand = self.console.hand
        assert hand is not None
        text = Text()
        text.append("hand ", style="bold")
        text.append(hand.description + "\n")
        if hand.state is not None:
            axes = " ".join(f"{a.code}={hand.state.values.get(a.code, a.center):+.0f}" for a in hand.state.mapping.axes)
            held = "held" if hand.state.deadman_held else "released"
            text.append(f"axes {axes}\ndead-man {held}\n")
        units = ("m/s",) * 3 + ("rad/s",) * 3
        text.append(
            "command "
            + " ".join(
                f"{n} {v:+.4f} {u}"
                for n, v, u in zip(("X", "Y", "Z", "roll", "pitch", "yaw"), rate, units, strict=True)
            )
        )
        self.query_one("#hand", Static).update(text)

    def action_joint_mode(self) -> None:
        self.joint_mode = not self.joint_mode
        self._draw_jog()

    def action_units(self) -> None:
        self.console.units = Units(not self.console.units.imperial)
        self.redraw()

    def action_faster(self) -> None:
        self.console.speed_index = min(self.console.speed_index + 1, len(self.console.settings.speed_levels) - 1)
        self._draw_jog()

    def action_slower(self) -> None:
        self.console.speed_index = max(self.console.speed_index - 1, 0)
        self._draw_jog()

    def action_mode(self) -> None:
        status = self.data.get("status")
        if not status or not status.get("modes"):
            self.notify("the driver has not said which modes it accepts", severity="warning")
            return
        modes = status["modes"]
        nxt = modes[(modes.index(status["mode"]) + 1) % len(modes)] if status["mode"] in modes else modes[0]
        self.console.client.send(ModeCommand(nxt))
        self.query_one(EventLog).add(f"mode {nxt} requested")

    def action_thresholds(self) -> None:
        fma = self.console.client.take_latest().get("fma")
        current = [d["threshold"] for d in fma["dofs"]] if fma else [None] * 6
        limits = (self.data.get("status", {}).get("limits") or {}).get("fma_max")
        self.app.push_screen(ThresholdScreen(current, self.console.units, limits), self._thresholds_chosen)

    def _thresholds_chosen(self, changes: dict[int, float] | None) -> None:
        if not changes:
            return
        for dof, value in changes.items():
            self.console.client.send(FmaThresholdCommand(dof, value))
            self.query_one(EventLog).add(f"FMA {DOF_LABELS[dof]} threshold {value:.2f} SI sent")

    # --- a replay (titan replay): pause, speed, seek ------------------------------------------------
    def _replay(self) -> dict | None:
        info = self.data.get("status", {}).get("replay")
        if not info:
            self.notify("not a replay: the replay keys act on `titan replay` only", severity="warning")
        return info

    def action_replay_pause(self) -> None:
        if (info := self._replay()) is not None:
            self.console.client.send_replay({"pause": not info.get("paused", False)})

    def _replay_speed(self, step: int) -> None:
        if (info := self._replay()) is not None:
            now = float(info.get("speed", 1.0))
            i = min(range(len(REPLAY_SPEEDS)), key=lambda k: abs(REPLAY_SPEEDS[k] - now))
            speed = REPLAY_SPEEDS[max(0, min(len(REPLAY_SPEEDS) - 1, i + step))]
            self.console.client.send_replay({"speed": speed})

    def action_replay_slower(self) -> None:
        self._replay_speed(-1)

    def action_replay_faster(self) -> None:
        self._replay_speed(1)

    def action_replay_back(self) -> None:
        if self._replay() is not None:
            self.console.client.send_replay({"skip": -5.0})

    def action_replay_forward(self) -> None:
        if self._replay() is not None:
            self.console.client.send_replay({"skip": 5.0})

    def action_help(self) -> None:
        self.app.push_screen(HelpScreen(self.console.settings, self.console.read_only))

    def action_quit(self) -> None:
        self.app.exit()
