"""An operator's command applied to the driver, the same for every service that takes commands.

Both the real-time station (commands parsed by the telemetry side, :mod:`titan_driver.apps.driver_service`)
and the in-process lockstep service (:mod:`titan_driver.apps.local_service`) call :func:`apply_command` at a
cycle boundary; a refused command raises :class:`~titan_driver.errors.TitanError` with the reason.
"""

from __future__ import annotations

import numpy as np

from titan_driver.control.driver import ArmDriver
from titan_driver.wire.commands import (
    ConsoleLost,
    FmaThresholdCommand,
    FreezeCommand,
    ModeCommand,
    RateCommand,
    ReleaseCommand,
    TareCommand,
)


def apply_command(driver: ArmDriver, command: object) -> None:
    """Apply one parsed command; raises TitanError (CommandRejected, StabilityError, ...) when refused."""
    if isinstance(command, ConsoleLost):
        driver.freeze("console lost")
    elif isinstance(command, FreezeCommand):
        driver.freeze("operator")
    elif isinstance(command, ReleaseCommand):
        driver.release(confirm=command.confirm)
    elif isinstance(command, TareCommand):
        driver.tare()
    elif isinstance(command, RateCommand):
        if command.space == "joint":
            driver.jog_joints(np.array(command.rate))
        else:
            driver.set_cartesian_rate(np.array(command.rate))
    elif isinstance(command, FmaThresholdCommand):
        driver.set_fma_threshold(command.dof, command.threshold)
    elif isinstance(command, ModeCommand):
        driver.request_mode(command.mode)
