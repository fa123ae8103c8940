"""Strobe pictures and animations of one run (the paper's Figure 2, ``spec/metric.md`` §5).

A strobe draws the robot at regular intervals along one recorded trajectory, the fill darkening
with time from white at the start (the paper: "white fill at the top left ... the shading of the
robot gets darker as time progresses"), with the ground line, equal axis scales in metres and a
colour bar of time.  Later robots are drawn over earlier ones, with thin edges, so that
overlapping poses stay readable.  An animation shows the same run as a GIF.

Both read arrays (``times``, ``states``) that a simulation recorded; neither simulates.
Figures are built on matplotlib's Agg canvas without pyplot, so nothing opens a window and
no global figure state is touched.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Colormap, ListedColormap, Normalize
from matplotlib.figure import Figure

from hopper.io import atomic_path
from hopper.params import ModelParams
from hopper.state import N_STATE
from hopper.viz.robot import RobotArtist, RobotGeometry, extent, robot_points
from hopper.world import World, ground_heights, pack

#: Fraction of the grey ramp reached at the last time: the darkest fill stays lighter than the
#: black edges, so the last robot's outline is still visible.
MAX_SHADE = 0.8
#: Most frames :func:`save_animation` writes (about 100 s of GIF at 30 frames per second).
MAX_FRAMES = 3000
#: Ground colour (below y = 0).
GROUND_COLOR = "0.88"


def _trajectory(times: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check shapes; return ``(times (K,), states (K, 12), finite (K,) bool)``."""
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(states, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != N_STATE:
        raise ValueError(f"states has shape {x.shape}; expected (K, {N_STATE})")
    if t.shape != (x.shape[0],):
        raise ValueError(f"times has shape {t.shape}; expected ({x.shape[0]},) to match states")
    finite = np.all(np.isfinite(x[:, :5]), axis=1) & np.isfinite(t)
    if not finite.any():
        raise ValueError("states has no finite row to draw")
    tf = t[finite]
    if np.any(np.diff(tf) <= 0):
        raise ValueError("times must be strictly increasing")
    return t, x, finite


def strobe_indices(
    times: np.ndarray, finite: np.ndarray, interval: float, *, include_last: bool = True
) -> np.ndarray:
    """Indices of the samples drawn in a strobe.

    One sample nearest to each of ``t0, t0 + interval, t0 + 2 interval, ...`` up to the last
    finite sample, among the finite samples only (a trajectory is NaN after its fall), and, if
    ``include_last``, the last finite sample too (the pose at the fall or at the horizon).

    Parameters
    ----------
    times : (K,) sample times [s], increasing.
    finite : (K,) bool, which samples hold a finite state.
    interval : spacing of the drawn robots [s], > 0.

    Returns
    -------
    (n,) int64 increasing indices into ``times``.
    """
    if not (math.isfinite(interval) and interval > 0):
        raise ValueError(f"interval={interval!r} must be a positive number of seconds")
    valid = np.flatnonzero(finite)
    if valid.size == 0:
        return valid.astype(np.int64)
    tv = np.asarray(times, dtype=np.float64)[valid]
    t0, t1 = tv[0], tv[-1]
    # A small tolerance so that a sample at exactly t0 + k interval (up to rounding) counts.
    n = int(math.floor((t1 - t0) / interval + 1e-9)) + 1
    targets = t0 + interval * np.arange(n)
    pos = np.clip(np.searchsorted(tv, targets), 1, tv.size - 1) if tv.size > 1 else None
    if pos is None:
        chosen = np.zeros(n, dtype=np.int64)
    else:
        left_closer = (targets - tv[pos - 1]) <= (tv[pos] - targets)
        chosen = np.where(left_closer, pos - 1, pos)
    if include_last:
        chosen = np.append(chosen, tv.size - 1)
    return valid[np.unique(chosen)].astype(np.int64)


def time_colormap(cmap: str | Colormap = "Greys", max_shade: float = MAX_SHADE) -> Colormap:
    """The time ramp: ``cmap`` from its light end (white for ``Greys``) to ``max_shade``."""
    from matplotlib import colormaps

    base = colormaps[cmap] if isinstance(cmap, str) else cmap
    if not 0 < max_shade <= 1:
        raise ValueError(f"max_shade={max_shade!r} must lie in (0, 1]")
    return ListedColormap(base(np.linspace(0.0, max_shade, 256)), name=f"{base.name}_time")


def _new_figure(limits: tuple[float, float, float, float], width: float) -> tuple[Figure, Axes]:
    x0, x1, y0, y1 = limits
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    # Room for labels and the colour bar around an equal-scale data area.
    height = min(max(width * 0.8 * aspect + 1.0, 2.5), 2.0 * width)
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _limits(
    states: np.ndarray, params: ModelParams, geometry: RobotGeometry, margin: float = 0.15
) -> tuple[float, float, float, float]:
    x0, x1, y0, y1 = extent(states, params, geometry)
    # Always show some ground below y = 0.
    return x0 - margin, x1 + margin, min(y0, 0.0) - margin, y1 + margin


def _draw_ground(
    ax: Axes, limits: tuple[float, float, float, float], world: World | None = None
) -> None:
    y0 = limits[2]
    bottom = min(y0, -0.05) - 10.0
    if world is None or world.terrain is None:
        ax.axhspan(bottom, 0.0, facecolor=GROUND_COLOR, edgecolor="none", zorder=0)
        ax.axhline(0.0, color="black", linewidth=1.0, zorder=1)
        return
    # The terrain's profile h(x) (model.md §11), fine enough to show every ramp.
    x = np.linspace(limits[0], limits[1], 4000)
    h = ground_heights(x, pack(ModelParams(), World(terrain=world.terrain)))
    ax.fill_between(x, bottom, h, facecolor=GROUND_COLOR, edgecolor="none", zorder=0)
    ax.plot(x, h, color="black", linewidth=1.0, zorder=1)


def _draw_pushes(
    ax: Axes, t: np.ndarray, x: np.ndarray, finite: np.ndarray, params: ModelParams, world: World
) -> None:
    """An arrow at the COM for each push, its length proportional to dv (0.3 m per m/s)."""
    for q in world.pushes:
        ok = np.flatnonzero(finite & (t >= q.time))
        if ok.size == 0:
            continue
        com = robot_points(x[ok[:1]], params).com[0]
        ax.annotate(
            f"push {q.dv:+g} m/s\nat {q.time:g} s", xy=(com[0], com[1]),
            xytext=(com[0] - 0.3 * q.dv, com[1] + 0.25), fontsize="small", ha="center",
            arrowprops={"arrowstyle": "->", "color": "tab:red", "linewidth": 1.5},
            color="tab:red", zorder=50,
        )  # fmt: skip


def plot_strobe(
    times: np.ndarray,
    states: np.ndarray,
    params: ModelParams,
    *,
    ax: Axes | None = None,
    interval: float = 0.1,
    include_last: bool = True,
    geometry: RobotGeometry | None = None,
    cmap: str | Colormap = "Greys",
    max_shade: float = MAX_SHADE,
    linewidth: float = 0.5,
    fill_alpha: float = 0.9,
    com_path: bool = True,
    colorbar: bool = True,
    title: str | None = None,
    width: float = 8.0,
    world: World | None = None,
) -> Figure:
    """Draw one run as a strobe: the robot every ``interval`` seconds, darker as time goes on.

    Parameters
    ----------
    times : (K,) sample times [s], increasing.
    states : (K, 12) recorded states; rows with non-finite values (after a fall) are skipped.
    params : the plant the states belong to (lengths ``r1``, ``r2`` and masses for the COMs).
    ax : draw into these axes (then the caller owns the layout); default: a new figure.
    interval : time between drawn robots [s].
    include_last : also draw the last finite state (the fall or the final pose).
    geometry : drawing sizes, :class:`hopper.viz.robot.RobotGeometry`.
    cmap, max_shade : fill colours, from ``cmap(0)`` (white for ``Greys``) at the first sample
        to ``cmap(max_shade)`` at the last.
    linewidth : edge width [pt]; thin, so that overlapping robots stay readable.
    fill_alpha : opacity of the fills; slightly transparent so covered edges show through.
    com_path : draw the whole-robot COM path (all finite samples) as a dotted line.
    colorbar : add a colour bar of time [s].
    title : axes title.
    width : width of a new figure [in]; its height follows the data's aspect ratio.
    world : the terrain (drawn as the ground's profile) and pushes (arrows at the COM) of the
        run (model.md §11); default flat ground.

    Returns
    -------
    The :class:`matplotlib.figure.Figure` drawn on (Agg canvas when created here).
    """
    g = geometry if geometry is not None else RobotGeometry()
    t, x, finite = _trajectory(times, states)
    idx = strobe_indices(t, finite, interval, include_last=include_last)
    limits = _limits(x[finite], params, g)
    if ax is None:
        fig, ax = _new_figure(limits, width)
    else:
        fig = ax.get_figure()  # type: ignore[assignment]
    t_first, t_last = float(t[finite][0]), float(t[finite][-1])
    norm = Normalize(vmin=t_first, vmax=t_last if t_last > t_first else t_first + 1.0)
    ramp = time_colormap(cmap, max_shade)
    _draw_ground(ax, limits, world)
    if world is not None:
        _draw_pushes(ax, t, x, finite, params, world)
    for k, i in enumerate(idx):
        # Later robots on top (zorder grows with time), each robot's parts kept together.
        robot = RobotArtist(
            ax,
            params,
            geometry=g,
            facecolor=(*ramp(norm(t[i]))[:3], fill_alpha),
            edgecolor="black",
            linewidth=linewidth,
            zorder=2.0 + k,
        )
        robot.set_state(x[i])
    if com_path:
        com = robot_points(x[finite], params).com
        ax.plot(
            com[:, 0], com[:, 1], linestyle=(0, (1, 2)), color="0.25", linewidth=0.8,
            zorder=3.0 + len(idx), label="COM path",
        )  # fmt: skip
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize="medium")
    if colorbar:
        sm = ScalarMappable(norm=norm, cmap=ramp)
        cb = fig.colorbar(sm, ax=ax, shrink=0.8, pad=0.02)
        cb.set_label(f"time [s] (robot every {interval:g} s)")
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 150) -> Path:
    """Save ``fig`` atomically (the format from the file's extension); returns the path."""
    target = Path(path)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=dpi, format=target.suffix.lstrip(".") or None)
    return target


def frame_indices(
    times: np.ndarray, finite: np.ndarray, *, fps: float, speed: float
) -> tuple[np.ndarray, np.ndarray]:
    """Samples shown by an animation: ``(frame times (F,) [s], indices (F,))``.

    Frames are ``speed / fps`` simulated seconds apart (``speed`` 1 is real time), from the first
    to the last finite sample; each shows the finite sample nearest to its time.
    """
    for name, v in (("fps", fps), ("speed", speed)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}={v!r} must be a positive number")
    valid = np.flatnonzero(finite)
    tv = np.asarray(times, dtype=np.float64)[valid]
    step = speed / fps
    n = int(math.floor((tv[-1] - tv[0]) / step + 1e-9)) + 1
    frame_t = tv[0] + step * np.arange(n)
    pos = np.clip(np.searchsorted(tv, frame_t), 0, tv.size - 1)
    prev = np.clip(pos - 1, 0, tv.size - 1)
    pick = np.where(np.abs(tv[prev] - frame_t) <= np.abs(tv[pos] - frame_t), prev, pos)
    return frame_t, valid[pick]


def save_animation(
    times: np.ndarray,
    states: np.ndarray,
    params: ModelParams,
    path: str | os.PathLike[str],
    *,
    fps: int = 30,
    speed: float = 1.0,
    geometry: RobotGeometry | None = None,
    title: str | None = None,
    width: float = 6.0,
    dpi: int = 80,
    max_frames: int = MAX_FRAMES,
    world: World | None = None,
) -> Path:
    """Write one run as an animated GIF (matplotlib's ``PillowWriter``); returns the path.

    Parameters
    ----------
    times : (K,) sample times [s]; states : (K, 12) recorded states (non-finite rows skipped).
    params : the plant.
    path : the ``.gif`` to write (atomically).
    fps : frames per second of the GIF; speed : simulated seconds per second of playback.
    geometry : drawing sizes.
    title : text above the axes.
    width, dpi : figure width [in] and resolution.
    max_frames : refuse to write more frames than this (``ValueError``).
    world : terrain and pushes of the run (the ground's profile is drawn; default flat).
    """
    from matplotlib.animation import PillowWriter

    g = geometry if geometry is not None else RobotGeometry()
    t, x, finite = _trajectory(times, states)
    frame_t, idx = frame_indices(t, finite, fps=fps, speed=speed)
    if idx.size > max_frames:
        raise ValueError(
            f"{idx.size} frames at fps={fps!r}, speed={speed!r} exceed max_frames={max_frames}; "
            "raise speed or lower fps"
        )
    limits = _limits(x[finite], params, g)
    fig, ax = _new_figure(limits, width)
    _draw_ground(ax, limits, world)
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize="medium")
    com = robot_points(x, params).com
    (trail,) = ax.plot([], [], linestyle=(0, (1, 2)), color="0.35", linewidth=0.8, zorder=1.5)
    robot = RobotArtist(ax, params, geometry=g, facecolor="0.75", linewidth=0.8, zorder=2.0)
    clock = ax.text(
        0.02, 0.97, "", transform=ax.transAxes, ha="left", va="top", family="monospace",
        zorder=10,
    )  # fmt: skip
    # Lay the figure out once, with the widest clock text, then freeze it: the constrained
    # layout would otherwise be recomputed for every frame (most of the drawing time).
    clock.set_text(f"t = {frame_t[-1]:5.2f} s")
    fig.canvas.draw()
    fig.set_layout_engine("none")
    writer = PillowWriter(fps=fps)
    target = Path(path)
    with atomic_path(target) as tmp, writer.saving(fig, str(tmp), dpi):
        for ft, i in zip(frame_t, idx, strict=True):
            robot.set_state(x[i])
            shown = finite & (t <= t[i])
            trail.set_data(com[shown, 0], com[shown, 1])
            clock.set_text(f"t = {ft:5.2f} s")
            writer.grab_frame()
    return target


def describe_run(
    controller: str, body_angle: float, hip_angle: float, t_fall: float, fell: bool, **_: Any
) -> str:
    """A one-line title for a run's picture."""
    outcome = f"fell at {t_fall:.2f} s" if fell else f"balanced for {t_fall:g} s"
    return f"{controller}: φ = {body_angle:.2f} rad, φ − θ = {hip_angle:.2f} rad, {outcome}"
