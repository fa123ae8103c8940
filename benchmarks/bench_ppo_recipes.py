"""Two PPO recipes side by side at equal wall time: validation ROS against wall time and
against simulated seconds, over several training seeds.

The recipes are those of the upright network (issue "learn in minutes"):

* ``reference``: how the upright network inside ``learned`` was trained: ``configs/ppo.toml``
  (60,000 simulated s of 10 s episodes from the behaviour clone of Raibert's equations), then
  ``configs/ppo_upright_20s.toml`` (40,000 s of 20 s episodes at learning rate 1e-4, from the
  first stage's policy); RK4 at 2e-4 s, one simulator thread;
* ``fast``: ``configs/ppo_fast.toml`` (the same two stages with 60,000 + 20,000 s, RK4 at
  5e-4 s, the simulator on both cores).

Each (recipe, seed) trains in this process, one after the other, until its budget is spent or
``--wall`` seconds of training wall time have passed.  Every ``--every`` seconds of wall time the
deterministic policy is exported (a snapshot, with its wall time and simulated seconds); after
all runs, every snapshot is measured on the validation drops of ``[select]`` (400 drops of the
paper's distribution, seed 777, never the frozen set: upright at 20 s, RK4 at 5e-4 s) and the
last snapshot of each run on the first ``--frozen`` frozen starts.  Measuring after training
keeps the evaluation's cost out of the wall-time axis.  The weights at a given simulated time are
bit-reproducible for a seed; which rollout a snapshot falls on depends on the machine's speed.

    python benchmarks/bench_ppo_recipes.py --wall 360 --seeds 0,1,2 --out DIR

Writes ``DIR/ppo_recipes.json`` (every snapshot) and ``DIR/ppo_recipes.png`` (median and range
over the seeds against wall time and against simulated seconds).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from hopper.rl.ppo import PPOSettings, export_controller, train_ppo
from hopper.rl.run import ppo_config_from_dict

ROOT = Path(__file__).resolve().parents[1]


def _config(name: str):  # type: ignore[no-untyped-def]
    with open(ROOT / "configs" / name, "rb") as fh:
        return ppo_config_from_dict(tomllib.load(fh))


def recipe_stages(recipe: str, seed: int, previous: Any) -> list[PPOSettings]:
    """The stages of ``recipe`` for ``seed``; stage k > 1 warm-starts from ``previous(k - 1)``."""
    if recipe == "reference":
        first = _config("ppo.toml").ppo.replace(seed=seed)
        second = _config("ppo_upright_20s.toml").ppo.replace(seed=seed, warm_start=previous(1))
        return [first, second]
    if recipe == "fast":
        cfg = _config("ppo_fast.toml")
        return [s.replace(seed=seed) for s in cfg.stage_settings(previous)]
    raise ValueError(f"recipe={recipe!r} must be one of reference, fast")


class WallBudgetSpentError(Exception):
    """Raised from the rollout hook when the run's wall time is spent."""


class _Snapshots:
    """The rollout hook of one run: a snapshot every ``every`` s of wall time, and the stop."""

    def __init__(self, wall: float, every: float) -> None:
        self.t0 = time.perf_counter()
        self.wall = wall
        self.every = every
        self.next_at = every
        self.stage = 1
        self.sim_before = 0.0
        self.snapshots: list[dict[str, Any]] = []

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def take(self, model: Any, record: dict[str, Any], sim: float, **extra: Any) -> None:
        self.snapshots.append(
            {"stage": self.stage, "wall_s": self.elapsed(), "simulated_s": sim,
             "controller": export_controller(model, record), **extra}
        )  # fmt: skip

    def __call__(self, model: Any, record: dict[str, Any]) -> None:
        elapsed = self.elapsed()
        if elapsed >= self.next_at or elapsed >= self.wall:
            self.take(model, record, self.sim_before + float(record["curve"][-1]["simulated_s"]))
            while self.next_at <= elapsed:
                self.next_at += self.every
        if elapsed >= self.wall:
            raise WallBudgetSpentError


def train_with_snapshots(
    recipe: str, seed: int, wall: float, every: float, work: Path
) -> list[dict[str, Any]]:
    """Train ``recipe`` for ``seed`` and return its snapshots (controller, wall, simulated s)."""
    hook = _Snapshots(wall, every)

    def previous(k: int) -> str:
        return str(work / f"{recipe}_seed{seed}_stage{k}.zip")

    for k, settings in enumerate(recipe_stages(recipe, seed, previous), start=1):
        hook.stage = k
        try:
            model, record = train_ppo(settings, on_rollout=hook)
        except WallBudgetSpentError:
            break
        model.save(previous(k))
        hook.sim_before += float(record["simulated_seconds"])
        hook.take(model, record, hook.sim_before, stage_end=True)
    return hook.snapshots


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wall", type=float, default=360.0, help="training wall time per run [s]")
    ap.add_argument("--every", type=float, default=30.0, help="snapshot interval [s of wall]")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--recipes", default="reference,fast")
    ap.add_argument("--frozen", type=int, default=1000, help="frozen starts for the last snapshot")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    from hopper.analysis.ros import evaluate_controller
    from hopper.evalset import first_frozen_starts
    from hopper.initial_conditions import sample_starts
    from hopper.params import ModelParams

    args.out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in args.seeds.split(",")]
    recipes = args.recipes.split(",")
    runs: dict[str, dict[int, list[dict[str, Any]]]] = {r: {} for r in recipes}
    for recipe in recipes:
        for seed in seeds:
            t = time.perf_counter()
            runs[recipe][seed] = train_with_snapshots(recipe, seed, args.wall, args.every, args.out)
            print(f"{recipe} seed {seed}: {len(runs[recipe][seed])} snapshots, "
                  f"{time.perf_counter() - t:.0f} s", flush=True)  # fmt: skip
    select = _config("ppo_fast.toml").select
    _, _, val = sample_starts(select.n, np.random.default_rng(select.seed), ModelParams())
    frozen = first_frozen_starts(args.frozen) if args.frozen else None
    rows: list[dict[str, Any]] = []
    for recipe in recipes:
        for seed in seeds:
            snaps = runs[recipe][seed]
            for i, snap in enumerate(snaps):
                ev = evaluate_controller(
                    snap["controller"], val, dt=select.dt, horizons=(select.horizon,),
                    threads=0, criterion=select.success,
                )  # fmt: skip
                row = {k: v for k, v in snap.items() if k != "controller"}
                ros = float(ev.criterion_summary(select.success)["ros"])
                row.update(recipe=recipe, seed=seed, validation_ros=ros)
                if frozen is not None and i == len(snaps) - 1:
                    fz = evaluate_controller(
                        snap["controller"], frozen.states, dt=5e-4, horizons=(5.0, 20.0), threads=0,
                        criterion="upright",
                    )  # fmt: skip
                    row["frozen"] = {
                        "n": args.frozen,
                        **{
                            f"{c}@{T:g}s": fz.criterion_summary(c, T)["ros"]
                            for c in ("com", "clear", "upright")
                            for T in (5.0, 20.0)
                        },
                    }
                rows.append(row)
                print(json.dumps(row), flush=True)
    result = {
        "benchmark": "bench_ppo_recipes",
        "wall_per_run_s": args.wall,
        "snapshot_every_s": args.every,
        "seeds": seeds,
        "validation": dataclasses.asdict(select),
        "snapshots": rows,
    }
    (args.out / "ppo_recipes.json").write_text(json.dumps(result, indent=1))
    plot(result, args.out / "ppo_recipes.png")


def plot(result: dict[str, Any], path: Path) -> None:
    """Median and range over seeds of the validation ROS, against wall time and simulated s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    rows = result["snapshots"]
    for recipe, colour in (("reference", "tab:blue"), ("fast", "tab:orange")):
        mine = [r for r in rows if r["recipe"] == recipe]
        if not mine:
            continue
        for ax, key, scale in ((axes[0], "wall_s", 60.0), (axes[1], "simulated_s", 1000.0)):
            top = max(r[key] for r in mine)
            grid = np.linspace(0.0, top, 60)
            curves = []
            for seed in result["seeds"]:
                own = sorted((r[key], r["validation_ros"]) for r in mine if r["seed"] == seed)
                if not own:
                    continue
                xs, ys = zip(*own, strict=True)
                # The best snapshot so far (what [select] would keep) at each point of the axis.
                best = np.maximum.accumulate(np.array(ys))
                idx = np.searchsorted(np.array(xs), grid, side="right") - 1
                curves.append(np.where(idx >= 0, best[np.maximum(idx, 0)], np.nan))
            c = np.array(curves) * 100.0
            # From the first snapshot of any seed on.
            ok = np.isfinite(c).any(axis=0)
            c, x = c[:, ok], grid[ok] / scale
            ax.plot(x, np.nanmedian(c, axis=0), color=colour, label=recipe)
            ax.fill_between(x, np.nanmin(c, axis=0), np.nanmax(c, axis=0), color=colour, alpha=0.2)
    axes[0].set_xlabel("training wall time [min]")
    axes[1].set_xlabel("simulated seconds [thousands]")
    axes[0].set_ylabel("best validation upright@20s so far [%]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"PPO recipes: median and range over seeds {result['seeds']}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def replot(path: Path) -> None:
    """Redraw ``ppo_recipes.png`` beside a ``ppo_recipes.json`` written by :func:`main`."""
    plot(json.loads(path.read_text()), path.with_suffix(".png"))


if __name__ == "__main__":
    main()
