"""The whole reproduction in one call: train, measure, map, draw, report (``hopper reproduce``).

Starting from Raibert's equations and nothing else, :func:`reproduce` trains a controller with
one method, measures it beside Raibert's controller (paper §5.1) and the controller shipped with
the package (``learned``) on the frozen evaluation set (metric.md §1-§3), draws the map of
Figure 3 (metric.md §4), a Figure 2 strobe of a hard recovery and an animation (metric.md §5),
the learning curve, and writes ``report.md`` and ``report.json`` with the commands that redo
each piece.

Methods (``method``):

* ``ppo``: PPO on the Gymnasium environment (:mod:`hopper.rl.run`, the budget's configuration:
  for ``default``, ``configs/ppo_fast.toml``, the two-stage upright recipe from a behaviour
  clone of Raibert's equations), exported into the kernel as a sampled-and-held MLP controller
  (:class:`hopper.controllers.MlpController`);
* ``paper``: the paper's recipe (§5: pretraining, line search and simplex over a slowly
  expanding horizon), ``configs/paper.toml``;
* ``cma-es``: diagonal CMA-ES under the same schedule, ``configs/cmaes.toml``.

Budgets (:data:`BUDGETS`, the files ``configs/reproduce/<name>.toml``): ``smoke`` (seconds: a
tiny training, 50 evaluation starts, a coarse map), ``default`` (``make run``) and ``paper`` (the
configurations' own full budgets, evaluation at the reference step).

Layout of the output directory ``DIR``::

    trained.npz, trained.json   the trained controller (hopper.weights format)
    train/                      the training run: a `hopper train` run directory
    evaluation/<label>.npz      per-start outcomes of each controller; evaluation/ also holds
                                results.npz, config.json, summary.json as `hopper evaluate`
    maps/<label>/map.npz        the map of each controller; maps/map.npz the comparison
    strobe/<label>.npz          the recorded trajectories of the hard recovery
    *.png, recovery.gif         the pictures
    report.md, report.json      the report
    steps/<step>.json           what each step computed, with the hash of its configuration

Each step writes its outputs atomically and then its ``steps/<step>.json``; a step whose record
holds the same configuration hash and whose outputs exist is skipped, so an interrupted run
continues where it stopped and a finished one costs nothing to repeat.  A step's configuration
includes the hashes of the files it reads, so changing an earlier step redoes the later ones.
Settings that do not change a result (``workers``) are not part of any hash.

The package follows the data flow: :mod:`~hopper.reproduce.budgets` (what to do),
:mod:`~hopper.reproduce.training` (``trained.npz``), :mod:`~hopper.reproduce.steps`
(evaluations, maps, strobe, pictures), :mod:`~hopper.reproduce.report` (the report), with
:mod:`~hopper.reproduce.evaluations` for the evaluation files and :class:`hopper.runner.StepRunner`
for the resumable steps.

The library prints nothing; progress goes to an optional :class:`hopper.runner.Progress`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hopper.analysis.ros import Evaluation
from hopper.io import read_json
from hopper.params import preset
from hopper.reproduce.budgets import (
    BUDGETS,
    LABELS,
    LEARNED,
    METHODS,
    PRESET,
    RAIBERT,
    TRAINED,
    Budget,
    ReproduceSettings,
    config_path,
)
from hopper.reproduce.evaluations import load_evaluation, save_evaluation
from hopper.reproduce.report import step_report
from hopper.reproduce.steps import (
    RECOVERY_RULES,
    Context,
    controllers,
    eval_starts,
    hard_recovery_start,
    step_dt_check,
    step_evaluate,
    step_map,
    step_pictures,
    step_strobe,
)
from hopper.reproduce.training import network_train_config, ppo_run_config, ppo_settings, step_train
from hopper.runner import Progress, StepRunner

__all__ = [
    "BUDGETS",
    "LABELS",
    "LEARNED",
    "METHODS",
    "PRESET",
    "RAIBERT",
    "RECOVERY_RULES",
    "TRAINED",
    "Budget",
    "Progress",
    "ReproduceSettings",
    "config_path",
    "hard_recovery_start",
    "load_evaluation",
    "network_train_config",
    "ppo_run_config",
    "ppo_settings",
    "reproduce",
    "save_evaluation",
    "wall_time",
]


def reproduce(
    settings: ReproduceSettings,
    out: str | os.PathLike[str],
    *,
    progress: Progress | None = None,
    train_progress: bool = False,
) -> dict[str, Any]:
    """Run (or continue) the whole reproduction in ``out``; returns the report (``report.json``).

    Parameters
    ----------
    settings : method, budget, seed, evaluation starts, workers.
    out : the output directory (created if needed).
    progress : where to report progress (default: nowhere).
    train_progress : let ``hopper train`` draw its own progress bars (network methods).

    Raises
    ------
    ImportError
        For ``method="ppo"`` without the ``rl`` extra.
    ValueError
        If a configuration file is missing or invalid.
    """
    if settings.method == "ppo":
        from hopper.rl.ppo import require_rl

        require_rl()
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    ctx = Context(
        settings=settings,
        plan=settings.plan,
        out=d,
        runner=StepRunner(d, progress),
        model=preset(PRESET),
        train_progress=train_progress,
    )
    train = step_train(ctx)
    named = controllers(ctx)
    by_label = {nc.label: nc for nc in named}
    starts = eval_starts(ctx)
    evals: dict[str, Evaluation] = {}
    deps: dict[str, str] = {"train": train["key"]}
    for nc in named:
        rec = step_evaluate(ctx, nc, starts)
        deps[rec["step"]] = rec["key"]
        evals[nc.label] = load_evaluation(d / "evaluation" / f"{nc.label}.npz")
    for nc in named:
        rec = step_dt_check(ctx, nc, starts)
        deps[rec["step"]] = rec["key"]
    for label in (TRAINED, RAIBERT):
        rec = step_map(ctx, by_label[label])
        deps[rec["step"]] = rec["key"]
    strobe = step_strobe(ctx, by_label, starts, evals)
    deps["strobe"] = strobe["key"]
    pictures = step_pictures(ctx, by_label, deps)
    deps["pictures"] = pictures["key"]
    step_report(ctx, named, starts, deps, strobe["info"], train["info"])
    return read_json(d / "report.json")  # type: ignore[no-any-return]


def wall_time(report: dict[str, Any]) -> float:
    """Seconds the steps took when they were computed (whichever run computed them)."""
    return float(sum(v["wall_s"] for v in report.get("steps", {}).values()))
