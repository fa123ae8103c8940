"""The ceiling study's pictures (:mod:`hopper.analysis.ceiling`).

:func:`plot_ceiling` puts the studied failures on the (φ, φ − θ) plane of the Figure-3 map, by
outcome; :func:`plot_ceiling_strobe` replays one saved start as a strobe (Figure 2).  Both
return a Matplotlib figure (save it with :func:`hopper.viz.maps.save_figure`); nothing is
written here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from hopper.analysis.ceiling import CeilingSettings, StartResult, replay
from hopper.controllers import Controller
from hopper.integrate import SuccessParams
from hopper.params import ModelParams
from hopper.viz.maps import style_plane_axes
from hopper.viz.strobe import plot_strobe
from hopper.world import World

__all__ = ["plot_ceiling", "plot_ceiling_strobe"]


def plot_ceiling(
    pool_body: np.ndarray,
    pool_hip: np.ndarray,
    pool_success: np.ndarray,
    body: np.ndarray,
    hip: np.ndarray,
    saved: np.ndarray,
    saved_search: np.ndarray,
    body_clear: np.ndarray,
    *,
    label: str,
    horizon: float,
    dt_search: float,
    dt_confirm: float,
    criterion: str = "com",
    open_loop: float | None = None,
) -> Figure:
    """The studied failures on the (φ, φ − θ) plane of the Figure-3 map; returns the figure.

    Axes as :mod:`hopper.viz.maps` (radians, φ horizontal); the controller's own successes in
    the pool (under ``criterion``, metric.md §2) are the light gray background.  Saved starts
    are filled when the saving schedule also keeps the body clear of the ground, hollow when
    it does not.  ``open_loop`` [s]: the prefix before the controller takes over (``upright``).
    """
    fig = Figure(figsize=(9.0, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ok = pool_success
    ax.scatter(
        pool_body[ok], pool_hip[ok], s=2, color="0.78", linewidths=0,
        label=f"{label} balances ({ok.mean():.1%} of {ok.size} starts)",
    )  # fmt: skip
    only_search = saved_search & ~saved
    lost = ~saved_search
    groups = (
        (saved & body_clear, "o", "tab:blue", "tab:blue", "saved, body clear"),
        (saved & ~body_clear, "o", "none", "tab:blue", "saved, body touches the ground"),
        (only_search, "s", "tab:orange", "tab:orange", f"saved at dt {dt_search:g} s only"),
        (lost, "x", "tab:red", "tab:red", "nothing found"),
    )
    for mask, marker, face, edge, text in groups:
        # A line marker ("x") has no face: it takes one colour.
        colours: dict[str, Any] = (
            {"color": edge} if marker == "x" else {"facecolors": face, "edgecolors": edge}
        )
        ax.scatter(
            body[mask], hip[mask], s=18, marker=marker, linewidths=1.0,
            label=f"{text} ({int(mask.sum())})", **colours,
        )  # fmt: skip
    style_plane_axes(ax)
    if criterion == "upright":
        question = (
            f"does {open_loop or 0:g} s of open loop, then {label}, keep it clear and end upright"
        )
    elif criterion == "clear":
        question = "does an open-loop schedule keep the COM, hip and body clear"
    else:
        question = "does an open-loop schedule keep the COM up"
    ax.set_title(
        f"{saved.size} failures of {label} at T = {horizon:g} s under success '{criterion}':\n"
        f"{question} (at dt {dt_confirm:g} s)?",
        fontsize="medium",
    )
    ax.legend(
        loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False, fontsize="small"
    )
    return fig


def plot_ceiling_strobe(
    results: list[StartResult],
    x0: np.ndarray,
    controller_t: np.ndarray,
    body: np.ndarray,
    hip: np.ndarray,
    settings: CeilingSettings,
    model: ModelParams,
    label: str,
    controller: Controller | None = None,
    world: World | None = None,
) -> Figure | None:
    """One saved start replayed as a strobe (Figure 2); returns the figure, None if none saved.

    The start is the one the controller lost soonest (``controller_t`` (n,) [s]) among those
    saved with the body clear of the ground (any saved one if none is); ``x0`` (n, 12) are the
    starts of ``results``, ``body`` and ``hip`` (n,) their angles [rad].
    """
    saved = [i for i, r in enumerate(results) if r.saved]
    if not saved:
        return None

    clear = [i for i in saved if results[i].min_body_height > 0.0]
    i = min(clear or saved, key=lambda j: (controller_t[j], j))
    out = replay(
        x0[i], results[i].controls, settings=settings, model=model, controller=controller,
        world=world,
    )  # fmt: skip
    assert out.trajectory is not None and out.times is not None
    r = results[i]
    crit = settings.success_criterion
    kept = {
        "com": "COM up",
        "clear": "COM, hip and body clear",
        "upright": f"clear and upright over the last {SuccessParams().window:g} s",
    }[crit]
    what = (
        f"{settings.open_loop:g} s of open loop, then {label},"
        if settings.upright
        else "open-loop schedule"
    )
    title = (
        f"{what} from φ = {body[i]:.2f} rad, φ − θ = {hip[i]:.2f} rad "
        f"({label} failed '{crit}' at {controller_t[i]:.2f} s):\n{kept} for "
        f"{settings.horizon:g} s; at T ẋ_com = {r.end_com_velocity[0]:+.1f} m/s, "
        f"φ = {r.end_body_angle:+.2f} rad"
    )
    return plot_strobe(out.times, out.trajectory[0], model, interval=0.25, title=title)
