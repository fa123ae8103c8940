"""The report of a reproduction: ``report.md`` (a :mod:`hopper.analysis.pages` page) and
``report.json``, with the commands that redo each step.

It reads what the steps wrote (``evaluation/``, ``maps/``, the strobe's record) and writes the
evaluation files of ``hopper evaluate`` beside them (``evaluation/results.npz``,
``summary.json``, ``config.json``), and the starts as files ``hopper evaluate --starts`` reads.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hopper.analysis.pages import _pct
from hopper.analysis.ros import CRITERION_TEXT, integrator_text, json_ready
from hopper.io import provenance, write_json, write_npz
from hopper.reproduce.budgets import LABELS, LEARNED, PRESET, RAIBERT, TRAINED
from hopper.reproduce.evaluations import load_evaluation
from hopper.reproduce.steps import Context, Named
from hopper.reproduce.training import train_overrides, training_of
from hopper.starts import StartSet

__all__ = ["step_report"]


def _fmt_int(v: Any) -> str:
    return "–" if v is None else f"{int(v):,}"


def _commands(ctx: Context, start: dict[str, Any], subset: bool) -> dict[str, str]:
    """Commands that redo each step, run in the output directory (paths relative to it, so a
    report reads the same on every machine); ``scripts/`` and ``configs/`` are the source tree's.
    """
    s, plan = ctx.settings, ctx.plan
    d = "."
    hs = ",".join(f"{h:g}" for h in plan.horizons)
    starts = " --starts evaluation/starts.npz" if subset else ""
    num = integrator_flags(s.simulate_options)
    cmds = {
        "everything": f"hopper reproduce --out {d} --method {s.method} --budget {s.budget} "
        f"--seed {s.seed}" + (f" --n-eval {s.n_eval}" if s.n_eval is not None else "") + num,
    }
    file, _ = plan.configs[s.method]
    sets = "".join(f" --set '{o}'" for o in train_overrides(s))
    cmds["train"] = f"hopper train --config {file}{sets} --seed {s.seed} --out train"
    net = "--controller network --weights trained.npz"
    cmds["evaluate"] = (
        f"hopper evaluate {net} --compare raibert --horizons {hs} "
        f"--dt {plan.eval_dt:g}{num}{starts} --json   (and --controller learned)"
    )
    cmds["dt_check"] = (
        f"hopper evaluate {net} --horizon "
        f"{plan.horizons[0]:g} --dt {plan.eval_dt:g}{num} --dt-check "
        "--starts evaluation/dt_check_starts.npz"
    )
    g = f"{plan.map_grid[0]}x{plan.map_grid[1]}"
    cmds["map"] = (
        f"hopper map {net} --compare raibert --grid {g} --dt {plan.map_dt:g}{num} --out maps"
    )
    a, b = start["body_angle"], start["hip_angle"]
    cmds["strobe"] = (
        f"hopper strobe {net} --body-angle {a!r} --hip-angle {b!r} "
        f"--horizon {plan.strobe_duration:g} --dt {plan.eval_dt:g}{num} "
        f"--interval {plan.strobe_interval:g} --out strobe_trained.png"
    )
    cmds["animation"] = (
        f"hopper strobe {net} --body-angle {a!r} --hip-angle {b!r} "
        f"--horizon {plan.animation_duration:g} --dt {plan.eval_dt:g}{num} --out recovery.png "
        f"--animate recovery.gif --fps {plan.animation_fps}"
    )
    return cmds


def integrator_flags(options: dict[str, Any]) -> str:
    """The command-line options that ask for the integrator keywords ``options`` ("" for
    RK4), with a leading space."""
    if not options:
        return ""
    flags = f" --integrator {options['integrator']}"
    for k in ("rtol", "atol", "max_step"):
        if k in options:
            flags += f" --{k.replace('_', '-')} {options[k]:g}"
    return flags


def step_report(
    ctx: Context,
    named: list[Named],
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
    ctx: Context,
    named: list[Named],
    starts: StartSet,
    strobe: dict[str, Any],
    train_info: dict[str, Any],
) -> dict[str, Any]:
    from hopper.analysis.pages import (
        Block,
        criteria_rows,
        metric_rows,
        paired_dicts,
        paired_table,
        to_markdown,
        write_evaluation,
        write_text,
    )
    from hopper.named import NamedController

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
        if h.numerics is not None:
            flips[nc.label]["numerics"] = h.numerics
    trainings = {nc.label: training_of(nc, train_info) for nc in named}
    from hopper.analysis.maps import load_map

    shown = load_map(out / "maps")
    maps = {TRAINED: shown.fraction, RAIBERT: float(shown.fraction_b or 0.0)}
    start = {k: strobe[k] for k in ("index", "rule", "body_angle", "hip_angle")}
    commands = _commands(ctx, start, subset)
    steps = {
        r["step"]: {
            "wall_s": r["wall_s"],
            "skipped_this_time": r["skipped"],
            **({"reference": r["info"]["reference"]} if "reference" in r.get("info", {}) else {}),
        }
        for r in ctx.runner.log
    }
    headline = {nc.label: evals[nc.label].summary() for nc in named}

    # ---- report.md
    T0 = plan.horizons[0]
    adaptive = s.simulate_options
    b: list[Block] = [
        Block("heading", "Reproduction: Tedrake & Seung 2002, region of stability", level=1),
        Block(
            "para",
            f"Method **{s.method}**, budget **{s.budget}**, seed {s.seed}. The trained "
            + (
                "controller is PPO's policy, started from a behaviour clone of Raibert's "
                "equations (paper §5.1) and trained in the stages of its configuration"
                + (
                    ", with the righting reflex of the first flight in front of its networks "
                    '(`[export] reflex`, README section "The righting reflex"; the networks '
                    "are trained without it); "
                    if train_info.get("config", {}).get("export", {}).get("reflex")
                    else "; "
                )
                if s.method == "ppo"
                else "network starts from its imitation of Raibert's equations (paper §5.1); "
            )
            + f"it is measured beside Raibert's "
            f"controller (paper §5.1) and the controller shipped with the package (`learned`) "
            f"on {_starts_title(starts)}. Success at T under `{s.success}`: "
            f"{CRITERION_TEXT[s.success]} (metric.md §2); the second table gives all three "
            "criteria. "
            + (
                f"The training's objective (or PPO's episodes) and every measurement are "
                f"simulated with {integrator_text(adaptive)}, the measurements on a grid of "
                f"dt = {plan.eval_dt:g} s; the last column reruns the first starts with the "
                "tolerances a factor 32 tighter"
                if adaptive
                else f"RK4 at dt = {plan.eval_dt:g} s"
                + (
                    " (five times the reference step 1e-4 s, so that 10,000 starts to 20 s fit "
                    "the budget; the dt/2 column measures what it costs)"
                    if plan.eval_dt > 1e-4
                    else " (the reference step, model.md §9)"
                )
            )
            + "; 95% Wilson intervals.",
        ),
        Block("heading", "Measurements (metric.md §3)"),
    ]
    header, rows = metric_rows(pairs)
    check = "tolerances/32" if adaptive else "dt/2"
    header = (*header[:-1], f"{check} flips@{T0:g}s (first starts)")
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
            f"π/2 − 0.25], T = {T0:g} s, "
            + (
                f"{integrator_text(adaptive)} on a grid of dt = {plan.map_dt:g} s"
                if adaptive
                else f"RK4 at dt = {plan.map_dt:g} s" + (map_note if plan.map_dt > 1e-4 else "")
            )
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
    srow = tuple((name, f"{v['wall_s']:.1f}", _how_computed(v)) for name, v in steps.items())
    b.append(Block("table", header=("step", "wall time [s]", "this run"), rows=srow))
    if any(v.get("reference", {}).get("verified") for v in steps.values()):
        b.append(
            Block(
                "para",
                "Reference: the controller's weights are fixed, so the step took the "
                "package's reference evaluation of the same configuration after "
                "re-simulating every 50th start to the same bits "
                "(`hopper.reproduce.references`; `--fresh-references` measures in full).",
            )
        )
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


def _how_computed(step: dict[str, Any]) -> str:
    """The steps table's "this run" cell."""
    if step["skipped_this_time"]:
        return "reused"
    ref = step.get("reference")
    if ref is None:
        return "computed"
    if ref["verified"]:
        return f"reference, {ref['starts_resimulated']} starts verified"
    return f"computed (reference did not verify: {', '.join(ref['mismatched'])})"
