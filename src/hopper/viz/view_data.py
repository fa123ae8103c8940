"""What the interactive page of ``hopper view`` shows, gathered from a map or report directory.

:func:`find_maps` reads the maps under a directory (a map file, a map directory or a report),
:func:`build_view` turns them into the :class:`~hopper.viz.html.ViewData` that
:func:`hopper.viz.html.write_page` draws: one panel per controller with its recorded drops
(:func:`cell_drops`, simulated once and kept beside the page), the survival curves and the
summary table.  Nothing prints; files are written only under the drops' cache directory.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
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
from hopper.analysis.ros import integrator_key, integrator_text
from hopper.controllers import (
    CONTROLLER_NAMES,
    Controller,
    RaibertGains,
    make_controller,
)
from hopper.initial_conditions import START_AREA
from hopper.io import file_sha256, read_json, read_npz
from hopper.params import ModelParams
from hopper.viz.html import MapPanel, ViewData


class ControllerUnavailableError(ValueError):
    """A map's controller cannot be rebuilt (unknown kind, or its weights file is not here)."""


@dataclass(frozen=True)
class DropSettings:
    """Which drops the page replays and how they are recorded."""

    every: int = DEFAULT_EVERY  # record the drop of every k-th cell along both axes
    fps: float = DEFAULT_FPS  # animation frames per simulated second
    workers: int = 0  # cores the simulator uses (0: all)
    #: ``integrator``, ``rtol``, ``atol``, ``max_step`` of the drops' simulations (default RK4).
    integrator: tuple[tuple[str, Any], ...] = ()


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


def find_maps(root: Path) -> tuple[list[MapData], Path | None]:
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


def map_entries(
    maps: list[MapData], root: Path | None
) -> list[tuple[str, dict[str, Any], Any, Any]]:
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


def report_survival(root: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(label, times (K,) [s], S(t) (K,))`` per controller of a report's evaluation."""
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


def report_table(root: Path) -> tuple[list[str], list[list[str]]]:
    """``(header, rows)`` of a report's summary table (empty if it has no ``report.json``)."""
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


def map_table(panels: list[MapPanel], horizon: float) -> tuple[list[str], list[list[str]]]:
    """``(header, rows)``: the cells each controller balanced, and the paired count."""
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


def grid_survival(panels: list[MapPanel], horizon: float) -> list[tuple[str, Any, Any]]:
    """``(label, times (501,) [s], S(t) (501,))`` of each map's cells."""
    times = np.linspace(0.0, horizon, 501)
    out = []
    for p in panels:
        up = p.success.ravel()[None, :] | (p.t_fall.ravel()[None, :] > times[:, None])
        out.append((f"{p.label} (map cells)", times, up.mean(axis=1)))
    return out


def slug(label: str) -> str:
    """``label`` as a file name."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)


def cell_drops(
    label: str,
    desc: dict[str, Any],
    controller: Controller,
    m: MapData,
    model: ModelParams,
    settings: DropSettings,
    cache: Path,
) -> Replays:
    """The recorded drops of every ``settings.every``-th cell of ``m``, from ``cache`` if they
    were recorded with the same settings, else simulated and saved there."""
    n_body, n_hip = m.shape
    key = {
        "label": label,
        "weights_sha256": desc.get("weights_sha256"),
        "every": settings.every,
        "fps": settings.fps,
        "dt": m.config.get("dt"),
        "horizon": m.horizon,
        "grid": [n_body, n_hip],
        # Nothing under RK4: the drops recorded before the integrator was an option still match.
        **integrator_key(dict(settings.integrator)),
    }
    path = cache / f"{slug(label)}.npz"
    if path.is_file():
        try:
            saved = load_replays(path)
            if saved.config.get("key") == key:
                return saved
        except ValueError:
            pass
    ii, jj = thinned_cells(n_body, n_hip, settings.every)
    rep = record_drops(
        controller, m.body_angle[ii], m.hip_angle[jj], model=model,
        dt=float(m.config.get("dt", 1e-4)), horizon=m.horizon, fps=settings.fps, cells=(ii, jj),
        threads=settings.workers, config={"key": key, "label": label},
        integrator=dict(settings.integrator),
    )  # fmt: skip
    rep.save(path)
    return rep


def build_view(
    maps: list[MapData],
    report: Path | None,
    root: Path,
    model: ModelParams,
    *,
    drops: DropSettings | None,
    cache: Path,
    overrides: dict[str, str] | None = None,
) -> ViewData:
    """The page of ``maps`` (found under ``root``; ``report``: the report directory, if any).

    ``drops`` None: no animations (nothing simulated); else each controller's drops are
    recorded under ``cache``, its weights looked up in ``overrides`` (label -> file) first (see
    :func:`controller_from_description`).  :class:`ControllerUnavailableError` if a controller
    cannot be rebuilt.
    """
    overrides = overrides or {}
    base = maps[0]
    grid = base.shape
    horizon = base.horizon
    dt = float(base.config.get("dt", 1e-4))
    entries = map_entries(maps, report)
    # Where the files a map names relative to its output directory may be.
    top = root if root.is_dir() else root.parent
    near = [top, *list(top.parents)[:2]]
    which = {id(s): m for m in maps for s in (m.success, m.success_b) if s is not None}
    panels: list[MapPanel] = []
    for label, desc, success, t_fall in entries:
        replays = None
        if drops is not None:
            try:
                controller = controller_from_description(desc, overrides, near)
            except ValueError as exc:
                raise ControllerUnavailableError(str(exc)) from None
            replays = cell_drops(label, desc, controller, which[id(success)], model, drops, cache)
        panels.append(
            MapPanel(
                label=label, success=np.asarray(success, dtype=np.bool_), t_fall=t_fall,
                raibert=str(desc.get("name", "")).startswith("raibert"), replays=replays,
            )
        )  # fmt: skip

    if report is not None:
        survival = report_survival(report) or grid_survival(panels, horizon)
        table = report_table(report)
        if not table[0]:
            table = map_table(panels, horizon)
    else:
        survival = grid_survival(panels, horizon)
        table = map_table(panels, horizon)
    labels = ", ".join(p.label for p in panels)
    map_numerics = base.config.get("numerics") or {}
    adaptive_map = map_numerics.get("integrator") == "adaptive"
    notes = [
        f"{grid[0]} × {grid[1]} starts over φ ∈ [−π, π] and φ − θ ∈ [−π/2 + 0.25, π/2 − 0.25], "
        f"dropped with the COM at 2 m; balanced = the COM stays above the ground for "
        f"T = {horizon:g} s ("
        + (
            f"adaptive integrator, rtol {map_numerics.get('rtol')}, atol {map_numerics.get('atol')}"
            if adaptive_map
            else f"RK4, dt = {dt:g} s"
        )
        + ").",
    ]
    if drops is not None:
        how = integrator_text(dict(drops.integrator))
        notes.append(
            f"The drops of 1 cell in {drops.every} along each axis are recorded "
            f"({panels[0].replays.n if panels[0].replays else 0} per controller, "
            f"{drops.fps:g} frames per simulated second"
            + ("" if how == "RK4" else f", {how}")
            + "); a click plays the recorded cell nearest to it."
        )
    return ViewData(
        title=f"Region of stability: {labels}", body_angle=base.body_angle,
        hip_angle=base.hip_angle, panels=panels, horizon=horizon, dt=dt, model=model,
        survival=survival, table=table, notes=notes,
    )  # fmt: skip
