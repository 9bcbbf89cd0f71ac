"""Operator commands: types, their JSON form, and validation with errors that name field and limit.

Both ends use this module: the console builds payloads with :func:`command_payload`, the driver side
turns received bytes into a command with :func:`parse_command` (raising :class:`CommandRejected`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

from titan_driver.errors import CommandRejected
from titan_driver.units import INCH, LBF
from titan_driver.wire.snapshot import DOF_NAMES, JOINT_NAMES

RateSpace = Literal["cartesian", "joint"]

#: The shipped operator limits (config/control.yaml, ``control.rate_limits``, ``joint_jog_limit`` and
#: ``limits.fma_max``) for a parser built without a configuration; the driver uses :meth:`CommandLimits.from_config`.
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class CommandLimits:
    """What a command may ask for; anything beyond is rejected, never clipped silently."""

    max_rate: tuple[float, ...] = (2 * INCH,) * 3 + (10 * _DEG,) * 3
    """Cartesian rate per DOF: X, Y, Z in m/s, roll, pitch, yaw in rad/s."""
    max_joint_rate: float = 10 * _DEG
    """Joint jog rate, rad/s."""
    fma_max: tuple[float, ...] = (50 * LBF,) * 3 + (50.0,) * 3
    """Largest FMA threshold per DOF (N for X, Y, Z; N m for roll, pitch, yaw)."""
    modes: tuple[str, ...] | None = None
    """Modes a mode command may name; None accepts any non-empty name (the driver checks)."""

    @classmethod
    def from_config(cls, config: Any, modes: tuple[str, ...] | None = None) -> CommandLimits:
        """The operator limits of a ``TitanConfig`` (its ``control`` section): the same as the driver's."""
        c = config.control
        return cls(
            max_rate=tuple(float(v) for v in c.rate_limits),
            max_joint_rate=float(c.joint_jog_limit),
            fma_max=tuple(float(v) for v in c.limits.fma_max),
            modes=modes,
        )

    def as_dict(self) -> dict[str, Any]:
        """For the status topic, so that the console applies the same limits."""
        return {"rate": list(self.max_rate), "joint_rate": self.max_joint_rate, "fma_max": list(self.fma_max)}


@dataclass(frozen=True)
class RateCommand:
    """Hand-controller rate: Cartesian (m/s, rad/s in the base frame) or joint jog (rad/s)."""

    space: RateSpace
    rate: tuple[float, ...]
    sent: float = 0.0
    """Sender's wall clock, s."""
    received: float = 0.0
    """Receiver's ``time.monotonic()``: the rate expires counted from here."""
    seq: int = 0


@dataclass(frozen=True)
class ModeCommand:
    mode: str
    sent: float = 0.0
    received: float = 0.0


@dataclass(frozen=True)
class FmaThresholdCommand:
    """New FMA threshold for one DOF (index into DOF_NAMES), N or N m."""

    dof: int
    threshold: float
    sent: float = 0.0
    received: float = 0.0

    @property
    def dof_name(self) -> str:
        return DOF_NAMES[self.dof]


@dataclass(frozen=True)
class FreezeCommand:
    reason: str = "operator"
    sent: float = 0.0
    received: float = 0.0


@dataclass(frozen=True)
class ReleaseCommand:
    """Release a freeze or fault; ``confirm``: the operator accepts that a joint far from its command
    is driven back to it (the driver refuses an unconfirmed release then, and says how far)."""

    confirm: bool = False
    sent: float = 0.0
    received: float = 0.0


@dataclass(frozen=True)
class TareCommand:
    """Re-estimate the JR3 offsets (tool weight removed); the driver accepts it only at rest."""

    sent: float = 0.0
    received: float = 0.0


@dataclass(frozen=True)
class ConsoleLost:
    """Not sent by anyone: put in the command queue when the console's liveliness token vanishes."""

    received: float = field(default_factory=time.monotonic)


Command = RateCommand | ModeCommand | FmaThresholdCommand | FreezeCommand | ReleaseCommand | TareCommand


def _number(body: dict[str, Any], name: str, kind: str) -> float:
    value = body.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandRejected(f'{kind} command: field "{name}" must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise CommandRejected(f'{kind} command: field "{name}" must be finite, got {value}')
    return value


def _rate_limits(space: str, limits: CommandLimits) -> tuple[float, ...]:
    if space == "joint":
        return (limits.max_joint_rate,) * 6
    return tuple(limits.max_rate)


def _parse_rate(body: dict[str, Any], limits: CommandLimits, received: float) -> RateCommand:
    space = body.get("space", "cartesian")
    if space not in ("cartesian", "joint"):
        raise CommandRejected(f'rate command: field "space" must be "cartesian" or "joint", got {space!r}')
    rate = body.get("rate")
    if not isinstance(rate, list) or len(rate) != 6:
        raise CommandRejected('rate command: field "rate" must be a list of 6 numbers')
    names = JOINT_NAMES if space == "joint" else DOF_NAMES
    units = ("rad/s",) * 6 if space == "joint" else ("m/s",) * 3 + ("rad/s",) * 3
    values = []
    for i, (v, lim) in enumerate(zip(rate, _rate_limits(space, limits), strict=True)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise CommandRejected(f'rate command: field "rate[{i}]" ({names[i]}) must be a finite number')
        if abs(v) > lim:
            raise CommandRejected(
                f'rate command: field "rate[{i}]" ({names[i]}) = {v:g} {units[i]} exceeds the limit {lim:g} {units[i]}'
            )
        values.append(float(v))
    seq = body.get("seq", 0)
    return RateCommand(
        space=space,
        rate=tuple(values),
        sent=float(body.get("stamp", 0.0) or 0.0),
        received=received,
        seq=int(seq) if isinstance(seq, int) else 0,
    )


def _parse_fma(body: dict[str, Any], limits: CommandLimits, received: float) -> FmaThresholdCommand:
    dof = body.get("dof")
    if isinstance(dof, str) and dof.lower() in DOF_NAMES:
        index = DOF_NAMES.index(dof.lower())
    elif isinstance(dof, int) and not isinstance(dof, bool) and 0 <= dof < 6:
        index = dof
    else:
        raise CommandRejected(f'fma command: field "dof" must be one of {", ".join(DOF_NAMES)}, got {dof!r}')
    threshold = _number(body, "threshold", "fma")
    unit = "N" if index < 3 else "N m"
    if threshold <= 0.0:
        raise CommandRejected(f'fma command: field "threshold" must be > 0 {unit}, got {threshold:g}')
    if threshold > limits.fma_max[index]:
        raise CommandRejected(
            f'fma command: field "threshold" for {DOF_NAMES[index]} = {threshold:g} {unit} exceeds the '
            f"operator limit {limits.fma_max[index]:g} {unit} (control.limits.fma_max)"
        )
    return FmaThresholdCommand(index, threshold, float(body.get("stamp", 0.0) or 0.0), received)


def parse_command(
    kind: str, data: bytes | str, limits: CommandLimits | None = None, received: float | None = None
) -> Command:
    """Decode and validate one command payload received on ``cmd/<kind>``."""
    limits = limits or CommandLimits()
    received = time.monotonic() if received is None else received
    try:
        body = json.loads(data) if data else {}
    except (ValueError, UnicodeDecodeError) as exc:
        raise CommandRejected(f"{kind} command: payload is not JSON ({exc})") from exc
    if not isinstance(body, dict):
        raise CommandRejected(f"{kind} command: payload must be a JSON object")
    sent = body.get("stamp", 0.0)
    sent = float(sent) if isinstance(sent, int | float) and not isinstance(sent, bool) else 0.0
    if kind == "rate":
        return _parse_rate(body, limits, received)
    if kind == "fma":
        return _parse_fma(body, limits, received)
    if kind == "mode":
        mode = body.get("mode")
        if not isinstance(mode, str) or not mode:
            raise CommandRejected(f'mode command: field "mode" must be a non-empty string, got {mode!r}')
        if limits.modes is not None and mode not in limits.modes:
            raise CommandRejected(f'mode command: field "mode" = "{mode}" is not one of {", ".join(limits.modes)}')
        return ModeCommand(mode, sent, received)
    if kind == "freeze":
        reason = body.get("reason", "operator")
        return FreezeCommand(str(reason)[:200], sent, received)
    if kind == "release":
        confirm = body.get("confirm", False)
        if not isinstance(confirm, bool):
            raise CommandRejected(f'release command: field "confirm" must be true or false, got {confirm!r}')
        return ReleaseCommand(confirm, sent, received)
    if kind == "tare":
        return TareCommand(sent, received)
    raise CommandRejected(f'unknown command kind "{kind}"')


def command_payload(command: Command) -> tuple[str, bytes]:
    """The (kind, JSON bytes) that :func:`parse_command` reads back; stamps with the sender's clock."""
    now = command.sent or time.time()
    if isinstance(command, RateCommand):
        kind, body = "rate", {"space": command.space, "rate": list(command.rate), "seq": command.seq}
    elif isinstance(command, ModeCommand):
        kind, body = "mode", {"mode": command.mode}
    elif isinstance(command, FmaThresholdCommand):
        kind, body = "fma", {"dof": DOF_NAMES[command.dof], "threshold": command.threshold}
    elif isinstance(command, FreezeCommand):
        kind, body = "freeze", {"reason": command.reason}
    elif isinstance(command, ReleaseCommand):
        kind, body = "release", {"confirm": command.confirm}
    elif isinstance(command, TareCommand):
        kind, body = "tare", {}
    else:
        raise TypeError(f"not a command: {command!r}")
    body["stamp"] = now
    return kind, json.dumps(body, separators=(",", ":")).encode()


def describe(command: Command) -> dict[str, Any]:
    """A short JSON-able description for an event."""
    if isinstance(command, RateCommand):
        return {"command": "rate", "space": command.space, "rate": list(command.rate)}
    if isinstance(command, ModeCommand):
        return {"command": "mode", "mode": command.mode}
    if isinstance(command, FmaThresholdCommand):
        return {"command": "fma", "dof": command.dof_name, "threshold": command.threshold}
    if isinstance(command, FreezeCommand):
        return {"command": "freeze", "reason": command.reason}
    if isinstance(command, TareCommand):
        return {"command": "tare"}
    return {"command": "release", "confirm": command.confirm}
