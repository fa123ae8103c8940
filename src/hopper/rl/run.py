"""PPO as a ``hopper train`` method: a TOML configuration and a resumable run directory.

``hopper train --config configs/ppo.toml --out DIR`` runs :func:`hopper.rl.ppo.train_ppo` with
the run-directory conventions of the paper's recipe and the population methods:

* ``config.json``: the resolved configuration, the seed, the versions;
* ``log.jsonl``: one line per PPO rollout (the learning-curve row: environment steps,
  simulated seconds, episodes, mean episode length, wall time);
* ``checkpoint/``: the PPO model (policy, value function, optimiser state) and the record so
  far, written atomically every ``run.checkpoint_seconds`` and on Ctrl-C; ``--resume``
  continues from it (the environments restart from fresh drops: the resumed run is not
  bit-identical to an uninterrupted one, while an uninterrupted run is bit-reproducible for a
  seed with the same code and thread settings);
* ``best.npz``: the deterministic policy exported into the kernel
  (:class:`hopper.controllers.MlpController`): the final one, or with ``[select] every > 0``
  the best of the checkpoints measured on validation drops (:class:`SelectSettings`; the best
  so far is ``selected.npz``); with ``policy.zip`` (the final PPO model) and
  ``training.json``;
* ``learning_curve.png``, ``report.json`` and ``report.md``: ROS under ``com``, ``clear`` and
  ``upright`` of the policy and of Raibert's controller on the first ``eval.n`` frozen starts.

A run may train in stages (``[[stages]]``, :attr:`PPORunConfig.stages`): each stage changes some
of ``[ppo]``'s settings (a longer horizon, a lower learning rate, a budget of its own) and starts
from the previous stage's whole PPO model (actor, critic and action noise, as ``warm_start`` of a
``policy.zip``).  Stage ``k`` trains in ``stageK/`` (its own ``log.jsonl``, ``checkpoint/``,
``policy.zip``, ``training.json``); ``--resume`` skips finished stages and continues the current
one; the run's ``best.npz``, ``policy.zip`` and report are the last stage's, and its learning
curve shows every stage.  Two ``hopper train`` runs, the second warm-started from the first's
``policy.zip``, give the same bits.

The TOML sections: ``[schedule] method = "ppo"``; ``[run]`` (``seed``, ``checkpoint_seconds``);
``[ppo]`` (every field of :class:`hopper.rl.ppo.PPOSettings` but the seed); ``[[stages]]``
(optional: per stage, changes to ``[ppo]``; ``--set stages.K.key=value`` changes stage K,
counted from 1); ``[eval]`` (``n``,
``horizons``, ``dt``, ``success``); ``[select]`` (:class:`SelectSettings`); ``[export]``
(:class:`ExportSettings`: ``reflex = true`` puts the righting reflex in front of the exported
networks).  Nothing here
prints; :func:`run_ppo` reports through its ``log`` callback.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hopper.adaptive import DEFAULT_INTEGRATOR
from hopper.config import ConfigError, with_recorded_integrators, without_rk4_keys
from hopper.integrate import CRITERIA, integrator_keywords
from hopper.rl.ppo import PPOSettings

__all__ = [
    "ExportSettings",
    "PPORunConfig",
    "has_checkpoint",
    "is_ppo_config",
    "ppo_config_from_dict",
    "ppo_config_from_record",
    "run_ppo",
    "training_totals",
]

CHECKPOINT_DIR = "checkpoint"
_SECTIONS = ("schedule", "run", "ppo", "stages", "eval", "select", "export")
#: Settings a stage may not change: the seed is the run's, a later stage starts from the one
#: before it.
STAGE_FIXED = ("seed", "warm_start")


@dataclass(frozen=True)
class EvalSettings:
    """The final report's evaluation (metric.md §2-§3)."""

    n: int = field(default=10000, metadata={"doc": "the first n starts of the frozen set"})
    horizons: tuple[float, ...] = field(
        default=(5.0, 20.0), metadata={"unit": "s", "doc": "horizons; the first is the headline"}
    )
    dt: float = field(default=1e-4, metadata={"unit": "s", "source": "model.md §9"})
    success: str = field(default="upright", metadata={"doc": "criterion of the headline"})
    integrator: str = field(
        default=DEFAULT_INTEGRATOR,
        metadata={"doc": "rk4 (step dt) or adaptive (dt is only its grid)"},
    )
    rtol: float = field(default=1e-7, metadata={"doc": "adaptive: relative tolerance"})
    atol: float = field(default=1e-9, metadata={"doc": "adaptive: absolute tolerance"})

    def __post_init__(self) -> None:
        if not (isinstance(self.n, int) and not isinstance(self.n, bool) and self.n >= 1):
            raise ConfigError("eval.n", self.n, "a positive number of starts")
        hs = tuple(float(h) for h in self.horizons)
        if not hs or not all(math.isfinite(h) and h > 0 for h in hs):
            raise ConfigError("eval.horizons", self.horizons, "positive seconds, e.g. [5.0, 20.0]")
        object.__setattr__(self, "horizons", hs)
        if not (isinstance(self.dt, int | float) and math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError("eval.dt", self.dt, "a positive step [s]")
        if self.success not in CRITERIA:
            raise ConfigError("eval.success", self.success, f"one of {', '.join(CRITERIA)}")
        _check_integrator("eval", self.integrator, self.rtol, self.atol)

    def integrator_options(self) -> dict[str, Any]:
        """Keywords of :func:`hopper.analysis.ros.evaluate_controller` for the integrator."""
        return integrator_keywords(self.integrator, self.rtol, self.atol)

    def to_dict(self) -> dict[str, Any]:
        """Every key; the integrator's only when it is not RK4 (so that the records of earlier
        runs keep their keys; :func:`ppo_config_from_record` reads their absence as RK4)."""
        return without_rk4_keys({**dataclasses.asdict(self), "horizons": list(self.horizons)})


def _check_integrator(section: str, integrator: Any, rtol: Any, atol: Any) -> None:
    if integrator not in ("rk4", "adaptive"):
        raise ConfigError(f"{section}.integrator", integrator, "one of rk4, adaptive")
    for key, v in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise ConfigError(f"{section}.{key}", v, "a positive tolerance")


@dataclass(frozen=True)
class SelectSettings:
    """Checkpoint selection: keep the policy that does best on validation starts.

    Single PPO checkpoints are noisy: continued past its best point a run can lose much of
    what it had (see README, section "Headline", the two stages).  Every ``every`` simulated
    seconds the deterministic policy is measured on ``n`` random drops of the paper's
    distribution drawn with seed ``seed`` (never the frozen evaluation set, metric.md §1), on
    the plant and terrain it trains on, under ``success`` at ``horizon``; ``best.npz`` is the
    best of these and the final policy.

    ``horizons`` scores the mean ROS over several horizons instead (one simulation to the
    longest; e.g. ``[5, 20]`` to prefer checkpoints that are upright soon as well as late).
    ``worlds`` > 0 measures on that many worlds drawn from the training's domain randomisation
    (``ppo.dr_*``, :class:`hopper.gym.randomize.Randomization`, seeded by ``seed``), ``n //
    worlds`` drops each, the drop start computed for each world's plant: a robust controller
    is then chosen for how it holds up over the randomised plants, terrain and pushes rather
    than on the nominal plant alone.
    """

    every: float = field(
        default=0.0, metadata={"unit": "s", "doc": "simulated s between measures (0: off)"}
    )
    n: int = field(default=300, metadata={"doc": "validation drops"})
    seed: int = field(default=777, metadata={"doc": "seed of the validation drops"})
    horizon: float = field(default=20.0, metadata={"unit": "s"})
    dt: float = field(
        default=5e-4, metadata={"unit": "s", "doc": "RK4 step of the measures (adaptive: grid)"}
    )
    success: str = field(default="upright", metadata={"doc": "criterion of the measures"})
    horizons: tuple[float, ...] = field(
        default=(),
        metadata={"unit": "s", "doc": "score the mean ROS over these horizons (default: horizon)"},
    )
    worlds: int = field(
        default=0,
        metadata={"doc": "validation worlds drawn from the domain randomisation (0: nominal)"},
    )
    integrator: str = field(
        default=DEFAULT_INTEGRATOR,
        metadata={"doc": "rk4 (step dt) or adaptive (dt is only its grid)"},
    )
    rtol: float = field(default=1e-7, metadata={"doc": "adaptive: relative tolerance"})
    atol: float = field(default=1e-9, metadata={"doc": "adaptive: absolute tolerance"})

    def __post_init__(self) -> None:
        hs = self.horizons
        if isinstance(hs, list):
            hs = tuple(hs)
            object.__setattr__(self, "horizons", hs)
        if not isinstance(hs, tuple) or not all(
            isinstance(h, int | float) and not isinstance(h, bool) and math.isfinite(h) and h > 0
            for h in hs
        ):
            raise ConfigError("select.horizons", self.horizons, "a list of positive seconds")
        if not (
            isinstance(self.worlds, int) and not isinstance(self.worlds, bool) and self.worlds >= 0
        ):
            raise ConfigError("select.worlds", self.worlds, "a non-negative integer (0: nominal)")
        if self.worlds > self.n:
            raise ConfigError("select.worlds", self.worlds, f"at most select.n = {self.n}")
        if not (
            isinstance(self.every, int | float) and math.isfinite(self.every) and self.every >= 0
        ):
            raise ConfigError("select.every", self.every, "simulated seconds >= 0 (0: off)")
        if not (isinstance(self.n, int) and not isinstance(self.n, bool) and self.n >= 1):
            raise ConfigError("select.n", self.n, "a positive number of drops")
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise ConfigError("select.seed", self.seed, "a non-negative integer")
        for name in ("horizon", "dt"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"select.{name}", v, "a positive number of seconds")
        if self.success not in CRITERIA:
            raise ConfigError("select.success", self.success, f"one of {', '.join(CRITERIA)}")
        _check_integrator("select", self.integrator, self.rtol, self.atol)

    def to_dict(self) -> dict[str, Any]:
        """Every key; the integrator's only when it is not RK4 (as :meth:`EvalSettings.to_dict`)."""
        return without_rk4_keys(dataclasses.asdict(self))


@dataclass(frozen=True)
class ExportSettings:
    """What is put around the trained networks in the exported controller (``best.npz``).

    ``reflex``: the righting reflex of :mod:`hopper.controllers.reflex` (at its default
    settings) acts first in a drop's first flight, the networks everywhere else (README,
    section "The righting reflex").  The networks are trained without it (the environment's
    episodes are not changed); the checkpoint selection and the final report measure the
    controller as exported, reflex included.
    """

    reflex: bool = field(
        default=False, metadata={"doc": "put the righting reflex in front of the networks"}
    )

    def __post_init__(self) -> None:
        if not isinstance(self.reflex, bool):
            raise ConfigError("export.reflex", self.reflex, "true or false")

    def apply(self, controller: Any) -> Any:
        """``controller`` (an :class:`hopper.controllers.MlpController`) as exported."""
        return controller.behind_reflex() if self.reflex else controller


@dataclass(frozen=True)
class PPORunConfig:
    """A resolved PPO training configuration."""

    ppo: PPOSettings
    eval: EvalSettings = field(default_factory=EvalSettings)
    checkpoint_seconds: float = field(default=60.0, metadata={"unit": "s"})
    select: SelectSettings = field(default_factory=SelectSettings)
    export: ExportSettings = field(default_factory=ExportSettings)
    stages: tuple[tuple[tuple[str, Any], ...], ...] = field(
        default=(),
        metadata={"doc": "per stage, changes to ppo (empty: one stage, ppo itself); stage k > 1 "
                  "starts from stage k - 1's model"},
    )  # fmt: skip

    #: Keys a ``--resume`` may change (how the run executes, not what it learns).
    RESUME_KEYS = ("run.checkpoint_seconds", "ppo.threads", "ppo.torch_threads")

    def to_dict(self) -> dict[str, Any]:
        ppo = self.ppo.to_dict()
        seed = ppo.pop("seed")
        return {
            "schedule": {"method": "ppo"},
            "run": {"seed": seed, "checkpoint_seconds": self.checkpoint_seconds},
            "ppo": ppo,
            "eval": self.eval.to_dict(),
            "select": self.select.to_dict(),
            # Only when staged, so that the records of one-stage runs keep their keys.
            **({"stages": [dict(c) for c in self.stages]} if self.stages else {}),
            # Only when it changes the export, for the same reason.
            **({"export": dataclasses.asdict(self.export)} if self.export.reflex else {}),
        }

    def changed_keys(self, other: PPORunConfig) -> list[str]:
        """The dotted keys (``ppo.horizon``, ``stages.2``) in which ``other`` trains otherwise:
        every key of :meth:`to_dict` but :attr:`RESUME_KEYS`."""
        a, b = _flat(self.to_dict()), _flat(other.to_dict())
        return [k for k in {**a, **b} if a.get(k) != b.get(k) and k not in self.RESUME_KEYS]

    def stage_settings(
        self, previous_policy: Callable[[int], str] | None = None
    ) -> list[PPOSettings]:
        """The settings of each stage (one: ``ppo``).  Stage ``k > 1`` warm-starts from
        ``previous_policy(k - 1)``, the path of stage ``k - 1``'s ``policy.zip`` (a
        placeholder when not given)."""
        if not self.stages:
            return [self.ppo]
        out = []
        for k, changes in enumerate(self.stages, start=1):
            s = self.ppo.replace(**dict(changes))
            if k > 1:
                prev = previous_policy(k - 1) if previous_policy else f"stage{k - 1}/policy.zip"
                s = s.replace(warm_start=prev)
            out.append(s)
        return out


def _flat(d: dict[str, Any]) -> dict[str, Any]:
    # Sections by key; an array of tables ([[stages]]) by table number, counted from 1.
    flat: dict[str, Any] = {}
    for sec, body in d.items():
        if isinstance(body, list):
            for k, table in enumerate(body, start=1):
                flat[f"{sec}.{k}"] = table
        else:
            flat.update({f"{sec}.{k}": v for k, v in body.items()})
    return flat


def has_checkpoint(out: Path) -> bool:
    """Whether ``out`` holds a PPO run's checkpoint: its own, or a stage's (``stageK/``)."""
    return any((d / CHECKPOINT_DIR / "record.json").is_file() for d in (out, *out.glob("stage*")))


def is_ppo_config(data: Mapping[str, Any]) -> bool:
    """Whether a configuration's ``schedule.method`` is ``ppo``."""
    schedule = data.get("schedule")
    return isinstance(schedule, Mapping) and schedule.get("method") == "ppo"


#: The sections whose ``integrator`` a record may leave out (:func:`ppo_config_from_record`).
INTEGRATOR_SECTIONS = ("ppo", "eval", "select")


def ppo_config_from_record(data: Mapping[str, Any]) -> PPORunConfig:
    """:func:`ppo_config_from_dict` of a recorded configuration (a run directory's
    ``config.json``): a section without an ``integrator`` key was recorded at RK4."""
    return ppo_config_from_dict(with_recorded_integrators(data, INTEGRATOR_SECTIONS))


def ppo_config_from_dict(data: Mapping[str, Any]) -> PPORunConfig:
    """Check and resolve a PPO configuration (``ConfigError`` naming the key on bad input)."""
    for sec in data:
        if sec not in _SECTIONS:
            raise ConfigError(sec, data[sec], f"sections of a PPO run: {', '.join(_SECTIONS)}")
    run = dict(data.get("run", {}))
    for k in run:
        if k not in ("seed", "checkpoint_seconds"):
            raise ConfigError(f"run.{k}", run[k], "run keys of PPO: seed, checkpoint_seconds")
    extra = set(data.get("schedule", {})) - {"method"}
    if extra:
        raise ConfigError(f"schedule.{sorted(extra)[0]}", None, "PPO's schedule has only method")
    ppo = dict(data.get("ppo", {}))
    if "seed" in ppo:
        raise ConfigError("ppo.seed", ppo["seed"], "the seed is run.seed")
    known = {f.name for f in dataclasses.fields(PPOSettings)} - {"seed"}
    for k in ppo:
        if k not in known:
            raise ConfigError(f"ppo.{k}", ppo[k], f"PPO settings: {', '.join(sorted(known))}")
    try:
        settings = PPOSettings.from_dict({**ppo, "seed": run.get("seed", 0)})
    except (ValueError, TypeError) as exc:
        raise ConfigError("ppo", ppo, str(exc)) from None
    stages = _stages_from(data.get("stages", ()), ppo, run.get("seed", 0), known)
    ev = dict(data.get("eval", {}))
    eval_known = {f.name for f in dataclasses.fields(EvalSettings)}
    for k in ev:
        if k not in eval_known:
            raise ConfigError(f"eval.{k}", ev[k], f"eval keys: {', '.join(sorted(eval_known))}")
    if "horizons" in ev:
        ev["horizons"] = tuple(ev["horizons"])
    cps = run.get("checkpoint_seconds", 60.0)
    if not (isinstance(cps, int | float) and math.isfinite(cps) and cps > 0):
        raise ConfigError("run.checkpoint_seconds", cps, "a positive number of seconds")
    sel = dict(data.get("select", {}))
    sel_known = {f.name for f in dataclasses.fields(SelectSettings)}
    for k in sel:
        if k not in sel_known:
            raise ConfigError(f"select.{k}", sel[k], f"select keys: {', '.join(sorted(sel_known))}")
    exp = dict(data.get("export", {}))
    exp_known = {f.name for f in dataclasses.fields(ExportSettings)}
    for k in exp:
        if k not in exp_known:
            raise ConfigError(f"export.{k}", exp[k], f"export keys: {', '.join(sorted(exp_known))}")
    return PPORunConfig(
        ppo=settings, eval=EvalSettings(**ev), checkpoint_seconds=float(cps),
        select=SelectSettings(**sel), export=ExportSettings(**exp), stages=stages,
    )  # fmt: skip


def _stages_from(
    raw: Any, ppo: Mapping[str, Any], seed: Any, known: set[str]
) -> tuple[tuple[tuple[str, Any], ...], ...]:
    """``[[stages]]`` checked: a list of tables of PPO settings, each valid over ``[ppo]``."""
    if not isinstance(raw, list | tuple):
        raise ConfigError("stages", raw, "a list of stage tables ([[stages]])")
    out = []
    for k, table in enumerate(raw, start=1):
        if not isinstance(table, Mapping):
            raise ConfigError(f"stages.{k}", table, "a table of PPO settings")
        for key, value in table.items():
            if key in STAGE_FIXED:
                raise ConfigError(
                    f"stages.{k}.{key}", value,
                    "the run's: the seed is run.seed, and stage k > 1 starts from stage k - 1",
                )  # fmt: skip
            if key not in known:
                raise ConfigError(
                    f"stages.{k}.{key}", value, f"PPO settings: {', '.join(sorted(known))}"
                )
        try:
            PPOSettings.from_dict({**ppo, **table, "seed": seed})
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"stages.{k}", dict(table), str(exc)) from None
        out.append(tuple((str(key), value) for key, value in table.items()))
    return tuple(out)


def _atomic_write_text(path: Path, text: str) -> None:
    from hopper.io import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def run_ppo(
    cfg: PPORunConfig,
    out: Path,
    *,
    resume: bool = False,
    log: Callable[[str], object] | None = None,
    progress_seconds: float = 30.0,
    on_row: Callable[[int, dict[str, float]], object] | None = None,
) -> dict[str, Any]:
    """Train (or resume) PPO in ``out``, export, evaluate and report; returns the report.

    ``on_row(stage, row)`` receives every learning-curve row (stage counted from 1; ``row`` as
    in ``log.jsonl``, its counters the stage's own): where a caller keeps a progress bar.

    A staged configuration (:attr:`PPORunConfig.stages`) trains its stages one after the other,
    stage ``k`` in ``out/stageK`` from stage ``k - 1``'s ``policy.zip``; ``resume`` skips the
    finished stages.  ``log`` receives a line at the start of each stage, at most every
    ``progress_seconds`` during training (what step, how far along), and at each later step.
    Raises ``KeyboardInterrupt`` after writing a checkpoint when interrupted.
    """
    from hopper.io import provenance, write_json
    from hopper.rl.ppo import export_controller, save_run

    say = log if log is not None else (lambda _msg: None)
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        write_json(
            out / "config.json",
            {
                "format": "hopper-train-config-1",
                "config": cfg.to_dict(),
                "seeds": {"run.seed": cfg.ppo.seed, "note": "PPO, torch and the drops"},
                "provenance": provenance(),
            },
        )
        (out / "log.jsonl").unlink(missing_ok=True)
    staged = bool(cfg.stages)

    def stage_dir(k: int) -> Path:
        return out / f"stage{k}" if staged else out

    stages = cfg.stage_settings(lambda k: str(stage_dir(k) / "policy.zip"))
    picker = _Picker(cfg, out) if cfg.select.every > 0 else None
    records: list[dict[str, Any]] = []
    model: Any = None
    for k, settings in enumerate(stages, start=1):
        d = stage_dir(k)
        label = f"train (stage {k} of {len(stages)})" if staged else "train"
        last = k == len(stages)
        model, record = _train_stage(
            settings, d, cfg.checkpoint_seconds, resume=resume, say=say, label=label,
            progress_seconds=progress_seconds, picker=picker if last else None,
            run_log=out / "log.jsonl" if staged else None, stage=k, on_row=on_row,
        )  # fmt: skip
        if staged:
            save_run(d, model, record)
        records.append(record)
    record = records[-1]
    if staged:
        record = {**record, "stages": [_short(r) for r in records]}
    save_run(out, model, record)
    controller = cfg.export.apply(export_controller(model, record))
    from hopper.weights import save_controller

    extra: dict[str, Any] = {"training": _short(record)}
    if cfg.export.reflex:
        extra["export"] = {
            "reflex": "the righting reflex of hopper.controllers.reflex (default settings) in "
            "front of the trained networks, which were trained without it"
        }
    if picker is not None:
        final_score = picker.score(controller)
        say(f"select: final policy {100 * final_score:.1f}%; best {100 * picker.best:.1f}% "
            f"at {picker.best_at:.0f} simulated s")  # fmt: skip
        extra["selection"] = picker.summary(final_score)
        if picker.best > final_score and picker.best_controller is not None:
            controller = picker.best_controller
    save_controller(out / "best.npz", controller, extra=extra)
    from hopper.viz.learning import plot_ppo_curve

    plot_ppo_curve(records, out / "learning_curve.png")
    numerics = (
        f"dt {cfg.eval.dt:g} s"
        if cfg.eval.integrator == "rk4"
        else f"adaptive, rtol {cfg.eval.rtol:g}, atol {cfg.eval.atol:g}"
    )
    say(f"evaluate: {cfg.eval.n} frozen starts, {numerics}, under {cfg.eval.success}")
    report = _evaluate(cfg, controller, record, out, say=say, progress_seconds=progress_seconds)
    return report


def _train_stage(
    s: PPOSettings,
    out: Path,
    checkpoint_seconds: float,
    *,
    resume: bool,
    say: Callable[[str], object],
    label: str,
    progress_seconds: float,
    picker: _Picker | None,
    run_log: Path | None,
    stage: int,
    on_row: Callable[[int, dict[str, float]], object] | None,
) -> tuple[Any, dict[str, Any]]:
    """One PPO training in ``out`` (its ``log.jsonl`` and ``checkpoint/``): from the checkpoint
    there when ``resume`` and it exists, else afresh.  ``run_log`` also receives every
    learning-curve row, tagged with ``stage``."""
    from hopper.rl.ppo import train_ppo

    out.mkdir(parents=True, exist_ok=True)
    ck = out / CHECKPOINT_DIR
    resume_state: dict[str, Any] | None = None
    if resume and (ck / "record.json").is_file():
        record = json.loads((ck / "record.json").read_text(encoding="utf-8"))
        resume_state = {"model": ck / "model.zip", "record": record}
        say(f"{label}: resuming from {record['env_steps']} environment steps")
    elif run_log is not None:
        # A stage starting afresh (a staged run's own directory): no rows of an earlier try.
        (out / "log.jsonl").unlink(missing_ok=True)
    last = {"checkpoint": time.monotonic(), "said": 0.0}

    def checkpoint(model: Any, record: dict[str, Any]) -> None:
        ck.mkdir(exist_ok=True)
        tmp = ck / "model.tmp.zip"
        model.save(tmp)
        os.replace(tmp, ck / "model.zip")
        _atomic_write_text(ck / "record.json", json.dumps(record))

    def on_rollout(model: Any, record: dict[str, Any]) -> None:
        row = record["curve"][-1]
        with open(out / "log.jsonl", "a", encoding="utf-8") as fh:
            fh.write(json.dumps(row) + "\n")
        if run_log is not None:
            with open(run_log, "a", encoding="utf-8") as fh:
                fh.write(json.dumps({"stage": stage, **row}) + "\n")
        if on_row is not None:
            on_row(stage, row)
        now = time.monotonic()
        if now - last["checkpoint"] >= checkpoint_seconds:
            checkpoint(model, record)
            last["checkpoint"] = now
        if now - last["said"] >= progress_seconds:
            last["said"] = now
            done = row["simulated_s"] / s.sim_seconds
            say(
                f"{label}: {row['simulated_s']:.0f} of {s.sim_seconds:.0f} simulated s "
                f"({100 * min(done, 1.0):.0f}%), {int(row['episodes'])} episodes, mean episode "
                f"{row['mean_episode_s']:.2f} s, {row['wall_s']:.0f} s wall"
            )
        state["model"], state["record"] = model, record
        if picker is not None and row["simulated_s"] >= picker.next_at:
            picker.measure(model, record, say)

    state: dict[str, Any] = {}
    say(
        f"{label}: PPO, {s.sim_seconds:g} simulated s, {s.n_envs} hoppers, horizon "
        f"{s.horizon:g} s, terminate on {s.terminate_on}, warm start {s.warm_start or 'none'}"
    )
    try:
        model, record = train_ppo(s, on_rollout=on_rollout, resume=resume_state)
    except KeyboardInterrupt:
        if "model" in state:
            checkpoint(state["model"], state["record"])
        raise
    checkpoint(model, record)
    return model, record


class _Picker:
    """The validation measures of :class:`SelectSettings` and the best policy so far."""

    def __init__(self, cfg: PPORunConfig, out: Path) -> None:
        from hopper.initial_conditions import sample_starts

        self.cfg = cfg.select
        self.export = cfg.export
        model, world = cfg.ppo.plant_and_world()
        rng = np.random.default_rng(self.cfg.seed)
        #: (model, world, starts) per validation world: the training's plant and terrain, or
        #: ``worlds`` draws of its domain randomisation around them.
        self.worlds: list[tuple[Any, Any, np.ndarray]] = []
        if self.cfg.worlds == 0:
            self.worlds.append((model, world, sample_starts(self.cfg.n, rng, model)[2]))
        else:
            from hopper.rl.ppo import randomization
            from hopper.world import World

            dr = randomization(cfg.ppo)
            if dr is None:
                raise ConfigError(
                    "select.worlds", self.cfg.worlds,
                    "0 without domain randomisation (every ppo.dr_* is off)",
                )  # fmt: skip
            per = self.cfg.n // self.cfg.worlds
            for _ in range(self.cfg.worlds):
                w = dr.draw(rng, model, cfg.ppo.control_dt)
                terrain = w.terrain if w.terrain is not None else world.terrain
                drawn = World(terrain=terrain, pushes=w.pushes)
                self.worlds.append((w.model, drawn, sample_starts(per, rng, w.model)[2]))
        self.horizons = self.cfg.horizons or (self.cfg.horizon,)
        self.next_at = self.cfg.every
        self.best = -1.0
        self.best_at = 0.0
        self.best_controller: Any = None
        self.points: list[dict[str, Any]] = []
        self.out = out

    def score(self, controller: Any) -> float:
        """The ROS under ``success`` pooled over the validation worlds' drops, averaged over
        the horizons."""
        return _mean_score(self.by_horizon(controller))

    def by_horizon(self, controller: Any) -> dict[str, float]:
        """The pooled ROS at each horizon (keyed ``f"{T:g}"``); :meth:`score` is their mean.
        Kept per horizon in the record, so a run shows what another choice of horizons would
        have picked among the same checkpoints."""
        from hopper.analysis.ros import evaluate_controller

        successes = np.zeros(len(self.horizons))
        total = 0
        for model, world, starts in self.worlds:
            ev = evaluate_controller(
                controller, starts, model=model, world=world, dt=self.cfg.dt,
                horizons=self.horizons, threads=0, criterion=self.cfg.success,
                **integrator_keywords(self.cfg.integrator, self.cfg.rtol, self.cfg.atol),
            )  # fmt: skip
            successes += [np.count_nonzero(ev.success_for(self.cfg.success, T))
                          for T in self.horizons]  # fmt: skip
            total += starts.shape[0]
        return {f"{T:g}": float(k / total) for T, k in zip(self.horizons, successes, strict=True)}

    def measure(self, model: Any, record: dict[str, Any], say: Callable[[str], object]) -> None:
        from hopper.rl.ppo import export_controller
        from hopper.weights import save_controller

        sim = float(record["curve"][-1]["simulated_s"])
        controller = self.export.apply(export_controller(model, record))
        by_horizon = self.by_horizon(controller)
        ros = _mean_score(by_horizon)
        # The stage's wall time at the checkpoint too: validation ROS against wall time.
        self.points.append(
            {"simulated_s": sim, "wall_s": float(record["curve"][-1]["wall_s"]), "ros": ros,
             "ros_by_horizon": by_horizon}
        )  # fmt: skip
        if ros > self.best:
            self.best, self.best_at, self.best_controller = ros, sim, controller
            save_controller(self.out / "selected.npz", controller,
                            extra={"selection": self.summary(None)})  # fmt: skip
        at = ",".join(f"{h:g}" for h in self.horizons)
        where = f" in {self.cfg.worlds} randomised worlds" if self.cfg.worlds else ""
        say(f"select: {sim:.0f} simulated s: {self.cfg.success}@{at}s{where} "
            f"{100 * ros:.1f}% on {self.cfg.n} validation drops (best {100 * self.best:.1f}% "
            f"at {self.best_at:.0f} s)")  # fmt: skip
        self.next_at = sim + self.cfg.every

    def summary(self, final: float | None) -> dict[str, Any]:
        return {
            "settings": dataclasses.asdict(self.cfg),
            "starts": "numpy.random.default_rng(select.seed), paper §5.3 distribution"
            + (", after each world's draw of the domain randomisation" if self.cfg.worlds else ""),
            "worlds": [
                {"plant": m.to_dict(), "world": w.to_dict(), "drops": int(x.shape[0])}
                for m, w, x in self.worlds
            ],
            "points": list(self.points),
            "best": self.best,
            "best_at_simulated_s": self.best_at,
            "final": final,
            "chosen": None if final is None else ("final" if final >= self.best else "best"),
        }


def training_totals(training: Mapping[str, Any]) -> dict[str, float]:
    """Simulated seconds, wall time [s], episodes and environment steps of a PPO run's
    training record, summed over its stages (``training["stages"]``) when it has them."""
    stages = training.get("stages") or [training]
    return {
        key: sum(float(st[key]) for st in stages)
        for key in ("simulated_seconds", "wall_s", "episodes", "env_steps")
    }


def _mean_score(by_horizon: dict[str, float]) -> float:
    """The selection score: the mean of the per-horizon ROS (in the horizons' order)."""
    return float(np.mean(np.array(list(by_horizon.values()))))


def _short(record: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in record.items() if k != "curve"}


def _final_evaluations(
    cfg: PPORunConfig,
    controllers: dict[str, Any],
    states: np.ndarray,
    model: Any,
    world: Any,
    *,
    say: Callable[[str], object],
    progress_seconds: float,
) -> dict[str, Any]:
    """``eval``'s evaluation of each controller on ``states``; ``say`` gets how far along at
    most every ``progress_seconds``, so a log file, not only a terminal, shows it moving."""
    from hopper.analysis.ros import evaluate_controller

    t0 = time.monotonic()
    n = states.shape[0]
    evals = {}
    for name, c in controllers.items():
        done = [0.0, time.monotonic()]

        def advance(k: int, name: str = name, done: list[float] = done) -> None:
            done[0] += k
            if time.monotonic() - done[1] >= progress_seconds:
                done[1] = time.monotonic()
                say(f"evaluate: {name}: {int(done[0])} of {n} starts "
                    f"({100 * done[0] / n:.0f}%), {time.monotonic() - t0:.0f} s")  # fmt: skip

        evals[name] = evaluate_controller(
            c, states, model=model, world=world, dt=cfg.eval.dt, horizons=cfg.eval.horizons,
            threads=0, criterion=cfg.eval.success, progress=advance,
            **cfg.eval.integrator_options(),
        )  # fmt: skip
    return evals


def _evaluate(
    cfg: PPORunConfig,
    controller: Any,
    record: dict[str, Any],
    out: Path,
    *,
    say: Callable[[str], object] = lambda _msg: None,
    progress_seconds: float = 30.0,
) -> dict[str, Any]:
    """The final evaluation of the trained and of Raibert's controller on the first
    ``eval.n`` frozen starts, and the report."""
    from hopper.analysis.ros import compare_evaluations, json_ready
    from hopper.controllers import make_controller
    from hopper.evalset import first_frozen_starts
    from hopper.io import provenance, write_json

    # Measured where it was trained: the changed plant and terrain of ppo.plant / ppo.terrain.
    model, world = cfg.ppo.plant_and_world()
    starts = first_frozen_starts(cfg.eval.n, model)
    states, source = starts.states, starts.describe()
    t0 = time.monotonic()
    evals = _final_evaluations(
        cfg, {"learned": controller, "raibert": make_controller("raibert")}, states, model, world,
        say=say, progress_seconds=progress_seconds,
    )  # fmt: skip
    report = {
        "format": "hopper-train-report-1",
        "method": "ppo",
        "eval": {
            "set": source,
            "horizons": list(cfg.eval.horizons),
            "dt": cfg.eval.dt,
            **cfg.eval.integrator_options(),
            "success": cfg.eval.success,
            "seconds": round(time.monotonic() - t0, 3),
        },
        "results": {name: ev.to_dict() for name, ev in evals.items()},
        "paired": {
            f"learned_vs_raibert@{T:g}s": compare_evaluations(
                evals["learned"], evals["raibert"], T
            ).to_dict()
            for T in cfg.eval.horizons
        },
        "training": _short(record),
        "config": cfg.to_dict(),
        "provenance": provenance(),
    }
    write_json(out / "report.json", json_ready(report))
    _atomic_write_text(out / "report.md", _markdown(report))
    return report


def _markdown(r: dict[str, Any]) -> str:
    ev, tr = r["eval"], r["training"]
    total = training_totals(tr)
    hs = ev["horizons"]
    lines = [
        "# Training report (PPO)",
        "",
        f"{ev['set'].get('used', ev['set'].get('n'))} starts of {ev['set']['source']}, RK4 "
        f"dt = {ev['dt']:g} s; headline criterion `{ev['success']}` (metric.md §2).",
        "",
        "| controller | " + " | ".join(f"{c}@{T:g}s" for T in hs for c in CRITERIA) + " |",
        "|---|" + "---|" * (len(hs) * len(CRITERIA)),
    ]
    for name, s in r["results"].items():
        cells = []
        for T in hs:
            by = next(b for b in s["by_horizon"] if math.isclose(b["horizon"], T))
            cells += [f"{100 * by['criteria'][c]['ros']:.2f}%" for c in CRITERIA]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Paired with Raibert's controller (exact McNemar test):", ""]
    for key, p in r["paired"].items():
        lines.append(
            f"- {key}: both {p['both']}, only learned {p['only_a']}, only raibert "
            f"{p['only_b']}, neither {p['neither']}; p = {p['mcnemar_p']:.3g}"
        )
    lines += [
        "",
        "## Training",
        "",
        f"- PPO, seed {tr['seed']}, {tr['n_envs']} hoppers; {total['simulated_seconds']:.0f} "
        f"simulated s, {total['episodes']:.0f} episodes, {total['wall_s']:.0f} s of wall time"
        + (" (resumed from a checkpoint)" if tr.get("resumed") else "")
        + ".",
        f"- warm start: {(tr.get('stages') or [tr])[0].get('warm_start', {}).get('kind', 'none')}.",
        *(
            ["- exported with the righting reflex in front of the networks ([export] reflex)."]
            if r["config"].get("export", {}).get("reflex")
            else []
        ),
        *(
            [
                f"- {len(tr['stages'])} stages: "
                + "; ".join(
                    f"stage {k}: horizon {st['env']['horizon']:g} s, learning rate "
                    f"{st['settings']['learning_rate']:g}, {st['simulated_seconds']:.0f} s, "
                    f"{st['wall_s']:.0f} s wall"
                    for k, st in enumerate(tr["stages"], start=1)
                )
                + "."
            ]
            if tr.get("stages")
            else []
        ),
        *(
            [
                f"- a gated pair: `{g['inner']}` (SHA-256 {g['inner_sha256'][:12]}…) acts while "
                f"|wrap(φ)| ≤ {g['gate']:g} rad, the trained network beyond (hopper.rl.gated)."
            ]
            if (g := (tr.get("stages") or [tr])[-1].get("gated"))
            else []
        ),
        f"- episode end: {tr['env']['terminate_on']}; upright bonus "
        f"{tr['env']['upright_bonus']:g} per second.",
        "",
        "![learning curve](learning_curve.png)",
    ]
    return "\n".join(lines) + "\n"
