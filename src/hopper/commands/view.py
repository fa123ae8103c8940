"""``hopper view DIR``: one self-contained interactive HTML page for a map or a report.

DIR is a map directory (``hopper map --out DIR``, or a map's ``.npz`` file) or a report
directory (``hopper report --out DIR``).  The page shows the region-of-stability map of each
controller (hover a cell: its start and t_f; click it: the drop plays), the survival curves
and the summary table; it needs no server.  The drops of every ``--every``-th cell along both
axes are simulated once with the map's plant, step and horizon and kept beside the page
(``NAME_drops/*.npz``) so that the page is redrawn without simulating again.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.maps import MAP_FILE, MapData, load_map
from hopper.analysis.replays import (
    DEFAULT_EVERY,
    DEFAULT_FPS,
    Replays,
    load_replays,
    record_drops,
    thinned_cells,
)
from hopper.commands.common import CLIError, add_workers_option, check_workers
from hopper.controllers import (
    CONTROLLER_NAMES,
    Controller,
    RaibertGains,
    make_controller,
)
from hopper.initial_conditions import START_AREA
from hopper.io import file_sha256, read_json, read_npz
from hopper.params import ModelParams
from hopper.viz.html import MapPanel, ViewData, write_page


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
    add_workers_option(p)
    p.set_defaults(func=run)


# --------------------------------------------------------------------------- inputs


def controller_from_description(
    desc: dict[str, Any], overrides: dict[str, str], near: Sequence[Path] = ()
) -> Controller:
    """Rebuild a map's controller from its saved description (``ValueError`` if impossible).

    Weights are looked up in ``overrides`` (by label), then the recorded ``weights_file`` (as
    it is, then under each directory of ``near``: reports name files relative to their output
    directory), then the shipped weight files, each accepted only if its SHA-256 is the
    recorded one.
    """
    from hopper.weights import SHIPPED_WEIGHTS, load_controller, shipped_weights_path

    label = str(desc.get("label") or desc.get("name"))
    name = str(desc.get("name"))
    if label in overrides:
        return load_controller(overrides[label])
    if name in CONTROLLER_NAMES:
        gains = desc.get("gains")
        return make_controller(name, gains=RaibertGains(**gains) if gains else RaibertGains())
    if name not in ("network", "mlp"):
        raise ValueError(f"controller {label!r} ({name}) cannot be rebuilt")
    want = desc.get("weights_sha256")
    recorded = desc.get("weights_file")
    candidates = [Path(recorded), *(d / recorded for d in near)] if recorded else []
    if want is not None:
        candidates += [shipped_weights_path(n) for n in sorted(SHIPPED_WEIGHTS)]
    elif label in SHIPPED_WEIGHTS:
        candidates.append(shipped_weights_path(label))
    for path in candidates:
        if path.is_file() and (want is None or file_sha256(path) == want):
            return load_controller(path)
    raise ValueError(
        f"controller {label!r}: its weights file {desc.get('weights_file')} is not here; "
        f"give --weights {label}=FILE"
    )


def _find_maps(root: Path) -> tuple[list[MapData], Path | None]:
    """The maps under ``root`` (a map file, a map directory or a report) and the report dir."""
    if root.is_file():
        return [load_map(root)], None
    if (root / MAP_FILE).is_file():
        return [load_map(root)], None
    data = root / "data"
    if data.is_dir():
        singles = sorted(p for p in data.glob("map_*") if (p / MAP_FILE).is_file())
        maps = [load_map(p) for p in singles]
        if not maps and (data / "map" / MAP_FILE).is_file():
            maps = [load_map(data / "map")]
        return maps, root
    return [], None


def _panels(maps: list[MapData], root: Path | None) -> list[tuple[str, dict[str, Any], Any, Any]]:
    """``(label, description, success, t_fall)`` per controller, the paper's pair first."""
    out: list[tuple[str, dict[str, Any], Any, Any]] = []
    for m in maps:
        out.append((m.label("a"), m.config.get("controller") or {}, m.success, m.t_fall))
        if m.success_b is not None:
            out.append((m.label("b"), m.config.get("compare") or {}, m.success_b, m.t_fall_b))
    if root is not None and (root / "data" / "map" / MAP_FILE).is_file() and len(out) > 1:
        shown = load_map(root / "data" / "map")
        first = [shown.label("a")] + ([shown.label("b")] if shown.has_comparison else [])
        out.sort(key=lambda p: first.index(p[0]) if p[0] in first else len(first))
    return out


def _report_survival(root: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    path = root / "data" / "evaluation" / "results.npz"
    if not path.is_file():
        return []
    z = read_npz(path)
    config = json.loads(str(z["config"][()])) if "config" in z else {}
    labels = [str(c.get("label") or c.get("name")) for c in config.get("controllers", [])]
    out = []
    for k, label in enumerate(labels):
        key = "survival" + ("" if k == 0 else "_b" if k == 1 else f"_{k}")
        if key in z and "survival_times" in z:
            out.append((label, z["survival_times"], z[key]))
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def _report_table(root: Path) -> tuple[list[str], list[list[str]]]:
    path = root / "report.json"
    if not path.is_file():
        return [], []
    rep = read_json(path)
    rows: list[list[str]] = []
    horizons: list[float] = []
    for c in rep.get("controllers", []):
        by = c.get("by_horizon") or [c]
        horizons = horizons or [float(s.get("horizon", 0.0)) for s in by]
        row = [str(c.get("label")), str(c.get("n", ""))]
        for s in by:
            ci = ""
            if "ros_ci_low" in s:
                ci = f" [{_pct(s['ros_ci_low'])}, {_pct(s['ros_ci_high'])}]"
            row.append(_pct(float(s.get("ros", float("nan")))) + ci)
        row.append(f"{float(c.get('rmst', float('nan'))):.3f}")
        row.append(_pct(float(c["body_clear_ros"])) if "body_clear_ros" in c else "")
        rows.append(row)
    for m in rep.get("maps", []):
        for row in rows:
            if row[0] == m.get("label"):
                row.append(_pct(float(m.get("fraction", float("nan")))))
    head = horizons[0] if horizons else 0.0
    header = ["controller", "starts", *(f"ROS@{T:g}s [95% CI]" for T in horizons)]
    header += [f"RMST@{head:g}s [s]", f"body clear@{head:g}s"]
    if any(len(r) > len(header) for r in rows):
        header.append("map cells balanced")
    return header, [r + [""] * (len(header) - len(r)) for r in rows]


def _map_table(panels: list[MapPanel], horizon: float) -> tuple[list[str], list[list[str]]]:
    header = ["controller", "cells balanced", "fraction", "area [rad²]", "median t_f of falls [s]"]
    rows = []
    for p in panels:
        falls = p.t_fall[~p.success]
        rows.append(
            [
                p.label,
                f"{int(p.success.sum()):,} / {p.success.size:,}",
                _pct(float(p.success.mean())),
                f"{float(p.success.mean()) * START_AREA:.3f}",
                f"{float(np.median(falls)):.3f}" if falls.size else "–",
            ]
        )
    if len(panels) >= 2:
        a, b = panels[0].success, panels[1].success
        header.append(f"paired with {panels[1].label}: both / only A / only B / neither")
        rows[0].append(f"{int((a & b).sum())} / {int((a & ~b).sum())} / {int((~a & b).sum())} / "
                       f"{int((~a & ~b).sum())}")  # fmt: skip
        for r in rows[1:]:
            r.append("")
    return header, rows


def _grid_survival(panels: list[MapPanel], horizon: float) -> list[tuple[str, Any, Any]]:
    times = np.linspace(0.0, horizon, 501)
    out = []
    for p in panels:
        up = p.success.ravel()[None, :] | (p.t_fall.ravel()[None, :] > times[:, None])
        out.append((f"{p.label} (map cells)", times, up.mean(axis=1)))
    return out


# --------------------------------------------------------------------------- command


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)


def _drops(
    label: str,
    desc: dict[str, Any],
    controller: Controller,
    m: MapData,
    model: ModelParams,
    args: argparse.Namespace,
    cache: Path,
) -> Replays:
    n_body, n_hip = m.shape
    key = {
        "label": label,
        "weights_sha256": desc.get("weights_sha256"),
        "every": args.every,
        "fps": args.fps,
        "dt": m.config.get("dt"),
        "horizon": m.horizon,
        "grid": [n_body, n_hip],
    }
    path = cache / f"{_slug(label)}.npz"
    if path.is_file():
        try:
            saved = load_replays(path)
            if saved.config.get("key") == key:
                return saved
        except ValueError:
            pass
    ii, jj = thinned_cells(n_body, n_hip, args.every)
    rep = record_drops(
        controller, m.body_angle[ii], m.hip_angle[jj], model=model,
        dt=float(m.config.get("dt", 1e-4)), horizon=m.horizon, fps=args.fps, cells=(ii, jj),
        threads=args.workers, config={"key": key, "label": label},
    )  # fmt: skip
    rep.save(path)
    return rep


def run(args: argparse.Namespace) -> int:
    root = Path(args.dir)
    if not root.exists():
        raise CLIError("DIR", args.dir, "no such file or directory")
    if args.every < 1:
        raise CLIError("--every", args.every, "must be a positive number of cells")
    if not (np.isfinite(args.fps) and args.fps > 0):
        raise CLIError("--fps", args.fps, "must be a positive number of frames per second")
    check_workers(args)
    overrides: dict[str, str] = {}
    for item in args.weights:
        label, sep, file = item.partition("=")
        if not sep or not label or not Path(file).is_file():
            raise CLIError("--weights", item, "must be LABEL=FILE with an existing weights file")
        overrides[label] = file
    try:
        maps, report = _find_maps(root)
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
    horizon = base.horizon
    dt = float(base.config.get("dt", 1e-4))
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

    entries = _panels(maps, report)
    # Where the files a map names relative to its output directory may be.
    top = root if root.is_dir() else root.parent
    near = [top, *list(top.parents)[:2]]
    which = {id(s): m for m in maps for s in (m.success, m.success_b) if s is not None}
    panels: list[MapPanel] = []
    for label, desc, success, t_fall in entries:
        replays = None
        if not args.no_drops:
            try:
                controller = controller_from_description(desc, overrides, near)
            except ValueError as exc:
                raise CLIError("--weights", "(missing)", str(exc)) from None
            replays = _drops(label, desc, controller, which[id(success)], model, args, cache)
        panels.append(
            MapPanel(
                label=label, success=np.asarray(success, dtype=np.bool_), t_fall=t_fall,
                raibert=str(desc.get("name", "")).startswith("raibert"), replays=replays,
            )
        )  # fmt: skip

    if report is not None:
        survival = _report_survival(report) or _grid_survival(panels, horizon)
        table = _report_table(report)
        if not table[0]:
            table = _map_table(panels, horizon)
    else:
        survival = _grid_survival(panels, horizon)
        table = _map_table(panels, horizon)
    labels = ", ".join(p.label for p in panels)
    notes = [
        f"{grid[0]} × {grid[1]} starts over φ ∈ [−π, π] and φ − θ ∈ [−π/2 + 0.25, π/2 − 0.25], "
        f"dropped with the COM at 2 m; balanced = the COM stays above the ground for "
        f"T = {horizon:g} s (RK4, dt = {dt:g} s).",
    ]
    if not args.no_drops:
        notes.append(
            f"The drops of 1 cell in {args.every} along each axis are recorded "
            f"({panels[0].replays.n if panels[0].replays else 0} per controller, "
            f"{args.fps:g} frames per simulated second); a click plays the recorded cell "
            "nearest to it."
        )
    view = ViewData(
        title=f"Region of stability: {labels}", body_angle=base.body_angle,
        hip_angle=base.hip_angle, panels=panels, horizon=horizon, dt=dt, model=model,
        survival=survival, table=table, notes=notes,
    )  # fmt: skip
    page = write_page(out, view)
    size = page.stat().st_size
    print(f"hopper view: {labels} ({grid[0]}x{grid[1]} cells) -> {page} ({size / 1e6:.2f} MB)")
    if not args.no_drops:
        print(f"  drops: {cache}/ ({', '.join(_slug(p.label) + '.npz' for p in panels)})")
    return 0
