"""Methods x seeds at an equal simulation budget: ROS@5s against the simulations used.

Trains the 9-25-2 network with each method -- the paper's recipe (line search and downhill
simplex, Tedrake & Seung 2002 §5), separable CMA-ES, the OpenAI evolution strategy and ARS --
from the same pretrained start (paper §5.1: pretrained once per seed, handed to every method
through ``pretrain.weights``), under one expanding-horizon schedule and the same budget of
simulations (``configs/compare/*.toml`` explain the schedule and each method's settings), for
several training seeds.  Every run saves its best-so-far weights whenever its simulation count
crosses a multiple of ``--snapshot-every`` (``run.snapshot_every``); those snapshots, the
pretrained start and the final weights are evaluated on the first ``--n-eval`` starts of the
frozen evaluation set (``spec/metric.md`` §1) at RK4 dt = 1e-4 s, which gives ROS@5s against
simulations.

Usage::

    python benchmarks/compare_methods.py --out out/compare            # 4 methods x seeds 0 1 2
    python benchmarks/compare_methods.py --out out/compare --methods cma-es ars --seeds 0
    python benchmarks/compare_methods.py --out out/compare --plot-only  # figure and tables again

Re-running the same command after a kill or Ctrl-C continues: finished training runs and
evaluations are skipped, an interrupted run resumes from its checkpoint (``hopper train
--resume``, which gives the same result as an uninterrupted run), and the results are gathered
again.  An ``--out`` directory holding runs made with another configuration is refused.

``--out`` holds::

    pretrain/seed-S/      a ``hopper train`` run of the pretraining stage alone
    runs/METHOD/seed-S/   the ``hopper train`` runs (their snapshots/ among them)
    evals/*.json          one evaluation each, named by a digest of the weights and settings
    results.json          every run: method, seed, budget, simulations, simulated seconds,
                          wall time, the ROS curve with its intervals, the configuration files
    table.md              per run and per method (median and range over seeds)
    compare.png           ROS vs simulations: median line and min-max band over the seeds

Simulated seconds are bracketed, not measured: at least the sum of the shaped rewards (their
integrand is at most 1 per simulated second, paper §3), at most simulations x horizon.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.config import METHOD_SECTIONS, ConfigError, TrainConfig, diff_keys, load_config
from hopper.errors import OptionError as CLIError
from hopper.io import atomic_path, provenance, read_json, report_path, write_json
from hopper.runner import read_record, write_record
from hopper.train import plan_stages
from hopper.weights import load_weights

ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = ROOT / "configs" / "compare"
#: Method -> its configuration file in configs/compare/.
METHOD_FILES = {
    "paper": "paper.toml",
    "cma-es": "cmaes.toml",
    "openai-es": "openai_es.toml",
    "ars": "ars.toml",
}
METHOD_LABELS = {
    "paper": "paper's recipe (line search + simplex)",
    "cma-es": "separable CMA-ES",
    "openai-es": "OpenAI-ES",
    "ars": "ARS",
}
COLOURS = {"paper": "tab:red", "cma-es": "tab:blue", "openai-es": "tab:green", "ars": "tab:purple"}
#: Sections that decide the pretrained start; every method's configuration must agree on them.
SHARED_SECTIONS = ("model", "network", "objective", "pretrain")
#: The training run's own report is only a by-product here (the harness measures ROS itself):
#: this many evaluation starts, at the training step.
TRAIN_REPORT_N = 100
#: ROS@5s of Raibert's controller on all 10,000 frozen starts (README, metric.md §3).
RAIBERT_FULL_SET = 0.1077
RESULTS_FORMAT = "hopper-compare-methods-1"


def _stage_sections(method: str) -> tuple[str, ...]:
    if method == "paper":
        return ("line_search", "simplex_loose", "simplex_strict")
    return (METHOD_SECTIONS[method],)


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class Options:
    """The resolved command line."""

    out: Path
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: int
    snapshot_every: int
    n_eval: int
    eval_dt: float
    eval_horizon: float
    workers: int
    backend: str
    sets: tuple[str, ...]
    config_dir: Path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="compare_methods.py",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output directory (resumable)")
    p.add_argument(
        "--methods",
        nargs="+",
        default=list(METHOD_FILES),
        metavar="METHOD",
        help=f"methods among {', '.join(METHOD_FILES)} (default: all)",
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds")
    p.add_argument(
        "--budget",
        type=int,
        default=50_000,
        help="simulations per run (default 50,000); per-stage budgets scale with it",
    )
    p.add_argument(
        "--snapshot-every",
        type=int,
        default=None,
        help="simulations between snapshots of the best weights (default: budget / 5)",
    )
    p.add_argument("--n-eval", type=int, default=2000, help="frozen evaluation starts used")
    p.add_argument("--eval-dt", type=float, default=1e-4, help="RK4 step of the evaluation [s]")
    p.add_argument("--eval-horizon", type=float, default=5.0, help="ROS horizon T [s]")
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="training worker processes and evaluation threads (default 2)",
    )
    p.add_argument(
        "--backend",
        default="process",
        choices=("serial", "threads", "process"),
        help="training evaluation backend (default: process)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of every method's configuration (repeatable), before the budget "
        "is scaled",
    )
    p.add_argument(
        "--config-dir",
        default=str(CONFIG_DIR),
        help="directory of the methods' TOML files (default: configs/compare)",
    )
    p.add_argument(
        "--plot-only",
        action="store_true",
        help="only draw compare.png and write table.md again from results.json",
    )
    return p


def _options(args: argparse.Namespace) -> Options:
    methods = tuple(args.methods)
    for m in methods:
        if m not in METHOD_FILES:
            raise CLIError("--methods", m, f"allowed: {', '.join(METHOD_FILES)}")
    if len(set(methods)) != len(methods):
        raise CLIError("--methods", " ".join(methods), "each method at most once")
    seeds = tuple(args.seeds)
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise CLIError("--seeds", " ".join(map(str, seeds)), "distinct integers >= 0")
    if args.budget < 1:
        raise CLIError("--budget", args.budget, "must be a positive number of simulations")
    every = args.budget // 5 if args.snapshot_every is None else args.snapshot_every
    if every < 1:
        raise CLIError("--snapshot-every", every, "must be a positive number of simulations")
    if args.n_eval < 1:
        raise CLIError("--n-eval", args.n_eval, "must be >= 1")
    for opt, v in (("--eval-dt", args.eval_dt), ("--eval-horizon", args.eval_horizon)):
        if not (math.isfinite(v) and v > 0):
            raise CLIError(opt, v, "must be a positive finite number of seconds")
    if args.workers < 0:
        raise CLIError("--workers", args.workers, "must be >= 0 (0: one per core)")
    config_dir = Path(args.config_dir)
    return Options(
        out=Path(args.out),
        methods=methods,
        seeds=seeds,
        budget=args.budget,
        snapshot_every=every,
        n_eval=args.n_eval,
        eval_dt=args.eval_dt,
        eval_horizon=args.eval_horizon,
        workers=args.workers,
        backend=args.backend,
        sets=tuple(args.sets),
        config_dir=config_dir,
    )


def _load(path: Path, overrides: Sequence[str]) -> TrainConfig:
    try:
        return load_config(path, overrides)
    except ConfigError as exc:
        option = "--config-dir" if exc.key == "--config" else f"--set / {path.name}: {exc.key}"
        raise CLIError(option, repr(exc.value), exc.allowed) from None


def budget_overrides(base: TrainConfig, method: str, budget: int) -> list[str]:
    """``--set`` values that give ``base`` the run budget ``budget`` [simulations].

    The run's ``budget.max_simulations`` becomes ``budget``; each stage's ``max_simulations``
    is scaled by ``budget / base.budget.max_simulations`` (rounded, at least 1), so that the
    split between stages that the configuration documents is kept.  Stages without a budget
    (0) stay without.
    """
    b0 = base.budget.max_simulations
    if b0 <= 0:
        raise CLIError(
            "--config-dir",
            f"budget.max_simulations = {b0}",
            "each method's configuration needs a run budget to scale",
        )
    out = [f"budget.max_simulations={budget}"]
    for sec in _stage_sections(method):
        m = getattr(base, sec).max_simulations
        if m:
            out.append(f"{sec}.max_simulations={max(1, round(m * budget / b0))}")
    return out


@dataclass(frozen=True)
class Plan:
    """Everything to run: per method its file and overrides; the pretraining overrides."""

    opts: Options
    files: dict[str, Path]
    method_sets: dict[str, list[str]]
    pretrain_file: Path
    pretrain_sets: list[str]

    def run_dir(self, method: str, seed: int) -> Path:
        return self.opts.out / "runs" / method / f"seed-{seed}"

    def pretrain_dir(self, seed: int) -> Path:
        return self.opts.out / "pretrain" / f"seed-{seed}"

    def method_overrides(self, method: str, seed: int, *, shown: bool = False) -> list[str]:
        """The run's overrides; ``shown``: with the starting weights named as results.json
        records paths (:func:`shown_path`), not by the absolute path the run is given."""
        pre = (self.pretrain_dir(seed) / "pretrained.npz").resolve()
        path = shown_path(pre, self.opts.out) if shown else str(pre)
        return [
            *self.method_sets[method],
            f"run.seed={seed}",
            f"pretrain.weights={json.dumps(path)}",
        ]

    def method_config(self, method: str, seed: int) -> TrainConfig:
        return _load(self.files[method], self.method_overrides(method, seed))

    def pretrain_overrides(self, seed: int) -> list[str]:
        return [*self.pretrain_sets, f"run.seed={seed}"]

    def pretrain_config(self, seed: int) -> TrainConfig:
        return _load(self.pretrain_file, self.pretrain_overrides(seed))


def shown_path(path: Path, out: Path) -> str:
    """How results.json names a path, the same on every machine: relative to ``out`` or to the
    source tree when inside one, else as :func:`hopper.io.report_path` names it."""
    resolved = Path(path).resolve()
    for base in (Path(out).resolve(), ROOT):
        if resolved.is_relative_to(base):
            return resolved.relative_to(base).as_posix()
    return report_path(path)


def make_plan(opts: Options) -> Plan:
    """Check every method's configuration and compute the overrides of every run.

    Pretraining uses the paper's file (``paper.toml``) with its optimisation stages switched
    off, whichever methods run, so that one ``--out`` can take the methods in several
    invocations; every method's file must agree with it on :data:`SHARED_SECTIONS`.
    """
    files = {m: opts.config_dir / METHOD_FILES[m] for m in opts.methods}
    pretrain_file = opts.config_dir / METHOD_FILES["paper"]
    reference = _load(pretrain_file, opts.sets).to_dict()
    shared = {s: reference[s] for s in SHARED_SECTIONS}
    method_sets: dict[str, list[str]] = {}
    report_eval = [f"eval.n={min(TRAIN_REPORT_N, opts.n_eval)}"]
    for m in opts.methods:
        base = _load(files[m], opts.sets)
        if base.schedule.method != m:
            raise CLIError(
                "--config-dir",
                str(files[m]),
                f"schedule.method is {base.schedule.method!r}, not {m!r}",
            )
        d = base.to_dict()
        diff = [s for s in SHARED_SECTIONS if d[s] != shared[s]]
        if diff:
            raise CLIError(
                "--config-dir",
                str(files[m]),
                f"differs from {pretrain_file.name} in [{'], ['.join(diff)}]: the methods "
                "would not share their pretrained start",
            )
        method_sets[m] = [
            *opts.sets,
            *budget_overrides(base, m, opts.budget),
            f"run.snapshot_every={opts.snapshot_every}",
            *report_eval,
            f"eval.dt={base.objective.dt!r}",
        ]
        # Every override must give a valid configuration before anything runs.
        _load(files[m], [*method_sets[m], "run.seed=0"])
    off = [f"{s}.enabled=false" for s in ("line_search", "simplex_loose", "simplex_strict")]
    pre_sets = [*opts.sets, "schedule.method=paper", *off, *report_eval]
    pre_sets.append(f"eval.dt={shared['objective']['dt']!r}")
    _load(pretrain_file, pre_sets)
    return Plan(opts, files, method_sets, pretrain_file, pre_sets)


# --------------------------------------------------------------------------- training runs


class Interrupted(Exception):  # noqa: N818 - an outcome
    """A training run was interrupted (Ctrl-C); its checkpoint is saved."""


def _run_state(out: Path) -> str:
    """``"done"``, ``"partial"`` (a checkpoint to resume) or ``"new"``."""
    ptr = out / "checkpoint" / "latest.json"
    if not ptr.exists():
        return "new"
    try:
        state = read_json(out / "checkpoint" / read_json(ptr)["dir"] / "state.json")
    except (ValueError, KeyError):
        return "partial"
    return "done" if state["counters"].get("finished") else "partial"


def _check_same_config(
    out: Path, cfg: TrainConfig, option: str, *, sections: Sequence[str] | None = None
) -> None:
    """Refuse a run directory made with another configuration (a different ``--budget`` ...);
    only the keys of ``sections`` (and ``run.seed``) count if given."""
    saved = TrainConfig.from_record(read_json(out / "config.json")["config"])
    changed = diff_keys(cfg, saved, ignore=TrainConfig.RESUME_KEYS)
    if sections is not None:
        changed = [k for k in changed if k.split(".")[0] in sections or k == "run.seed"]
    if changed:
        raise CLIError(
            option,
            str(out),
            f"holds a run made with another configuration (differs in {', '.join(changed)}); "
            "use another --out",
        )


def _train(
    out: Path,
    cfg: TrainConfig,
    file: Path,
    overrides: Sequence[str],
    opts: Options,
    *,
    sections: Sequence[str] | None = None,
) -> str:
    """Run, resume or skip one ``hopper train`` run; returns what was done."""
    from hopper.cli import main as hopper_main

    state = _run_state(out)
    if state != "new":
        _check_same_config(out, cfg, "--out", sections=sections)
    if state == "done":
        print(f"compare: {out} is finished; skipped", file=sys.stderr, flush=True)
        return "skipped (finished)"
    common = ["--workers", str(opts.workers), "--backend", opts.backend, "--progress", "never"]
    if state == "partial":
        argv = ["train", "--out", str(out), "--resume", *common]
    else:
        argv = ["train", "--config", str(file), "--out", str(out), *common]
        for s in overrides:
            argv += ["--set", s]
    print(f"compare: hopper {' '.join(argv)}", file=sys.stderr, flush=True)
    code = hopper_main(argv)
    if code == 130:
        raise Interrupted(str(out))
    if code != 0:
        raise RuntimeError(f"hopper train failed (exit status {code}) in {out}")
    return "resumed" if state == "partial" else "trained"


# --------------------------------------------------------------------------- evaluation


@dataclass
class Evaluator:
    """ROS@T of weight files on the first ``n`` frozen starts, cached in ``out/evals/``."""

    opts: Options
    cfg: TrainConfig

    def __post_init__(self) -> None:
        from hopper.analysis.ros import states_sha256
        from hopper.evalset import load_eval_set

        self.model = self.cfg.model_params()
        self.spec = self.cfg.spec()
        es = load_eval_set(self.model)
        if self.opts.n_eval > es.n:
            raise CLIError("--n-eval", self.opts.n_eval, f"the frozen set has {es.n} starts")
        self.states = np.ascontiguousarray(es.states[: self.opts.n_eval])
        self.set_info = {**es.describe(), "used": self.opts.n_eval}
        self.states_sha = states_sha256(self.states)
        self.dir = self.opts.out / "evals"

    def _key(self, what: dict[str, Any]) -> str:
        doc = {
            **what,
            "model": self.model.to_dict(),
            "dt": self.opts.eval_dt,
            "horizon": self.opts.eval_horizon,
            "states_sha256": self.states_sha,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]

    def _evaluate(self, key: str, label: str, controller: Any) -> dict[str, Any]:
        from hopper.analysis.ros import evaluate_controller

        path = self.dir / f"{key}.json"
        # A record holding its key (hopper.runner): a damaged or foreign file is evaluated again.
        cached = read_record(path, key)
        if cached is not None and isinstance(cached.get("summary"), dict):
            return dict(cached["summary"])
        t0 = time.monotonic()
        ev = evaluate_controller(
            controller,
            self.states,
            model=self.model,
            dt=self.opts.eval_dt,
            horizons=(self.opts.eval_horizon,),
            threads=self.opts.workers,
        )
        s = ev.summary()
        summary = {k: s[k] for k in ("n", "successes", "ros", "ros_ci_low", "ros_ci_high", "rmst")}
        summary["wall_seconds"] = round(time.monotonic() - t0, 3)
        write_record(
            path,
            key,
            {
                "label": label,
                "summary": summary,
                "horizon": self.opts.eval_horizon,
                "dt": self.opts.eval_dt,
                "set": self.set_info,
                "states_sha256": self.states_sha,
                "provenance": provenance(),
            },
        )
        print(
            f"compare: evaluated {label}: ROS {summary['ros']:.4f} "
            f"({summary['wall_seconds']:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
        return summary

    def weights(self, path: Path) -> dict[str, Any]:
        from hopper.controllers import NetworkController

        w, spec, _ = load_weights(path)
        digest = hashlib.sha256(np.ascontiguousarray(w).tobytes()).hexdigest()
        key = self._key({"weights_sha256": digest, "network": spec.to_dict()})
        label = (
            str(path.relative_to(self.opts.out))
            if path.is_relative_to(self.opts.out)
            else str(path)
        )
        out = self._evaluate(key, label, NetworkController(w, spec=spec))
        return {**out, "weights_sha256": digest}

    def raibert(self) -> dict[str, Any]:
        from hopper.controllers import RaibertController

        return self._evaluate(self._key({"controller": "raibert"}), "raibert", RaibertController())


# --------------------------------------------------------------------------- gathering


def _log_totals(log: Path) -> dict[str, float]:
    """Simulated-time bounds from a run's log: ``sum R`` (shaped or plain) and ``sum sims x T``."""
    low = high = 0.0
    prev_sims = prev_cand = 0
    for line in log.read_text().splitlines():
        r = json.loads(line)
        if r.get("event") != "batch":
            continue
        k = r["candidates"] - prev_cand
        low += r["mean_reward"] * k
        high += (r["simulations"] - prev_sims) * r["horizon"]
        prev_sims, prev_cand = r["simulations"], r["candidates"]
    return {"simulated_seconds_min": low, "simulated_seconds_max": high}


def gather_run(plan: Plan, ev: Evaluator, method: str, seed: int) -> dict[str, Any]:
    """Evaluate one finished run's pretrained start, snapshots and final weights."""
    d = plan.run_dir(method, seed)
    report = read_json(d / "report.json")
    tr = report["training"]
    curve: list[dict[str, Any]] = []
    pre = ev.weights(plan.pretrain_dir(seed) / "pretrained.npz")
    curve.append({"simulations": 0, "kind": "pretrained", "file": "pretrained.npz", **pre})
    for p in sorted((d / "snapshots").glob("sims-*.npz")):
        _, _, meta = load_weights(p)
        info = meta["training"]
        curve.append(
            {
                "simulations": int(info["simulations"]),
                "kind": "snapshot",
                "file": f"snapshots/{p.name}",
                "stage": f"{info['stage']['kind']} T={info['horizon']:g}",
                "horizon": info["horizon"],
                "train_wall_seconds": info.get("wall_seconds"),
                **ev.weights(p),
            }
        )
    final = ev.weights(d / "learned.npz")
    total = int(tr["simulations"])
    last = curve[-1]
    if (
        last["kind"] == "snapshot"
        and last["simulations"] == total
        and last["weights_sha256"] == final["weights_sha256"]
    ):
        last["final"] = True  # the last batch crossed a snapshot count: the same weights
    else:
        curve.append(
            {
                "simulations": total,
                "kind": "final",
                "file": "learned.npz",
                "train_wall_seconds": tr["wall_seconds"],
                "final": True,
                **final,
            }
        )
    bounds = _log_totals(d / "log.jsonl")
    cfg = read_json(d / "config.json")
    return {
        "method": method,
        "seed": seed,
        "budget": plan.opts.budget,
        "simulations": total,
        "candidates": int(tr["candidates"]),
        **bounds,
        "train_wall_seconds": tr["wall_seconds"],
        "eval_wall_seconds": round(sum(p.get("wall_seconds", 0.0) for p in curve), 3),
        "budget_exhausted": tr["budget_exhausted"],
        "final": final,
        "curve": curve,
        "stages": [
            {k: s.get(k) for k in ("stage", "horizon", "stage_simulations", "stop", "skipped")}
            for s in tr["stages"]
            if s["stage"] != "pretrain"
        ],
        # Paths relative to --out (the runs) or to the source tree (the configurations).
        "config_file": shown_path(plan.files[method], plan.opts.out),
        "overrides": plan.method_overrides(method, seed, shown=True),
        "resolved_config": shown_path(d / "config.json", plan.opts.out),
        "run_dir": shown_path(d, plan.opts.out),
        "provenance_version": cfg.get("provenance", {}).get("version"),
    }


def value_at(curve: Sequence[dict[str, Any]], x: float) -> dict[str, Any]:
    """The last evaluated point at or before ``x`` simulations (the curve starts at 0): what
    is known of the run at ``x``, a step function between the snapshots."""
    known = [p for p in curve if p["simulations"] <= x]
    return dict(known[-1] if known else curve[0])


def curve_grid(runs: Sequence[dict[str, Any]]) -> list[int]:
    """The simulation counts where any of ``runs`` has a point (the same for every seed of a
    method unless a stage stopped early)."""
    return sorted({p["simulations"] for r in runs for p in r["curve"]})


def summarise(runs: Sequence[dict[str, Any]], methods: Sequence[str]) -> list[dict[str, Any]]:
    """Per method: median and range over the seeds of the final ROS, simulations, wall time."""
    out = []
    for m in methods:
        rs = [r for r in runs if r["method"] == m]
        if not rs:
            continue
        ros = [r["final"]["ros"] for r in rs]
        out.append(
            {
                "method": m,
                "seeds": [r["seed"] for r in rs],
                "ros_median": statistics.median(ros),
                "ros_min": min(ros),
                "ros_max": max(ros),
                "simulations_median": statistics.median(r["simulations"] for r in rs),
                "train_wall_seconds_median": statistics.median(r["train_wall_seconds"] for r in rs),
            }
        )
    return out


# --------------------------------------------------------------------------- outputs


def plot(results: dict[str, Any], path: Path) -> Path:
    """ROS vs simulations: per method the median over seeds and the min-max band."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    opts = results["options"]
    budget = opts["budget"]
    fig = Figure(figsize=(7.5, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for m in opts["methods"]:
        rs = [r for r in results["runs"] if r["method"] == m]
        if not rs:
            continue
        grid = curve_grid(rs)
        Y = np.array([[value_at(r["curve"], x)["ros"] for x in grid] for r in rs]) * 100
        c = COLOURS.get(m, None)
        ax.fill_between(grid, Y.min(axis=0), Y.max(axis=0), color=c, alpha=0.18, lw=0)
        ax.plot(
            grid,
            np.median(Y, axis=0),
            "-o",
            color=c,
            ms=3.5,
            label=f"{METHOD_LABELS.get(m, m)} ({len(rs)} seed{'s' if len(rs) != 1 else ''})",
        )
    rb = results["raibert"]
    n = results["eval"]["set"]["used"]
    label = f"Raibert's controller: {rb['ros']:.2%} on these {n:,} starts"
    if results["eval"]["horizon"] == 5.0 and results["eval"]["dt"] == 1e-4 and n != 10_000:
        label += f" ({RAIBERT_FULL_SET:.2%} on all 10,000)"
    ax.axhline(rb["ros"] * 100, color="black", ls="--", lw=1, label=label)
    ax.set_xlabel("training simulations (one = one candidate on one training start)")
    ax.set_ylabel(f"ROS@{results['eval']['horizon']:g}s [%]")
    ax.set_xlim(0, max([budget, *(r["simulations"] for r in results["runs"])]))
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.set_title(
        f"The weights each run reports (best.npz) at its snapshots, on the first {n:,} frozen\n"
        f"starts (dt {results['eval']['dt']:g} s): median and min-max over seeds",
        fontsize=9,
    )
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    return path


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def table(results: dict[str, Any]) -> str:
    """``table.md``: every run, then per method the median and range over seeds."""
    ev, opts = results["eval"], results["options"]
    es = ev["set"]
    H = f"{ev['horizon']:g}"
    lines = [
        f"# Methods x seeds at a budget of {opts['budget']:,} simulations",
        "",
        f"ROS@{H}s of the final weights on the first {es['used']:,} starts of the frozen "
        f"evaluation set (v{es.get('version')}, SHA-256 `{str(es.get('sha256'))[:16]}...`), "
        f"RK4 dt = {ev['dt']:g} s, with 95% Wilson intervals.  Training: "
        f"configs/compare/*.toml ({results['training_note']}).",
        "",
        f"| method | seed | ROS@{H}s | 95% interval | simulations | simulated s "
        "| training wall time [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results["runs"]:
        f = r["final"]
        lines.append(
            f"| {r['method']} | {r['seed']} | {_pct(f['ros'])} | "
            f"[{_pct(f['ros_ci_low'])}, {_pct(f['ros_ci_high'])}] | {r['simulations']:,} | "
            f"{r['simulated_seconds_min']:,.0f} | {r['train_wall_seconds']:,.0f} |"
        )
    rb = results["raibert"]
    lines += [
        "",
        f"Reference on the same starts: Raibert's controller {_pct(rb['ros'])} "
        f"[{_pct(rb['ros_ci_low'])}, {_pct(rb['ros_ci_high'])}]; the pretrained start "
        + ", ".join(f"seed {s} {_pct(p['ros'])}" for s, p in sorted(results["pretrained"].items()))
        + ".",
        "",
        "Simulated s: at least the sum of the shaped rewards over every simulation "
        "(the integrand is at most 1), at most simulations x horizon (results.json has both). "
        "Wall time: the training run (pretraining excluded, it is shared per seed), "
        f"workers: {opts['workers']}; the evaluations are separate (results.json).",
        "",
        "## Per method (median and range over seeds)",
        "",
        f"| method | seeds | median ROS@{H}s | range | median simulations "
        "| median training wall time [s] |",
        "|---|---|---|---|---|---|",
    ]
    for s in results["summary"]:
        lines.append(
            f"| {s['method']} | {len(s['seeds'])} | {_pct(s['ros_median'])} | "
            f"{_pct(s['ros_min'])} - {_pct(s['ros_max'])} | {s['simulations_median']:,.0f} | "
            f"{s['train_wall_seconds_median']:,.0f} |"
        )
    return "\n".join(lines) + "\n"


def write_outputs(results: dict[str, Any], out: Path) -> None:
    write_json(out / "results.json", results)
    with atomic_path(out / "table.md") as tmp:
        tmp.write_text(table(results))
    if results["runs"]:
        plot(results, out / "compare.png")


# --------------------------------------------------------------------------- main


def run(opts: Options) -> dict[str, Any]:
    """Pretrain, train, evaluate and report every method x seed (see the module docstring)."""
    t0 = time.monotonic()
    plan = make_plan(opts)
    # Refuse an --out holding runs of another configuration before doing anything.
    for seed in opts.seeds:
        if _run_state(plan.pretrain_dir(seed)) != "new":
            # Only what pretraining depends on: its run may come from another invocation.
            _check_same_config(
                plan.pretrain_dir(seed),
                plan.pretrain_config(seed),
                "--out",
                sections=SHARED_SECTIONS,
            )
        for m in opts.methods:
            if _run_state(plan.run_dir(m, seed)) != "new":
                _check_same_config(plan.run_dir(m, seed), plan.method_config(m, seed), "--out")
    opts.out.mkdir(parents=True, exist_ok=True)
    ev = Evaluator(opts, plan.pretrain_config(opts.seeds[0]))
    # (Without pretrain.weights: that file does not exist before the first pretraining.)
    cfg0 = _load(plan.files[opts.methods[0]], plan.method_sets[opts.methods[0]])
    horizons = sorted({s.horizon for s in plan_stages(cfg0) if s.horizon is not None})
    results: dict[str, Any] = {
        "format": RESULTS_FORMAT,
        "options": {
            "methods": list(opts.methods),
            "seeds": list(opts.seeds),
            "budget": opts.budget,
            "snapshot_every": opts.snapshot_every,
            "n_eval": opts.n_eval,
            "workers": opts.workers,
            "backend": opts.backend,
            "sets": list(opts.sets),
            "config_dir": shown_path(opts.config_dir, opts.out),
        },
        "eval": {"set": ev.set_info, "horizon": opts.eval_horizon, "dt": opts.eval_dt},
        "training_note": (
            f"{cfg0.objective.n_starts} training starts, dt {cfg0.objective.dt:g} s, "
            f"horizons {', '.join(f'{h:g}' for h in horizons)} s"
        ),
        "raibert": ev.raibert(),
        "pretrained": {},
        "runs": [],
        "summary": [],
        "provenance": provenance(),
    }
    for seed in opts.seeds:
        pcfg = plan.pretrain_config(seed)
        _train(
            plan.pretrain_dir(seed),
            pcfg,
            plan.pretrain_file,
            plan.pretrain_overrides(seed),
            opts,
            sections=SHARED_SECTIONS,
        )
        results["pretrained"][str(seed)] = ev.weights(plan.pretrain_dir(seed) / "pretrained.npz")
        for m in opts.methods:
            cfg = plan.method_config(m, seed)
            _train(plan.run_dir(m, seed), cfg, plan.files[m], plan.method_overrides(m, seed), opts)
            results["runs"].append(gather_run(plan, ev, m, seed))
            results["summary"] = summarise(results["runs"], opts.methods)
            results["invocation_wall_seconds"] = round(time.monotonic() - t0, 3)
            write_outputs(results, opts.out)
    # Runs in method order within each seed above; the table reads better by method.
    order = {m: i for i, m in enumerate(opts.methods)}
    results["runs"].sort(key=lambda r: (order[r["method"]], r["seed"]))
    results["invocation_wall_seconds"] = round(time.monotonic() - t0, 3)
    write_outputs(results, opts.out)
    return results


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        opts = _options(args)
        if args.plot_only:
            path = opts.out / "results.json"
            if not path.exists():
                raise CLIError("--plot-only", str(opts.out), "no results.json there to plot")
            results = read_json(path)
            if results.get("format") != RESULTS_FORMAT:
                raise CLIError("--plot-only", str(path), f"not a {RESULTS_FORMAT} file")
            write_outputs(results, opts.out)
        else:
            results = run(opts)
    except CLIError as exc:
        print(f"compare_methods.py: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a training run failed; what it printed says why
        print(f"compare_methods.py: error: {exc}", file=sys.stderr)
        return 1
    except (Interrupted, KeyboardInterrupt):
        print(
            "compare_methods.py: interrupted; run the same command again to continue",
            file=sys.stderr,
        )
        return 130
    for s in results["summary"]:
        print(
            f"compare: {s['method']}: median ROS {s['ros_median']:.4f} "
            f"(range {s['ros_min']:.4f}-{s['ros_max']:.4f}) over seeds {s['seeds']}",
            file=sys.stderr,
        )
    print(str(opts.out / "table.md"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
