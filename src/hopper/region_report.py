"""The page of ``hopper report``: the region of stability of one or more controllers.

For each controller, on the same starts (by default the frozen evaluation set, metric.md §1):
the table of metric.md §3 (ROS@5s with its Wilson interval, area in rad², RMST, ROS@10s/20s,
the body-clear criterion, failures by cause, the dt/2 flip fraction), the paired comparisons
with exact McNemar tests, the map of Figure 3 with its t_f heat map, a strobe of a hard
recovery (the successful start farthest from upright, largest |phi|) and the survival curves.
:func:`write_region_report` writes everything under one directory: ``report.md`` (and
``report.html``), ``report.json``, the pictures beside them, and the data under ``data/`` so
that every picture can be redrawn.  The page is a list of :class:`hopper.analysis.pages.Block`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.maps import MapData, compute_map
from hopper.analysis.pages import paired_dicts, to_html, to_markdown, write_evaluation, write_text
from hopper.analysis.region_page import ReportSettings, region_page
from hopper.analysis.ros import Evaluation, evaluate_controller, json_ready
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.io import provenance, write_json
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.starts import StartSet
from hopper.viz.maps import save_figure, save_map_figures
from hopper.viz.survival import plot_revolutions, plot_survival
from hopper.world import World

__all__ = ["RegionReport", "ReportSettings", "hard_recovery", "total_work", "write_region_report"]


@dataclass(frozen=True)
class RegionReport:
    """What :func:`write_region_report` wrote: the page, and whether the strobe was drawn."""

    markdown: Path
    html: Path | None
    json: Path
    strobe_missing: bool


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


def total_work(n_starts: int, n_controllers: int, settings: ReportSettings) -> int:
    """Simulations and map cells :func:`write_region_report` runs (for a progress bar)."""
    total = n_starts * n_controllers * (2 if settings.dt_check else 1)
    if settings.grid is not None:
        total += settings.grid[0] * settings.grid[1] * n_controllers
    return total


def write_region_report(
    named: Sequence[NamedController],
    starts: StartSet,
    model: ModelParams,
    world: World,
    settings: ReportSettings,
    out: Path,
    *,
    simulator: Any = None,
    progress: Callable[[int], object] | None = None,
) -> RegionReport:
    """Measure ``named`` on ``starts`` and write the report under ``out`` (see the module).

    ``simulator`` is a batch simulator (a Dask cluster's; None: in-process) and ``progress``
    is called with the number of simulations or cells done (:func:`total_work` in all).
    """
    data_dir = out / "data"
    horizons = settings.horizons
    grid = settings.grid

    # ---- evaluations on the same starts
    evaluations: list[tuple[NamedController, Evaluation]] = []
    maps: list[MapData] = []
    for nc in named:
        ev = evaluate_controller(
            nc.controller, starts.states, model=model, world=world, dt=settings.dt,
            horizons=horizons, threads=settings.threads, progress=progress,
            dt_check=settings.dt_check, simulator=simulator, criterion=settings.success,
            **settings.integrator,
        )  # fmt: skip
        evaluations.append((nc, ev))
    if grid is not None:
        for nc in named:
            m = compute_map(
                nc.controller, grid=grid, model=model, world=world, dt=settings.dt,
                horizon=horizons[0], threads=settings.threads, progress=progress,
                labels=(nc.label, None), simulator=simulator, criterion=settings.success,
                **settings.integrator,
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
        pictures.update(save_map_figures(shown, out))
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
            world=world, dt=settings.dt, duration=settings.strobe_duration,
            interval=settings.strobe_interval, path=out / f"strobe_{_slug(nc.label)}.png",
        )  # fmt: skip
        if path is None:
            strobe_missing = True
            break
        strobes.append((nc, i, path))

    # ---- the page
    blocks = region_page(
        settings, model, world, starts, evaluations, paired, maps, pictures, strobes, out
    )
    title = "Region of stability: " + ", ".join(nc.label for nc in named)
    write_text(out / "report.md", to_markdown(blocks))
    html_path = None
    if settings.html:
        html_path = out / "report.html"
        write_text(html_path, to_html(blocks, title))
    json_path = write_json(
        out / "report.json",
        json_ready(
            {
                "controllers": summaries,
                "paired": paired,
                "maps": [
                    {"label": nc.label, "grid": list(grid or ()), "fraction": m.fraction}
                    for nc, m in zip(named, maps, strict=False)
                ],
                "starts": starts.source,
                "model": model.to_dict(),
                "world": world.to_dict(),
                "provenance": provenance(),
            }
        ),
    )
    return RegionReport(out / "report.md", html_path, json_path, strobe_missing)


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)
