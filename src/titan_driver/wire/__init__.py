"""The wire schema every party speaks: zenoh keys, payload builders, operator commands, session endpoints.

The driver's telemetry side, the console, the monitor, a recorder and a replay all use it; it sits at the
protocol level (below devices and the driver), so that the console never imports the driver's apps layer.
"""

from titan_driver.wire.commands import (
    Command,
    CommandLimits,
    ConsoleLost,
    FmaThresholdCommand,
    FreezeCommand,
    ModeCommand,
    RateCommand,
    ReleaseCommand,
    TareCommand,
    command_payload,
    parse_command,
)
from titan_driver.wire.keys import ArmKeys
from titan_driver.wire.snapshot import DOF_NAMES, JOINT_NAMES, StationSnapshot

__all__ = [
    "DOF_NAMES",
    "JOINT_NAMES",
    "ArmKeys",
    "Command",
    "CommandLimits",
    "ConsoleLost",
    "FmaThresholdCommand",
    "FreezeCommand",
    "ModeCommand",
    "RateCommand",
    "ReleaseCommand",
    "StationSnapshot",
    "TareCommand",
    "command_payload",
    "parse_command",
]
