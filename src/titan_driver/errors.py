"""One error tree for Titan.

::

    TitanError
     +-- ConfigError (ValueError)          a bad configuration file or value
     +-- BusError (OSError)                the CAN bus cannot be opened or used
     +-- ProtocolError (ValueError)        a frame that does not decode
     +-- DeviceError                       a bus node misbehaves
     |    +-- DeviceTimeoutError (TimeoutError)
     +-- KinematicsError (ValueError)      a pose out of reach or near a singularity
     +-- StabilityError (ValueError)       an impedance outside the stability boundary
     +-- CommandRejected (ValueError)      an operator command beyond limits or not permitted
     +-- ControlError                      the control cycle produced something it must not send

Each error also inherits the matching built-in, so callers may catch either.
"""


class TitanError(Exception):
    """Base of every error Titan raises on purpose."""


class ConfigError(TitanError, ValueError):
    """A configuration file or value is wrong; the message names the file, key and expectation."""


class BusError(TitanError, OSError):
    """The CAN bus cannot be opened or used."""


class ProtocolError(TitanError, ValueError):
    """A frame does not decode: wrong length, unknown ID, counter jump, value out of range."""


class DeviceError(TitanError):
    """A bus node misbehaves (missing heartbeat, EMCY, wrong state)."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A bus node did not answer in time."""


class KinematicsError(TitanError, ValueError):
    """A pose is out of reach, beyond a joint limit, or too near a singularity."""


class StabilityError(TitanError, ValueError):
    """An impedance lies outside the stability boundary (or inside it by less than the margin)."""


class CommandRejected(TitanError, ValueError):
    """An operator command is beyond limits or not permitted; the arm does not move."""


class ControlError(TitanError):
    """The control cycle produced something it must never send (NaN setpoint, unknown mode): it faults."""
