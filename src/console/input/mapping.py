"""From hand-controller axes and buttons to a Cartesian rate command (pure logic, no device access).

Per axis: the Cartesian DOF it drives, a sign, a deadband (fraction of full deflection) and the rate at full
deflection (m/s or rad/s); deflection is normalised by the axis' full-scale value (a SpaceMouse reports about
+-350 counts, a gamepad stick +-32767). Beyond the deadband the rate rises linearly from 0 to full scale, so
a small deflection does not jump. Dominant-axis mode keeps only the axis with the largest normalised
deflection. The console's speed setting scales the result. A dead-man button must be held for any rate; its
release gives a zero rate at once (which then expires in the driver as any rate does). Freeze and
release-with-confirmation buttons give actions, not rates.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from titan_driver import units
from titan_driver.errors import ConfigError

DOFS = ("X", "Y", "Z", "roll", "pitch", "yaw")
RELEASE_CONFIRM = 2.0
"""Seconds within which a second press of the release button confirms the release."""


@dataclass(frozen=True)
class AxisMap:
    """One device axis (evdev code name, e.g. ``REL_Z`` or ``ABS_Y``) -> one Cartesian DOF."""

    code: str
    dof: int
    sign: float
    deadband: float
    full_scale: float
    """Device value at full deflection (counts)."""
    rate: float
    """Rate at full deflection (m/s for X, Y, Z; rad/s for roll, pitch, yaw)."""
    center: float = 0.0
    """Device value at rest (counts): 0 for SpaceMouse axes, the mid-point for unsigned gamepad axes."""

    def command(self, value: float) -> float:
        x = (value - self.center) / self.full_scale
        x = max(-1.0, min(1.0, x))
        if abs(x) <= self.deadband:
            return 0.0
        scaled = (abs(x) - self.deadband) / (1.0 - self.deadband)
        return self.sign * self.rate * (scaled if x > 0 else -scaled)


@dataclass(frozen=True)
class InputMapping:
    """A device profile: axes, buttons, dominant-axis mode."""

    name: str
    axes: tuple[AxisMap, ...]
    deadman: str | None
    """Button code held to move (None: no dead-man, only for tests of the mapping itself)."""
    freeze: str | None = None
    release: str | None = None
    dominant: bool = False
    match: tuple[str, ...] = ()
    """Substrings of device names this profile is for (``--input auto`` picks by them and by capabilities)."""

    @property
    def codes(self) -> set[str]:
        return {a.code for a in self.axes}


def _one_of(value: Any, choices: Sequence[str], what: str) -> str:
    if value not in choices:
        raise ConfigError(f"input mapping: {what} must be one of {list(choices)}, got {value!r}")
    return str(value)


def mapping_from_config(name: str, data: Mapping[str, Any]) -> InputMapping:
    """A profile from configuration, rates with units, e.g.
    ``{"axes": [{"code": "REL_Z", "dof": "Z", "sign": -1, "deadband": 0.1, "full_scale": 350, "rate": "2 in/s"}],
    "deadman": "BTN_0", "freeze": "BTN_1", "dominant": true}``."""
    known = {"axes", "deadman", "freeze", "release", "dominant", "match"}
    extra = sorted(set(data) - known)
    if extra:
        raise ConfigError(f"input mapping {name!r}: unknown key(s) {extra}; known: {sorted(known)}")
    axes = []
    for i, item in enumerate(data.get("axes", [])):
        where = f"input mapping {name!r} axis {i}"
        extra = sorted(set(item) - {"code", "dof", "sign", "deadband", "full_scale", "rate", "center"})
        if extra:
            raise ConfigError(f"{where}: unknown key(s) {extra}")
        dof = DOFS.index(_one_of(item.get("dof"), DOFS, f"{where} dof"))
        sign = item.get("sign", 1)
        if sign not in (1, -1):
            raise ConfigError(f"{where}: sign must be +1 or -1, got {sign!r}")
        deadband = float(item.get("deadband", 0.1))
        if not 0.0 <= deadband < 1.0:
            raise ConfigError(f"{where}: deadband must be a fraction in [0, 1), got {deadband!r}")
        full_scale = float(item.get("full_scale", 350))
        if not full_scale > 0:
            raise ConfigError(f"{where}: full_scale must be > 0 counts, got {full_scale!r}")
        try:
            rate = units.to_si(item.get("rate"), units.VELOCITY if dof < 3 else units.ANGULAR_VELOCITY)
        except ValueError as exc:
            raise ConfigError(f"{where} ({DOFS[dof]}): rate: {exc}") from exc
        if not rate > 0:
            raise ConfigError(f"{where}: rate must be > 0, got {rate!r}")
        code = str(item.get("code", ""))
        if not code.startswith(("REL_", "ABS_")):
            raise ConfigError(f"{where}: code must be an evdev axis name (REL_... or ABS_...), got {code!r}")
        axes.append(AxisMap(code, dof, float(sign), deadband, full_scale, rate, float(item.get("center", 0.0))))
    if not axes:
        raise ConfigError(f"input mapping {name!r}: needs at least one axis")
    return InputMapping(
        name,
        tuple(axes),
        data.get("deadman"),
        data.get("freeze"),
        data.get("release"),
        bool(data.get("dominant", False)),
        tuple(data.get("match", ())),
    )


SPACEMOUSE = mapping_from_config(
    "spacemouse",
    {
        "match": ["SpaceMouse", "SpaceNavigator", "3Dconnexion", "Space Mouse"],
        "axes": [
            {"code": "REL_X", "dof": "X", "full_scale": 350, "rate": "2 in/s"},
            {"code": "REL_Y", "dof": "Y", "sign": -1, "full_scale": 350, "rate": "2 in/s"},
            {"code": "REL_Z", "dof": "Z", "sign": -1, "full_scale": 350, "rate": "2 in/s"},
            {"code": "REL_RX", "dof": "roll", "full_scale": 350, "rate": "10 deg/s"},
            {"code": "REL_RY", "dof": "pitch", "sign": -1, "full_scale": 350, "rate": "10 deg/s"},
            {"code": "REL_RZ", "dof": "yaw", "sign": -1, "full_scale": 350, "rate": "10 deg/s"},
        ],
        "deadman": "BTN_0",
        "freeze": "BTN_1",
        "dominant": False,
    },
)
"""A SpaceMouse: six relative axes (+-350 counts) and two buttons; left button is the dead-man, right freezes.
(SpaceMouse Y points away from the operator and Z down: hence the signs.)"""

GAMEPAD = mapping_from_config(
    "gamepad",
    {
        "match": ["Gamepad", "Controller", "X-Box", "Xbox", "PLAYSTATION", "Wireless Controller", "Joystick"],
        "axes": [
            {"code": "ABS_X", "dof": "Y", "sign": -1, "full_scale": 32767, "rate": "2 in/s", "deadband": 0.15},
            {"code": "ABS_Y", "dof": "X", "sign": -1, "full_scale": 32767, "rate": "2 in/s", "deadband": 0.15},
            {"code": "ABS_RY", "dof": "Z", "sign": -1, "full_scale": 32767, "rate": "2 in/s", "deadband": 0.15},
            {"code": "ABS_RX", "dof": "yaw", "sign": -1, "full_scale": 32767, "rate": "10 deg/s", "deadband": 0.15},
        ],
        "deadman": "BTN_TR",
        "freeze": "BTN_SOUTH",
        "release": "BTN_START",
        "dominant": True,
    },
)
"""A gamepad: left stick X/Y, right stick Z and yaw; right shoulder is the dead-man, A freezes, Start releases."""

PROFILES = (SPACEMOUSE, GAMEPAD)


@dataclass
class HandState:
    """The device's live state and what it asks for; feed it events, read ``command()``."""

    mapping: InputMapping
    values: dict[str, float] = field(default_factory=dict)
    buttons: dict[str, bool] = field(default_factory=dict)
    actions: list[str] = field(default_factory=list)
    """Pending "freeze", "release" and "confirm_release" requests (the console takes them)."""
    _release_armed: float | None = None

    def on_axis(self, code: str, value: float) -> None:
        self.values[code] = float(value)

    def on_button(self, code: str, pressed: bool, now: float | None = None) -> None:
        """A button changed; freeze acts on the press, release needs a second press within RELEASE_CONFIRM s."""
        was = self.buttons.get(code, False)
        self.buttons[code] = pressed
        if not pressed or was:
            return
        if code == self.mapping.freeze:
            self.actions.append("freeze")
        elif code == self.mapping.release:
            now = time.monotonic() if now is None else now
            if self._release_armed is not None and now - self._release_armed <= RELEASE_CONFIRM:
                self._release_armed = None
                self.actions.append("release")
            else:
                self._release_armed = now
                self.actions.append("confirm_release")

    def take_actions(self) -> list[str]:
        out, self.actions = self.actions, []
        return out

    @property
    def deadman_held(self) -> bool:
        return self.mapping.deadman is None or self.buttons.get(self.mapping.deadman, False)

    def command(self, speed: float = 1.0) -> tuple[float, ...]:
        """Cartesian rate (X, Y, Z m/s; roll, pitch, yaw rad/s), scaled by ``speed``; zero without dead-man."""
        rate = [0.0] * 6
        if not self.deadman_held:
            return tuple(rate)
        contributions = []
        for axis in self.mapping.axes:
            v = axis.command(self.values.get(axis.code, axis.center))
            if v:
                contributions.append((abs(v) / axis.rate, axis.dof, v))
        if self.mapping.dominant and contributions:
            contributions = [max(contributions)]
        for _, dof, v in contributions:
            rate[dof] += v * speed
        return tuple(rate)

    def reset(self) -> None:
        """The device went away: nothing held, nothing deflected."""
        self.values.clear()
        self.buttons.clear()
        self._release_armed = None
