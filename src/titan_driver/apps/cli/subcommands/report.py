"""``titan report FILE``: summary of a recording (modes, FMA trips, faults, misses, peak forces) and PNG plots."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("report", help="summarise and plot a recording", description=__doc__)
    parser.add_argument("file", type=Path, metavar="FILE", help="an .mcap recording or incident file")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write the PNG plots into DIR")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from titan_driver.apps.recorder.reading import read_any
    from titan_driver.apps.recorder.report import build_report, plot_report

    rec = read_any(args.file)
    if rec.warning:
        print(f"warning: {rec.warning}", file=sys.stderr)
    report = build_report(rec)
    if args.json:
        print(json.dumps(report.as_json(), indent=2))
    else:
        print(report.text())
    if args.plot:
        for path in plot_report(rec, report, args.plot):
            print(f"wrote {path}", file=sys.stderr)
    return 0
