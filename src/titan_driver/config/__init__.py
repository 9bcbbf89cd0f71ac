"""Configuration: typed models of the YAML files in ``config/``, validated on load.

``load_config()`` reads the shipped defaults, overlays the files given, and returns a ``TitanConfig``
in SI units. Any error raises :class:`titan_driver.errors.ConfigError` naming the file, the key and
what was expected, before anything touches the bus.
"""

from titan_driver.config.loader import (
    DEFAULT_CONFIG_DIR,
    default_config_files,
    load_config,
    resolved_dict,
)
from titan_driver.config.models import (
    ArmConfig,
    BusConfig,
    ControlConfig,
    Jr3Config,
    SimConfig,
    TitanConfig,
)

__all__ = [
    "DEFAULT_CONFIG_DIR",
    "ArmConfig",
    "BusConfig",
    "ControlConfig",
    "Jr3Config",
    "SimConfig",
    "TitanConfig",
    "default_config_files",
    "load_config",
    "resolved_dict",
]
