"""``hopper report``: one page measuring the region of stability of one or more controllers.

Parses the options and calls :func:`hopper.region_report.write_region_report`, which writes
under ``--out DIR``: ``report.md`` (and ``report.html`` with ``--html``), ``report.json``, the
pictures beside them, and the data under ``DIR/data`` so that every picture can be redrawn.
"""

from __future__ import annotations

import argparse

from hopper.analysis.maps import DEFAULT_GRID, parse_grid
from hopper.commands.common import (
    CLIError,
    add_model_options,
    add_success_option,
    check_count,
    check_output_dir,
    check_world_controller,
    model_from_args,
    warn,
    world_from_args,
)
from hopper.commands.options import (
    add_numerics_options,
    add_start_options,
    check_numerics,
    controller_from_spec,
    integrator_options,
    parse_horizons,
    progress_bar,
    simulation_backend,
    starts_from_args,
)
from hopper.region_report import ReportSettings, total_work, write_region_report

DEFAULT_HORIZONS = (5.0, 10.0, 20.0)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "report",
        help="one page measuring the region of stability of one or more controllers",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    p.add_argument(
        "--controllers", required=True, metavar="C1[,C2...]",
        help="controllers: names (none, raibert, raibert-sm) or weights files "
        "(network:FILE.npz or FILE.npz), comma-separated",
    )  # fmt: skip
    add_start_options(p)
    p.add_argument(
        "--horizons", default=",".join(f"{T:g}" for T in DEFAULT_HORIZONS), metavar="T1,T2,...",
        help="horizons [s]; the first is the headline (default: 5,10,20)",
    )  # fmt: skip
    p.add_argument(
        "--grid", default=f"{DEFAULT_GRID[0]}x{DEFAULT_GRID[1]}", metavar="NBODYxNHIP",
        help="map grid (default: 180x90)",
    )  # fmt: skip
    p.add_argument("--no-map", action="store_true", help="skip the map")
    p.add_argument("--no-dt-check", action="store_true", help="skip the dt/2 accuracy check")
    p.add_argument(
        "--strobe-duration", type=float, default=2.0, help="strobe length [s] (default: 2)"
    )
    p.add_argument(
        "--strobe-interval", type=float, default=0.1, help="time between robots [s] (default 0.1)"
    )
    p.add_argument("--html", action="store_true", help="also write report.html")
    add_numerics_options(p)
    add_model_options(p)
    add_success_option(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    model = model_from_args(args)
    world = world_from_args(args)
    specs = [s for s in args.controllers.split(",") if s.strip()]
    if not specs:
        raise CLIError("--controllers", args.controllers, "name at least one controller")
    named = [controller_from_spec(s, option="--controllers") for s in specs]
    labels = [nc.label for nc in named]
    for nc in named:
        check_world_controller(args, world, nc.controller, nc.label)
    if len(set(labels)) != len(labels):
        raise CLIError("--controllers", args.controllers, "each controller may appear only once")
    horizons = parse_horizons(args.horizons)
    if not horizons:
        raise CLIError("--horizons", args.horizons, "name at least one horizon")
    check_numerics(args, horizons, horizon_option="--horizons")
    for opt in ("strobe_duration", "strobe_interval"):
        v = getattr(args, opt)
        if not v > 0:
            raise CLIError("--" + opt.replace("_", "-"), v, "must be a positive number of seconds")
    check_numerics(args, (args.strobe_duration,), horizon_option="--strobe-duration")
    try:
        grid = parse_grid(args.grid)
    except ValueError:
        raise CLIError("--grid", args.grid, "must be NBODYxNHIP, e.g. 180x90") from None
    if not args.no_map:
        check_count("--grid", grid[0] * grid[1], "cells", value=args.grid)
    starts = starts_from_args(args, model)
    out = check_output_dir("--out", args.out, command="report")

    settings = ReportSettings(
        horizons=horizons,
        dt=args.dt,
        grid=None if args.no_map else grid,
        dt_check=not args.no_dt_check,
        strobe_duration=args.strobe_duration,
        strobe_interval=args.strobe_interval,
        html=args.html,
        success=args.success,
        threads=args.workers,
        preset=args.preset,
        params=tuple(args.param or ()),
        integrator=integrator_options(args),
    )
    total = total_work(starts.n, len(named), settings)
    with (
        simulation_backend(args) as simulator,
        progress_bar(total, enabled=True, desc="report") as progress,
    ):
        written = write_region_report(
            named, starts, model, world, settings, out, simulator=simulator, progress=progress
        )
    if written.strobe_missing:
        warn("hopper.viz.strobe is not available; the report has no strobe")
    print(f"wrote {written.markdown}" + (f", {written.html}" if written.html else ""))
    return 0
