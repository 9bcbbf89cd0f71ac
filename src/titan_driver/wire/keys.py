"""Every zenoh key expression of one arm, in one place, so driver, console and monitor agree."""

from __future__ import annotations

import re
from dataclasses import dataclass

from titan_driver.errors import ConfigError

_ARM_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")

#: Telemetry topics published at the telemetry rate.
FAST_TOPICS = ("joints", "wrench", "pose", "fma")
#: Command kinds under ``titan/<arm>/cmd/``.
COMMAND_KINDS = ("rate", "mode", "fma", "freeze", "release")


@dataclass(frozen=True)
class ArmKeys:
    """Key expressions under ``titan/<arm>/``."""

    arm: str = "arm0"

    def __post_init__(self) -> None:
        if not _ARM_NAME.match(self.arm):
            raise ConfigError(f'arm name "{self.arm}" is not a valid zenoh key chunk: use letters, digits, "_" or "-"')

    @property
    def prefix(self) -> str:
        return f"titan/{self.arm}"

    def topic(self, name: str) -> str:
        return f"{self.prefix}/{name}"

    @property
    def joints(self) -> str:
        return self.topic("joints")

    @property
    def wrench(self) -> str:
        return self.topic("wrench")

    @property
    def pose(self) -> str:
        return self.topic("pose")

    @property
    def fma(self) -> str:
        return self.topic("fma")

    @property
    def status(self) -> str:
        return self.topic("status")

    @property
    def events(self) -> str:
        return self.topic("events")

    @property
    def alive(self) -> str:
        """Liveliness token of the driver."""
        return self.topic("alive")

    @property
    def console_alive(self) -> str:
        """Liveliness token of the operator's console."""
        return self.topic("console/alive")

    @property
    def config(self) -> str:
        """Queryable answering with the resolved configuration."""
        return self.topic("config")

    @property
    def telemetry_all(self) -> str:
        """Every telemetry topic (for a subscriber)."""
        return self.topic("*")

    def cmd(self, kind: str) -> str:
        if kind not in COMMAND_KINDS:
            raise ValueError(f'unknown command kind "{kind}"; expected one of {", ".join(COMMAND_KINDS)}')
        return self.topic(f"cmd/{kind}")

    @property
    def cmd_all(self) -> str:
        return self.topic("cmd/**")

    def command_kind(self, key: str) -> str | None:
        """The command kind of a received key, or None if it is not one of ours."""
        head = self.prefix + "/cmd/"
        if not key.startswith(head):
            return None
        kind = key[len(head) :]
        return kind if kind in COMMAND_KINDS else None
