"""One self-contained interactive HTML page for a map or a report (``hopper view``).

The page works from ``file://`` without a server and without JavaScript libraries: its data
are one JSON object inside the page, drawn on ``<canvas>`` elements by plain JavaScript.

* the region-of-stability map of one or more controllers over the start rectangle (the paper's
  Figure 3 colours for two controllers, or one controller's ``t_f`` heat map); hovering a cell
  shows its start ``(phi, phi - theta)`` and each controller's ``t_f``; clicking it plays the
  drop of the nearest pre-recorded cell (:mod:`hopper.analysis.replays`) for every controller
  side by side, drawn as in :mod:`hopper.viz.robot` (body, upper and lower leg, foot, hip,
  ground);
* the survival curves ``S(t)``;
* the summary table.

While a drop plays, the element ``#player`` carries ``data-cell="i,j"``,
``data-playing="phi,alpha"`` (the start [rad], 4 decimals) and ``data-frame`` (the frame
drawn), and ``#playing`` says it in words; ``location.hash = "#cell=i,j"`` plays a cell on
load.  ``window.hopperView`` exposes ``play(i, j)`` and ``cellCenter(i, j)`` (client
coordinates of a cell) for scripted use.

Trajectories are stored compactly: per drop, the frames ``(x_ft, y_ft, theta, phi, r)`` in
thousandths (mm and mrad) as integers, differenced along time.  Everything here reads data;
:func:`view_page` returns the text and :func:`write_page` writes it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.replays import Replays
from hopper.io import atomic_path
from hopper.params import ModelParams
from hopper.viz.robot import RobotGeometry

#: Fixed-point scale of stored trajectories: 1 unit = 1 mm or 1 mrad.
FRAME_SCALE = 1000


@dataclass(frozen=True, eq=False)
class MapPanel:
    """One controller on the map grid.

    ``success`` (n_body, n_hip) bool and ``t_fall`` (n_body, n_hip) [s] at the map's horizon;
    ``replays`` the drops recorded for it (on the same thinned cells for every panel), or None.
    """

    label: str
    success: np.ndarray
    t_fall: np.ndarray
    raibert: bool = False
    replays: Replays | None = None


@dataclass(frozen=True, eq=False)
class ViewData:
    """Everything the page shows.

    Attributes
    ----------
    title : the page title.
    body_angle, hip_angle : (n_body,), (n_hip,) cell centres [rad].
    panels : one :class:`MapPanel` per controller; the first two make the paper's two-colour map.
    horizon, dt : the map's T and RK4 step [s].
    model : the plant (its ``r2`` places the body COM when drawing).
    survival : ``(label, times (K,) [s], S (K,))`` per curve.
    table : ``(header, rows)`` of the summary table.
    notes : paragraphs under the title (plain text).
    """

    title: str
    body_angle: np.ndarray
    hip_angle: np.ndarray
    panels: Sequence[MapPanel]
    horizon: float
    dt: float
    model: ModelParams = field(default_factory=ModelParams)
    survival: Sequence[tuple[str, np.ndarray, np.ndarray]] = ()
    table: tuple[Sequence[str], Sequence[Sequence[str]]] = ((), ())
    notes: Sequence[str] = ()
    geometry: RobotGeometry = field(default_factory=RobotGeometry)


def encode_frames(frames: np.ndarray) -> list[int]:
    """Frames (F, 5) -> flat integers: the first frame in thousandths, then differences."""
    q = np.rint(np.asarray(frames, dtype=np.float64) * FRAME_SCALE).astype(np.int64)
    if q.size == 0:
        return []
    d = np.diff(q, axis=0, prepend=np.zeros((1, q.shape[1]), dtype=np.int64))
    return [int(v) for v in d.ravel()]


def decode_frames(values: Sequence[int], n_components: int = 5) -> np.ndarray:
    """Inverse of :func:`encode_frames` (to the stored resolution): (F, n_components)."""
    d = np.asarray(values, dtype=np.int64).reshape(-1, n_components)
    return np.cumsum(d, axis=0) / FRAME_SCALE


def _thin(t: np.ndarray, s: np.ndarray, max_points: int = 600) -> tuple[list[float], list[float]]:
    t = np.asarray(t, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    if t.size > max_points:
        k = np.unique(np.linspace(0, t.size - 1, max_points).round().astype(int))
        t, s = t[k], s[k]
    return [round(float(v), 4) for v in t], [round(float(v), 5) for v in s]


def page_data(view: ViewData) -> dict[str, Any]:
    """The JSON object embedded in the page (see the module doc for the trajectory coding)."""
    n_body, n_hip = view.body_angle.size, view.hip_angle.size
    controllers = []
    recorded: tuple[np.ndarray, np.ndarray] | None = None
    for p in view.panels:
        if p.success.shape != (n_body, n_hip) or p.t_fall.shape != (n_body, n_hip):
            raise ValueError(
                f"panel {p.label!r}: success {p.success.shape} and t_fall {p.t_fall.shape} "
                f"must be ({n_body}, {n_hip})"
            )
        c: dict[str, Any] = {
            "label": p.label,
            "raibert": bool(p.raibert),
            "success": "".join("1" if v else "0" for v in p.success.ravel()),
            "t_fall_ms": [int(v) for v in np.rint(np.asarray(p.t_fall).ravel() * 1000)],
            "fraction": float(np.mean(p.success)),
        }
        if p.replays is not None:
            r = p.replays
            cells = (r.cell_i, r.cell_j)
            if recorded is None:
                recorded = cells
            elif not (
                np.array_equal(recorded[0], cells[0]) and np.array_equal(recorded[1], cells[1])
            ):
                raise ValueError(f"panel {p.label!r}: its drops are on other cells than the first")
            c["drops"] = [encode_frames(r.frames[k, : r.n_frames[k]]) for k in range(r.n)]
            c["drop_t_fall"] = [round(float(v), 4) for v in r.t_fall]
            c["drop_fell"] = [bool(v) for v in r.fell]
            c["frame_interval"] = r.frame_interval
        controllers.append(c)
    g = view.geometry
    data: dict[str, Any] = {
        "title": view.title,
        "notes": list(view.notes),
        "horizon": float(view.horizon),
        "dt": float(view.dt),
        "grid": [n_body, n_hip],
        "body_angle": [round(float(v), 6) for v in view.body_angle],
        "hip_angle": [round(float(v), 6) for v in view.hip_angle],
        "controllers": controllers,
        "recorded": None if recorded is None else [
            [int(i), int(j)] for i, j in zip(*recorded, strict=True)
        ],
        "frame_scale": FRAME_SCALE,
        "geometry": {
            "body_length": g.resolved_body_length(view.model),
            "body_width": g.body_width,
            "sleeve_length": g.sleeve_length,
            "sleeve_width": g.sleeve_width,
            "foot_radius": g.foot_radius,
            "hip_radius": g.hip_radius,
            "r2": view.model.r2,
        },
        "survival": [
            dict(zip(("label", "t", "s"), (label, *_thin(t, s)), strict=True))
            for label, t, s in view.survival
        ],
        "table": {"header": list(view.table[0]), "rows": [list(r) for r in view.table[1]]},
    }  # fmt: skip
    return data


def view_page(view: ViewData) -> str:
    """The page's HTML text."""
    data = json.dumps(page_data(view), separators=(",", ":"), allow_nan=False)
    # A JSON string cannot end the script element early once "</" is escaped.
    data = data.replace("</", "<\\/")
    title = view.title.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return (
        _TEMPLATE.replace("@TITLE@", title)
        .replace("@STYLE@", _STYLE)
        .replace("@SCRIPT@", _SCRIPT_FILE.read_text(encoding="utf-8"))
        .replace("@DATA@", data)
    )


def write_page(path: str | os.PathLike[str], view: ViewData) -> Path:
    """Write the page atomically; returns the path."""
    target = Path(path)
    text = view_page(view)
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
        os.chmod(tmp, 0o644)
    return target


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>@TITLE@</title>
<style>@STYLE@</style></head>
<body>
<h1 id="title">@TITLE@</h1>
<div id="notes"></div>
<h2>Region of stability</h2>
<p class="controls">Show <select id="mode"></select>
<label><input type="checkbox" id="marks" checked> recorded cells</label>
&nbsp; speed <select id="speed"><option value="1">1×</option><option value="0.5">½×</option>
<option value="0.25">¼×</option></select>
<button id="replay" disabled>replay</button></p>
<div id="mapbox"><canvas id="map"></canvas><div id="legend"></div></div>
<p id="info">Hover over a cell to see its start and fall times; click it to play the drop.</p>
<div id="player" data-cell="" data-playing="" data-frame="-1">
<p id="playing">No drop playing.</p><canvas id="anim"></canvas></div>
<h2>Survival</h2>
<canvas id="survival"></canvas>
<h2>Summary</h2>
<div id="table"></div>
<script type="application/json" id="hopper-data">@DATA@</script>
<script>@SCRIPT@</script>
</body></html>
"""

_STYLE = (
    "body{font-family:sans-serif;max-width:62em;margin:1.5em auto;padding:0 1em;color:#222}"
    "h1{font-size:1.4em}h2{font-size:1.15em;margin-top:1.6em}canvas{display:block}"
    "#map{cursor:crosshair}#info,#playing{font-size:0.95em;min-height:1.3em}"
    "#legend span{display:inline-block;margin-right:1.2em;font-size:0.9em}"
    "#legend i{display:inline-block;width:1em;height:1em;border:1px solid #888;"
    "vertical-align:middle;margin-right:0.3em}"
    "table{border-collapse:collapse;margin:0.6em 0;font-size:0.9em}"
    "td,th{border:1px solid #bbb;padding:0.25em 0.6em;text-align:right}th{background:#eee}"
    "td:first-child{text-align:left}.controls{font-size:0.95em}"
)

#: The page's script, kept beside this module as plain JavaScript.
_SCRIPT_FILE = Path(__file__).resolve().with_name("view_page.js")
