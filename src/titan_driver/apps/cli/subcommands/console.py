"""``titan console``: the operator's console (Textual), on the driver's local control socket.

Keys are configurable with ``--bind ID=KEY`` (IDs listed on the help screen, ``?``); the release key
is ``x`` by default.
"""

from __future__ import annotations

import argparse

from titan_driver.apps.cli.common import add_config_argument, add_receive_priority_argument, config_from_args


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "console", help="the operator's console (hand controller, panels)", description=__doc__
    )
    add_config_argument(parser)
    parser.add_argument("--arm", help="arm name (default: configured, arm0)")
    parser.add_argument(
        "--socket",
        metavar="PATH",
        help="the driver's control socket (default: $XDG_RUNTIME_DIR/titan/titan-<arm>.sock "
        "or /tmp/titan-<uid>/titan-<arm>.sock)",
    )
    parser.add_argument(
        "--bind",
        metavar="ID=KEY",
        action="append",
        default=[],
        help="rebind a key, e.g. --bind freeze=b --bind release=ctrl+r (repeatable)",
    )
    parser.add_argument("--imperial", action="store_true", help="start in lbf, in, in-lbf")
    parser.add_argument(
        "--stale-timeout",
        type=float,
        metavar="S",
        help="freeze when telemetry is older than S seconds (default: configured, 0.5)",
    )
    parser.add_argument(
        "--input",
        metavar="auto|PATH|NAME",
        help="a hand controller through evdev (Linux): auto = the first SpaceMouse or gamepad found, a "
        "/dev/input/event* path, or part of a device name; hot-plugged devices that match are picked up",
    )
    parser.add_argument(
        "--input-map",
        metavar="FILE",
        help="YAML of hand-controller profiles (name: {axes: [{code, dof, sign, deadband, full_scale, rate}], "
        "deadman, freeze, release, dominant, match}); rates with units; default: SpaceMouse and gamepad",
    )
    add_receive_priority_argument(parser)
    parser.set_defaults(func=_run)  # fmt: skip


def settings_from_args(args: argparse.Namespace):
    from console.settings import ConsoleSettings, parse_bind_options

    config = config_from_args(args)
    return ConsoleSettings(
        arm=args.arm or config.arm.name,
        bindings=parse_bind_options(args.bind) if hasattr(args, "bind") else {},
        stale_timeout=args.stale_timeout or float(config.telemetry.stale_timeout),
        imperial=bool(getattr(args, "imperial", False)),
        input_rate=float(config.telemetry.telemetry_rate),
    )


def hand_from_args(args: argparse.Namespace):
    """The evdev hand controller of ``--input`` (None without it); ConfigError for a bad device or map."""
    if not getattr(args, "input", None):
        return None
    from console.input.device import HandController
    from console.input.mapping import PROFILES, mapping_from_config
    from titan_driver.errors import ConfigError

    profiles = PROFILES
    if getattr(args, "input_map", None):
        import yaml

        with open(args.input_map, encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
        if not isinstance(data, dict) or not data:
            raise ConfigError(f"--input-map {args.input_map}: expected a mapping of profile name -> profile")
        profiles = tuple(mapping_from_config(str(k), v) for k, v in data.items())
    return HandController(args.input, profiles)


def _run(args: argparse.Namespace) -> int:
    from console.app import make_app
    from console.client import control_client_factory

    settings = settings_from_args(args)
    hand = hand_from_args(args)
    app = make_app(settings, control_client_factory(settings.arm, args.socket, args.receive_priority), hand=hand)
    app.run()
    return 0
