"""``titan bus-budget``: the cyclic frames of one control period, their worst-case bits, the bus load."""

from __future__ import annotations

import argparse
import json

from titan_driver.apps.cli.common import add_config_argument, config_from_args
from titan_driver.config.models import TitanConfig
from titan_driver.errors import ConfigError
from titan_driver.protocol.budget import BUDGET_FRACTION, bus_budget


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bus-budget", help="bus load of the cyclic exchange at a control rate", description=__doc__
    )
    add_config_argument(parser)
    parser.add_argument("--rate", type=float, required=True, metavar="HZ", help="control rate")
    parser.add_argument("--bitrate", type=int, default=1_000_000, metavar="BPS", help="bit rate (default 1 Mbit/s)")
    parser.add_argument(
        "--approach",
        choices=("position", "torque"),
        help="which command frames (default: the configured approach)",
    )
    parser.add_argument(
        "--velocity-divisor",
        type=int,
        metavar="N",
        help="torque based: velocity feedback every N-th SYNC, 0 none (default: arm.velocity_divisor)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if args.rate <= 0 or args.bitrate <= 0:
        raise ConfigError(f"--rate ({args.rate} Hz) and --bitrate ({args.bitrate} bit/s) must be positive")
    nodes = [(n.node_id, len(n.joints)) for n in config.arm.nodes]
    approach = args.approach or config.control.approach
    divisor = config.arm.velocity_divisor if args.velocity_divisor is None else args.velocity_divisor
    if divisor < 0:
        raise ConfigError(f"--velocity-divisor must be 0 (no velocity feedback) or positive, got {divisor}")
    budget = bus_budget(args.rate, args.bitrate, nodes, config.jr3.node_id, approach, divisor)
    if args.json:
        print(json.dumps(budget.as_dict(), indent=1))
        return 0
    extra = ""
    if approach == "torque":
        extra = f", velocity every {divisor}. SYNC" if divisor else ", no velocity feedback (positions differenced)"
    print(
        f"Cyclic frames of one period at {args.rate:g} Hz, {args.bitrate / 1e6:g} Mbit/s ({approach} based{extra}),"
        " with E2E counter and CRC:"
    )
    print(f"  {'frame':<22} {'ID':>6} {'bytes':>5} {'per cycle':>9} {'bits (worst)':>12}  direction")
    for f in budget.frames:
        print(
            f"  {f.name:<22} {f'0x{f.can_id:03X}':>6} {f.dlc:>5} {f.per_cycle:>9.2f} {f.bits_worst:>12}  {f.direction}"
        )
    print(f"  {'total':<22} {'':>6} {'':>5} {budget.frames_per_cycle:>9.2f} {budget.bits_per_cycle_worst:>12.1f}")
    period_us = 1e6 / args.rate
    print(
        f"Period {period_us:.0f} us; worst-case bus time {budget.bits_per_cycle_worst / args.bitrate * 1e6:.0f} us; "
        f"bus load {budget.bus_load:.1%} (budget {BUDGET_FRACTION:.0%}: "
        f"{'within' if budget.within_budget else 'OVER'})"
    )
    return 0


def budget_summary(config: TitanConfig, rate: float, bitrate: int) -> str:
    """One line for a driver's start-up: the worst-case bus load of both approaches at ``rate`` on ``bitrate``.

    So that an integrator sees before the arm moves that a rate is more than the bus carries: 1 kHz takes
    114 % of a 1 Mbit/s bus position based. A virtual bus (vcan, a hub) carries it anyway; a real one
    cannot, and its frames would queue up a period late or be lost."""
    nodes = [(n.node_id, len(n.joints)) for n in config.arm.nodes]
    loads = {
        approach: bus_budget(rate, bitrate, nodes, config.jr3.node_id, approach, config.arm.velocity_divisor).bus_load
        for approach in ("position", "torque")
    }
    worst = max(loads.values())
    if worst > 1.0:
        verdict = "OVER: more than a real bus at this bit rate can carry (only a virtual bus, vcan or a hub, keeps up)"
    elif worst > BUDGET_FRACTION:
        over = " and ".join(f"{a} based" for a, load in loads.items() if load > BUDGET_FRACTION)
        verdict = f"OVER the {BUDGET_FRACTION:.0%} budget {over}: little room for anything else on the bus"
    else:
        verdict = f"within the {BUDGET_FRACTION:.0%} budget"
    return (
        f"bus budget at {rate:g} Hz on {bitrate / 1e6:g} Mbit/s (worst case): position based {loads['position']:.0%}, "
        f"torque based {loads['torque']:.0%}; {verdict} (`titan bus-budget --rate {rate:g}` lists the frames)"
    )
