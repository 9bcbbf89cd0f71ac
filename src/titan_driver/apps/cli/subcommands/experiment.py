"""``titan experiment contact``: the thesis's contact experiment (4.4) on the simulated station, in lockstep;
``titan experiment stability-sweep``: the stability theory checked against the simulated contact."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--rate {text!r} is not a number of Hz") from None
    if not (math.isfinite(value) and 1 <= value <= 2000):
        raise argparse.ArgumentTypeError(f"--rate {text!r} must be within 1..2000 Hz")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--slide-time {text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0 <= value <= 600):
        raise argparse.ArgumentTypeError(f"--slide-time {text!r} must be within 0..600 s")
    return value


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("experiment", help="the thesis's experiments on the simulated station")
    kinds = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    contact = kinds.add_parser("contact", help="free motion onto the plate, F_d along Z while sliding on X")
    contact.add_argument("--approach", choices=("position", "torque"), default="position")
    contact.add_argument("--estimate-stiffness", action="store_true", help="use the online K_e estimate")
    contact.add_argument("--rate", type=_rate, help="control loop rate (Hz; default: config)")
    contact.add_argument("--json", action="store_true", help="print the result as JSON")
    contact.add_argument("--plot", metavar="DIR", help="write the figures (PNG) into DIR")
    contact.add_argument("--record", metavar="DIR", help="record the run into DIR (candump .log + MCAP)")
    contact.add_argument(
        "--against", metavar="FILE.log",
        help="regression: instead of the simulator, play the device side of a recorded run (same options) and "
        "check that the driver sends the recorded commands bit for bit",
    )  # fmt: skip
    contact.add_argument(
        "--slide-time", type=_seconds, metavar="S", help="seconds of sliding along X (default: config)"
    )
    contact.set_defaults(func=_contact)
    sweep = kinds.add_parser(
        "stability-sweep",
        help="simulated contact over a grid of (k, b) on Z next to the computed stability boundary",
    )
    sweep.add_argument("--json", action="store_true", help="print the result as JSON")
    sweep.add_argument("--plot", metavar="FILE.png", help="write the boundary and the grid (PNG)")
    sweep.set_defaults(func=_stability_sweep)


def _stability_sweep(args: argparse.Namespace) -> int:
    from titan_driver.apps.experiments.stability_sweep import plot_sweep, run_sweep
    from titan_driver.config import load_config

    result = run_sweep(load_config())
    if args.plot:
        plot_sweep(result, Path(args.plot))
    out = result.as_json()
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for name in result.loops:
        ident = out["identified"][name]
        print(f"{name:10} fit: k_m {ident['km']:.4g} N/m, b_m {ident['bm']:.4g} N s/m, m_c {ident['mc']:.4g} kg")
    print(f"{'k (N/m)':>10} {'b (N s/m)':>10} {'sim':>8} {'theory':>8} {'PM (deg)':>9}  sim finding")
    for g in out["grid"]:
        pm = "-" if g["phase_margin_deg"] is None else f"{g['phase_margin_deg']:.1f}"
        sim = "stable" if g["sim_stable"] else "UNSTABLE"
        theory = "stable" if g["theory_stable"] else "UNSTABLE"
        print(f"{g['k']:10.4g} {g['b']:10.4g} {sim:>8} {theory:>8} {pm:>9}  {g['sim_reason']}")
    for name in result.loops:
        share, with_margin = out["agreement"][name], out["agreement"]["with_guard_margin"][name]
        print(f"agreement ({name} fit): {share:.0%} of the grid; {with_margin:.0%} with the guard's margin")
    return 0


def _contact(args: argparse.Namespace) -> int:
    from titan_driver.apps.experiments.contact import run_contact
    from titan_driver.config import load_config

    regression = None
    device = None
    if args.against:
        from titan_driver.apps.recorder.reading import read_canlog
        from titan_driver.apps.recorder.regression import RecordedDevice, driver_ids

        log = read_canlog(args.against)
        ids = driver_ids()
        played: list[Any] = []

        def device(spec: Any) -> Any:
            played.append(RecordedDevice(log.frames, spec, ids))
            return played[-1]

    result = run_contact(
        load_config(),
        device=device,
        approach=args.approach,
        estimate_stiffness=args.estimate_stiffness,
        rate=args.rate,
        record=bool(args.plot),
        slide_time=args.slide_time,
        record_dir=Path(args.record) if args.record else None,
    )
    if args.plot:
        _plot(result, Path(args.plot))
    out = result.as_json()
    if args.against:
        regression = played[0].result
        out["regression"] = regression.as_dict()
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for key, value in out.items():
            print(f"{key:32} {value}")
        if result.lost_contact:
            print("contact was lost after the first touch")
    if regression is not None and not regression.bit_exact:
        print(f"regression against {args.against}: NOT bit-exact: {regression.first_mismatch}", file=sys.stderr)
        return 1
    return 0


def _plot(result: Any, folder: Path) -> None:
    """The thesis's figures, drawn by the same code as ``titan report --plot``."""
    import numpy as np

    from titan_driver.apps.recorder.plots import Axes, figure
    from titan_driver.units import LBF, LBF_IN

    a = result.trace.arrays()
    t, w = a["t"], a["wrench"]
    contact = result.contact_time_s

    def save(name: str, x: np.ndarray, ys: list[tuple[np.ndarray, str]], ylabel: str, title: str) -> None:
        figure(folder / name, [Axes(ylabel, [(x, y, label) for y, label in ys])], title)

    save(
        "command.png",
        t,
        [(a["rate"][:, 2] / 0.0254, "Z rate"), (a["rate"][:, 0] / 0.0254, "X rate")],
        "hand-controller rate (in/s)",
        "Command: the same input through free motion and contact",
    )
    save("overall.png", t, [(w[:, 2] / LBF, "Z force (JR3)")], "force (lbf)", "Overall force response")
    free = t < (contact if contact is not None else t[-1])
    save("free_motion.png", t[free], [(w[free, 2] / LBF, "Z force")], "force (lbf)", "Free motion until contact")
    if contact is not None:
        m = t >= contact
        save(
            "contact.png",
            t[m] - contact,
            [(w[m, 2] / LBF, "Z force (JR3)"), (a["true_force"][m] / LBF, "Z force (true)")],
            "force (lbf)",
            "Contact: t = 0 at the first touch",
        )
    names = ("X", "Y", "Z", "roll", "pitch", "yaw")
    for i, name in enumerate(names):
        scale, unit = (LBF, "lbf") if i < 3 else (LBF_IN, "in-lbf")
        save(f"dof_{name}.png", t, [(w[:, i] / scale, name)], f"{name} ({unit})", f"{name} forces")
