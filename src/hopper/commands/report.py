"""``hopper report``: one page measuring the region of stability of one or more controllers.

For each controller, on the same starts (by default the frozen evaluation set, metric.md §1):
the table of metric.md §3 (ROS@5s with its Wilson interval, area in rad², RMST, ROS@10s/20s,
the body-clear criterion, failures by cause, the dt/2 flip fraction), the paired comparisons
with exact McNemar tests, the map of Figure 3 with its t_f heat map, a strobe of a hard
recovery (the successful start farthest from upright, largest |phi|) and the survival curves.
Everything goes under ``--out DIR``: ``report.md`` (and ``report.html`` with ``--html``), the
pictures beside it, and the data under ``DIR/data`` so that every picture can be redrawn.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.maps import DEFAULT_GRID, MapData, compute_map, parse_grid
from hopper.analysis.pages import (
    Block,
    _pct,
    _ros_cell,
    criteria_rows,
    metric_rows,
    paired_dicts,
    paired_table,
    to_html,
    to_markdown,
    write_evaluation,
    write_text,
)
from hopper.analysis.ros import (
    CRITERION_TEXT,
    Evaluation,
    evaluate_controller,
    json_ready,
)
from hopper.commands.common import (
    CLIError,
    add_model_options,
    add_success_option,
    check_count,
    check_output_dir,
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
from hopper.initial_conditions import START_AREA, drop_states
from hopper.integrate import simulate
from hopper.io import provenance, write_json
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.starts import StartSet
from hopper.viz.maps import save_figure, save_map_figures
from hopper.viz.survival import plot_revolutions, plot_survival
from hopper.world import World

DEFAULT_HORIZONS = (5.0, 10.0, 20.0)


# --------------------------------------------------------------------------- page model


# --------------------------------------------------------------------------- figures of merit


def hard_recovery(ev: Evaluation, starts: StartSet) -> int | None:
    """Index of the successful start (headline horizon) with the largest |phi|, or None."""
    ok = np.flatnonzero(ev.success[0])
    if ok.size == 0:
        return None
    return int(ok[np.argmax(np.abs(starts.body_angle[ok]))])


def _strobe(
    nc: NamedController,
    phi: float,
    alpha: float,
    *,
    model: ModelParams,
    world: World | None = None,
    dt: float,
    duration: float,
    interval: float,
    path: Path,
) -> Path | None:
    try:
        from hopper.viz.strobe import plot_strobe
    except ImportError:  # the strobe module is optional for the report
        return None
    record_every = max(1, round(1e-3 / dt))
    res = simulate(
        drop_states(phi, alpha, model), nc.controller, model=model,
        world=None if world is None or world.nominal else world, dt=dt, horizon=duration,
        record_every=record_every,
    )  # fmt: skip
    assert res.trajectory is not None and res.times is not None
    title = f"{nc.label}: φ = {phi:.3f} rad, φ − θ = {alpha:.3f} rad, first {duration:g} s"
    fig = plot_strobe(res.times, res.trajectory, model, interval=interval, title=title, world=world)
    return save_figure(fig, path)


# --------------------------------------------------------------------------- command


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


def _map_pair(named: Sequence[NamedController]) -> tuple[int, int | None]:
    """Which controllers the map shows as A (gray) and B (black).

    The paper draws the learned controller gray and Raibert's black: if exactly one of the first
    two is a Raibert controller it becomes B.
    """
    if len(named) == 1:
        return 0, None
    raibert = [nc.controller.name.startswith("raibert") for nc in named[:2]]
    if raibert[0] and not raibert[1]:
        return 1, 0
    return 0, 1


def run(args: argparse.Namespace) -> int:
    model = model_from_args(args)
    world = world_from_args(args)
    specs = [s for s in args.controllers.split(",") if s.strip()]
    if not specs:
        raise CLIError("--controllers", args.controllers, "name at least one controller")
    named = [controller_from_spec(s, option="--controllers") for s in specs]
    labels = [nc.label for nc in named]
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
    data_dir = out / "data"
    dt_check = not args.no_dt_check

    # ---- evaluations on the same starts
    total = starts.n * len(named) * (2 if dt_check else 1)
    if not args.no_map:
        total += grid[0] * grid[1] * len(named)
    evaluations: list[tuple[NamedController, Evaluation]] = []
    maps: list[MapData] = []
    with (
        simulation_backend(args) as simulator,
        progress_bar(total, enabled=True, desc="report") as progress,
    ):
        for nc in named:
            ev = evaluate_controller(
                nc.controller, starts.states, model=model, world=world, dt=args.dt,
                horizons=horizons, threads=args.workers, progress=progress, dt_check=dt_check,
                simulator=simulator, criterion=args.success, **integrator_options(args),
            )  # fmt: skip
            evaluations.append((nc, ev))
        if not args.no_map:
            for nc in named:
                m = compute_map(
                    nc.controller, grid=grid, model=model, world=world, dt=args.dt,
                    horizon=horizons[0],
                    threads=args.workers, progress=progress, labels=(nc.label, None),
                    simulator=simulator, criterion=args.success, **integrator_options(args),
                )  # fmt: skip
                m.config["controller"] = {**m.config["controller"], **nc.describe()}
                m.save(data_dir / f"map_{_slug(nc.label)}")
                maps.append(m)

    summaries = []
    for nc, ev in evaluations:
        s = ev.to_dict()
        s["label"] = nc.label
        s["controller"] = nc.describe()
        summaries.append(s)
    paired = {
        f"{named[i].label} vs {named[j].label}": paired_dicts(evaluations[i][1], evaluations[j][1])
        for i in range(len(named))
        for j in range(i + 1, len(named))
    }
    write_evaluation(
        data_dir / "evaluation",
        evaluations,
        starts,
        {"controllers": summaries, "paired": paired, "starts": starts.source},
        extra_config={"command": "report", "world": world.to_dict()},
    )

    # ---- pictures
    pictures: dict[str, Path] = {}
    if maps:
        ia, ib = _map_pair(named)
        shown = maps[ia] if ib is None else maps[ia].with_comparison(maps[ib])
        shown.save(data_dir / "map")
        figs = save_map_figures(shown, out)
        pictures.update(figs)
    t_max = max(horizons)
    times = np.linspace(0.0, t_max, int(round(t_max * 100)) + 1)
    curves = [(nc.label, times, ev.survival(times)) for nc, ev in evaluations]
    pictures["survival"] = save_figure(
        plot_survival(curves, horizons=horizons), out / "survival.png"
    )
    turns = [(nc.label, ev.revolutions) for nc, ev in evaluations if ev.revolutions is not None]
    if turns:
        pictures["revolutions"] = save_figure(plot_revolutions(turns), out / "revolutions.png")
    strobes: list[tuple[NamedController, int, Path]] = []
    strobe_missing = False
    for nc, ev in evaluations:
        i = hard_recovery(ev, starts)
        if i is None:
            continue
        path = _strobe(
            nc, float(starts.body_angle[i]), float(starts.hip_angle[i]), model=model,
            world=world, dt=args.dt, duration=args.strobe_duration, interval=args.strobe_interval,
            path=out / f"strobe_{_slug(nc.label)}.png",
        )  # fmt: skip
        if path is None:
            strobe_missing = True
            break
        strobes.append((nc, i, path))
    if strobe_missing:
        warn("hopper.viz.strobe is not available; the report has no strobe")

    # ---- the page
    blocks = _page(
        args, model, world, starts, evaluations, paired, maps, pictures, strobes, grid, horizons,
        out,
    )  # fmt: skip
    title = "Region of stability: " + ", ".join(labels)
    write_text(out / "report.md", to_markdown(blocks))
    if args.html:
        write_text(out / "report.html", to_html(blocks, title))
    write_json(
        out / "report.json",
        json_ready(
            {
                "controllers": summaries,
                "paired": paired,
                "maps": [
                    {"label": nc.label, "grid": list(grid), "fraction": m.fraction}
                    for nc, m in zip(named, maps, strict=False)
                ],
                "starts": starts.source,
                "model": model.to_dict(),
                "world": world.to_dict(),
                "provenance": provenance(),
            }
        ),
    )
    print(f"wrote {out / 'report.md'}" + (f", {out / 'report.html'}" if args.html else ""))
    return 0


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)


def _page(
    args: argparse.Namespace,
    model: ModelParams,
    world: World,
    starts: StartSet,
    evaluations: list[tuple[NamedController, Evaluation]],
    paired: dict[str, list[dict[str, Any]]],
    maps: list[MapData],
    pictures: dict[str, Path],
    strobes: list[tuple[NamedController, int, Path]],
    grid: tuple[int, int],
    horizons: tuple[float, ...],
    out: Path,
) -> list[Block]:
    first = evaluations[0][1]
    head = horizons[0]
    rel = lambda p: os.path.relpath(p, out)  # noqa: E731
    b: list[Block] = [
        Block("heading", "Region of stability", level=1),
        Block(
            "para",
            f"Controllers {', '.join(nc.label for nc, _ in evaluations)} on {starts.title}. "
            f"Success at T under `{first.criterion}` ({CRITERION_TEXT[first.criterion]}; "
            "metric.md §2); the table below it gives all three criteria. "
            f"RK4, dt = {first.dt:g} s, preset "
            f"{args.preset}; intervals are 95% Wilson score intervals; area = ROS × "
            f"{START_AREA:.2f} rad² (the φ × (φ − θ) rectangle).",
        ),
        Block("heading", "Measurements"),
    ]
    header, rows = metric_rows(evaluations)
    b.append(Block("table", header=header, rows=tuple(rows)))
    header, rows = criteria_rows(evaluations)
    b.append(Block("heading", "Success criteria and body turns"))
    b.append(Block("table", header=header, rows=tuple(rows)))
    if "revolutions" in pictures:
        b.append(
            Block(
                "image",
                "Net turns of the body over each run (a body spinning around the hip shows "
                "up as many whole turns)",
                src=rel(pictures["revolutions"]),
            )
        )
    if any(nc.controller.name in ("network", "mlp") for nc, _ in evaluations):
        b.append(
            Block(
                "para",
                "A learned controller's ROS varies over training seeds: a claim of improvement "
                "rests on the median and range over several independent training runs "
                "(metric.md §3), not on one weight file.",
            )
        )
    if paired:
        b.append(Block("heading", "Paired comparisons"))
        b.append(paired_table(paired))
        b.append(Block("para", "Exact two-sided McNemar test on the discordant starts."))
    if maps:
        b.append(Block("heading", "Map (Figure 3)"))
        mc_rows = []
        for (nc, ev), m in zip(evaluations, maps, strict=True):
            s = ev.summary()
            half = 0.5 * (s["ros_ci_high"] - s["ros_ci_low"])
            agree = abs(m.fraction - s["ros"]) <= 2 * half
            mc_rows.append(
                (
                    nc.label,
                    _pct(m.fraction),
                    f"{m.fraction * START_AREA:.3f}",
                    _ros_cell(s),
                    "yes" if agree else "NO",
                )
            )
        b.append(
            Block(
                "table",
                header=(
                    "controller",
                    f"grid fraction ({grid[0]}×{grid[1]})",
                    "grid area [rad²]",
                    f"Monte Carlo ROS@{head:g}s",
                    "within 2 half-widths",
                ),
                rows=tuple(mc_rows),
            )
        )
        b.append(Block("image", f"Region of stability at T = {head:g} s", src=rel(pictures["map"])))
        b.append(Block("image", "Time to fall t_f over the grid", src=rel(pictures["tf_map"])))
        if "criteria_map" in pictures:
            b.append(
                Block(
                    "image",
                    "The first controller's region under com, clear and upright",
                    src=rel(pictures["criteria_map"]),
                )
            )
    if strobes:
        b.append(Block("heading", "A hard recovery (Figure 2)"))
        for nc, i, path in strobes:
            b.append(
                Block(
                    "para",
                    f"{nc.label}: the successful start with the largest |φ|, start {i} of the "
                    f"set: φ = {starts.body_angle[i]:.3f} rad, φ − θ = {starts.hip_angle[i]:.3f} "
                    f"rad.",
                )
            )
            b.append(Block("image", f"Strobe of {nc.label}", src=rel(path)))
    b.append(Block("heading", "Survival"))
    b.append(Block("image", "Survival curves S(t)", src=rel(pictures["survival"])))
    srow = []
    for nc, ev in evaluations:
        for T in ev.horizons:
            s = ev.summary(T)
            srow.append((nc.label, f"{T:g}", _ros_cell(s), f"{s['rmst']:.3f}"))
    b.append(
        Block(
            "table", header=("controller", "T [s]", "S(T) [95% CI]", "RMST [s]"), rows=tuple(srow)
        )
    )
    b.append(Block("heading", "Configuration"))
    prov = provenance()
    src = starts.source
    cfg_rows = [
        ("starts", starts.title),
        ("starts sha256", str(src.get("sha256"))),
        ("integrator", f"RK4, fixed step dt = {first.dt:g} s"),
        ("horizons", ", ".join(f"{T:g} s" for T in horizons)),
        ("dt check", f"dt/2 = {first.dt / 2:g} s" if first.success_half is not None else "off"),
        ("model preset", args.preset),
        ("plant changes (--param)", ", ".join(args.param or ()) or "none"),
        ("terrain", world.terrain_spec()),
        ("pushes", ", ".join(f"{q.dv:+g} m/s at {q.time:g} s" for q in world.pushes) or "none"),
        ("hopper", prov["hopper_version"]),
        ("python / numpy / numba", f"{prov['python']} / {prov['numpy']} / {prov['numba']}"),
        ("created", prov["created_utc"]),
    ]
    b.append(Block("table", header=("item", "value"), rows=tuple(cfg_rows)))
    b.append(
        Block(
            "table",
            header=("model parameter", "value"),
            rows=tuple((k, str(v)) for k, v in model.to_dict().items()),
        )
    )
    for nc, _ in evaluations:
        b.append(Block("para", f"Controller {nc.label}:"))
        b.append(Block("code", _describe_controller(nc)))
    b.append(Block("para", "Data: data/evaluation (per-start outcomes), data/map* (map arrays)."))
    return b


def _describe_controller(nc: NamedController) -> str:
    return json.dumps(json_ready(nc.describe()), indent=1, default=str)
