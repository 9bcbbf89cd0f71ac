"""Zenoh telemetry and the operator command endpoint of the driver service.

The driver fills a :class:`StationSnapshot` each cycle and hands it to :class:`TelemetryService`;
accepted operator commands come back through :meth:`TelemetryService.drain_commands`.
"""

from titan_driver.apps.telemetry.service import ServiceSettings, TelemetryService
from titan_driver.wire.commands import (
    CommandLimits,
    ConsoleLost,
    FmaThresholdCommand,
    FreezeCommand,
    ModeCommand,
    RateCommand,
    ReleaseCommand,
)
from titan_driver.wire.keys import ArmKeys
from titan_driver.wire.snapshot import StationSnapshot

__all__ = [
    "ArmKeys",
    "CommandLimits",
    "ConsoleLost",
    "FmaThresholdCommand",
    "FreezeCommand",
    "ModeCommand",
    "RateCommand",
    "ReleaseCommand",
    "ServiceSettings",
    "StationSnapshot",
    "TelemetryService",
]
