"""``hopper view DIR``: one self-contained interactive HTML page for a map or a report.

DIR is a map directory (``hopper map --out DIR``, or a map's ``.npz`` file) or a report
directory (``hopper report --out DIR``).  The page shows the region-of-stability map of each
controller (hover a cell: its start and t_f; click it: the drop plays), the survival curves
and the summary table; it needs no server.  The drops of every ``--every``-th cell along both
axes are simulated once with the map's plant, step and horizon and kept beside the page
(``NAME_drops/*.npz``) so that the page is redrawn without simulating again.  ``--integrator
adaptive`` (``--rtol``, ``--atol``, ``--max-step``) simulates them with the adaptive integrator
(the default is RK4 at the map's step, whatever the map was made with).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from hopper.analysis.replays import DEFAULT_EVERY, DEFAULT_FPS
from hopper.commands.common import CLIError, add_workers_option, check_workers, warn
from hopper.commands.options import add_integrator_options, integrator_options
from hopper.params import ModelParams
from hopper.viz.html import write_page
from hopper.viz.view_data import (
    ControllerUnavailableError,
    DropSettings,
    build_view,
    find_maps,
    slug,
)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "view",
        help="one self-contained interactive HTML page for a map or report directory",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    p.add_argument("dir", metavar="DIR", help="a map directory (or map .npz) or a report directory")
    p.add_argument(
        "--out", default=None, metavar="FILE.html", help="page to write (default: DIR/view.html)"
    )
    p.add_argument(
        "--every", type=int, default=DEFAULT_EVERY, metavar="K",
        help=f"record the drop of every K-th cell along both axes (default {DEFAULT_EVERY})",
    )  # fmt: skip
    p.add_argument(
        "--fps", type=float, default=DEFAULT_FPS,
        help=f"animation frames per simulated second (default {DEFAULT_FPS:g})",
    )  # fmt: skip
    p.add_argument(
        "--weights", action="append", default=[], metavar="LABEL=FILE",
        help="weights file of a controller whose recorded file is not here (repeatable)",
    )  # fmt: skip
    p.add_argument("--no-drops", action="store_true", help="no animations (nothing simulated)")
    add_integrator_options(p)
    add_workers_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    root = Path(args.dir)
    if not root.exists():
        raise CLIError("DIR", args.dir, "no such file or directory")
    if args.every < 1:
        raise CLIError("--every", args.every, "must be a positive number of cells")
    if not (np.isfinite(args.fps) and args.fps > 0):
        raise CLIError("--fps", args.fps, "must be a positive number of frames per second")
    check_workers(args)
    integrator = integrator_options(args)
    if args.no_drops and integrator["integrator"] != "rk4":
        raise CLIError("--integrator", args.integrator, "simulates the drops; --no-drops has none")
    overrides: dict[str, str] = {}
    for item in args.weights:
        label, sep, file = item.partition("=")
        if not sep or not label or not Path(file).is_file():
            raise CLIError("--weights", item, "must be LABEL=FILE with an existing weights file")
        overrides[label] = file
    try:
        maps, report = find_maps(root)
    except ValueError as exc:
        raise CLIError("DIR", args.dir, str(exc)) from None
    if not maps:
        raise CLIError(
            "DIR", args.dir, "holds no map: give a hopper map or hopper report output directory"
        )
    grid = maps[0].shape
    if any(m.shape != grid for m in maps):
        raise CLIError("DIR", args.dir, "its maps are on different grids")
    base = maps[0]
    world = base.config.get("world") or {}
    if world.get("terrain") or world.get("pushes"):
        # The page draws flat ground and replays drops without pushes: it would show another
        # experiment than the map's.
        raise CLIError(
            "DIR", args.dir, f"its map was made on {world.get('terrain_spec', 'terrain')} with "
            f"{len(world.get('pushes') or [])} push(es); the page replays flat ground only"
        )  # fmt: skip
    if world.get("sensor_noise") or world.get("delay"):
        raise CLIError(
            "DIR", args.dir, "its map was made with observation noise or a delay; the page "
            "replays exact, immediate sensing only",
        )  # fmt: skip
    try:
        model = ModelParams(**base.config["model"]) if base.config.get("model") else ModelParams()
    except (TypeError, ValueError) as exc:
        raise CLIError("DIR", args.dir, f"malformed model in the map ({exc})") from None
    if args.out:
        out = Path(args.out)
    elif root.is_file():
        out = root.with_name(root.stem + "_view.html")
    else:
        out = root / "view.html"
    if out.suffix != ".html":
        raise CLIError("--out", args.out, "must be a file name ending in .html")
    cache = out.with_name(out.stem + "_drops")

    made_with = str((base.config.get("numerics") or {}).get("integrator", "rk4"))
    if not args.no_drops and made_with != integrator["integrator"]:
        warn(
            f"the map was simulated with the {made_with} integrator, its drops are replayed with "
            f"{integrator['integrator']} (--integrator): a drop may end otherwise than its cell"
        )
    settings = (
        None
        if args.no_drops
        else DropSettings(args.every, args.fps, args.workers, tuple(integrator.items()))
    )
    try:
        view = build_view(
            maps, report, root, model, drops=settings, cache=cache, overrides=overrides
        )
    except ControllerUnavailableError as exc:
        raise CLIError("--weights", "(missing)", str(exc)) from None
    labels = ", ".join(p.label for p in view.panels)
    page = write_page(out, view)
    size = page.stat().st_size
    print(f"hopper view: {labels} ({grid[0]}x{grid[1]} cells) -> {page} ({size / 1e6:.2f} MB)")
    if not args.no_drops:
        print(f"  drops: {cache}/ ({', '.join(slug(p.label) + '.npz' for p in view.panels)})")
    return 0
