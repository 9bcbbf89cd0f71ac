"""``titan calibrate tool``: fit the tool on the JR3 (mass, centre of mass, offsets) from static wrist poses.

The wrist turns through at least six orientations spread over its range (the tool must be clear of
everything), stopping at each to settle; mass, centre of mass and the sensor's offsets are fitted by least
squares and the tool section (``arm.tool``, with units) is written into a configuration overlay that the
driver then takes with ``--config FILE``.

``--sim`` runs the simulated arm in this process in lockstep (deterministic, as fast as the machine goes;
the cross-process simulator bus is not used here); ``--bus`` calibrates whatever is on that bus in real time.
"""

from __future__ import annotations

import argparse
import json
import sys

from titan_driver.apps.cli.common import add_bus_arguments, add_config_argument, config_from_args


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("calibrate", help="calibrations (the tool on the JR3)", description=__doc__)
    what = parser.add_subparsers(dest="what", metavar="WHAT", required=True)
    tool = what.add_parser(
        "tool", help="fit the tool's mass, centre of mass and the JR3 offsets", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    add_bus_arguments(tool)
    add_config_argument(tool)
    tool.add_argument("--sim", action="store_true", help="calibrate the simulated arm (in-process, lockstep)")
    tool.add_argument("--json", action="store_true", help="print the fit as JSON")
    tool.add_argument(
        "--write", metavar="FILE", default="tool.yaml", help="configuration overlay to write arm.tool into "
        "(default tool.yaml; other keys kept)",
    )  # fmt: skip
    tool.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from titan_driver.apps.station import Station
    from titan_driver.apps.tool_calibration import calibrate_tool, write_tool_section
    from titan_driver.errors import CommandRejected

    if args.sim and args.bus:
        print("error: --sim and --bus exclude each other", file=sys.stderr)
        return 2
    config = config_from_args(args)
    station = Station.create(
        config, in_process_sim=args.sim, lockstep=args.sim, bus_argument=args.bus, zenoh=False
    )  # fmt: skip
    driver = station.driver
    step = driver.cycle if args.sim else (lambda: driver.run(duration=driver.period))
    out = sys.stderr if args.json else sys.stdout
    try:
        waited = 0.0
        while driver.mode.value != "hold" or not driver.at_rest:
            step()
            waited += driver.period
            if waited > 10.0:
                raise CommandRejected(f"the arm did not come up holding within 10 s (mode {driver.mode.value})")

        def progress(i: int, s: object) -> None:
            q = [round(v * 57.29578, 1) for v in s.q[3:]]  # type: ignore[attr-defined]
            state = "ok" if s.usable else f"not used: {s.reason}"  # type: ignore[attr-defined]
            print(f"pose {i + 1}: wrist {q} deg: {state}", file=out, flush=True)

        fit, _ = calibrate_tool(driver, step, progress=progress)
    finally:
        station.close()
    write_tool_section(args.write, fit)
    if args.json:
        print(json.dumps(fit.as_json(), indent=2))
    else:
        c = fit.center_of_mass
        print(f"mass            {fit.mass:.3f} kg")
        print(f"centre of mass  [{c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}] m (sensor frame)")
        print(f"force offset    [{', '.join(f'{v:.2f}' for v in fit.force_offset)}] N")
        print(f"torque offset   [{', '.join(f'{v:.3f}' for v in fit.torque_offset)}] N m")
        print(f"residual        {fit.residual_force:.2f} N (mass + CoM), {fit.residual_force_matrix:.2f} N "
              f"(weight matrix), over {fit.poses} poses")  # fmt: skip
    print(f"wrote arm.tool to {args.write}", file=sys.stderr)
    return 0
