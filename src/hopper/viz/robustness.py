"""The robustness suite as a picture: ROS@T per condition, controllers side by side.

One panel per success criterion (metric.md §2); conditions run down the vertical axis in the
suite's order, grouped by kind; each controller is a marker with its 95% Wilson interval as an
error bar.  Reads the data of ``robustness.json`` (written by ``hopper robustness``); nothing
simulates.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: Markers cycled over controllers, so they stay distinct in grayscale print.
_MARKERS = ("o", "s", "^", "D", "v", "P", "X")
#: The criteria drawn, one panel each.
CRITERIA = ("com", "clear", "upright")


def plot_robustness(data: dict[str, Any], *, criteria: Sequence[str] = CRITERIA) -> Figure:
    """Draw ROS@T with Wilson error bars for every controller and condition of ``data``.

    ``data`` is the document of ``robustness.json``: ``suite.conditions`` (name, kind),
    ``config.horizon`` and ``results[label][condition]["criteria"][criterion]`` with ``ros``,
    ``ros_ci_low``, ``ros_ci_high``.
    """
    conditions = data["suite"]["conditions"]
    results = data["results"]
    if not conditions or not results:
        raise ValueError("the robustness data holds no conditions or no controllers")
    labels = list(results)
    n_c, n_l = len(conditions), len(labels)
    fig = Figure(
        figsize=(3.6 * len(criteria) + 1.6, 0.26 * n_c * max(1.0, n_l / 3) + 1.6),
        layout="constrained",
    )
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(criteria), sharey=True, squeeze=False)[0]
    width = 0.7
    offsets = [(k - (n_l - 1) / 2) * width / max(n_l, 1) for k in range(n_l)]
    # Lines between the kinds of condition (single changes, random plants, terrain, pushes).
    breaks = [i - 0.5 for i in range(1, n_c) if conditions[i]["kind"] != conditions[i - 1]["kind"]]
    for ax, crit in zip(axes, criteria, strict=True):
        for k, label in enumerate(labels):
            ys, xs, lo, hi = [], [], [], []
            for i, cond in enumerate(conditions):
                s = results[label].get(cond["name"], {}).get("criteria", {}).get(crit)
                if s is None:
                    continue
                ys.append(i + offsets[k])
                xs.append(100 * s["ros"])
                lo.append(100 * (s["ros"] - s["ros_ci_low"]))
                hi.append(100 * (s["ros_ci_high"] - s["ros"]))
            ax.errorbar(
                xs, ys, xerr=[lo, hi], fmt=_MARKERS[k % len(_MARKERS)], markersize=3.5,
                elinewidth=0.9, capsize=1.5, label=label if ax is axes[0] else None,
            )  # fmt: skip
        for y in breaks:
            ax.axhline(y, color="0.75", linewidth=0.6)
        ax.set_xlim(-2, 102)
        ax.set_xlabel(f"ROS@{data['config']['horizon']:g}s under {crit} [%]")
        ax.grid(True, axis="x", color="0.9", linewidth=0.6)
        ax.set_title(crit)
    ax0 = axes[0]
    ax0.set_yticks(range(n_c), [c["name"] for c in conditions], fontsize=8)
    ax0.set_ylim(n_c - 0.5, -0.5)
    fig.legend(loc="outside lower center", ncols=min(n_l, 4), frameon=False)
    fig.suptitle(
        f"Robustness suite v{data['suite']['version']}: {data['config']['n']} frozen starts per "
        "condition, 95% Wilson intervals",
        fontsize=10,
    )
    return fig
