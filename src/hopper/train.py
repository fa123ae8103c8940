"""The paper's learning recipe (Tedrake & Seung 2002 §5) as a resumable state machine.

Stages, in order (:func:`plan_stages`)::

    0           pretrain        imitate the autonomous Raibert controller (§5.1)
    1, 2, ...   line_search T   heuristic line search (§5.2) at T = 0.5 : 0.25 : 4.75
                simplex_loose T downhill simplex with very loose convergence, same T
    last        simplex_strict  downhill simplex at T = 5, forced to converge

That is ``schedule.method = "paper"``.  With a population method (``"cma-es"``, ``"openai-es"``,
``"ars"``; settings in ``[cmaes]``, ``[openai_es]``, ``[ars]``) the stages are instead::

    0           pretrain        as above
    1, 2, ...   cmaes T         one run of the optimiser per horizon T = 0.5 : 0.25 : 4.75,
    last        cmaes 5         then one at the final horizon (if it is longer than the last T)

(kind ``openai_es`` or ``ars`` for the others), or, with ``schedule.expanding = false``, the
pretraining and a single stage at the final horizon.  Each stage is a fresh optimiser started
at the previous stage's point (the distribution mean of CMA-ES, the mean of the evolution
strategies), bounded by its section's ``max_simulations``/``max_seconds`` and the run's budget.

Each optimisation stage starts from the point the previous one ended at (the line search's
:attr:`~hopper.optim.LineSearch.current`, the simplex's best vertex) and runs
``ask -> evaluate -> tell`` on the objective ``R(w, X0, T)`` of :mod:`hopper.objective` over the
50 training starts.  Rewards are maximised and the optimisers minimise: the loss told is
``rewards_to_losses(R) = -R``, in :meth:`Trainer._run_optimizer` and nowhere else.

Budgets: each stage stops when its optimiser stops, or when its own budget
(``max_simulations``, counted as candidates x starts, or ``max_seconds``) is used up; when the
run's budget (``[budget]``) is used up, the remaining stages are skipped.  Budgets are checked
before each batch, so a stage may overshoot by one batch.  Simulation budgets are
deterministic; wall-time budgets are not (a resumed run stops where the clock says).

Run directory::

    config.json      resolved configuration, seeds, stage plan, provenance
    starts.npz       the training starts (phi, phi - theta, states) and their seed
    log.jsonl        one line per batch: stage, horizon, candidates, simulations, best and
                     mean reward, wall time; one line per stage end
    checkpoint/      latest.json -> ckpt-NNNNNN/{state.json, arrays.npz, optimizer.npz}
    best.npz/.json   best weights so far (the latest stage's best candidate)
    pretrained.npz   the pretrained network; learned.npz the final one
    snapshots/       with ``run.snapshot_every = S > 0``: sims-NNNNNNNN.npz/.json, the best
                     weights so far (what best.npz would hold) after each batch that takes the
                     cumulative simulation count NNNNNNNN across a multiple of S
    learning_curve.png, report.md, report.json, eval.npz   written at the end

Checkpoints are written after every stage, at least every ``run.checkpoint_seconds`` within a
stage, and on Ctrl-C; each is a new directory made complete before ``latest.json`` points to it
(an atomic rename), so a kill at any moment leaves a usable one.  A checkpoint holds the stage
index, the optimiser's full state (:func:`hopper.optim.save_state`, including its random
generator and any asked-but-unevaluated batch), the current, best and pretrained weights, the
counters and the length of the log.  ``resume`` truncates the log to that length and continues;
the resumed run computes exactly what the uninterrupted one would have, so with simulation
budgets it ends with bit-identical weights.  Snapshots are written by the batch that crosses
their count, so a resumed run writes again, with the same weights, any snapshot of the batches
it replays.

Randomness: every random choice derives from ``run.seed`` through ``numpy.random.SeedSequence``
with a fixed spawn key per use (training starts, pretraining, each stage's optimiser), so a
stage's generator does not depend on what happened before it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from hopper.config import METHOD_SECTIONS, TrainConfig
from hopper.controllers import NetworkController, RaibertController
from hopper.evalset import first_frozen_starts
from hopper.evaluate import Backend, make_backend
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.io import provenance, read_json, read_npz, write_json, write_npz
from hopper.objective import ObjectiveConfig, Task, rewards_to_losses
from hopper.optim import Optimizer, load_state, make_optimizer, save_state
from hopper.pretrain import PretrainSettings, initial_weights, pretrain

__all__ = [
    "STAGE_KINDS",
    "Stage",
    "TrainResult",
    "Trainer",
    "TrainingInterrupted",
    "plan_stages",
    "train",
]

CHECKPOINT_FORMAT = "hopper-train-checkpoint-1"
#: Stage kinds; every kind but ``pretrain`` is also the name of its configuration section.
STAGE_KINDS = (
    "pretrain",
    "line_search",
    "simplex_loose",
    "simplex_strict",
    *METHOD_SECTIONS.values(),
)
# Spawn keys of the run's SeedSequence (see the module docstring).
_KEY_STARTS = 0
_KEY_PRETRAIN = 1
_KEY_STAGE = 2


@dataclass(frozen=True)
class Stage:
    """One step of the recipe: ``kind`` (one of :data:`STAGE_KINDS`) at ``horizon`` [s]."""

    index: int
    kind: str
    horizon: float | None = None

    @property
    def label(self) -> str:
        return self.kind if self.horizon is None else f"{self.kind} T={self.horizon:g}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def plan_stages(cfg: TrainConfig) -> list[Stage]:
    """The stages of ``cfg`` (see the module docstring).

    ``schedule.method = "paper"``: the recipe of paper §5, pretrain, (line search, loose
    simplex) per horizon, strict simplex at the final horizon.  A population method: pretrain,
    then one stage of it per horizon of the expanding schedule and one at the final horizon
    when that is longer (or a single stage at the final horizon if ``schedule.expanding`` is
    false).  Disabled stages are left out (pretrain always stays: it provides the starting
    weights).
    """
    stages = [Stage(0, "pretrain")]
    method = cfg.schedule.method
    if method != "paper":
        kind = METHOD_SECTIONS[method]
        final = cfg.schedule.final_horizon
        horizons = cfg.schedule.horizons() if cfg.schedule.expanding else []
        if not horizons or final > horizons[-1]:
            horizons.append(final)
        if getattr(cfg, kind).enabled:
            stages += [Stage(len(stages) + i, kind, T) for i, T in enumerate(horizons)]
        return stages
    for T in cfg.schedule.horizons():
        if cfg.line_search.enabled:
            stages.append(Stage(len(stages), "line_search", T))
        if cfg.simplex_loose.enabled:
            stages.append(Stage(len(stages), "simplex_loose", T))
    if cfg.simplex_strict.enabled:
        stages.append(Stage(len(stages), "simplex_strict", cfg.schedule.final_horizon))
    return stages


def _seq(seed: int, *key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=key)


def training_starts(cfg: TrainConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(phi, phi - theta, states (N, 12))``: the training starts, from ``run.seed``."""
    rng = np.random.default_rng(_seq(cfg.run.seed, _KEY_STARTS))
    return sample_starts(cfg.objective.n_starts, rng, cfg.model_params())


class TrainingInterrupted(Exception):  # noqa: N818 - an outcome, not an error
    """Raised by :func:`train` after Ctrl-C, once the checkpoint is written."""

    def __init__(self, out_dir: Path, stage: str) -> None:
        super().__init__(f"interrupted during {stage}; checkpoint saved in {out_dir}")
        self.out_dir = out_dir
        self.stage = stage


class CheckpointError(ValueError):
    """The checkpoint a resumed run needs is missing, truncated or of another format."""


@dataclass
class TrainResult:
    """What a finished run produced."""

    out_dir: Path
    weights: np.ndarray
    report: dict[str, Any]


@dataclass
class _Counters:
    """Everything besides arrays and the optimiser that a checkpoint holds."""

    stage_index: int = 0
    simulations: int = 0  # candidates x starts, all optimisation stages
    candidates: int = 0
    seconds: float = 0.0  # wall time of the run before the current session
    stage_simulations: int = 0
    stage_candidates: int = 0
    stage_batches: int = 0
    stage_seconds: float = 0.0  # wall time of the current stage before the current session
    log_bytes: int = 0
    budget_exhausted: str = ""
    best_info: dict[str, Any] = field(default_factory=dict)
    pretrain: dict[str, Any] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)
    finished: bool = False


class _Interrupts:
    """SIGINT handling: raise at once while evaluating, defer while state is being changed.

    Inside :meth:`critical` (an optimiser's ask or tell, the bookkeeping, a checkpoint) a Ctrl-C
    is remembered and raised when the block ends, so a checkpoint never sees a half-updated
    optimiser.
    """

    def __init__(self) -> None:
        self.deferring = 0
        self.pending = False

    def handler(self, signum: int, frame: FrameType | None) -> None:
        if self.deferring:
            self.pending = True
        else:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def critical(self) -> Iterator[None]:
        self.deferring += 1
        try:
            yield
        finally:
            self.deferring -= 1
        if not self.deferring and self.pending:
            self.pending = False
            raise KeyboardInterrupt


class Trainer:
    """Runs (or resumes) the recipe for one configuration in one run directory.

    Parameters
    ----------
    cfg : the resolved configuration.
    out_dir : the run directory.
    backend : evaluation backend (default: ``make_backend(cfg.run.backend, cfg.run.workers)``);
        the trainer closes a backend it made, not one it was given.
    progress : show a progress bar per stage on stderr (the CLI passes ``stderr.isatty()``).
    """

    def __init__(
        self,
        cfg: TrainConfig,
        out_dir: str | Path,
        *,
        backend: Backend | None = None,
        progress: bool = False,
    ) -> None:
        self.cfg = cfg
        self.out = Path(out_dir)
        self.stages = plan_stages(cfg)
        self.progress = progress
        self._backend = backend
        self._own_backend = backend is None
        self._interrupts = _Interrupts()
        self.spec = cfg.spec()
        self.model = cfg.model_params()
        self.objective = ObjectiveConfig(
            dt=cfg.objective.dt,
            integrator=cfg.objective.integrator,
            rtol=cfg.objective.rtol,
            atol=cfg.objective.atol,
            shaped=cfg.objective.shaped,
            reward=cfg.objective.reward(),
            model=self.model,
            spec=self.spec,
        )
        self.c = _Counters()
        self.current: np.ndarray | None = None
        self.pretrained: np.ndarray | None = None
        self.best: np.ndarray | None = None
        self.optimizer: Optimizer | None = None
        self._session_t0 = time.monotonic()
        self._stage_t0 = time.monotonic()
        self._last_checkpoint = time.monotonic()
        self._log_fh: Any = None

    # -- paths ------------------------------------------------------------------------------

    @property
    def checkpoint_dir(self) -> Path:
        return self.out / "checkpoint"

    @property
    def log_path(self) -> Path:
        return self.out / "log.jsonl"

    @property
    def snapshot_dir(self) -> Path:
        return self.out / "snapshots"

    def has_checkpoint(self) -> bool:
        return (self.checkpoint_dir / "latest.json").exists()

    # -- the run ----------------------------------------------------------------------------

    def run(self, *, resume: bool = False) -> TrainResult:
        """Run every stage (from the last checkpoint if ``resume``), then evaluate and report.

        Raises :class:`TrainingInterrupted` after Ctrl-C, once a checkpoint is written.
        """
        install = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, self._interrupts.handler) if install else None
        try:
            if resume:
                self._load_checkpoint()
            else:
                self._prepare()
            self.starts = np.asarray(read_npz(self.out / "starts.npz")["states"])
            self._open_log()
            self._session_t0 = time.monotonic()
            self._last_checkpoint = time.monotonic()
            try:
                self._run_stages()
                return self._finish()
            except KeyboardInterrupt:
                with self._interrupts.critical():
                    self._checkpoint("interrupt")
                label = (
                    self.stages[self.c.stage_index].label
                    if self.c.stage_index < len(self.stages)
                    else "the final evaluation"
                )
                raise TrainingInterrupted(self.out, label) from None
        finally:
            if self._log_fh is not None:
                self._log_fh.close()
                self._log_fh = None
            if self._own_backend and self._backend is not None:
                self._backend.close()
                self._backend = None
            if install and previous is not None:
                signal.signal(signal.SIGINT, previous)

    @property
    def backend(self) -> Backend:
        if self._backend is None:
            self._backend = make_backend(
                self.cfg.run.backend, self.cfg.run.workers, self.cfg.run.scheduler
            )
        return self._backend

    def _seconds(self) -> float:
        return self.c.seconds + (time.monotonic() - self._session_t0)

    def _stage_seconds(self) -> float:
        return self.c.stage_seconds + (time.monotonic() - self._stage_t0)

    def _prepare(self) -> None:
        """A new run: write the configuration and the training starts."""
        self.out.mkdir(parents=True, exist_ok=True)
        cfg = self.cfg
        phi, alpha, states = training_starts(cfg)
        seeds = {
            "run.seed": cfg.run.seed,
            "starts": [cfg.run.seed, _KEY_STARTS],
            "pretrain": [cfg.run.seed, _KEY_PRETRAIN],
            "stage_optimizer": [cfg.run.seed, _KEY_STAGE, "<stage index>"],
            "note": "numpy.random.SeedSequence(entropy, spawn_key=(...)) -> default_rng",
        }
        write_json(
            self.out / "config.json",
            {
                "format": "hopper-train-config-1",
                "config": cfg.to_dict(),
                "seeds": seeds,
                "stages": [s.to_dict() for s in self.stages],
                "provenance": provenance(),
            },
        )
        write_npz(
            self.out / "starts.npz",
            body_angle=phi,
            hip_angle=alpha,
            states=states,
            seed=np.array([cfg.run.seed, _KEY_STARTS]),
        )
        if self.log_path.exists():
            self.log_path.unlink()
        # Snapshots left by an earlier run in this directory would mix with this run's.
        for old in self.snapshot_dir.glob("sims-*.*"):
            old.unlink()
        self.c = _Counters()

    def _run_stages(self) -> None:
        while self.c.stage_index < len(self.stages):
            stage = self.stages[self.c.stage_index]
            if stage.kind == "pretrain":
                self._run_pretrain(stage)
            elif self.c.budget_exhausted:
                self._end_stage(stage, {"skipped": self.c.budget_exhausted})
            else:
                self._run_optimizer(stage)

    # -- stages -----------------------------------------------------------------------------

    def _run_pretrain(self, stage: Stage) -> None:
        cfg = self.cfg
        t0 = time.monotonic()
        info: dict[str, Any]
        if cfg.pretrain.weights:
            from hopper.weights import load_weights

            w, _, _ = load_weights(cfg.pretrain.weights)
            info = {"source": "weights file", "path": cfg.pretrain.weights}
        else:
            rng = np.random.default_rng(_seq(cfg.run.seed, _KEY_PRETRAIN))
            if cfg.pretrain.enabled:
                settings = PretrainSettings(
                    horizon=cfg.pretrain.horizon,
                    dt=cfg.objective.dt,
                    record_every=cfg.pretrain.record_every,
                    mirror=cfg.pretrain.mirror,
                    max_iter=cfg.pretrain.max_iter,
                    init_scale=cfg.pretrain.init_scale,
                )
                w, report = pretrain(
                    self.starts, rng=rng, spec=self.spec, model=self.model, settings=settings
                )
                info = {"source": "pretrained (paper §5.1)", **report.to_dict()}
            else:
                w = initial_weights(self.spec, rng, cfg.pretrain.init_scale)
                info = {"source": "random initial weights"}
        # How the starting network compares with Raibert's on the training starts (§5.1).
        T = cfg.eval.horizon
        for name, ctrl in (
            ("raibert", RaibertController()),
            ("network", NetworkController(w, spec=self.spec)),
        ):
            res = simulate(
                self.starts, ctrl, model=self.model, dt=cfg.objective.dt, horizon=T, threads=1
            )
            info[f"{name}_train_survivors"] = int(np.sum(~res.fell))
            info[f"{name}_train_mean_survival"] = float(np.mean(res.reward_plain))
        info["train_horizon"] = T
        info["seconds"] = time.monotonic() - t0
        with self._interrupts.critical():
            self.pretrained = w.copy()
            self.current = w.copy()
            self.best = w.copy()
            self.c.best_info = {"stage": stage.index, "kind": stage.kind, "horizon": None}
            self.c.pretrain = info
            from hopper.weights import save_weights

            save_weights(
                self.out / "pretrained.npz",
                w,
                self.spec,
                model=self.model.to_dict(),
                extra={"training": {"stage": "pretrain", **info}},
            )
            self._end_stage(stage, {"pretrain": info})

    def _make_optimizer(self, stage: Stage) -> Optimizer:
        assert self.current is not None
        settings = self.cfg.optimizer_settings(stage.kind)
        rng = np.random.default_rng(_seq(self.cfg.run.seed, _KEY_STAGE, stage.index))
        name = getattr(self.cfg, stage.kind).optimizer  # the section's optimiser
        return make_optimizer(name, self.current, rng=rng, **settings.to_dict())

    def _budget_reason(self, stage: Stage) -> str:
        """Why the stage must stop before its next batch ('' if it may go on)."""
        sec = getattr(self.cfg, stage.kind)
        g = self.cfg.budget
        if g.max_simulations and self.c.simulations >= g.max_simulations:
            self.c.budget_exhausted = "budget.max_simulations"
            return self.c.budget_exhausted
        if g.max_seconds and self._seconds() >= g.max_seconds:
            self.c.budget_exhausted = "budget.max_seconds"
            return self.c.budget_exhausted
        if sec.max_simulations and self.c.stage_simulations >= sec.max_simulations:
            return f"{stage.kind}.max_simulations"
        if sec.max_seconds and self._stage_seconds() >= sec.max_seconds:
            return f"{stage.kind}.max_seconds"
        return ""

    def _run_optimizer(self, stage: Stage) -> None:
        assert stage.horizon is not None
        task = Task(self.starts, stage.horizon, self.objective)
        with self._interrupts.critical():
            if self.optimizer is None:
                self.optimizer = self._make_optimizer(stage)
                self.c.stage_simulations = self.c.stage_candidates = self.c.stage_batches = 0
                self.c.stage_seconds = 0.0
                self._stage_t0 = time.monotonic()
        opt = self.optimizer
        bar = self._progress_bar(stage)
        reason: dict[str, Any] = {}
        try:
            while True:
                with self._interrupts.critical():
                    reason = dict(opt.stop())
                    why = "" if reason else self._budget_reason(stage)
                    if why:
                        reason = {"budget": why}
                    if reason:
                        break
                    X = opt.ask()
                rewards = self.backend.evaluate(task, X)  # may be interrupted (Ctrl-C)
                with self._interrupts.critical():
                    # The one place where rewards (maximised) become losses (minimised).
                    opt.tell(X, rewards_to_losses(rewards))
                    k = X.shape[0]
                    n_sims = k * task.n_starts
                    sims_before = self.c.simulations
                    self.c.simulations += n_sims
                    self.c.candidates += k
                    self.c.stage_simulations += n_sims
                    self.c.stage_candidates += k
                    self.c.stage_batches += 1
                    x_best, loss_best = opt.best
                    self.best = x_best
                    self.c.best_info = {
                        "stage": stage.index,
                        "kind": stage.kind,
                        "horizon": stage.horizon,
                        "reward": -loss_best,
                        "max_reward": task.max_reward,
                    }
                    self._log(
                        {
                            "event": "batch",
                            "stage": stage.kind,
                            "stage_index": stage.index,
                            "horizon": stage.horizon,
                            "batch": self.c.stage_batches,
                            "candidates": self.c.candidates,
                            "simulations": self.c.simulations,
                            "best_reward": -loss_best,
                            "mean_reward": float(np.mean(rewards)),
                            "batch_best_reward": float(np.max(rewards)),
                            "max_reward": task.max_reward,
                            "wall_seconds": round(self._seconds(), 3),
                        }
                    )
                    every = self.cfg.run.snapshot_every
                    if every and self.c.simulations // every > sims_before // every:
                        self._write_snapshot(stage)
                    if bar is not None:
                        bar.update(n_sims)
                        bar.set_postfix(best=f"{-loss_best / task.max_reward:.3f}", refresh=False)
                    if time.monotonic() - self._last_checkpoint >= self.cfg.run.checkpoint_seconds:
                        self._checkpoint("periodic")
        finally:
            if bar is not None:
                bar.close()
        with self._interrupts.critical():
            x_best, loss_best = opt.best
            # Continue from the optimiser's own point (line search: where it moved; simplex:
            # its best vertex; CMA-ES, OpenAI-ES, ARS: the distribution mean); report its best
            # candidate.
            self.current = opt.current
            if math.isfinite(loss_best):
                self.best = x_best
            self.optimizer = None
            self._end_stage(
                stage,
                {
                    "stop": reason,
                    "stage_candidates": self.c.stage_candidates,
                    "stage_simulations": self.c.stage_simulations,
                    "best_reward": -loss_best if math.isfinite(loss_best) else None,
                    "max_reward": task.max_reward,
                },
            )

    def _end_stage(self, stage: Stage, info: dict[str, Any]) -> None:
        """Record a finished (or skipped) stage, move on, checkpoint."""
        record = {
            "event": "stage_end",
            "stage": stage.kind,
            "stage_index": stage.index,
            "horizon": stage.horizon,
            "candidates": self.c.candidates,
            "simulations": self.c.simulations,
            "stage_seconds": round(self._stage_seconds(), 3),
            "wall_seconds": round(self._seconds(), 3),
            **info,
        }
        self.c.stages.append(record)
        self._log(record)
        self.c.stage_index = stage.index + 1
        self.c.stage_simulations = self.c.stage_candidates = self.c.stage_batches = 0
        self.c.stage_seconds = 0.0
        self._stage_t0 = time.monotonic()
        self._checkpoint("stage")

    # -- files ------------------------------------------------------------------------------

    def _open_log(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        # Keep exactly what the checkpoint had seen: lines after it are written again.
        fh = open(self.log_path, "a+b")  # closed in run()
        fh.truncate(self.c.log_bytes)
        fh.seek(self.c.log_bytes)
        self._log_fh = fh

    def _log(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, default=_json_default) + "\n"
        self._log_fh.write(line.encode())
        self._log_fh.flush()
        self.c.log_bytes = self._log_fh.tell()

    def _write_best(self) -> None:
        from hopper.weights import save_weights

        if self.best is None:
            return
        save_weights(
            self.out / "best.npz",
            self.best,
            self.spec,
            model=self.model.to_dict(),
            extra={"training": {"best": self.c.best_info, "seed": self.cfg.run.seed}},
        )

    def _simulated_seconds_max(self, stage: Stage) -> float:
        """Upper bound of the simulated time so far [s]: simulations x horizon, summed over the
        stages (a simulation stops at its fall, so the true figure is lower)."""
        done = sum(
            s.get("stage_simulations", 0) * (s.get("horizon") or 0.0)
            for s in self.c.stages
            if s["stage_index"] != stage.index
        )
        return done + self.c.stage_simulations * (stage.horizon or 0.0)

    def _write_snapshot(self, stage: Stage) -> None:
        """Save the best weights so far as ``snapshots/sims-NNNNNNNN.npz`` (``run.snapshot_every``).

        Deterministic under simulation budgets: a resumed run that replays the batch writes the
        same weights again.
        """
        from hopper.weights import save_weights

        assert self.best is not None
        self.snapshot_dir.mkdir(parents=True, exist_ok=True)
        save_weights(
            self.snapshot_dir / f"sims-{self.c.simulations:08d}.npz",
            self.best,
            self.spec,
            model=self.model.to_dict(),
            extra={
                "training": {
                    "snapshot_every": self.cfg.run.snapshot_every,
                    "simulations": self.c.simulations,
                    "candidates": self.c.candidates,
                    "simulated_seconds_max": self._simulated_seconds_max(stage),
                    "stage": stage.to_dict(),
                    "horizon": stage.horizon,
                    "best": self.c.best_info,
                    "seed": self.cfg.run.seed,
                    "wall_seconds": round(self._seconds(), 3),
                }
            },
        )

    def _checkpoint(self, why: str) -> None:
        """Write a complete checkpoint directory, then point ``latest.json`` at it."""
        self._last_checkpoint = time.monotonic()
        root = self.checkpoint_dir
        root.mkdir(parents=True, exist_ok=True)
        pointer = root / "latest.json"
        n = 0
        if pointer.exists():
            n = int(read_json(pointer)["number"]) + 1
        d = root / f"ckpt-{n:06d}"
        if d.exists():
            shutil.rmtree(d)
        d.mkdir()
        c = dataclasses.replace(
            self.c, seconds=self._seconds(), stage_seconds=self._stage_seconds()
        )
        arrays = {
            k: v
            for k, v in (
                ("current", self.current),
                ("best", self.best),
                ("pretrained", self.pretrained),
            )
            if v is not None
        }
        write_npz(d / "arrays.npz", **arrays)
        if self.optimizer is not None:
            save_state(d / "optimizer.npz", self.optimizer)
        write_json(
            d / "state.json",
            {
                "format": CHECKPOINT_FORMAT,
                "why": why,
                "stage": self.stages[c.stage_index].to_dict()
                if c.stage_index < len(self.stages)
                else None,
                "has_optimizer": self.optimizer is not None,
                "counters": dataclasses.asdict(c),
                "provenance": provenance(),
            },
        )
        write_json(pointer, {"number": n, "dir": d.name})  # the atomic commit
        self._write_best()
        for old in root.glob("ckpt-*"):
            if old.name != d.name and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)

    def verify_checkpoint(self) -> None:
        """Raise :class:`CheckpointError` unless the checkpoint a resume needs is complete."""
        self._load_checkpoint()

    def _load_checkpoint(self) -> None:
        try:
            self._read_checkpoint()
        except (ValueError, KeyError, TypeError, OSError) as exc:
            raise CheckpointError(
                f"the checkpoint in {self.checkpoint_dir} is damaged or incomplete ({exc}); "
                "start the run afresh in another directory"
            ) from None

    def _read_checkpoint(self) -> None:
        pointer = self.checkpoint_dir / "latest.json"
        if not pointer.exists():
            raise ValueError(f"{self.out}: no checkpoint to resume from")
        d = self.checkpoint_dir / str(read_json(pointer)["dir"])
        state = read_json(d / "state.json")
        if state.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{d}: not a checkpoint of format {CHECKPOINT_FORMAT!r}")
        self.c = _Counters(**state["counters"])
        arrays = read_npz(d / "arrays.npz")
        self.current = arrays.get("current")
        self.best = arrays.get("best")
        self.pretrained = arrays.get("pretrained")
        self.optimizer = load_state(d / "optimizer.npz") if state["has_optimizer"] else None
        self._stage_t0 = time.monotonic()

    def _progress_bar(self, stage: Stage) -> Any:
        if not self.progress:
            return None
        from tqdm import tqdm

        sec = getattr(self.cfg, stage.kind)
        return tqdm(
            total=sec.max_simulations or None,
            initial=self.c.stage_simulations,
            desc=f"[{stage.index}/{len(self.stages) - 1}] {stage.label}",
            unit="sim",
            file=sys.stderr,
            leave=False,
            dynamic_ncols=True,
        )

    # -- the end ----------------------------------------------------------------------------

    def _finish(self) -> TrainResult:
        from hopper.weights import save_weights

        assert self.best is not None
        learned = self.best
        save_weights(
            self.out / "learned.npz",
            learned,
            self.spec,
            model=self.model.to_dict(),
            extra={
                "training": {
                    "best": self.c.best_info,
                    "seed": self.cfg.run.seed,
                    "config": self.cfg.to_dict(),
                    "simulations": self.c.simulations,
                }
            },
        )
        report = _write_report(self, learned)
        with self._interrupts.critical():
            self.c.finished = True
            self._checkpoint("finished")
        return TrainResult(self.out, learned, report)


# -- the final report ---------------------------------------------------------------------------


def evaluation_starts(cfg: TrainConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """The first ``eval.n`` starts of the frozen evaluation set (``spec/metric.md`` §1).

    Returns ``(states (n, 12), source)``: see :func:`hopper.evalset.first_frozen_starts` (with
    its fallback when the set is missing).
    """
    starts = first_frozen_starts(cfg.eval.n, cfg.model_params())
    return starts.states, starts.describe()


def _write_report(tr: Trainer, learned: np.ndarray) -> dict[str, Any]:
    """ROS@T of Raibert's, the pretrained and the learned controller; plot; report files."""
    from hopper.analysis.ros import compare_evaluations, evaluate_controller

    cfg = tr.cfg
    t0 = time.monotonic()
    states, eval_set = evaluation_starts(cfg)
    # Nothing trains on the evaluation set (metric.md §1): count identical starts (expected 0).
    train_rows = {row.tobytes() for row in np.ascontiguousarray(tr.starts)}
    eval_set["overlap_with_training"] = sum(
        row.tobytes() in train_rows for row in np.ascontiguousarray(states)
    )
    controllers: list[tuple[str, Any]] = [("raibert", RaibertController())]
    if tr.pretrained is not None:
        controllers.append(("pretrained", NetworkController(tr.pretrained, spec=tr.spec)))
    controllers.append(("learned", NetworkController(learned, spec=tr.spec)))
    evals = {
        name: evaluate_controller(
            ctrl,
            states,
            model=tr.model,
            dt=cfg.eval.dt,
            horizons=(cfg.eval.horizon,),
            threads=cfg.run.workers,
            criterion=cfg.eval.success,
            **cfg.eval.integrator_options(),
        )
        for name, ctrl in controllers
    }
    arrays: dict[str, np.ndarray] = {"states": states}
    for name, ev in evals.items():
        arrays[f"{name}_t_fall"] = ev.t_fall
        arrays[f"{name}_success"] = ev.success[0]
    write_npz(tr.out / "eval.npz", **arrays)
    results = {name: ev.summary() for name, ev in evals.items()}
    paired = {
        f"{name}_vs_raibert": compare_evaluations(evals[name], evals["raibert"]).to_dict()
        for name in evals
        if name != "raibert"
    }
    plot_path: str | None = None
    try:
        from hopper.viz.learning import plot_learning_curve

        # Named relative to the run directory, as every file of the report.
        plot_path = plot_learning_curve(tr.log_path, tr.out / "learning_curve.png").name
    except ValueError as exc:  # an empty log (no optimisation stage ran): no curve
        plot_path = None
        tr_note = str(exc)
    else:
        tr_note = ""
    report = {
        "format": "hopper-train-report-1",
        "eval": {
            "set": eval_set,
            "horizon": cfg.eval.horizon,
            "dt": cfg.eval.dt,
            **cfg.eval.integrator_options(),
            "seconds": round(time.monotonic() - t0, 3),
        },
        "results": results,
        "paired": paired,
        "training": {
            "seed": cfg.run.seed,
            "n_starts": int(tr.starts.shape[0]),
            "simulations": tr.c.simulations,
            "candidates": tr.c.candidates,
            # Wall time of pretraining and optimisation (the final evaluation is eval.seconds).
            "wall_seconds": tr.c.stages[-1]["wall_seconds"] if tr.c.stages else 0.0,
            "budget_exhausted": tr.c.budget_exhausted,
            "best": tr.c.best_info,
            "pretrain": tr.c.pretrain,
            "stages": tr.c.stages,
        },
        "learning_curve": plot_path,
        "learning_curve_note": tr_note,
        "config": cfg.to_dict(),
        "provenance": provenance(),
    }
    write_json(tr.out / "report.json", report)
    from hopper.analysis.pages import write_text

    write_text(tr.out / "report.md", _report_markdown(report))
    return report


def _report_markdown(r: dict[str, Any]) -> str:
    """``report.md``: the page of :func:`_report_blocks` (:mod:`hopper.analysis.pages`)."""
    from hopper.analysis.pages import to_markdown

    return to_markdown(_report_blocks(r))


def _report_blocks(r: dict[str, Any]) -> list[Any]:
    """The training report as :class:`hopper.analysis.pages.Block`, from ``report.json``."""
    from hopper.analysis.pages import Block

    ev, tr = r["eval"], r["training"]
    es = ev["set"]
    b = [
        Block("heading", "Training report", level=1),
        Block(
            "para",
            f"ROS@{ev['horizon']:g}s on {es['used']} starts of "
            + (
                f"the frozen evaluation set (v{es.get('version')}, SHA-256 `{es.get('sha256')}`)"
                if "sha256" in es
                else f"a **fallback** set ({es['source']}; seed {es['seed']})"
            )
            + f", RK4 dt = {ev['dt']:g} s.",
        ),
        Block(
            "table",
            header=(
                "controller",
                "successes",
                "ROS",
                "95% interval",
                "area [rad²]",
                "mean survival [s]",
            ),
            rows=tuple(
                (
                    name,
                    f"{s['successes']}/{s['n']}",
                    f"{s['ros']:.4f}",
                    f"[{s['ros_ci_low']:.4f}, {s['ros_ci_high']:.4f}]",
                    f"{s['area']:.2f}",
                    f"{s['rmst']:.3f}",
                )
                for name, s in r["results"].items()
            ),
        ),
        Block(
            "para", "Paired with Raibert's controller (exact McNemar test on the discordant pairs):"
        ),
        Block(
            "para",
            "\n".join(
                f"- {key}: both {p['both']}, only {key.split('_vs_')[0]} {p['only_a']}, "
                f"only raibert {p['only_b']}, neither {p['neither']}; p = {p['mcnemar_p']:.3g}"
                for key, p in r["paired"].items()
            ),
        ),
        Block("heading", "Training"),
    ]
    pre = tr["pretrain"]
    items = [
        f"- seed {tr['seed']}, {tr['n_starts']} training starts; {tr['simulations']} simulations "
        f"({tr['candidates']} candidates x starts) in {tr['wall_seconds']:.0f} s of wall time.",
        f"- starting network: {pre.get('source')}."
        + (
            f" Imitation MSE {pre['mse_before']:.4g} -> {pre['mse_after']:.4g} on "
            f"{pre['n_states']} states (RMSE {pre['rmse_u0']:.1f} N m, {pre['rmse_u1']:.3f} m/s)."
            if "mse_after" in pre
            else ""
        ),
        f"- on the training starts at T = {pre.get('train_horizon')} s: Raibert survives "
        f"{pre.get('raibert_train_survivors')}, the starting network "
        f"{pre.get('network_train_survivors')} of {tr['n_starts']}.",
    ]
    if tr["budget_exhausted"]:
        items.append(
            f"- the run's budget ran out ({tr['budget_exhausted']}); later stages skipped."
        )
    best = tr["best"]
    if best.get("reward") is not None:
        items.append(
            f"- learned network: best candidate of stage {best['stage']} ({best['kind']}, "
            f"T = {best['horizon']} s), R = {best['reward']:.3f} "
            f"of at most {best['max_reward']:.3f}."
        )
    b.append(Block("para", "\n".join(items)))
    rows = []
    for s in tr["stages"]:
        if s["stage"] == "pretrain":
            continue
        stop = s.get("stop") or {"skipped": s.get("skipped")}
        br = s.get("best_reward")
        frac = f"{br / s['max_reward']:.3f}" if br is not None and s.get("max_reward") else "-"
        rows.append(
            (
                str(s["stage"]), str(s["horizon"]), json.dumps(stop),
                str(s.get("stage_candidates", 0)), frac,
            )
        )  # fmt: skip
    b.append(
        Block(
            "table",
            header=("stage", "T [s]", "stop", "candidates", "best R / max"),
            rows=tuple(rows),
        )
    )
    if r.get("learning_curve"):
        b.append(Block("image", "learning curve", src=Path(r["learning_curve"]).name))
    return b


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"cannot write {type(o).__name__} as JSON")


def train(
    cfg: TrainConfig,
    out_dir: str | Path,
    *,
    resume: bool = False,
    backend: Backend | None = None,
    progress: bool = False,
) -> TrainResult:
    """Run the stages of ``cfg`` (paper §5 or a population method) in ``out_dir`` (see the
    module docstring)."""
    return Trainer(cfg, out_dir, backend=backend, progress=progress).run(resume=resume)
