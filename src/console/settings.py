"""Console settings: key bindings (by binding id), jog speeds, the stale-telemetry timeout."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from titan_driver.errors import ConfigError

#: binding id -> (default key, footer/help description). The id is what a config or --bind names.
BINDING_DEFAULTS: dict[str, tuple[str, str]] = {
    "jog_x_pos": ("w", "+X / joint 1 +"),
    "jog_x_neg": ("s", "-X / joint 1 -"),
    "jog_y_pos": ("a", "+Y / joint 2 +"),
    "jog_y_neg": ("d", "-Y / joint 2 -"),
    "jog_z_pos": ("r", "+Z / joint 3 +"),
    "jog_z_neg": ("f", "-Z / joint 3 -"),
    "jog_roll_pos": ("i", "+roll / joint 4 +"),
    "jog_roll_neg": ("k", "-roll / joint 4 -"),
    "jog_pitch_pos": ("o", "+pitch / joint 5 +"),
    "jog_pitch_neg": ("l", "-pitch / joint 5 -"),
    "jog_yaw_pos": ("q", "+yaw / joint 6 +"),
    "jog_yaw_neg": ("e", "-yaw / joint 6 -"),
    "freeze": ("space", "FREEZE the arm"),
    "release": ("x", "release the freeze"),
    "joint_mode": ("j", "toggle joint / Cartesian jog"),
    "units": ("u", "toggle SI / lbf-in units"),
    "faster": ("plus,equals_sign", "jog speed up"),
    "slower": ("minus", "jog speed down"),
    "thresholds": ("t", "edit FMA thresholds"),
    "tare": ("z", "tare the JR3 (arm at rest, not in cartesian mode)"),
    "mode": ("m", "next driver mode"),
    "help": ("question_mark,f1", "help"),
    "quit": ("ctrl+q", "quit"),
}

#: Keys for a replay (``titan replay``); sent on ``titan/<arm>/replay/control``, ignored by a live driver.
REPLAY_BINDINGS: dict[str, tuple[str, str]] = {
    "replay_pause": ("p", "replay: pause / resume"),
    "replay_slower": ("comma", "replay: slower"),
    "replay_faster": ("full_stop", "replay: faster"),
    "replay_back": ("left_square_bracket", "replay: back 5 s"),
    "replay_forward": ("right_square_bracket", "replay: forward 5 s"),
}
REPLAY_SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 10.0)

JOG_IDS = tuple(k for k in BINDING_DEFAULTS if k.startswith("jog_"))


@dataclass
class ConsoleSettings:
    """What the operator may tune; ``bindings`` maps a binding id to a key (Textual key names)."""

    arm: str = "arm0"
    bindings: dict[str, str] = field(default_factory=dict)
    stale_timeout: float = 0.5
    """Telemetry older than this (s) means the driver is lost: the console freezes."""
    speed_levels: tuple[float, ...] = (0.05, 0.1, 0.25, 0.5, 1.0)
    """Fractions of the maximum jog rates selectable with faster/slower."""
    speed_index: int = 2
    max_linear_rate: float = 0.05
    """Jog rate at speed 1.0 along X, Y, Z (m/s)."""
    max_angular_rate: float = 0.1
    """Jog rate at speed 1.0 about roll, pitch, yaw (rad/s)."""
    max_joint_rate: float = 0.1
    """Joint jog rate at speed 1.0 (rad/s)."""
    imperial: bool = False
    """Start in lbf, in, in-lbf."""
    freeze_repeat: float = 0.5
    """While frozen because the link is bad, resend freeze this often (s)."""
    input_rate: float = 50.0
    """How often a hand controller is read and its rate sent (Hz): the telemetry rate."""

    def __post_init__(self) -> None:
        unknown = sorted(set(self.bindings) - set(BINDING_DEFAULTS))
        if unknown:
            raise ConfigError(
                f"console bindings: unknown binding id(s) {unknown}; known: {', '.join(BINDING_DEFAULTS)}"
            )
        if not self.speed_levels or not 0 <= self.speed_index < len(self.speed_levels):
            raise ConfigError(f"console speed_index {self.speed_index} outside speed_levels {self.speed_levels}")
        if self.stale_timeout <= 0:
            raise ConfigError(f"console stale_timeout must be > 0 s, got {self.stale_timeout}")

    def key_for(self, binding_id: str) -> str:
        return self.bindings.get(binding_id, BINDING_DEFAULTS[binding_id][0])

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> ConsoleSettings:
        """From a config section such as ``{"bindings": {"freeze": "b"}, "stale_timeout": 0.3}``."""
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(data) - known)
        if extra:
            raise ConfigError(f"console settings: unknown key(s) {extra}; known: {sorted(known)}")
        values = dict(data)
        if "speed_levels" in values:
            values["speed_levels"] = tuple(values["speed_levels"])
        return cls(**values)


def parse_bind_options(options: list[str]) -> dict[str, str]:
    """``["freeze=b", "release=ctrl+r"]`` -> a bindings dict (the CLI's ``--bind``)."""
    out = {}
    for item in options:
        binding_id, sep, key = item.partition("=")
        if not sep or not key:
            raise ConfigError(f'--bind "{item}": expected ID=KEY, e.g. freeze=b')
        out[binding_id.strip()] = key.strip()
    return out
