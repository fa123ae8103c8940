"""Survival curves ``S(t)``: the fraction of starts still balancing at time t (metric.md §3).

Surviving 5 s is not asymptotic stability (the paper, §7); the curve up to 20 s shows how much of
the ROS@5s region keeps balancing.  Reads curves computed by
:func:`hopper.analysis.stats.survival_curve`; nothing simulates.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: Line styles cycled over controllers, so curves stay distinct in grayscale print.
_STYLES = ("-", "--", "-.", ":")


def plot_survival(
    curves: Sequence[tuple[str, np.ndarray, np.ndarray]],
    *,
    ax: Axes | None = None,
    horizons: Sequence[float] = (),
    log_scale: bool = False,
    title: str | None = "Survival of random drops",
) -> Figure:
    """Draw ``S(t)`` for each ``(label, times (K,) [s], S (K,))``; returns the figure.

    ``horizons`` get vertical guide lines (e.g. 5, 10, 20 s); ``log_scale`` draws S on a log axis,
    which separates the small surviving fractions.
    """
    if not curves:
        raise ValueError("curves is empty; give at least one (label, times, S) triple")
    if ax is None:
        fig = Figure(figsize=(7.0, 4.2), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    else:
        fig = ax.get_figure()  # type: ignore[assignment]
    t_end = 0.0
    for k, (label, times, s) in enumerate(curves):
        t = np.asarray(times, dtype=np.float64)
        v = np.asarray(s, dtype=np.float64)
        if t.shape != v.shape or t.ndim != 1:
            raise ValueError(f"curve {label!r}: times {t.shape} and S {v.shape} must be equal 1-D")
        ax.step(t, v, where="post", linestyle=_STYLES[k % len(_STYLES)], linewidth=1.4, label=label)
        t_end = max(t_end, float(t.max()) if t.size else 0.0)
    for h in horizons:
        ax.axvline(h, color="0.6", linewidth=0.8, linestyle=":", zorder=0)
    ax.set_xlim(0.0, t_end if t_end > 0 else 1.0)
    if log_scale:
        ax.set_yscale("log")
    else:
        ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("S(t): fraction of starts still up")
    ax.grid(True, color="0.9", linewidth=0.6)
    ax.legend(frameon=False)
    if title:
        ax.set_title(title, fontsize="medium")
    return fig


def plot_revolutions(
    runs: Sequence[tuple[str, np.ndarray]], *, title: str | None = "Net body turns per run"
) -> Figure:
    """Histogram of the body's net turns ``(phi_end - phi_0) / 2 pi`` for each ``(label, (n,))``.

    One panel per controller, bins one turn wide centred on whole turns: a controller that
    balances upright sits in the bin at 0; one that spins its body around the hip spreads over
    many whole turns (the paper's §6 "spinning the body ... around the hip").
    """
    if not runs:
        raise ValueError("runs is empty; give at least one (label, turns) pair")
    fig = Figure(figsize=(3.6 * len(runs), 3.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(runs), squeeze=False, sharey=True)[0]
    values = [np.asarray(v, dtype=np.float64) for _, v in runs]
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.zeros(0)
    reach = int(np.ceil(np.max(np.abs(finite)))) if finite.size else 1
    reach = max(1, min(reach, 50))
    edges = np.arange(-reach - 0.5, reach + 0.51, 1.0)
    for ax, (label, _), v in zip(axes, runs, values, strict=True):
        v = np.clip(v[np.isfinite(v)], -reach, reach)
        ax.hist(v, bins=edges, weights=np.full(v.size, 1.0 / max(v.size, 1)), color="0.45")
        ax.set_title(label, fontsize="medium")
        ax.set_xlabel("net body turns over the run")
        ax.grid(True, axis="y", color="0.9", linewidth=0.6)
    axes[0].set_ylabel("fraction of runs")
    if title:
        fig.suptitle(title, fontsize="medium")
    return fig
