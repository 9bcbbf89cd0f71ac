"""Zenoh telemetry and the operator command endpoint of the driver service: the telemetry side's code.

The side (:mod:`titan_driver.apps.telemetry.side`, its own process) turns each cycle the loop sends
through :mod:`~titan_driver.apps.telemetry.link` into a :class:`StationSnapshot` and publishes it with
:class:`TelemetryService`; accepted operator commands go back to the loop. The wire schema itself
(keys, payloads, commands) is :mod:`titan_driver.wire`; the names are re-exported here.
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
    TareCommand,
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
    "TareCommand",
    "TelemetryService",
]
