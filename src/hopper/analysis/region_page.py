"""The page of ``hopper report`` as :class:`hopper.analysis.pages.Block` (metric.md §3-§5).

:func:`region_page` turns the measurements of :func:`hopper.region_report.write_region_report`
(evaluations, paired tests, maps, pictures, strobes) into the page that
:func:`~hopper.analysis.pages.to_markdown` and :func:`~hopper.analysis.pages.to_html` write.
Data in, blocks out; nothing is simulated, drawn or written here.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hopper.analysis.maps import MapData
from hopper.analysis.pages import Block, _pct, _ros_cell, criteria_rows, metric_rows, paired_table
from hopper.analysis.ros import CRITERION_TEXT, Evaluation, json_ready
from hopper.initial_conditions import START_AREA
from hopper.io import provenance
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.starts import StartSet
from hopper.world import World

__all__ = ["ReportSettings", "region_page"]


@dataclass(frozen=True)
class ReportSettings:
    """What :func:`write_region_report` measures and draws.

    Attributes
    ----------
    horizons : T [s]; the first is the headline.
    dt : RK4 step [s] (or the first step of the adaptive integrator).
    grid : ``(n_body, n_hip)`` cells of the map; None: no map.
    dt_check : re-simulate every start at ``dt / 2`` (metric.md §3).
    strobe_duration, strobe_interval : length of each strobe [s], time between robots [s].
    html : also write ``report.html``.
    success : criterion of the headline figures (metric.md §2).
    threads : simulator threads (0: every core); changes no result.
    preset : name of the model preset, and ``params`` the ``--param`` changes, as shown.
    integrator : the ``integrator``, ``rtol``, ``atol``, ``max_step`` keywords of
        :func:`hopper.analysis.ros.evaluate_controller`.
    """

    horizons: tuple[float, ...]
    dt: float
    grid: tuple[int, int] | None
    dt_check: bool = True
    strobe_duration: float = 2.0
    strobe_interval: float = 0.1
    html: bool = False
    success: str = "com"
    threads: int = 0
    preset: str = "tedrake"
    params: tuple[str, ...] = ()
    integrator: dict[str, Any] = field(default_factory=lambda: {"integrator": "rk4"})


def region_page(
    settings: ReportSettings,
    model: ModelParams,
    world: World,
    starts: StartSet,
    evaluations: list[tuple[NamedController, Evaluation]],
    paired: dict[str, list[dict[str, Any]]],
    maps: list[MapData],
    pictures: dict[str, Path],
    strobes: list[tuple[NamedController, int, Path]],
    out: Path,
) -> list[Block]:
    """The page: measurements, criteria, paired tests, map, strobes, survival, configuration.

    Pictures are named relative to ``out`` (where the page is written).
    """
    first = evaluations[0][1]
    horizons = settings.horizons
    grid = settings.grid or (0, 0)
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
            f"{settings.preset}; intervals are 95% Wilson score intervals; area = ROS × "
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
        ("model preset", settings.preset),
        ("plant changes (--param)", ", ".join(settings.params) or "none"),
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
