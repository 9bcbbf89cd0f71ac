"""``titan stability``: the stability boundary of impedance control, a point's margin, a Lawrence plot.

Everything in SI: N/m, N s/m, kg, s. The boundary is where ``L(jw) = -1`` (thesis 3.24, 3.30 with
the phase conditions derived from 3.23, 3.29; see ``titan_driver.control.stability``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the analysis (numpy, scipy) is imported when the subcommand runs, not at start-up
    from titan_driver.control.stability import BoundaryPoint, LoopModel, PointVerdict

PLOT_DELAY_FACTORS = (0.5, 1.0, 2.0, 4.0)
"""Delays drawn by ``--plot``, as multiples of the given T_d (as in Lawrence 1988's figures)."""

_SIDES = {
    "position": "soft impedances inside the curve (towards k = b = 0) are unstable; outside is stable",
    "torque": "impedances between the curve and the b axis are stable; larger k (or b) is unstable",
}


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} must be finite")
    return value


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--td", type=_finite, required=True, help="delay of the impedance loop T_d (s)")
    p.add_argument("--j", type=_finite, default=0.0, help="target mass j (kg; default 0)")
    p.add_argument("--k", type=_finite, help="target stiffness of a point to classify (N/m); needs --b")
    p.add_argument("--b", type=_finite, help="target damping of a point to classify (N s/m); needs --k")
    p.add_argument("--points", type=int, default=20, help="boundary points to list (default 20)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--plot", metavar="FILE.png", help="draw b over k (log-log) for several delays into FILE.png")


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "stability",
        help="stability boundary and phase margin of position or torque based impedance control",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    approaches = parser.add_subparsers(dest="approach", metavar="APPROACH", required=True)
    pos = approaches.add_parser(
        "position",
        help="position based: L = k_m k_e e^{-s T_d} / ((m_c s^2 + b_m s + k_m)(j s^2 + b s + k))",
    )
    pos.add_argument("--km", type=_finite, required=True, help="joint loop stiffness k_m (N/m)")
    pos.add_argument("--bm", type=_finite, required=True, help="joint loop damping b_m (N s/m)")
    pos.add_argument("--mc", type=_finite, required=True, help="effective mass m_c (kg)")
    pos.add_argument("--ke", type=_finite, required=True, help="environment stiffness k_e (N/m)")
    _common(pos)
    trq = approaches.add_parser("torque", help="torque based: L = (j s^2 + b s + k) e^{-s T_d} / (m s^2)")
    trq.add_argument("--m", type=_finite, required=True, help="mass of the torque loop f_c = m x'' (kg)")
    _common(trq)
    for p in (pos, trq):
        p.set_defaults(func=_run, _parser=p)


def _model(args: argparse.Namespace, td: float | None = None) -> LoopModel:
    from titan_driver.control.stability import PositionLoopModel, TorqueLoopModel

    td = args.td if td is None else td
    if args.approach == "position":
        return PositionLoopModel(args.km, args.bm, args.mc, args.ke, td)
    return TorqueLoopModel(args.m, td)


def _params(model: LoopModel, j: float) -> dict[str, float]:
    if _is_position(model):
        return {"km": model.km, "bm": model.bm, "mc": model.mc, "ke": model.ke, "td": model.td, "j": j}
    return {"m": model.m, "td": model.td, "j": j}


def _is_position(model: LoopModel) -> bool:
    return hasattr(model, "km")


_PARAM_UNITS = {"km": "N/m", "bm": "N s/m", "mc": "kg", "ke": "N/m", "m": "kg", "td": "s", "j": "kg"}


def _run(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    if (args.k is None) != (args.b is None):
        parser.error("--k and --b go together")
    if args.points < 2:
        parser.error(f"--points {args.points}: must be >= 2")
    from titan_driver.control.stability import boundary, classify

    model = _model(args)
    pts = boundary(model, args.j, points=args.points)
    verdict = classify(model, args.j, args.k, args.b) if args.k is not None else None
    if args.plot:
        _plot(args, verdict)
    if args.json:
        out: dict[str, Any] = {
            "approach": args.approach,
            "params": _params(model, args.j),
            "boundary": [{"omega": p.omega, "k": p.k, "b": p.b} for p in pts],
        }
        if verdict is not None:
            out["point"] = {
                "k": args.k,
                "b": args.b,
                "stable": verdict.stable,
                "phase_margin_deg": verdict.phase_margin_deg,
                "crossover_omega": verdict.crossover_omega,
            }
        print(json.dumps(out, indent=2))
        return 0
    _print_table(args, model, pts, verdict)
    return 0


def _print_table(
    args: argparse.Namespace, model: LoopModel, pts: list[BoundaryPoint], verdict: PointVerdict | None
) -> None:
    params = ", ".join(f"{name} = {v:g} {_PARAM_UNITS[name]}" for name, v in _params(model, args.j).items())
    print(f"{args.approach} based impedance control: {params}")
    if pts:
        print(f"stability boundary, L(jw) = -1: {_SIDES[args.approach]}")
        print(f"{'omega (rad/s)':>14} {'k (N/m)':>14} {'b (N s/m)':>14}")
        for p in pts:
            print(f"{p.omega:14.6g} {p.k:14.6g} {p.b:14.6g}")
    else:
        print("no stability boundary with k > 0, b > 0 (without delay every k >= 0, b > 0 is stable)")
    if verdict is not None:
        state = "stable" if verdict.stable else "UNSTABLE"
        if verdict.phase_margin_deg is None:
            margin = "no gain crossover, phase margin infinite"
        else:
            margin = f"phase margin {verdict.phase_margin_deg:.2f} deg at {verdict.crossover_omega:.4g} rad/s"
        print(f"point k = {args.k:g} N/m, b = {args.b:g} N s/m: {state}, {margin}")


def _plot(args: argparse.Namespace, verdict: PointVerdict | None) -> None:
    """Boundaries for several delays, b over k on log-log axes, the sides labelled (Agg, no pyplot)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # a declared dependency, but say so plainly if it is missing
        print(f"error: --plot needs matplotlib ({exc})", file=sys.stderr)
        raise SystemExit(1) from None
    import numpy as np

    from titan_driver.control.stability import BoundaryPoint, boundary

    delays = [args.td * f for f in PLOT_DELAY_FACTORS] if args.td > 0 else [0.0]
    curves = [(td, boundary(_model(args, td), args.j, points=400)) for td in delays]
    fig = Figure(figsize=(7.5, 5.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for td, pts in curves:
        if pts:
            width = 2.4 if td == args.td else 1.3
            ax.loglog([p.k for p in pts], [p.b for p in pts], lw=width, label=f"$T_d$ = {td * 1e3:g} ms")
    drawn = [p for _, pts in curves for p in pts]
    if args.k is not None and args.k > 0 and args.b > 0:
        drawn.append(BoundaryPoint(0.0, args.k, args.b))
    if not drawn:
        ax.text(
            0.5,
            0.5,
            "no boundary: without delay every k >= 0, b > 0 is stable",
            ha="center",
            transform=ax.transAxes,
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
    else:
        # The curves run to k -> 0 or b -> 0 at their ends; show the few decades where they bend.
        ks, bs = np.array([p.k for p in drawn]), np.array([p.b for p in drawn])
        blim = (max(bs.min() / 3, bs.max() * 1e-4), bs.max() * 5)
        ks = ks[bs >= blim[0]]  # without delay the position curve runs off to k -> inf as b -> 0
        klim = (max(ks.min() / 3, ks.max() * 1e-5), ks.max() * 5)
        if args.k is not None and args.k > 0 and args.b > 0:
            klim = (min(klim[0], args.k / 3), max(klim[1], args.k * 3))
            blim = (min(blim[0], args.b / 3), max(blim[1], args.b * 3))
        ax.set_xlim(*klim)
        ax.set_ylim(*blim)
        _label_sides(ax, args, curves, klim, blim)
    if verdict is not None and args.k > 0 and args.b > 0:
        margin = "no crossover" if verdict.phase_margin_deg is None else f"PM {verdict.phase_margin_deg:.1f} deg"
        state = "stable" if verdict.stable else "unstable"
        ax.plot([args.k], [args.b], "ko", ms=7, zorder=5)
        ax.annotate(f"  point: {state}, {margin}", (args.k, args.b), fontsize=9, va="center")
    j = f", j = {args.j:g} kg" if args.j else ""
    if args.approach == "position":
        title = f"position based: $k_m$ = {args.km:g} N/m, $b_m$ = {args.bm:g} N s/m, $m_c$ = {args.mc:g} kg,\n"
        title += f"$k_e$ = {args.ke:g} N/m{j}"
    else:
        title = f"torque based: m = {args.m:g} kg{j}"
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("target stiffness k (N/m)")
    ax.set_ylabel("target damping b (N s/m)")
    ax.grid(True, which="both", alpha=0.25)
    if any(pts for _, pts in curves):
        ax.legend(title="marginal stability", fontsize=9, loc="best")
    fig.tight_layout()
    fig.savefig(args.plot)


def _label_sides(ax: Any, args: argparse.Namespace, curves: list, klim: tuple, blim: tuple) -> None:
    """Write 'stable' where even the longest delay is stable and 'unstable' where even the shortest
    is unstable, each at the candidate spot farthest (in log distance) from every curve."""
    import numpy as np

    from titan_driver.control.stability import classify

    pts = [p for _, c in curves for p in c]
    if not pts:
        return
    logs = np.log10([[p.k, p.b] for p in pts])
    # candidate spots inside the axes (away from the edges so the text is not clipped)
    lk, lb = np.log10(klim), np.log10(blim)
    grid_k = np.logspace(lk[0] + 0.15 * (lk[1] - lk[0]), lk[1] - 0.15 * (lk[1] - lk[0]), 14)
    grid_b = np.logspace(lb[0] + 0.08 * (lb[1] - lb[0]), lb[1] - 0.08 * (lb[1] - lb[0]), 14)
    spots = [(k, b) for k in grid_k for b in grid_b]
    scale = np.array([lk[1] - lk[0], lb[1] - lb[0]])

    def clearance(k: float, b: float) -> float:
        """Distance to the nearest curve point, in fractions of the axes."""
        return float(np.min(np.hypot(*((logs - np.log10([k, b])) / scale).T)))

    def rank(spot: tuple[float, float]) -> float:
        """Prefer spots near the curves, but clear of them by about a tenth of the axes."""
        return -abs(clearance(*spot) - 0.12)

    for text, td, want, colour in (
        ("stable", max(delays for delays, _ in curves), True, "tab:green"),
        ("unstable", min(delays for delays, _ in curves), False, "tab:red"),
    ):
        model = _model(args, td)
        best = max(
            (s for s in spots if classify(model, args.j, s[0], s[1]).stable is want),
            key=rank,
            default=None,
        )
        if best is not None:
            ax.text(*best, text, color=colour, fontsize=13, fontweight="bold", ha="center", va="center")
