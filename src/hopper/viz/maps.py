"""The region-of-stability map (the paper's Figure 3) and its ``t_f`` heat map (metric.md §4).

Colours follow the paper: the learned controller's region in gray, Raibert's in black.  With
two controllers A and B, cells where only A succeeds are gray, only B black, both a third,
intermediate shade, neither white.  A map of one controller draws its region black for a
Raibert controller and gray for any other, so a figure reads the same as the paper's either
way.  Axes are the start angles in radians: phi [rad] horizontally (periodic; -pi and pi are
the same body angle) and phi - theta [rad] vertically.

Everything here reads a :class:`hopper.analysis.maps.MapData`; nothing simulates.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from hopper.analysis.maps import MapData
from hopper.initial_conditions import BODY_ANGLE_RANGE, HIP_ANGLE_RANGE
from hopper.io import atomic_path

#: Fill colours (matplotlib gray levels: 0 black, 1 white).
COLOR_NEITHER = "1.0"
COLOR_A = "0.62"  # the learned controller in the paper: gray
COLOR_B = "0.0"  # Raibert's equations in the paper: black
COLOR_BOTH = "0.33"  # the third shade, between the two
#: Colour map of the t_f heat map.
TF_CMAP = "viridis"

MAP_PNG = "map.png"
TF_PNG = "map_tf.png"
CRITERIA_PNG = "map_criteria.png"


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _is_raibert(desc: dict[str, object] | None) -> bool:
    return desc is not None and str(desc.get("name", "")).startswith("raibert")


def _extent() -> tuple[float, float, float, float]:
    return (BODY_ANGLE_RANGE[0], BODY_ANGLE_RANGE[1], HIP_ANGLE_RANGE[0], HIP_ANGLE_RANGE[1])


def style_plane_axes(ax: Axes) -> None:
    """Axes of the Figure-3 plane (metric.md §4): φ across, φ − θ up, the paper's ranges."""
    ax.set_xlim(BODY_ANGLE_RANGE)
    ax.set_ylim(HIP_ANGLE_RANGE)
    ax.set_aspect("equal")
    ticks = np.arange(-4, 5) * math.pi / 4
    names = ["−π", "−3π/4", "−π/2", "−π/4", "0", "π/4", "π/2", "3π/4", "π"]
    ax.set_xticks(ticks, names)
    ax.set_yticks([-1.0, -0.5, 0.0, 0.5, 1.0])
    ax.set_xlabel("φ [rad]")
    ax.set_ylabel("φ − θ [rad]")


def _style_axes(ax: Axes) -> None:
    style_plane_axes(ax)
    for spine in ax.spines.values():
        spine.set_linewidth(0.8)


def map_categories(data: MapData) -> np.ndarray:
    """Cell codes (n_body, n_hip): 0 neither, 1 only A, 2 only B, 3 both (B absent: 0 or 1)."""
    a = data.success.astype(np.int8)
    if data.success_b is None:
        return a
    return a + 2 * data.success_b.astype(np.int8)


def plot_map(
    data: MapData, *, ax: Axes | None = None, title: str | None = None, legend: bool = True
) -> Figure:
    """Draw the map of Figure 3 (one or two controllers); returns the figure.

    Parameters
    ----------
    data : the map.
    ax : axes to draw into (default: a new figure).
    title : axes title (default: horizon and grid).
    legend : add the colour legend below the axes.
    """
    if ax is None:
        fig = _new_figure(9.0, 4.6)
        ax = fig.add_subplot()
    else:
        fig = ax.get_figure()  # type: ignore[assignment]
    codes = map_categories(data)
    n_cells = codes.size
    if data.success_b is None:
        # One controller: keep the paper's colour for it (Raibert black, learned gray).
        colour = COLOR_B if _is_raibert(data.config.get("controller")) else COLOR_A
        colours = [COLOR_NEITHER, colour]
        handles = [
            Patch(
                facecolor=colour,
                edgecolor="0.3",
                label=f"{data.label('a')} balances ({np.count_nonzero(codes == 1) / n_cells:.1%})",
            ),
            Patch(facecolor=COLOR_NEITHER, edgecolor="0.3", label="falls"),
        ]
    else:
        colours = [COLOR_NEITHER, COLOR_A, COLOR_B, COLOR_BOTH]
        a, b = data.label("a"), data.label("b")
        share = [np.count_nonzero(codes == k) / n_cells for k in range(4)]
        handles = [
            Patch(facecolor=COLOR_A, edgecolor="0.3", label=f"only {a} ({share[1]:.1%})"),
            Patch(facecolor=COLOR_B, edgecolor="0.3", label=f"only {b} ({share[2]:.1%})"),
            Patch(facecolor=COLOR_BOTH, edgecolor="0.3", label=f"both ({share[3]:.1%})"),
            Patch(facecolor=COLOR_NEITHER, edgecolor="0.3", label=f"neither ({share[0]:.1%})"),
        ]
    cmap = ListedColormap(colours)
    # imshow's rows are the vertical axis: transpose (n_body, n_hip) -> (n_hip, n_body).
    ax.imshow(
        codes.T,
        origin="lower",
        extent=_extent(),
        cmap=cmap,
        vmin=-0.5,
        vmax=len(colours) - 0.5,
        interpolation="nearest",
    )
    _style_axes(ax)
    n_body, n_hip = data.shape
    horizon = data.horizon
    if title is None:
        title = f"Region of stability (T = {horizon:g} s), {n_body} × {n_hip} cell centres"
    ax.set_title(title, fontsize="medium")
    if legend:
        ax.legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.16),
            ncol=len(handles),
            frameon=False,
            fontsize="small",
        )
    return fig


def plot_tf_map(data: MapData, *, title: str | None = None) -> Figure:
    """Heat map of ``min(t_f, T)`` [s] for A (and B beside it); returns the figure."""
    panels = [("a", data.t_fall)]
    if data.t_fall_b is not None:
        panels.append(("b", data.t_fall_b))
    fig = _new_figure(9.0, 3.9 * len(panels) + 0.4)
    horizon = data.horizon
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    image = None
    for ax, (which, t) in zip(axes, panels, strict=True):
        image = ax.imshow(
            np.minimum(t, horizon).T,
            origin="lower",
            extent=_extent(),
            cmap=TF_CMAP,
            vmin=0.0,
            vmax=horizon,
            interpolation="nearest",
        )
        _style_axes(ax)
        ax.set_title(f"{data.label(which)}: time to fall t_f", fontsize="medium")
    assert image is not None
    cb = fig.colorbar(image, ax=list(axes), shrink=0.85, pad=0.02)
    cb.set_label(f"min(t_f, T) [s]  (T = {horizon:g} s: balanced)")
    if title:
        fig.suptitle(title)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 150) -> Path:
    """Save ``fig`` atomically (format from the extension); returns the path."""
    target = Path(path)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=dpi, format=target.suffix.lstrip(".") or "png")
    return target


def plot_criteria_maps(data: MapData) -> Figure:
    """A's region of stability under ``com``, ``clear`` and ``upright`` side by side (§2)."""
    if not data.criteria_success:
        raise ValueError("this map holds no success arrays per criterion")
    names = list(data.criteria_success)
    fig = _new_figure(5.2 * len(names), 3.4)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    colour = COLOR_B if _is_raibert(data.config.get("controller")) else COLOR_A
    for ax, name in zip(axes, names, strict=True):
        ok = data.criteria_success[name]
        ax.imshow(
            ok.T.astype(np.int8),
            origin="lower",
            extent=_extent(),
            cmap=ListedColormap([COLOR_NEITHER, colour]),
            vmin=-0.5,
            vmax=1.5,
            interpolation="nearest",
        )
        _style_axes(ax)
        ax.set_title(f"{name}: {np.mean(ok):.1%} of cells", fontsize="medium")
    fig.suptitle(
        f"{data.label('a')}: region of stability at T = {data.horizon:g} s by success criterion",
        fontsize="medium",
    )
    return fig


def save_map_figures(
    data: MapData, directory: str | os.PathLike[str], *, dpi: int = 150
) -> dict[str, Path]:
    """Write ``map.png`` (Figure 3), ``map_tf.png`` (t_f heat map) and, when the map holds
    them, ``map_criteria.png`` (the three criteria side by side) under ``directory``."""
    d = Path(directory)
    out = {
        "map": save_figure(plot_map(data), d / MAP_PNG, dpi=dpi),
        "tf_map": save_figure(plot_tf_map(data), d / TF_PNG, dpi=dpi),
    }
    if data.criteria_success:
        out["criteria_map"] = save_figure(plot_criteria_maps(data), d / CRITERIA_PNG, dpi=dpi)
    return out
