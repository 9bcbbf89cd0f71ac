"""Opening the CAN bus the way python-can users expect.

Resolution order for which bus to open (issue 2, section 1):

1. ``--bus INTERFACE:CHANNEL`` (e.g. ``socketcan:vcan0``, ``virtual:titan``);
2. the configured bus (``config/bus.yaml``);
3. python-can's own configuration (its config file, ``CAN_INTERFACE`` / ``CAN_CHANNEL``);
4. the embedded default: python-can's ``virtual`` interface on channel ``titan``.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from titan_driver.config.models import BusConfig
from titan_driver.errors import BusError

EMBEDDED_DEFAULT_INTERFACE = "virtual"
EMBEDDED_DEFAULT_CHANNEL = "titan"


def interface_names() -> list[str]:
    """The python-can interfaces (its lazy registry), for ``--bus`` help and checks."""
    return sorted(can.interfaces.VALID_INTERFACES)


@dataclass(frozen=True)
class BusSpec:
    """Which bus to open, and where that choice came from (for messages and the console)."""

    interface: str
    channel: str | None
    bitrate: int = 1_000_000
    source: str = "embedded default"

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}" if self.channel is not None else self.interface

    @property
    def is_virtual(self) -> bool:
        return self.interface == "virtual"


def parse_bus_argument(text: str) -> tuple[str, str | None]:
    """Split ``INTERFACE:CHANNEL``; raise BusError naming the known interfaces if it is wrong."""
    interface, sep, channel = text.partition(":")
    interface = interface.strip()
    if interface not in can.interfaces.VALID_INTERFACES:
        raise BusError(
            f"--bus {text!r}: unknown python-can interface {interface!r}; "
            f"expected INTERFACE:CHANNEL with INTERFACE one of {', '.join(interface_names())}"
        )
    if sep and not channel:
        raise BusError(f"--bus {text!r}: the channel after ':' is empty (e.g. socketcan:vcan0)")
    return interface, (channel or None)


def resolve_bus(argument: str | None = None, config: BusConfig | None = None) -> BusSpec:
    """Decide which bus to open, following the order in the module docstring."""
    bitrate = int(config.bitrate) if config is not None else 1_000_000
    if argument:
        interface, channel = parse_bus_argument(argument)
        return BusSpec(interface, channel, bitrate, "--bus")
    if config is not None and config.interface:
        if config.interface not in can.interfaces.VALID_INTERFACES:
            raise BusError(f"bus.interface {config.interface!r} is not a python-can interface")
        return BusSpec(config.interface, config.channel, bitrate, "configuration")
    try:
        found = can.util.load_config()
    except can.CanInterfaceNotImplementedError:
        found = {}
    except Exception as exc:  # a broken python-can config file
        raise BusError(f"python-can's configuration cannot be read: {exc}") from exc
    if found.get("interface"):
        return BusSpec(
            str(found["interface"]),
            found.get("channel"),
            int(found.get("bitrate", bitrate)),
            "python-can configuration",
        )
    return BusSpec(EMBEDDED_DEFAULT_INTERFACE, EMBEDDED_DEFAULT_CHANNEL, bitrate, "embedded default")


def open_bus(spec: BusSpec, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open ``spec`` through python-can; raise BusError that says which bus and why."""
    kwargs: dict[str, object] = {"interface": spec.interface, "channel": spec.channel}
    if spec.interface == "virtual":
        kwargs["receive_own_messages"] = receive_own_messages
    elif spec.interface != "socketcan":
        kwargs["bitrate"] = spec.bitrate  # socketcan's bitrate is set with `ip link`, not by the process
    try:
        return can.Bus(**kwargs)  # type: ignore[arg-type]
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        hint = ""
        if spec.interface == "socketcan":
            hint = (
                f" (does {spec.channel} exist? e.g. `ip link add dev {spec.channel} type vcan && "
                f"ip link set up {spec.channel}`)"
            )
        raise BusError(f"cannot open CAN bus {spec} ({spec.source}): {exc}{hint}") from exc


def vcan_available(channel: str = "vcan0") -> bool:
    """True when a socketcan bus on ``channel`` can be opened here."""
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except Exception:
        return False
    bus.shutdown()
    return True
