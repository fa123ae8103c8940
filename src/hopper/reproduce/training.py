"""The training step of a reproduction: PPO, the paper's recipe or CMA-ES into ``trained.npz``.

Each method runs ``hopper train``'s own code in ``train/`` with the budget's configuration file
and overrides (:attr:`hopper.reproduce.budgets.Budget.configs`), continuing an interrupted run
of the same configuration from its checkpoint: ``ppo`` through :func:`hopper.rl.run.run_ppo`
(its policy exported as a sampled-and-held MLP controller, every stage of a staged
configuration in turn), ``paper`` and ``cma-es`` through :class:`hopper.train.Trainer`.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from hopper.io import read_json
from hopper.reproduce.budgets import TRAINED, ReproduceSettings, config_path
from hopper.reproduce.steps import Context, Named

__all__ = [
    "integrator_overrides",
    "network_train_config",
    "ppo_run_config",
    "ppo_settings",
    "step_train",
    "training_of",
]


def integrator_overrides(settings: ReproduceSettings) -> tuple[str, ...]:
    """The ``hopper train --set`` overrides that give the training the settings' integrator:
    ``objective.integrator`` (PPO: ``ppo.integrator``, the episodes) and the tolerances given;
    under RK4 the configuration's own steps (its records as before the integrator was a
    setting).  A PPO recipe's checkpoint selection keeps the recipe's own measures
    (``select.integrator``, ``select.dt``): part of how the recipe trains, like its episodes'
    ``sim_dt``, it is not one of the reproduction's measurements."""
    from hopper.config import toml_value

    kw = {"integrator": settings.integrator, **settings.simulate_options}
    section = "ppo" if settings.method == "ppo" else "objective"
    return tuple(
        f"{section}.{k}={toml_value(kw[k])}" for k in ("integrator", "rtol", "atol") if k in kw
    )


def train_overrides(settings: ReproduceSettings) -> tuple[str, ...]:
    """Every ``--set`` of the training: the budget's, then the integrator's."""
    _, overrides = settings.plan.configs[settings.method]
    return (*overrides, *integrator_overrides(settings))


def network_train_config(settings: ReproduceSettings) -> Any:
    """The :class:`hopper.config.TrainConfig` of a network method under the settings' budget
    (and integrator: :func:`integrator_overrides`, applied after the budget's overrides)."""
    from hopper.config import load_config

    file, _ = settings.plan.configs[settings.method]
    return load_config(
        config_path(file),
        train_overrides(settings),
        **{"run.seed": settings.seed, "run.workers": settings.workers},
    )


def ppo_run_config(settings: ReproduceSettings) -> Any:
    """The :class:`hopper.rl.run.PPORunConfig` of the budget's PPO configuration, with the
    settings' seed and integrator; ``workers`` sets the simulator's threads (no result
    changes: the batches give the same bits on any thread count)."""
    from hopper.config import apply_overrides, read_toml, toml_value
    from hopper.rl.run import ppo_config_from_dict

    file, _ = settings.plan.configs["ppo"]
    data = read_toml(config_path(file))
    top = {"run.seed": settings.seed, "ppo.threads": settings.workers}
    data = apply_overrides(data, [f"{k}={toml_value(v)}" for k, v in top.items()])
    return ppo_config_from_dict(apply_overrides(data, train_overrides(settings)))


def ppo_settings(settings: ReproduceSettings) -> Any:
    """The :class:`hopper.rl.ppo.PPOSettings` of the PPO configuration's last stage."""
    return ppo_run_config(settings).stage_settings()[-1]


def _train_config(ctx: Context) -> dict[str, Any]:
    s = ctx.settings
    if s.method == "ppo":
        cfg = ppo_run_config(s).to_dict()
        # Execution keys change no result: leave them out of the hash.
        for key in ("threads", "torch_threads"):
            cfg["ppo"].pop(key, None)
        cfg["run"] = {"seed": cfg["run"]["seed"]}
        return {"method": "ppo", "train_config": cfg}
    cfg = network_train_config(s).to_dict()
    # Execution keys change no result: leave them out of the hash.
    cfg["run"] = {k: v for k, v in cfg["run"].items() if k == "seed"}
    return {"method": s.method, "train_config": cfg}


def step_train(ctx: Context) -> dict[str, Any]:
    s = ctx.settings
    outputs = ["trained.npz", "trained.json"]
    outputs += (
        ["train/policy.zip", "train/training.json"] if s.method == "ppo" else ["train/report.json"]
    )
    fn = (lambda: _train_ppo(ctx)) if s.method == "ppo" else (lambda: _train_network(ctx))
    total = (
        sum(st.env_steps for st in ppo_run_config(s).stage_settings())
        if s.method == "ppo"
        else None
    )
    return ctx.runner.run(
        "train",
        f"train ({s.method}, budget {s.budget}, seed {s.seed})",
        _train_config(ctx),
        outputs,
        fn,
        total=total,
        unit="step",
    )


def _fresh_dir(path: Path) -> None:
    # The step's own sub-directory only: an earlier run's files must not mix with this one's.
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)


def _train_ppo(ctx: Context) -> dict[str, Any]:
    from hopper.rl.run import has_checkpoint, ppo_config_from_record, run_ppo, training_totals
    from hopper.weights import load_any_weights, save_weights

    cfg = ppo_run_config(ctx.settings)
    run_dir = ctx.out / "train"
    resume = False
    if has_checkpoint(run_dir):
        # An interrupted run of the same configuration continues from its checkpoint (the stage
        # it was in); anything else starts afresh.
        try:
            saved = ppo_config_from_record(read_json(run_dir / "config.json")["config"])
            resume = not cfg.changed_keys(saved)
        except (ValueError, KeyError, TypeError, OSError):
            resume = False
    if not resume:
        _fresh_dir(run_dir)
    done = {"steps": 0, "stage": 0, "before": 0}

    def on_row(stage: int, row: dict[str, float]) -> None:
        if stage != done["stage"]:
            done["before"], done["stage"] = done["steps"], stage
        steps = done["before"] + int(row["env_steps"])
        ctx.runner.advance(steps - done["steps"])
        done["steps"] = steps

    report = run_ppo(cfg, run_dir, resume=resume, on_row=on_row)
    total = training_totals(report["training"])
    w, spec, meta = load_any_weights(run_dir / "best.npz")
    info = {
        "method": "ppo",
        "algorithm": report["training"]["algorithm"],
        "simulations": int(total["episodes"]),
        "simulations_note": "episodes (one simulation from one start each)",
        "simulated_seconds": total["simulated_seconds"],
        "env_steps": int(total["env_steps"]),
        "wall_s": total["wall_s"],
        "seed": ctx.settings.seed,
        "config": cfg.to_dict(),
    }
    save_weights(
        ctx.out / "trained.npz",
        w,
        spec,
        model=ctx.model.to_dict(),
        extra={
            **({"selection": meta["selection"]} if "selection" in meta else {}),
            "training": info,
            "source": "hopper reproduce --method ppo",
        },
    )
    return info


def _train_network(ctx: Context) -> dict[str, Any]:
    from hopper.config import TrainConfig, diff_keys
    from hopper.train import CheckpointError, Trainer
    from hopper.weights import load_weights, save_weights

    cfg = network_train_config(ctx.settings)
    run_dir = ctx.out / "train"
    resume = False
    if (run_dir / "checkpoint" / "latest.json").exists():
        # An interrupted run of the same configuration continues from its checkpoint (with the
        # same result as an uninterrupted one); anything else starts afresh.
        try:
            saved = TrainConfig.from_record(read_json(run_dir / "config.json")["config"])
            resume = not diff_keys(cfg, saved, ignore=TrainConfig.EXECUTION_KEYS)
        except (ValueError, KeyError, TypeError):
            resume = False
    if not resume:
        _fresh_dir(run_dir)
    try:
        result = Trainer(cfg, run_dir, progress=ctx.train_progress).run(resume=resume)
    except CheckpointError:
        if not resume:
            raise
        # A damaged checkpoint (a killed copy, a full disk): the run starts afresh.
        _fresh_dir(run_dir)
        result = Trainer(cfg, run_dir, progress=ctx.train_progress).run(resume=False)
    tr = result.report["training"]
    w, spec, meta = load_weights(run_dir / "learned.npz")
    info = {
        "method": ctx.settings.method,
        "algorithm": "paper §5 recipe"
        if ctx.settings.method == "paper"
        else "CMA-ES (diagonal) under the paper's schedule",
        "simulations": tr["simulations"],
        "simulations_note": "candidates x training starts",
        "simulated_seconds": None,
        "wall_s": tr["wall_seconds"],
        "seed": ctx.settings.seed,
        "budget_exhausted": tr.get("budget_exhausted"),
    }
    save_weights(
        ctx.out / "trained.npz",
        w,
        spec,
        model=meta.get("model"),
        extra={
            "training": {**meta.get("training", {}), **info},
            "source": f"hopper reproduce --method {ctx.settings.method}",
        },
    )
    return info


def training_of(nc: Named, train_info: dict[str, Any]) -> dict[str, Any]:
    """Simulations, simulated seconds and wall time of a controller's training (if known)."""
    if nc.label == TRAINED:
        return train_info
    if nc.file is None:
        return {"algorithm": "Raibert's equations (paper §5.1); no training"}
    from hopper.weights import load_any_weights

    _, _, meta = load_any_weights(nc.file)
    tr = meta.get("training") or {}
    method = tr.get("method")
    if method is None and "config" in tr:
        # A `hopper train` configuration; files written before population methods existed
        # have no schedule.method, and ran the paper's recipe.
        method = (tr["config"].get("schedule") or {}).get("method", "paper")
    names = {
        "paper": "paper §5 recipe",
        "cma-es": "CMA-ES (diagonal) under the paper's schedule",
        "ppo": "PPO (stable-baselines3)",
    }
    return {
        "algorithm": tr.get("algorithm") or names.get(str(method), method) or "not recorded",
        "simulations": tr.get("simulations"),
        "simulated_seconds": tr.get("simulated_seconds"),
        "wall_s": tr.get("wall_s", tr.get("wall_seconds")),
        "seed": tr.get("seed"),
    }
