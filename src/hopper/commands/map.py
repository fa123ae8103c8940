"""``hopper map``: the region of stability over a grid of starts (the paper's Figure 3).

Simulates every cell centre of an ``NBODYxNHIP`` grid over phi in [-pi, pi] and
phi - theta in [-pi/2 + 0.25, pi/2 - 0.25] (metric.md §4) for one controller, or two with
``--compare``; writes ``map.npz`` (success and t_f arrays, grid axes, configuration),
``map.json``, and the pictures ``map.png`` (paper's colours) and ``map_tf.png`` (t_f heat map).
``hopper plot map DIR`` redraws the pictures from the saved data.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hopper.analysis.maps import DEFAULT_GRID, compute_map, parse_grid
from hopper.analysis.ros import json_ready
from hopper.analysis.stats import paired_table
from hopper.commands.common import (
    CLIError,
    add_controller_options,
    add_model_options,
    add_success_option,
    check_count,
    check_output_dir,
    check_world_controller,
    model_from_args,
    positive_float,
    world_from_args,
)
from hopper.commands.options import (
    add_numerics_options,
    check_numerics,
    controller_from_spec,
    integrator_options,
    named_controller,
    progress_bar,
    simulation_backend,
)
from hopper.initial_conditions import START_AREA
from hopper.io import provenance, to_json
from hopper.viz.maps import save_map_figures


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "map",
        help="map the region of stability over the start grid (Figure 3)",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    add_controller_options(p)
    p.add_argument(
        "--compare", default=None, metavar="NAME_OR_FILE",
        help="second controller (B, black) on the same grid: a name or a weights file (.npz)",
    )  # fmt: skip
    p.add_argument(
        "--grid", default=f"{DEFAULT_GRID[0]}x{DEFAULT_GRID[1]}", metavar="NBODYxNHIP",
        help=f"cells in phi x (phi - theta) (default: {DEFAULT_GRID[0]}x{DEFAULT_GRID[1]})",
    )  # fmt: skip
    p.add_argument("--horizon", type=float, default=5.0, help="horizon T [s] (default: 5)")
    add_numerics_options(p)
    add_model_options(p)
    add_success_option(p)
    p.add_argument(
        "--out", default=None, metavar="DIR", help="output directory (default: out/map_NAME)"
    )
    p.add_argument("--json", action="store_true", help="print a JSON summary, no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    model = model_from_args(args)
    world = world_from_args(args)
    a = named_controller(args.controller, args.weights)
    b = controller_from_spec(args.compare, option="--compare") if args.compare else None
    for nc in (a,) if b is None else (a, b):
        check_world_controller(args, world, nc.controller, nc.label)
    try:
        grid = parse_grid(args.grid)
    except ValueError:
        raise CLIError(
            "--grid", args.grid, "must be NBODYxNHIP with positive counts, e.g. 180x90"
        ) from None
    check_count("--grid", grid[0] * grid[1], "cells", value=args.grid)
    horizon = positive_float("--horizon", args.horizon)
    check_numerics(args, (horizon,))
    out = Path(args.out) if args.out else Path("out") / f"map_{a.label.replace(':', '_')}"
    check_output_dir("--out", out)

    total = grid[0] * grid[1] * (1 if b is None else 2)
    with (
        simulation_backend(args) as simulator,
        progress_bar(total, enabled=not args.json, desc="map") as progress,
    ):
        data = compute_map(
            a.controller, grid=grid, model=model, world=world, dt=args.dt, horizon=horizon,
            compare=None if b is None else b.controller, threads=args.workers,
            progress=progress, labels=(a.label, None if b is None else b.label),
            simulator=simulator, criterion=args.success, **integrator_options(args),
        )  # fmt: skip
    data.config["controller"] = {**data.config["controller"], **a.describe()}
    if b is not None:
        data.config["compare"] = {**data.config["compare"], **b.describe()}
    data.config["threads"] = args.workers
    data.config["provenance"] = provenance()
    npz = data.save(out)
    pictures = save_map_figures(data, out)

    summary = {
        "grid": list(grid),
        "cells": grid[0] * grid[1],
        "horizon": horizon,
        "dt": args.dt,
        "criterion": args.success,
        "world": world.to_dict(),
        "fraction": data.fraction,
        "fraction_by_criterion": data.config.get("fraction_by_criterion"),
        "area": data.fraction * START_AREA,
        "fraction_b": data.fraction_b,
        "area_b": None if data.fraction_b is None else data.fraction_b * START_AREA,
        "map": str(npz),
        "pictures": {k: str(v) for k, v in pictures.items()},
    }
    if data.success_b is not None:
        summary["paired_cells"] = paired_table(
            data.success.ravel(), data.success_b.ravel()
        ).to_dict()
    if args.json:
        print(to_json(json_ready(summary), indent=None))
        return 0
    print(
        f"hopper map: {grid[0]}x{grid[1]} cells, T = {horizon:g} s, dt {args.dt:g} s, "
        f"preset {args.preset}"
        + "".join(f", --param {t}" for t in args.param or ())
        + ("" if world.terrain is None else f", terrain {world.terrain_spec()}")
        + "".join(f", push {q.spec()}" for q in world.pushes)
    )
    by = ", ".join(f"{c} {v:.2%}" for c, v in (summary["fraction_by_criterion"] or {}).items())
    print(
        f"  {a.label}: {data.fraction:.2%} of cells under {args.success} "
        f"({summary['area']:.3f} rad²; {by})"
    )
    if b is not None and data.fraction_b is not None:
        print(f"  {b.label}: {data.fraction_b:.2%} of cells ({summary['area_b']:.3f} rad²)")
        t = summary["paired_cells"]
        print(
            f"  cells: both {t['both']}, only {a.label} {t['only_a']}, only {b.label} "
            f"{t['only_b']}, neither {t['neither']}"
        )
    print(f"wrote {npz}, {pictures['map']}, {pictures['tf_map']}")
    return 0
