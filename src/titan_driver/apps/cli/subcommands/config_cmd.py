"""``titan config check [FILE ...]``: validate configuration files and print the resolved values in SI."""

from __future__ import annotations

import argparse
import json

import yaml

from titan_driver.config import default_config_files, load_config, resolved_dict


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("config", help="validate and show configuration", description=__doc__)
    sub = parser.add_subparsers(dest="config_command", metavar="COMMAND", required=True)
    check = sub.add_parser("check", help="validate FILEs (overlaid on the shipped defaults) and print them in SI")
    check.add_argument("files", nargs="*", metavar="FILE", help="YAML files (default: the shipped ones)")
    check.add_argument(
        "--no-defaults",
        action="store_true",
        help="validate FILEs on their own, without the shipped defaults underneath",
    )
    check.add_argument("--json", action="store_true", help="print JSON instead of YAML")
    check.set_defaults(func=_check)


def _check(args: argparse.Namespace) -> int:
    config = load_config(args.files, defaults=not args.no_defaults or not args.files)
    data = resolved_dict(config)
    sources = [str(p) for p in default_config_files()] if not args.files or not args.no_defaults else []
    sources += list(args.files)
    if args.json:
        print(json.dumps({"files": sources, "config": data}, indent=1))
    else:
        print(f"# valid: {', '.join(sources)}\n# all values in SI (m, rad, N, N m, s, Hz, kg)")
        print(yaml.safe_dump(data, sort_keys=False), end="")
    return 0
