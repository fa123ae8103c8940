"""The whole reproduction in one call: train, measure, map, draw, report (``hopper reproduce``).

Starting from Raibert's equations and nothing else, :func:`reproduce` trains a controller with
one method, measures it beside Raibert's controller (paper §5.1) and the controller shipped with
the package (``learned``) on the frozen evaluation set (metric.md §1-§3), draws the map of
Figure 3 (metric.md §4), a Figure 2 strobe of a hard recovery and an animation (metric.md §5),
the learning curve, and writes ``report.md`` and ``report.json`` with the commands that redo
each piece.

Methods (``method``):

* ``ppo``: PPO on the Gymnasium environment (:mod:`hopper.rl.ppo`) within a budget of simulated
  seconds, exported into the kernel as a sampled-and-held MLP controller
  (:class:`hopper.controllers.MlpController`);
* ``paper``: the paper's recipe (§5: pretraining, line search and simplex over a slowly
  expanding horizon), ``configs/paper.toml``;
* ``cma-es``: diagonal CMA-ES under the same schedule, ``configs/cmaes.toml``.

Budgets (:data:`BUDGETS`): ``smoke`` (seconds: a tiny training, 50 evaluation starts, a coarse
map), ``default`` (about 20 minutes on a 2-core machine) and ``paper`` (the configurations' own
full budgets, evaluation at the reference step).

Layout of the output directory ``DIR``::

    trained.npz, trained.json   the trained controller (hopper.weights format)
    train/                      the training run (PPO: policy.zip, training.json; network
                                methods: a `hopper train` run directory)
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

The library prints nothing; progress goes to an optional :class:`Progress`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hopper.analysis.pages import StartSet
from hopper.analysis.ros import (
    CRITERION_TEXT,
    Evaluation,
    evaluate_controller,
    json_ready,
    states_sha256,
)
from hopper.controllers import Controller, RaibertController
from hopper.integrate import CRITERIA
from hopper.io import (
    file_sha256,
    provenance,
    read_json,
    read_npz,
    report_path,
    to_json,
    write_json,
    write_npz,
)
from hopper.params import ModelParams, preset

__all__ = [
    "BUDGETS",
    "METHODS",
    "Budget",
    "Progress",
    "ReproduceSettings",
    "reproduce",
]

#: Training methods, by name.
METHODS = ("ppo", "paper", "cma-es")
#: Labels of the three controllers in every table and file name.
TRAINED, RAIBERT, LEARNED = "trained", "raibert", "learned"
LABELS = (TRAINED, RAIBERT, LEARNED)
#: The plant of the frozen evaluation set's stored states (model.md §4).
PRESET = "tedrake"

_REPO_ROOT = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- budgets


@dataclass(frozen=True)
class Budget:
    """How much each step of a reproduction does.

    Attributes
    ----------
    name : ``smoke``, ``default`` or ``paper``.
    ppo_sim_seconds : PPO's training budget [simulated s].
    ppo_horizon : PPO's episode length in training [s] (truncation).
    ppo_gamma : PPO's discount per control step.
    ppo_tiny : PPO with tiny rollouts (:meth:`hopper.rl.ppo.PPOSettings.smoke`), for tests.
    configs : per network method, the configuration file (relative to the repository) and the
        ``--set`` overrides of ``hopper train``.
    n_eval : evaluation starts, the first ``n_eval`` of the frozen set (None: all 10,000).
    horizons : T [s] of the evaluation; the first is the headline (metric.md §2).
    eval_dt : RK4 step of the evaluations, strobes and animation [s].
    dt_check_n : starts (the first ones) re-simulated at ``eval_dt / 2`` to the headline
        horizon, for the fraction of outcomes that flip (metric.md §3).
    map_grid : ``(n_body, n_hip)`` cells of the map (metric.md §4).
    map_dt : RK4 step of the maps [s].
    strobe_duration, strobe_interval : length of the strobe [s] and time between robots [s].
    animation_duration, animation_fps : length [s] and frame rate of the GIF (real time).
    """

    name: str
    ppo_sim_seconds: float
    ppo_tiny: bool
    ppo_horizon: float
    ppo_gamma: float
    configs: dict[str, tuple[str, tuple[str, ...]]]
    n_eval: int | None
    horizons: tuple[float, ...]
    eval_dt: float
    dt_check_n: int
    map_grid: tuple[int, int]
    map_dt: float
    strobe_duration: float
    strobe_interval: float
    animation_duration: float
    animation_fps: int

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["configs"] = {k: {"file": f, "set": list(s)} for k, (f, s) in self.configs.items()}
        return json_ready(d)  # type: ignore[no-any-return]


# PPO trained on episodes of 20 s with a discount of 0.998 per 10 ms step (a time constant of
# 5 s) balances for the long run: with the paper's T = 5 s episodes and 0.99 (1 s) the policy
# catches more drops but its ROS@20s falls to about 40% (measured, see the README).
PPO_HORIZON = 20.0
PPO_GAMMA = 0.998

# The network methods' final evaluation inside `hopper train` is not the reproduction's (which
# measures every controller on the same starts afterwards), so it is kept small.
_TRAIN_EVAL = ("eval.n=500", "eval.dt=5e-4")

BUDGETS: dict[str, Budget] = {
    "smoke": Budget(
        name="smoke",
        ppo_sim_seconds=2.56,  # two rollouts of 4 hoppers x 32 steps of 10 ms
        ppo_tiny=True,
        ppo_horizon=5.0,
        ppo_gamma=0.99,
        configs={
            "paper": ("configs/smoke.toml", ()),
            "cma-es": (
                "configs/smoke.toml",
                ('schedule.method="cma-es"', "cmaes.max_simulations=168"),
            ),
        },
        n_eval=50,
        horizons=(5.0, 10.0, 20.0),
        eval_dt=5e-4,
        dt_check_n=20,
        map_grid=(12, 6),
        map_dt=5e-4,
        strobe_duration=1.0,
        strobe_interval=0.1,
        animation_duration=0.5,
        animation_fps=10,
    ),
    # About 15 minutes on a quiet 2-core machine.  Evaluation at dt = 5e-4 s: five times faster
    # than the reference 1e-4, which is what makes 10,000 starts to 20 s fit; the dt/2 check on
    # the first 1,000 starts measures what it costs in accuracy.
    # Measured (`/usr/bin/time hopper reproduce`, seed 0, quiet machine): 922.75 s in all, PPO
    # training of 30,000 simulated s 500 s, evaluations 146 + 20 + 159 s, dt/2 checks 14 s,
    # maps 60 + 15 s, pictures 6 s; trained ROS@5s 86.91%, ROS@20s 86.68%.  With 10,000
    # simulated s it took 621 s but the controller kept only 50.55% to 20 s (87.36% at 5 s).
    "default": Budget(
        name="default",
        ppo_sim_seconds=30_000.0,
        ppo_tiny=False,
        ppo_horizon=PPO_HORIZON,
        ppo_gamma=PPO_GAMMA,
        configs={
            # 5 expanding horizons (0.5 : 1 : 4.5 s) of 4 lines each, no loose simplex, then
            # the strict simplex at 5 s for its initial 303 vertices plus about 75 iterations:
            # about 51,000 simulations.
            "paper": (
                "configs/paper.toml",
                (
                    "schedule.horizon_step=1.0",
                    "line_search.max_simulations=4200",
                    "simplex_loose.enabled=false",
                    "simplex_strict.max_simulations=30300",
                    *_TRAIN_EVAL,
                ),
            ),
            # 4 generations of 21 x 50 per stage, 19 stages: 79,800 simulations.
            "cma-es": ("configs/cmaes.toml", ("cmaes.max_simulations=4200", *_TRAIN_EVAL)),
        },
        n_eval=None,
        horizons=(5.0, 10.0, 20.0),
        eval_dt=5e-4,
        dt_check_n=1000,
        map_grid=(180, 90),
        map_dt=5e-4,
        strobe_duration=2.0,
        strobe_interval=0.1,
        animation_duration=5.0,
        animation_fps=20,
    ),
    # The configurations' own budgets (about 480,000 simulations each), PPO for about the same
    # wall time as configs/paper.toml's measured run (66 min), evaluation at the reference step.
    "paper": Budget(
        name="paper",
        ppo_sim_seconds=100_000.0,
        ppo_tiny=False,
        ppo_horizon=PPO_HORIZON,
        ppo_gamma=PPO_GAMMA,
        configs={
            "paper": ("configs/paper.toml", ("eval.n=500",)),
            "cma-es": ("configs/cmaes.toml", ("eval.n=500",)),
        },
        n_eval=None,
        horizons=(5.0, 10.0, 20.0),
        eval_dt=1e-4,
        dt_check_n=2000,
        map_grid=(180, 90),
        map_dt=1e-4,
        strobe_duration=2.0,
        strobe_interval=0.1,
        animation_duration=5.0,
        animation_fps=20,
    ),
}


@dataclass(frozen=True)
class ReproduceSettings:
    """What :func:`reproduce` does.

    Attributes
    ----------
    method : one of :data:`METHODS`.
    budget : one of :data:`BUDGETS`.
    seed : training seed (PPO's starts and network, or ``run.seed`` of ``hopper train``).
    n_eval : evaluation starts (the first ``n_eval`` of the frozen set); None: the budget's.
    workers : simulator threads and training workers (0: every core); changes no result.
    success : criterion of the headline figures, maps and strobe (metric.md §2); every
        table shows all three.
    """

    method: str = "ppo"
    budget: str = "default"
    seed: int = 0
    n_eval: int | None = None
    workers: int = 0
    success: str = "com"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method={self.method!r}; allowed: {', '.join(METHODS)}")
        if self.budget not in BUDGETS:
            raise ValueError(f"budget={self.budget!r}; allowed: {', '.join(BUDGETS)}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed={self.seed!r} must be a non-negative integer")
        if self.n_eval is not None and not (isinstance(self.n_eval, int) and self.n_eval >= 1):
            raise ValueError(f"n_eval={self.n_eval!r} must be a positive number of starts")
        if not (isinstance(self.workers, int) and self.workers >= 0):
            raise ValueError(f"workers={self.workers!r} must be 0 (every core) or a positive count")
        if self.success not in CRITERIA:
            raise ValueError(f"success={self.success!r}; allowed: {', '.join(CRITERIA)}")

    @property
    def plan(self) -> Budget:
        """The budget, with ``n_eval`` applied."""
        b = BUDGETS[self.budget]
        return b if self.n_eval is None else dataclasses.replace(b, n_eval=self.n_eval)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------- progress


class Progress(Protocol):
    """Where a reproduction reports progress (the CLI draws tqdm bars on stderr)."""

    def begin(self, step: str, description: str, total: int | None, unit: str) -> None:
        """A step starts; ``total`` units of work (None: unknown)."""

    def advance(self, n: int) -> None:
        """``n`` more units of the current step are done."""

    def end(self, step: str, *, skipped: bool, seconds: float) -> None:
        """A step has finished (or was skipped: its outputs were up to date)."""


# --------------------------------------------------------------------------- steps


def _key(config: dict[str, Any]) -> str:
    text = json.dumps(json_ready(config), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class _Runner:
    """Runs steps, skipping those whose outputs exist with the same configuration."""

    out: Path
    progress: Progress | None
    log: list[dict[str, Any]] = field(default_factory=list)

    def stamp_path(self, name: str) -> Path:
        return self.out / "steps" / f"{name}.json"

    def run(
        self,
        name: str,
        description: str,
        config: dict[str, Any],
        outputs: Sequence[str],
        fn: Callable[[], dict[str, Any]],
        *,
        total: int | None = None,
        unit: str = "sim",
    ) -> dict[str, Any]:
        """Run ``fn`` (which writes ``outputs``, relative to the directory) unless up to date.

        Returns the step's record: its configuration, key, outputs, the ``info`` that ``fn``
        returned, the wall time and whether this call skipped it.
        """
        key = _key(config)
        stamp = self.stamp_path(name)
        if stamp.exists():
            try:
                old = read_json(stamp)
            except ValueError:
                old = {}
            if old.get("key") == key and all((self.out / o).exists() for o in outputs):
                if self.progress is not None:
                    self.progress.end(name, skipped=True, seconds=0.0)
                rec = {**old, "skipped": True}
                self.log.append(rec)
                return rec
        if self.progress is not None:
            self.progress.begin(name, description, total, unit)
        t0 = time.perf_counter()
        info = fn()
        seconds = time.perf_counter() - t0
        rec = {
            "step": name,
            "key": key,
            "config": json_ready(config),
            "outputs": list(outputs),
            "info": json_ready(info),
            "wall_s": seconds,
            "provenance": provenance(),
        }
        write_json(stamp, rec)
        if self.progress is not None:
            self.progress.end(name, skipped=False, seconds=seconds)
        rec = {**rec, "skipped": False}
        self.log.append(rec)
        return rec

    def advance(self, n: int) -> None:
        if self.progress is not None:
            self.progress.advance(n)


# --------------------------------------------------------------------------- evaluation files


_EVAL_META = (
    "controller", "model", "dt", "horizons", "states_sha256", "confidence", "threads", "criterion"
)  # fmt: skip


def save_evaluation(path: Path, ev: Evaluation) -> Path:
    """Write an :class:`Evaluation` (per-start arrays and its description) as one ``.npz``."""
    meta = {k: getattr(ev, k) for k in _EVAL_META}
    meta["wall_time"] = ev.wall_time
    arrays = ev.arrays()
    arrays["meta"] = np.array(to_json(json_ready(meta), indent=None))
    return write_npz(path, **arrays)


def load_evaluation(path: Path) -> Evaluation:
    """Read an :class:`Evaluation` written by :func:`save_evaluation`."""
    z = read_npz(path)
    meta = json.loads(str(z["meta"][()]))
    half = "success_half" in z
    return Evaluation(
        controller=meta["controller"],
        model=meta["model"],
        dt=float(meta["dt"]),
        horizons=tuple(float(h) for h in meta["horizons"]),
        t_fall=z["t_fall"],
        fell=z["fell"].astype(np.bool_),
        cause=z["cause"],
        min_body_height=z["min_body_height"],
        success=z["success"].astype(np.bool_),
        body_clear=z["body_clear"].astype(np.bool_),
        states_sha256=str(meta["states_sha256"]),
        t_fall_half=z["t_fall_half"] if half else None,
        fell_half=z["fell_half"].astype(np.bool_) if half else None,
        success_half=z["success_half"].astype(np.bool_) if half else None,
        confidence=float(meta["confidence"]),
        threads=int(meta["threads"]),
        wall_time=float(meta["wall_time"]),
        criterion=str(meta.get("criterion", "com")),
        t_clear=z["t_clear"] if "t_clear" in z else None,
        t_upright=z["t_upright"] if "t_upright" in z else None,
        revolutions=z["revolutions"] if "revolutions" in z else None,
    )


# --------------------------------------------------------------------------- the run


@dataclass
class _Context:
    settings: ReproduceSettings
    plan: Budget
    out: Path
    runner: _Runner
    model: ModelParams
    train_progress: bool
    records: dict[str, dict[str, Any]] = field(default_factory=dict)


def config_path(relative: str) -> Path:
    """A configuration file named relative to the repository (or the working directory)."""
    for base in (_REPO_ROOT, Path.cwd()):
        p = base / relative
        if p.is_file():
            return p
    raise ValueError(
        f"{relative}: configuration file not found under {_REPO_ROOT} or {Path.cwd()}; run "
        "from a checkout of the repository"
    )


def network_train_config(settings: ReproduceSettings) -> Any:
    """The :class:`hopper.config.TrainConfig` of a network method under the settings' budget."""
    from hopper.config import load_config

    file, overrides = settings.plan.configs[settings.method]
    return load_config(
        config_path(file),
        overrides,
        **{"run.seed": settings.seed, "run.workers": settings.workers},
    )


def ppo_settings(settings: ReproduceSettings) -> Any:
    """The :class:`hopper.rl.ppo.PPOSettings` of the settings' budget."""
    from hopper.rl.ppo import PPOSettings

    plan = settings.plan
    if plan.ppo_tiny:
        return PPOSettings.smoke(seed=settings.seed, sim_seconds=plan.ppo_sim_seconds)
    return PPOSettings(
        sim_seconds=plan.ppo_sim_seconds,
        seed=settings.seed,
        horizon=plan.ppo_horizon,
        gamma=plan.ppo_gamma,
    )


def _train_config(ctx: _Context) -> dict[str, Any]:
    s = ctx.settings
    if s.method == "ppo":
        return {"method": "ppo", "ppo": ppo_settings(s).to_dict()}
    cfg = network_train_config(s).to_dict()
    # Execution keys change no result: leave them out of the hash.
    cfg["run"] = {k: v for k, v in cfg["run"].items() if k == "seed"}
    return {"method": s.method, "train_config": cfg}


def _step_train(ctx: _Context) -> dict[str, Any]:
    s = ctx.settings
    outputs = ["trained.npz", "trained.json"]
    outputs += (
        ["train/policy.zip", "train/training.json"] if s.method == "ppo" else ["train/report.json"]
    )
    fn = (lambda: _train_ppo(ctx)) if s.method == "ppo" else (lambda: _train_network(ctx))
    total = ppo_settings(s).env_steps if s.method == "ppo" else None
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


def _train_ppo(ctx: _Context) -> dict[str, Any]:
    from hopper.rl.ppo import export_controller, save_run, train_ppo
    from hopper.weights import save_controller

    settings = ppo_settings(ctx.settings)
    done = [0]

    def progress(row: dict[str, float]) -> None:
        steps = int(row["env_steps"])
        ctx.runner.advance(steps - done[0])
        done[0] = steps

    model, record = train_ppo(settings, progress=progress)
    train_dir = ctx.out / "train"
    _fresh_dir(train_dir)
    save_run(train_dir, model, record)
    controller = export_controller(model, record)
    info = {
        "method": "ppo",
        "algorithm": record["algorithm"],
        "simulations": record["episodes"],
        "simulations_note": "episodes (one simulation from one start each)",
        "simulated_seconds": record["simulated_seconds"],
        "env_steps": record["env_steps"],
        "wall_s": record["wall_s"],
        "seed": settings.seed,
        "settings": settings.to_dict(),
    }
    save_controller(
        ctx.out / "trained.npz",
        controller,
        model=ctx.model.to_dict(),
        extra={"training": info, "source": "hopper reproduce --method ppo"},
    )
    return info


def _train_network(ctx: _Context) -> dict[str, Any]:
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
            saved = TrainConfig.from_dict(read_json(run_dir / "config.json")["config"])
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


@dataclass(frozen=True, eq=False)
class _Named:
    label: str
    controller: Controller
    file: Path | None
    description: dict[str, Any]


def _controllers(ctx: _Context) -> list[_Named]:
    from hopper.weights import load_controller, shipped_weights_path

    trained_file = ctx.out / "trained.npz"
    learned_file = shipped_weights_path("learned")
    trained = load_controller(trained_file)
    raibert = RaibertController()
    learned = load_controller(learned_file)
    out = []
    for label, c, f in (
        (TRAINED, trained, trained_file),
        (RAIBERT, raibert, None),
        (LEARNED, learned, learned_file),
    ):
        d = {**c.to_dict(), "label": label}
        if f is not None:
            # Named relative to the output directory (the trained file) or to the package
            # (the shipped one), so that the step hashes and the report do not change when the
            # directory or the source tree is moved.
            d["weights_file"] = report_path(f, ctx.out)
            d["weights_sha256"] = file_sha256(f)
        out.append(_Named(label, c, f, d))
    return out


def _eval_starts(ctx: _Context) -> StartSet:
    from hopper.evalset import load_eval_set

    es = load_eval_set(ctx.model)
    n = es.n if ctx.plan.n_eval is None else min(ctx.plan.n_eval, es.n)
    source: dict[str, Any] = dict(es.describe())
    if n < es.n:
        source.update(subset=f"first {n} of {es.n}", n=n)
    states = np.ascontiguousarray(es.states[:n])
    source["sha256_states"] = states_sha256(states)
    return StartSet(es.body_angle[:n].copy(), es.hip_angle[:n].copy(), states, source)


def _step_evaluate(ctx: _Context, nc: _Named, starts: StartSet) -> dict[str, Any]:
    plan = ctx.plan
    path = f"evaluation/{nc.label}.npz"
    config = {
        "controller": nc.description,
        "starts": starts.source,
        "horizons": list(plan.horizons),
        "dt": plan.eval_dt,
        "model": ctx.model.to_dict(),
        "success": ctx.settings.success,
    }

    def fn() -> dict[str, Any]:
        ev = evaluate_controller(
            nc.controller, starts.states, model=ctx.model, dt=plan.eval_dt,
            horizons=plan.horizons, threads=ctx.settings.workers,
            progress=ctx.runner.advance, criterion=ctx.settings.success,
        )  # fmt: skip
        save_evaluation(ctx.out / path, ev)
        return {"summary": ev.summary(), "wall_s": ev.wall_time}

    return ctx.runner.run(
        f"evaluate-{nc.label}",
        f"evaluate {nc.label} on {starts.states.shape[0]} starts to {max(plan.horizons):g} s",
        config,
        [path],
        fn,
        total=int(starts.states.shape[0]),
    )


def _step_dt_check(ctx: _Context, nc: _Named, starts: StartSet) -> dict[str, Any]:
    plan = ctx.plan
    m = min(plan.dt_check_n, starts.states.shape[0])
    T = plan.horizons[0]
    path = f"evaluation/{nc.label}_dt_half.npz"
    config = {
        "controller": nc.description,
        "starts": starts.source,
        "first": m,
        "horizon": T,
        "dt": plan.eval_dt / 2,
        "model": ctx.model.to_dict(),
        "success": ctx.settings.success,
    }

    def fn() -> dict[str, Any]:
        ev = evaluate_controller(
            nc.controller, starts.states[:m], model=ctx.model, dt=plan.eval_dt / 2,
            horizons=(T,), threads=ctx.settings.workers, progress=ctx.runner.advance,
            criterion=ctx.settings.success,
        )  # fmt: skip
        save_evaluation(ctx.out / path, ev)
        return {"n": m, "horizon": T, "dt": plan.eval_dt / 2, "wall_s": ev.wall_time}

    return ctx.runner.run(
        f"dtcheck-{nc.label}",
        f"dt/2 check of {nc.label} on the first {m} starts to {T:g} s",
        config,
        [path],
        fn,
        total=m,
    )


def _step_map(ctx: _Context, nc: _Named) -> dict[str, Any]:
    from hopper.analysis.maps import compute_map

    plan = ctx.plan
    rel = f"maps/{nc.label}/map.npz"
    config = {
        "controller": nc.description,
        "grid": list(plan.map_grid),
        "dt": plan.map_dt,
        "horizon": plan.horizons[0],
        "model": ctx.model.to_dict(),
        "success": ctx.settings.success,
    }

    def fn() -> dict[str, Any]:
        m = compute_map(
            nc.controller, grid=plan.map_grid, model=ctx.model, dt=plan.map_dt,
            horizon=plan.horizons[0], threads=ctx.settings.workers,
            progress=ctx.runner.advance, labels=(nc.label, None),
            criterion=ctx.settings.success,
        )  # fmt: skip
        m.config["controller"] = {**m.config["controller"], **nc.description}
        m.save(ctx.out / "maps" / nc.label)
        return {"fraction": m.fraction}

    n_cells = plan.map_grid[0] * plan.map_grid[1]
    return ctx.runner.run(
        f"map-{nc.label}",
        f"map of {nc.label}, {plan.map_grid[0]}x{plan.map_grid[1]} cells",
        config,
        [rel, f"maps/{nc.label}/map.json"],
        fn,
        total=n_cells,
        unit="cell",
    )


#: How :func:`hard_recovery_start` chose its start, in the order it tries the rules.
RECOVERY_RULES = ("saved", "saved-at-headline", "trained-success", "longest")


def hard_recovery_start(
    trained: Evaluation, raibert: Evaluation, body_angle: np.ndarray
) -> tuple[int, str]:
    """The start of the strobe: one the trained controller saves and Raibert's does not.

    Among the starts where the trained controller succeeds at the longest horizon and
    Raibert's fails at the headline horizon (rule ``saved``), the one with the largest
    ``|phi|``, the lowest index on a tie.  Falling back, in order: the trained controller
    succeeds at the headline horizon and Raibert's fails (``saved-at-headline``); the trained
    controller succeeds (``trained-success``); and last the start the trained controller kept
    up longest (``longest``).  Returns ``(index, rule)``.
    """
    t_ok_long = trained.success[trained.index(trained.max_horizon)]
    t_ok = trained.success[0]
    r_fail = ~raibert.success[0]
    phi = np.abs(np.asarray(body_angle))
    for rule, mask in zip(RECOVERY_RULES, (t_ok_long & r_fail, t_ok & r_fail, t_ok), strict=False):
        idx = np.flatnonzero(mask)
        if idx.size:
            return int(idx[np.argmax(phi[idx])]), rule
    return int(np.argmax(trained.t_fall)), RECOVERY_RULES[-1]


def _plot_arrays(res: Any) -> tuple[np.ndarray, np.ndarray]:
    """The finite samples of one recorded run, then the state just past the fall (if any)."""
    from hopper.integrate import CAUSE_COM_BELOW_GROUND

    assert res.trajectory is not None and res.times is not None
    x = res.trajectory[0]
    t = res.times
    finite = np.all(np.isfinite(x), axis=1)
    t, x = t[finite], x[finite]
    if bool(res.fell[0]) and int(res.cause[0]) == CAUSE_COM_BELOW_GROUND:
        if float(res.t_fall[0]) > t[-1]:
            t = np.append(t, float(res.t_fall[0]))
            x = np.vstack([x, res.final_state[0][None, :]])
    return t, x


def _step_strobe(
    ctx: _Context, named: dict[str, _Named], starts: StartSet, evals: dict[str, Evaluation]
) -> dict[str, Any]:
    from hopper.initial_conditions import drop_states
    from hopper.integrate import record_every_for, simulate

    plan = ctx.plan
    i, rule = hard_recovery_start(evals[TRAINED], evals[RAIBERT], starts.body_angle)
    phi, alpha = float(starts.body_angle[i]), float(starts.hip_angle[i])
    duration = max(plan.strobe_duration, plan.animation_duration)
    config = {
        "controllers": {k: named[k].description for k in (TRAINED, RAIBERT)},
        "start": {"index": i, "rule": rule, "body_angle": phi, "hip_angle": alpha},
        "dt": plan.eval_dt,
        "duration": duration,
        "model": ctx.model.to_dict(),
    }

    def fn() -> dict[str, Any]:
        x0 = drop_states(phi, alpha, ctx.model)
        every = record_every_for(plan.eval_dt)
        info: dict[str, Any] = {"index": i, "rule": rule, "body_angle": phi, "hip_angle": alpha}
        for label in (TRAINED, RAIBERT):
            res = simulate(
                x0[None, :], named[label].controller, model=ctx.model, dt=plan.eval_dt,
                horizon=duration, record_every=every,
            )  # fmt: skip
            t, x = _plot_arrays(res)
            write_npz(
                ctx.out / "strobe" / f"{label}.npz",
                times=t,
                states=x,
                x0=x0,
                t_fall=np.array(res.t_fall[0]),
                fell=np.array(res.fell[0]),
                dt=np.array(plan.eval_dt),
                body_angle=np.array(phi),
                hip_angle=np.array(alpha),
            )
            info[label] = {"fell": bool(res.fell[0]), "t_fall": float(res.t_fall[0])}
        return info

    return ctx.runner.run(
        "strobe",
        f"hard recovery: start {i} (phi {phi:.3f} rad, phi - theta {alpha:.3f} rad)",
        config,
        [f"strobe/{TRAINED}.npz", f"strobe/{RAIBERT}.npz"],
        fn,
        total=None,
    )


# --------------------------------------------------------------------------- pictures


def plot_ppo_curve(record: dict[str, Any], path: Path) -> Path:
    """PPO's learning curve: mean episode length against simulated training time (PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from hopper.viz.strobe import save_figure

    curve = record.get("curve") or []
    x = np.array([r["simulated_s"] for r in curve], dtype=float)
    y = np.array([r["mean_episode_s"] for r in curve], dtype=float)
    horizon = float(record.get("env", {}).get("horizon", 5.0))
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(x, y, marker="o" if x.size < 30 else None, ms=3, lw=1.5, color="tab:blue")
    ax.axhline(horizon, color="0.4", lw=0.8, ls="--", label=f"horizon T = {horizon:g} s")
    ax.set_xlabel("simulated training time [s] (all episodes, up to the falls)")
    ax.set_ylabel("mean episode length [s] (last 100 episodes)")
    ax.set_ylim(0.0, horizon * 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(
        f"PPO learning curve (seed {record.get('seed')}, {record.get('episodes')} episodes, "
        f"{float(record.get('simulated_seconds', 0.0)):.0f} simulated s)",
        fontsize="medium",
    )
    return save_figure(fig, path)


def _step_pictures(ctx: _Context, named: dict[str, _Named], deps: dict[str, str]) -> dict[str, Any]:
    plan = ctx.plan
    outputs = [
        "map.png",
        "map_tf.png",
        "maps/map.npz",
        "strobe_trained.png",
        "strobe_raibert.png",
        "recovery.gif",
        "learning_curve.png",
        "survival.png",
    ]
    config = {
        "after": deps,
        "strobe": [plan.strobe_duration, plan.strobe_interval],
        "animation": [plan.animation_duration, plan.animation_fps],
    }

    def fn() -> dict[str, Any]:
        from hopper.analysis.maps import load_map
        from hopper.viz.maps import save_map_figures
        from hopper.viz.strobe import plot_strobe, save_animation, save_figure
        from hopper.viz.survival import plot_survival

        out = ctx.out
        # Figure 3: the trained controller as A (gray), Raibert's as B (black), as the paper.
        shown = load_map(out / "maps" / TRAINED).with_comparison(load_map(out / "maps" / RAIBERT))
        shown.save(out / "maps")
        save_map_figures(shown, out)
        # Figure 2: the hard recovery, and Raibert's controller from the same start.
        for label in (TRAINED, RAIBERT):
            z = read_npz(out / "strobe" / f"{label}.npz")
            t, x = z["times"], z["states"]
            keep = t <= plan.strobe_duration + 1e-9
            outcome = (
                f"falls at {float(z['t_fall']):.2f} s"
                if bool(z["fell"])
                else f"no fall in the {float(t[-1]):g} s simulated"
            )
            title = (
                f"{label}: φ = {float(z['body_angle']):.3f} rad, φ − θ = "
                f"{float(z['hip_angle']):.3f} rad, first {plan.strobe_duration:g} s ({outcome})"
            )
            fig = plot_strobe(t[keep], x[keep], ctx.model, interval=plan.strobe_interval,
                              title=title)  # fmt: skip
            save_figure(fig, out / f"strobe_{label}.png")
            if label == TRAINED:
                keep_a = t <= plan.animation_duration + 1e-9
                save_animation(
                    t[keep_a], x[keep_a], ctx.model, out / "recovery.gif",
                    fps=plan.animation_fps, speed=1.0, title=title.split(", first")[0],
                )  # fmt: skip
        # Learning curve.
        if ctx.settings.method == "ppo":
            plot_ppo_curve(read_json(out / "train" / "training.json"), out / "learning_curve.png")
        else:
            from hopper.viz.learning import plot_learning_curve

            plot_learning_curve(
                out / "train" / "log.jsonl",
                out / "learning_curve.png",
                title=f"Learning curve ({ctx.settings.method}, budget {ctx.settings.budget})",
            )
        # Survival of random drops, up to the longest horizon.
        t_max = max(plan.horizons)
        times = np.linspace(0.0, t_max, int(round(t_max * 100)) + 1)
        curves = []
        for label in LABELS:
            ev = load_evaluation(out / "evaluation" / f"{label}.npz")
            curves.append((label, times, ev.survival(times)))
        save_figure(plot_survival(curves, horizons=plan.horizons), out / "survival.png")
        return {"pictures": outputs}

    return ctx.runner.run("pictures", "pictures", config, outputs, fn, total=None)


# --------------------------------------------------------------------------- report


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def _fmt_int(v: Any) -> str:
    return "–" if v is None else f"{int(v):,}"


def _training_of(nc: _Named, train_info: dict[str, Any]) -> dict[str, Any]:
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


def _commands(ctx: _Context, start: dict[str, Any], subset: bool) -> dict[str, str]:
    """Commands that redo each step, run in the output directory (paths relative to it, so a
    report reads the same on every machine); ``scripts/`` and ``configs/`` are the source tree's.
    """
    s, plan = ctx.settings, ctx.plan
    d = "."
    hs = ",".join(f"{h:g}" for h in plan.horizons)
    starts = " --starts evaluation/starts.npz" if subset else ""
    cmds = {
        "everything": f"hopper reproduce --out {d} --method {s.method} --budget {s.budget} "
        f"--seed {s.seed}" + (f" --n-eval {s.n_eval}" if s.n_eval is not None else ""),
    }
    if s.method == "ppo":
        p = ppo_settings(s)
        cmds["train"] = (
            f"python scripts/train_ppo.py --sim-seconds {p.sim_seconds:g} --seed {p.seed} "
            "--out train"
            + (" --smoke" if plan.ppo_tiny else "")
            + "   (then hopper.rl.ppo.export_controller and hopper.weights.save_controller)"
        )
    else:
        file, overrides = plan.configs[s.method]
        sets = "".join(f" --set '{o}'" for o in overrides)
        cmds["train"] = f"hopper train --config {file}{sets} --seed {s.seed} --out train"
    net = "--controller network --weights trained.npz"
    cmds["evaluate"] = (
        f"hopper evaluate {net} --compare raibert --horizons {hs} "
        f"--dt {plan.eval_dt:g}{starts} --json   (and --controller learned)"
    )
    cmds["dt_check"] = (
        f"hopper evaluate {net} --horizon "
        f"{plan.horizons[0]:g} --dt {plan.eval_dt:g} --dt-check "
        "--starts evaluation/dt_check_starts.npz"
    )
    g = f"{plan.map_grid[0]}x{plan.map_grid[1]}"
    cmds["map"] = f"hopper map {net} --compare raibert --grid {g} --dt {plan.map_dt:g} --out maps"
    a, b = start["body_angle"], start["hip_angle"]
    cmds["strobe"] = (
        f"hopper strobe {net} --body-angle {a!r} --hip-angle {b!r} "
        f"--horizon {plan.strobe_duration:g} --dt {plan.eval_dt:g} "
        f"--interval {plan.strobe_interval:g} --out strobe_trained.png"
    )
    cmds["animation"] = (
        f"hopper strobe {net} --body-angle {a!r} --hip-angle {b!r} "
        f"--horizon {plan.animation_duration:g} --dt {plan.eval_dt:g} --out recovery.png "
        f"--animate recovery.gif --fps {plan.animation_fps}"
    )
    return cmds


def _step_report(
    ctx: _Context,
    named: list[_Named],
    starts: StartSet,
    deps: dict[str, str],
    strobe: dict[str, Any],
    train_info: dict[str, Any],
) -> dict[str, Any]:
    outputs = [
        "report.md",
        "report.json",
        "evaluation/results.npz",
        "evaluation/summary.json",
        "evaluation/config.json",
    ]
    # ``workers`` changes no result (and is not in any step's hash).
    settings = {k: v for k, v in ctx.settings.to_dict().items() if k != "workers"}
    config = {"after": deps, "settings": settings, "plan": ctx.plan.to_dict()}

    def fn() -> dict[str, Any]:
        report = _write_report(ctx, named, starts, strobe, train_info)
        return {"headline": {k: v["ros"] for k, v in report["headline"].items()}}

    return ctx.runner.run("report", "report", config, outputs, fn, total=None)


def _write_report(
    ctx: _Context,
    named: list[_Named],
    starts: StartSet,
    strobe: dict[str, Any],
    train_info: dict[str, Any],
) -> dict[str, Any]:
    from hopper.analysis.pages import (
        Block,
        NamedController,
        criteria_rows,
        metric_rows,
        paired_dicts,
        paired_table,
        to_markdown,
        write_evaluation,
        write_text,
    )

    out, plan, s = ctx.out, ctx.plan, ctx.settings
    evals = {nc.label: load_evaluation(out / "evaluation" / f"{nc.label}.npz") for nc in named}
    halves = {
        nc.label: load_evaluation(out / "evaluation" / f"{nc.label}_dt_half.npz") for nc in named
    }
    pairs = [(NamedController(nc.controller, nc.label), evals[nc.label]) for nc in named]
    subset = starts.states.shape[0] < 10_000
    # The starts as files that `hopper evaluate --starts` reads, for the commands below.
    if subset:
        write_npz(
            out / "evaluation" / "starts.npz",
            body_angle=starts.body_angle,
            hip_angle=starts.hip_angle,
        )
    m_check = halves[TRAINED].n
    write_npz(
        out / "evaluation" / "dt_check_starts.npz",
        body_angle=starts.body_angle[:m_check],
        hip_angle=starts.hip_angle[:m_check],
    )
    summaries = []
    for nc in named:
        d = evals[nc.label].to_dict()
        d["label"] = nc.label
        d["controller"] = nc.description
        summaries.append(d)
    paired = {
        f"{a} vs {b}": paired_dicts(evals[a], evals[b])
        for a, b in ((TRAINED, RAIBERT), (TRAINED, LEARNED), (LEARNED, RAIBERT))
    }
    write_evaluation(
        out / "evaluation",
        pairs,
        starts,
        {"controllers": summaries, "paired": paired, "starts": starts.source},
        extra_config={"command": "reproduce", "labels": list(LABELS)},
    )
    # dt/2 check on the first m starts at the headline horizon.
    flips: dict[str, dict[str, Any]] = {}
    for nc in named:
        h = halves[nc.label]
        m = h.n
        a = evals[nc.label].success[0][:m]
        k = int(np.count_nonzero(a != h.success[0]))
        flips[nc.label] = {"n": m, "flips": k, "fraction": k / m, "dt_half": h.dt}
    trainings = {nc.label: _training_of(nc, train_info) for nc in named}
    from hopper.analysis.maps import load_map

    shown = load_map(out / "maps")
    maps = {TRAINED: shown.fraction, RAIBERT: float(shown.fraction_b or 0.0)}
    start = {k: strobe[k] for k in ("index", "rule", "body_angle", "hip_angle")}
    commands = _commands(ctx, start, subset)
    steps = {
        r["step"]: {"wall_s": r["wall_s"], "skipped_this_time": r["skipped"]}
        for r in ctx.runner.log
    }
    headline = {nc.label: evals[nc.label].summary() for nc in named}

    # ---- report.md
    T0 = plan.horizons[0]
    b: list[Block] = [
        Block("heading", "Reproduction: Tedrake & Seung 2002, region of stability", level=1),
        Block(
            "para",
            f"Method **{s.method}**, budget **{s.budget}**, seed {s.seed}. The trained "
            + (
                "controller is learned from scratch (a randomly initialised PPO policy, no "
                "controller given), on the model's equations only; "
                if s.method == "ppo"
                else "network starts from its imitation of Raibert's equations (paper §5.1); "
            )
            + f"it is measured beside Raibert's "
            f"controller (paper §5.1) and the controller shipped with the package (`learned`) "
            f"on {_starts_title(starts)}. Success at T under `{s.success}`: "
            f"{CRITERION_TEXT[s.success]} (metric.md §2); the second table gives all three "
            "criteria. RK4 at dt = "
            f"{plan.eval_dt:g} s"
            + (
                " (five times the reference step 1e-4 s, so that 10,000 starts to 20 s fit the "
                "budget; the dt/2 column measures what it costs)"
                if plan.eval_dt > 1e-4
                else " (the reference step, model.md §9)"
            )
            + "; 95% Wilson intervals.",
        ),
        Block("heading", "Measurements (metric.md §3)"),
    ]
    header, rows = metric_rows(pairs)
    header = (*header[:-1], f"dt/2 flips@{T0:g}s (first starts)")
    rows = [
        (*r[:-1], f"{flips[lab]['flips']} of {flips[lab]['n']} ({_pct(flips[lab]['fraction'])})")
        for r, lab in zip(rows, LABELS, strict=True)
    ]
    b.append(Block("table", header=header, rows=tuple(rows)))
    header, rows = criteria_rows(pairs)
    b.append(Block("table", header=header, rows=tuple(rows)))
    trow = []
    for nc in named:
        t = trainings[nc.label]
        sim_s = t.get("simulated_seconds")
        wall = t.get("wall_s")
        trow.append(
            (
                nc.label,
                str(t.get("algorithm", "–")),
                _fmt_int(t.get("simulations")),
                "–" if sim_s is None else f"{float(sim_s):,.0f}",
                "–" if wall is None else f"{float(wall):,.0f}",
            )
        )
    b.append(Block("heading", "Training"))
    b.append(
        Block(
            "table",
            header=("controller", "method", "simulations", "simulated s", "wall time [s]"),
            rows=tuple(trow),
        )
    )
    b.append(
        Block(
            "para",
            "Simulations: PPO's episodes (one start each); for the network methods, candidate "
            "weight vectors × training starts. Simulated seconds are counted by PPO's "
            "environment; `hopper train` does not count them. One training seed: a claim of "
            "improvement rests on the median and range over several seeds (metric.md §3).",
        )
    )
    b.append(Block("heading", "Paired comparisons"))
    b.append(paired_table(paired))
    b.append(Block("heading", "Map (Figure 3)"))
    g = plan.map_grid
    map_note = " (a map needs no finer step: outcomes flip only near the region's edge)"
    b.append(
        Block(
            "para",
            f"{g[0]} × {g[1]} cell centres over φ ∈ [−π, π] × (φ − θ) ∈ [−π/2 + 0.25, "
            f"π/2 − 0.25], T = {T0:g} s, RK4 at dt = {plan.map_dt:g} s"
            + (map_note if plan.map_dt > 1e-4 else "")
            + f". Trained: {_pct(maps[TRAINED])} of cells (gray), Raibert: "
            f"{_pct(maps[RAIBERT])} (black), both: dark gray.",
        )
    )
    b.append(
        Block("image", "Region of stability: trained (gray) vs Raibert (black)", src="map.png")
    )
    b.append(Block("image", "Time to fall over the grid", src="map_tf.png"))
    b.append(Block("heading", "A hard recovery (Figure 2)"))
    st = strobe
    why = {
        "saved": f"of the starts the trained controller keeps balanced for "
        f"{max(plan.horizons):g} s and Raibert's loses within {T0:g} s, the one farthest from "
        "upright (largest |φ|)",
        "saved-at-headline": f"no start is kept for {max(plan.horizons):g} s by the trained "
        f"controller alone; of those it keeps for {T0:g} s and Raibert's loses, the one "
        "farthest from upright (largest |φ|)",
        "trained-success": "the trained controller saves no start that Raibert's loses; of its "
        "successes, the one farthest from upright (largest |φ|)",
        "longest": f"the trained controller keeps no start balanced for {T0:g} s; this is the "
        "start it keeps up longest",
    }[st["rule"]]
    b.append(
        Block(
            "para",
            f"Start {st['index']} of the set, φ = {st['body_angle']:.3f} rad, φ − θ = "
            f"{st['hip_angle']:.3f} rad: {why}. Raibert's controller "
            + (
                f"falls at {st[RAIBERT]['t_fall']:.2f} s."
                if st[RAIBERT]["fell"]
                else "does not fall within the strobe."
            ),
        )
    )
    b.append(Block("image", "Strobe of the trained controller", src="strobe_trained.png"))
    b.append(Block("image", "Raibert's controller from the same start", src="strobe_raibert.png"))
    b.append(Block("image", "Animation of the recovery", src="recovery.gif"))
    b.append(Block("heading", "Learning curve"))
    b.append(Block("image", "Learning curve", src="learning_curve.png"))
    b.append(Block("heading", "Survival"))
    b.append(Block("image", "Survival curves S(t)", src="survival.png"))
    b.append(Block("heading", "Commands"))
    b.append(
        Block(
            "para",
            "Each piece on its own, run in this directory (the numbers above were computed by "
            "the same library code; scripts/ and configs/ are in the source tree):",
        )
    )
    b.append(Block("code", "\n".join(f"# {k}\n{v}" for k, v in commands.items())))
    b.append(Block("heading", "Steps"))
    srow = tuple(
        (name, f"{v['wall_s']:.1f}", "reused" if v["skipped_this_time"] else "computed")
        for name, v in steps.items()
    )
    b.append(Block("table", header=("step", "wall time [s]", "this run"), rows=srow))
    prov = provenance()
    b.append(
        Block(
            "para",
            f"hopper {prov['hopper_version']}, Python {prov['python']}, NumPy {prov['numpy']}, "
            f"numba {prov['numba']}; model preset {PRESET}; evaluation set "
            f"{starts.source.get('sha256', '')[:12]}…; created {prov['created_utc']}.",
        )
    )
    write_text(out / "report.md", to_markdown(b))

    report = {
        "format": "hopper-reproduce-report-1",
        "settings": s.to_dict(),
        "plan": plan.to_dict(),
        "starts": starts.source,
        "headline": headline,
        "controllers": summaries,
        "paired": paired,
        "dt_check": flips,
        "maps": {"grid": list(g), "dt": plan.map_dt, "fraction": maps},
        "hard_recovery": st,
        "training": trainings,
        "commands": commands,
        "steps": steps,
        "provenance": prov,
    }
    write_json(out / "report.json", json_ready(report))
    return report


def _starts_title(starts: StartSet) -> str:
    src = starts.source
    n = starts.states.shape[0]
    sub = f"the first {n} of " if "subset" in src else ""
    return (
        f"{sub}the frozen evaluation set v{src.get('version')} (10,000 starts, file SHA-256 "
        f"`{str(src.get('sha256'))[:12]}…`)"
    )


# --------------------------------------------------------------------------- entry point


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
    ctx = _Context(
        settings=settings,
        plan=settings.plan,
        out=d,
        runner=_Runner(d, progress),
        model=preset(PRESET),
        train_progress=train_progress,
    )
    train = _step_train(ctx)
    named = _controllers(ctx)
    by_label = {nc.label: nc for nc in named}
    starts = _eval_starts(ctx)
    evals: dict[str, Evaluation] = {}
    deps: dict[str, str] = {"train": train["key"]}
    for nc in named:
        rec = _step_evaluate(ctx, nc, starts)
        deps[rec["step"]] = rec["key"]
        evals[nc.label] = load_evaluation(d / "evaluation" / f"{nc.label}.npz")
    for nc in named:
        rec = _step_dt_check(ctx, nc, starts)
        deps[rec["step"]] = rec["key"]
    for label in (TRAINED, RAIBERT):
        rec = _step_map(ctx, by_label[label])
        deps[rec["step"]] = rec["key"]
    strobe = _step_strobe(ctx, by_label, starts, evals)
    deps["strobe"] = strobe["key"]
    pictures = _step_pictures(ctx, by_label, deps)
    deps["pictures"] = pictures["key"]
    _step_report(ctx, named, starts, deps, strobe["info"], train["info"])
    return read_json(d / "report.json")  # type: ignore[no-any-return]


def wall_time(report: dict[str, Any]) -> float:
    """Seconds the steps took when they were computed (whichever run computed them)."""
    return float(sum(v["wall_s"] for v in report.get("steps", {}).values()))
