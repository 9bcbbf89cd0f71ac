"""Arguments shared by the subcommands (python-can's ``add_bus_arguments`` habit)."""

from __future__ import annotations

import argparse

from titan_driver.config import TitanConfig, load_config
from titan_driver.transport.bus import BusSpec, interface_names, open_bus, resolve_bus
from titan_driver.transport.network import BusNetwork


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bus",
        metavar="INTERFACE:CHANNEL",
        help="CAN bus, e.g. socketcan:vcan0 or virtual:titan (default: the configured bus, else python-can's "
        f"own configuration, else virtual:titan); interfaces: {', '.join(interface_names())}",
    )


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        metavar="FILE",
        action="append",
        default=[],
        help="YAML file overlaid on the shipped configuration (repeatable)",
    )


def add_receive_priority_argument(parser: argparse.ArgumentParser) -> None:
    from titan_driver.wire.endpoints import RECEIVE_PRIORITY

    parser.add_argument(
        "--receive-priority", type=int, default=RECEIVE_PRIORITY, metavar="N",
        help=f"SCHED_FIFO level of the zenoh threads that receive telemetry (default {RECEIVE_PRIORITY}, the lowest: "
        "ahead of ordinary processes, behind the station's real-time ones; 0 = an ordinary process)",
    )  # fmt: skip


def config_from_args(args: argparse.Namespace) -> TitanConfig:
    return load_config(getattr(args, "config", []) or [])


def bus_spec_from_args(args: argparse.Namespace, config: TitanConfig) -> BusSpec:
    return resolve_bus(getattr(args, "bus", None), config.bus)


def open_network(spec: BusSpec) -> BusNetwork:
    return BusNetwork(open_bus(spec))
