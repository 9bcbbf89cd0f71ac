"""Entry point of ``titan``: discovers subcommands and turns errors into ``error: ...`` and exit 1."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from titan_driver import __version__
from titan_driver.apps.cli import subcommands
from titan_driver.errors import TitanError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="titan",
        description="Driver, simulator and console for the Schilling Titan II manipulator on CAN.",
    )
    parser.add_argument("--version", action="version", version=f"titan {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(title="subcommands", dest="subcommand", metavar="SUBCOMMAND")
    for info in sorted(pkgutil.iter_modules(subcommands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{subcommands.__name__}.{info.name}")
        module.add_subparser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (TitanError, OSError) as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
