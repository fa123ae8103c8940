"""The measuring steps of a reproduction: evaluate, dt/2 check, map, strobe, pictures.

Each ``step_*`` function runs one step through the context's :class:`hopper.runner.StepRunner`
(skipped when its outputs are up to date) and returns the step's record.  The data flow:

    trained.npz ──┬─> evaluation/<label>.npz ──┬─> strobe/<label>.npz ──┐
    (and raibert, ├─> evaluation/<label>_dt_half.npz                    ├─> *.png, recovery.gif
     learned)     └─> maps/<label>/map.npz ─────────────────────────────┘
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ros import (
    Evaluation,
    evaluate_controller,
    integrator_key,
    numerics_config,
    states_sha256,
)
from hopper.controllers import Controller, RaibertController
from hopper.io import file_sha256, read_json, read_npz, report_path, write_npz
from hopper.params import ModelParams
from hopper.reproduce.budgets import LABELS, LEARNED, RAIBERT, TRAINED, Budget, ReproduceSettings
from hopper.reproduce.evaluations import load_evaluation, save_evaluation
from hopper.reproduce.references import VERIFY_STRIDE, reference_path, verify_reference
from hopper.runner import StepRunner, config_key
from hopper.starts import StartSet

__all__ = [
    "RECOVERY_RULES",
    "Context",
    "Named",
    "check_numerics",
    "controllers",
    "eval_starts",
    "hard_recovery_start",
    "step_dt_check",
    "step_evaluate",
    "step_map",
    "step_pictures",
    "step_strobe",
]


@dataclass
class Context:
    """What every step reads: the settings, their budget, the directory and its runner."""

    settings: ReproduceSettings
    plan: Budget
    out: Path
    runner: StepRunner
    model: ModelParams
    train_progress: bool
    records: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Named:
    """A controller of the reproduction with its label, weight file and description."""

    label: str
    controller: Controller
    file: Path | None
    description: dict[str, Any]


def controllers(ctx: Context) -> list[Named]:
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
        out.append(Named(label, c, f, d))
    return out


def _integrator_key(ctx: Context) -> dict[str, Any]:
    """What the integrator adds to a measuring step's configuration (nothing under RK4, so a
    default run keeps the step hashes it had before the integrator was a setting)."""
    return integrator_key(ctx.settings.simulate_options)


def check_numerics(ctx: Context) -> tuple[float, dict[str, Any]]:
    """The step [s] and integrator keywords of the dt/2 check: RK4 at half the evaluations'
    step; the adaptive integrator at the same grid with its tolerances a factor 2^5 tighter
    (one halving of a fifth-order step, as ``hopper evaluate --dt-check``)."""
    dt = ctx.plan.eval_dt
    kw = ctx.settings.simulate_options
    if not kw:
        return dt / 2, {}
    numerics, _ = numerics_config(
        "adaptive", dt, kw.get("rtol"), kw.get("atol"), kw.get("max_step")
    )
    return dt, {**kw, "rtol": numerics["rtol"] / 32, "atol": numerics["atol"] / 32}


def eval_starts(ctx: Context) -> StartSet:
    from hopper.evalset import load_eval_set

    es = load_eval_set(ctx.model)
    first = es.first(es.n if ctx.plan.n_eval is None else min(ctx.plan.n_eval, es.n))
    states = np.ascontiguousarray(first.states)
    source = {**first.source, "sha256_states": states_sha256(states)}
    return StartSet(first.body_angle.copy(), first.hip_angle.copy(), states, source)


def step_evaluate(ctx: Context, nc: Named, starts: StartSet) -> dict[str, Any]:
    plan = ctx.plan
    path = f"evaluation/{nc.label}.npz"
    config = {
        "controller": nc.description,
        "starts": starts.source,
        "horizons": list(plan.horizons),
        "dt": plan.eval_dt,
        "model": ctx.model.to_dict(),
        "success": ctx.settings.success,
        **_integrator_key(ctx),
    }

    kw = {
        "model": ctx.model, "dt": plan.eval_dt, "horizons": plan.horizons,
        "threads": ctx.settings.workers, "criterion": ctx.settings.success,
        **ctx.settings.simulate_options,
    }  # fmt: skip

    def fn() -> dict[str, Any]:
        found = _from_reference(ctx, nc, f"evaluate-{nc.label}", config, path, starts.states, kw)
        if found is not None and found["reference"]["verified"]:
            return found
        ev = evaluate_controller(nc.controller, starts.states, progress=ctx.runner.advance, **kw)
        save_evaluation(ctx.out / path, ev)
        return {"summary": ev.summary(), "wall_s": ev.wall_time, **(found or {})}

    return ctx.runner.run(
        f"evaluate-{nc.label}",
        f"evaluate {nc.label} on {starts.states.shape[0]} starts to {max(plan.horizons):g} s",
        config,
        [path],
        fn,
        total=int(starts.states.shape[0]),
    )


def step_dt_check(ctx: Context, nc: Named, starts: StartSet) -> dict[str, Any]:
    plan = ctx.plan
    m = min(plan.dt_check_n, starts.states.shape[0])
    T = plan.horizons[0]
    path = f"evaluation/{nc.label}_dt_half.npz"
    dt, check = check_numerics(ctx)
    config = {
        "controller": nc.description,
        "starts": starts.source,
        "first": m,
        "horizon": T,
        "dt": dt,
        "model": ctx.model.to_dict(),
        "success": ctx.settings.success,
        **integrator_key(check),
    }

    kw = {
        "model": ctx.model, "dt": dt, "horizons": (T,), "threads": ctx.settings.workers,
        "criterion": ctx.settings.success, **check,
    }  # fmt: skip

    def fn() -> dict[str, Any]:
        info = {"n": m, "horizon": T, "dt": dt, **integrator_key(check)}
        step = f"dtcheck-{nc.label}"
        found = _from_reference(ctx, nc, step, config, path, starts.states[:m], kw)
        if found is not None and found["reference"]["verified"]:
            return {**info, "wall_s": found["wall_s"], "reference": found["reference"]}
        ev = evaluate_controller(
            nc.controller, starts.states[:m], progress=ctx.runner.advance, **kw
        )
        save_evaluation(ctx.out / path, ev)
        tried = {"reference": found["reference"]} if found else {}
        return {**info, "wall_s": ev.wall_time, **tried}

    return ctx.runner.run(
        f"dtcheck-{nc.label}",
        f"dt/2 check of {nc.label} on the first {m} starts to {T:g} s",
        config,
        [path],
        fn,
        total=m,
    )


def _from_reference(
    ctx: Context,
    nc: Named,
    step: str,
    config: dict[str, Any],
    path: str,
    states: np.ndarray,
    kw: dict[str, Any],
) -> dict[str, Any] | None:
    """The shipped reference evaluation of ``step`` written to ``path``, if there is one for
    ``config`` and a sample of its starts re-simulates to the same bits
    (:mod:`hopper.reproduce.references`); the step's info then says so.  None when there is
    no reference to try (a trained controller, ``references=False``, no file); with
    ``["reference"]["verified"]`` False when the sample did not match (nothing written)."""
    import shutil

    if nc.label == TRAINED or not ctx.settings.references:
        return None
    file = reference_path(step, config_key(config))
    if file is None:
        return None
    reference = load_evaluation(file)
    if reference.t_fall.shape[0] != states.shape[0]:
        return None
    rows = np.arange(0, states.shape[0], VERIFY_STRIDE)
    fresh = evaluate_controller(nc.controller, states[rows], **kw)
    check = verify_reference(reference, fresh, rows)
    record = {"file": file.name, "measured_wall_s": reference.wall_time, **check.to_dict()}
    if not check.ok:
        return {"reference": record}
    shutil.copyfile(file, ctx.out / path)
    ctx.runner.advance(int(states.shape[0]))
    return {"summary": reference.summary(), "wall_s": fresh.wall_time, "reference": record}


def step_map(ctx: Context, nc: Named) -> dict[str, Any]:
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
        **_integrator_key(ctx),
    }

    def fn() -> dict[str, Any]:
        m = compute_map(
            nc.controller, grid=plan.map_grid, model=ctx.model, dt=plan.map_dt,
            horizon=plan.horizons[0], threads=ctx.settings.workers,
            progress=ctx.runner.advance, labels=(nc.label, None),
            criterion=ctx.settings.success, **ctx.settings.simulate_options,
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


def step_strobe(
    ctx: Context, named: dict[str, Named], starts: StartSet, evals: dict[str, Evaluation]
) -> dict[str, Any]:
    from hopper.initial_conditions import drop_states
    from hopper.integrate import record_every_for, simulate
    from hopper.viz.recovery import recorded_arrays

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
        **_integrator_key(ctx),
    }

    def fn() -> dict[str, Any]:
        x0 = drop_states(phi, alpha, ctx.model)
        every = record_every_for(plan.eval_dt)
        info: dict[str, Any] = {"index": i, "rule": rule, "body_angle": phi, "hip_angle": alpha}
        for label in (TRAINED, RAIBERT):
            res = simulate(
                x0[None, :], named[label].controller, model=ctx.model, dt=plan.eval_dt,
                horizon=duration, record_every=every, **ctx.settings.simulate_options,
            )  # fmt: skip
            t, x = recorded_arrays(res)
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


def step_pictures(ctx: Context, named: dict[str, Named], deps: dict[str, str]) -> dict[str, Any]:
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
        from hopper.viz.learning import plot_learning_curve, plot_ppo_curve
        from hopper.viz.maps import save_map_figures
        from hopper.viz.recovery import save_recovery
        from hopper.viz.strobe import save_figure
        from hopper.viz.survival import plot_survival

        out = ctx.out
        # Figure 3: the trained controller as A (gray), Raibert's as B (black), as the paper.
        shown = load_map(out / "maps" / TRAINED).with_comparison(load_map(out / "maps" / RAIBERT))
        shown.save(out / "maps")
        save_map_figures(shown, out)
        # Figure 2: the hard recovery, and Raibert's controller from the same start.
        for label in (TRAINED, RAIBERT):
            save_recovery(
                read_npz(out / "strobe" / f"{label}.npz"), label, ctx.model,
                out / f"strobe_{label}.png", strobe_duration=plan.strobe_duration,
                strobe_interval=plan.strobe_interval,
                gif=out / "recovery.gif" if label == TRAINED else None,
                animation_duration=plan.animation_duration, fps=plan.animation_fps,
            )  # fmt: skip
        # Learning curve.
        if ctx.settings.method == "ppo":
            stages = sorted((out / "train").glob("stage*/training.json"), key=_stage_number)
            records = [read_json(f) for f in stages] or read_json(out / "train" / "training.json")
            plot_ppo_curve(records, out / "learning_curve.png")
        else:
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


def _stage_number(path: Path) -> int:
    # train/stageK/training.json -> K (stage 10 after stage 9).
    return int(path.parent.name.removeprefix("stage"))
