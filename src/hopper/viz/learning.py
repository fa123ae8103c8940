"""Learning curves of a training run, read from its JSON-lines log (:mod:`hopper.train`).

The reward ``R(w, X0, T)`` grows with the horizon T, so the curve shows it normalised by its
upper bound ``|X0| T`` (paper §3): the fraction of the possible reward, in ``[0, 1]``, which is
comparable across the stages of the expanding-horizon schedule (§5).  The horizon itself is
drawn as a step line on a second axis.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["plot_learning_curve", "plot_ppo_curve", "read_log"]

_COLOURS = {
    "line_search": "tab:blue",
    "simplex_loose": "tab:orange",
    "simplex_strict": "tab:red",
}


def read_log(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The records of a training log (one JSON object per line)."""
    p = Path(path)
    records = []
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read the training log ({exc})") from None
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}:{i}: not a JSON line ({exc})") from None
    return records


def plot_learning_curve(
    log: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Draw best and batch-mean reward fractions against simulations; write ``out`` (PNG).

    Parameters
    ----------
    log : the run's ``log.jsonl``.
    out : the image file to write.

    Raises
    ------
    ValueError
        If the log holds no batch records (no optimisation stage ran).
    """
    batches = [r for r in read_log(log) if r.get("event") == "batch"]
    if not batches:
        raise ValueError(f"{log}: no optimisation batches in the log; nothing to plot")
    sims = np.array([r["simulations"] for r in batches], dtype=float)
    best = np.array([r["best_reward"] / r["max_reward"] for r in batches])
    mean = np.array([r["mean_reward"] / r["max_reward"] for r in batches])
    horizon = np.array([r["horizon"] for r in batches], dtype=float)
    kinds = [r["stage"] for r in batches]
    stage_of = np.array([r.get("stage_index", -1) for r in batches])

    fig = Figure(figsize=(9, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    labelled: set[str] = set()
    for s in np.unique(stage_of):
        idx = np.flatnonzero(stage_of == s)
        kind = kinds[idx[0]]
        colour = _COLOURS.get(kind, "0.5")
        label = None if kind in labelled else kind
        labelled.add(kind)
        # The stage's best so far as a line; every batch's mean as faint dots.
        ax.plot(sims[idx], best[idx], color=colour, lw=1.6, label=label)
        ax.scatter(sims[idx], mean[idx], s=3, color=colour, alpha=0.3, linewidths=0)
    ax.set_xlabel("simulations (candidates x training starts)")
    ax.set_ylabel("R / (|X0| T)   (lines: stage best; dots: batch mean)")
    ax.set_ylim(0.0, 1.02)
    ax.grid(True, alpha=0.3)
    ax2 = ax.twinx()
    ax2.step(sims, horizon, where="post", color="0.35", lw=1.0, label="horizon T")
    ax2.set_ylabel("horizon T [s]")
    ax2.set_ylim(0.0, max(float(horizon.max()) * 1.05, 0.1))
    handles, labels = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(handles + h2, labels + l2, loc="lower right", fontsize=8)
    ax.set_title(title or "Learning curve (paper §5 recipe)")
    fig.tight_layout()
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    from hopper.io import atomic_path

    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=dpi, format=target.suffix.lstrip(".") or "png")
    return target


def plot_ppo_curve(
    records: dict[str, Any] | list[dict[str, Any]], path: str | os.PathLike[str]
) -> Path:
    """PPO's learning curve: mean episode length [s] against simulated training time [s] (PNG).

    ``records`` is PPO's ``training.json`` (:func:`hopper.rl.ppo.save_run`), or one per stage of
    a staged run (:mod:`hopper.rl.run`), drawn one after the other: their ``curve`` rows hold
    ``simulated_s`` and ``mean_episode_s``.
    """
    from hopper.viz.strobe import save_figure

    stages = [records] if isinstance(records, dict) else list(records)
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    offset, top = 0.0, 0.0
    for k, record in enumerate(stages, start=1):
        curve = record.get("curve") or []
        x = offset + np.array([r["simulated_s"] for r in curve], dtype=float)
        y = np.array([r["mean_episode_s"] for r in curve], dtype=float)
        horizon = float(record.get("env", {}).get("horizon", 5.0))
        end = offset + float(record.get("simulated_seconds", 0.0))
        color = "tab:blue" if len(stages) == 1 else f"C{(k - 1) % 10}"
        ax.plot(x, y, marker="o" if x.size < 30 else None, ms=3, lw=1.5, color=color,
                label=f"stage {k}" if len(stages) > 1 else None)  # fmt: skip
        ax.hlines(horizon, offset, end, color="0.4", lw=0.8, ls="--",
                  label=f"horizon T = {horizon:g} s")  # fmt: skip
        if k > 1:
            ax.axvline(offset, color="0.75", lw=0.8)
        offset, top = end, max(top, horizon)
    ax.set_xlabel("simulated training time [s] (all episodes, up to the falls)")
    ax.set_ylabel("mean episode length [s] (last 100 episodes)")
    ax.set_ylim(0.0, top * 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    episodes = sum(int(r.get("episodes") or 0) for r in stages)
    what = f"{len(stages)} stages, " if len(stages) > 1 else ""
    ax.set_title(
        f"PPO learning curve (seed {stages[-1].get('seed')}, {what}{episodes} episodes, "
        f"{offset:.0f} simulated s)",
        fontsize="medium",
    )
    return save_figure(fig, path)
