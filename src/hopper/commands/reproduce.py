"""``hopper reproduce``: the whole reproduction in one command (:mod:`hopper.reproduce`).

    hopper reproduce                                  # PPO, default budget, into out/reproduce
    hopper reproduce --budget smoke --out /tmp/r      # seconds: checks that everything runs
    hopper reproduce --method paper --budget paper    # the paper's recipe at its own scale

Trains a controller from Raibert's equations with ``--method`` (``ppo``, ``paper``,
``cma-es``), evaluates it, Raibert's controller and the shipped ``learned`` controller on the
frozen evaluation set (ROS at 5, 10 and 20 s, paired tests, a dt/2 check), maps it against
Raibert's (Figure 3), draws a hard recovery (Figure 2) with an animation, the learning curve
and the survival curves, and writes ``DIR/report.md`` and ``DIR/report.json``.  Running the same
command again skips every step whose outputs are up to date, so an interrupted run continues.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hopper.adaptive import DEFAULT_INTEGRATOR
from hopper.commands.common import (
    CLIError,
    add_disturbance_options,
    add_success_option,
    check_output_dir,
    output_lock,
    refuse_world_options,
)
from hopper.commands.options import add_integrator_options, integrator_options

DEFAULT_OUT = "out/reproduce"


class _StderrProgress:
    """Steps as lines on stderr, with a tqdm bar for each step when stderr is a terminal.

    When stderr is not a terminal (``make run > log 2>&1``), a line saying how far the current
    step is goes out at most every ``every`` seconds instead of the bar.
    """

    def __init__(self, every: float = 30.0) -> None:
        self.bars = sys.stderr.isatty()
        self._bar: Any = None
        self.every = every
        self._step = ""
        self._total: int | None = None
        self._done = 0
        self._unit = ""
        self._t0 = self._said = 0.0

    def begin(self, step: str, description: str, total: int | None, unit: str) -> None:
        import time

        print(f"hopper reproduce: {description} ...", file=sys.stderr, flush=True)
        self._step, self._total, self._done, self._unit = step, total, 0, unit
        self._t0 = self._said = time.monotonic()
        if self.bars and total:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total, desc=step, unit=unit, file=sys.stderr, dynamic_ncols=True,
                leave=False,
            )  # fmt: skip

    def advance(self, n: int) -> None:
        import time

        self._done += n
        if self._bar is not None:
            self._bar.update(n)
            return
        now = time.monotonic()
        if now - self._said >= self.every:
            self._said = now
            of = f" of {self._total:,}" if self._total else ""
            pct = f" ({100 * self._done / self._total:.0f}%)" if self._total else ""
            print(
                f"hopper reproduce: {self._step}: {self._done:,}{of} {self._unit}s{pct}, "
                f"{now - self._t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )

    def end(self, step: str, *, skipped: bool, seconds: float) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        what = "up to date, skipped" if skipped else f"done in {seconds:.1f} s"
        print(f"hopper reproduce: {step}: {what}", file=sys.stderr, flush=True)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from hopper.reproduce import BUDGETS, METHODS

    p = sub.add_parser(
        "reproduce",
        help="the whole reproduction: train, evaluate, map, strobe, report (resumable)",
        description=__doc__.split("\n\n")[2].replace("``", "") if __doc__ else None,
        epilog=__doc__.split("\n\n")[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_OUT})",
    )
    p.add_argument(
        "--budget", default="default", metavar="{" + ",".join(BUDGETS) + "}",
        help="smoke (seconds), default (about 15 min on 2 cores) or paper (full scale)",
    )  # fmt: skip
    p.add_argument(
        "--method", default="ppo", metavar="{" + ",".join(METHODS) + "}",
        help="how to train: ppo (default), paper (the paper's §5 recipe) or cma-es",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="training seed (default: 0)")
    p.add_argument(
        "--n-eval", type=int, default=None, metavar="N",
        help="evaluate on the first N starts of the frozen set (default: the budget's; "
        "all 10,000 except for smoke)",
    )  # fmt: skip
    p.add_argument(
        "--workers", type=int, default=0,
        help="simulator threads and training workers (default 0: every core)",
    )  # fmt: skip
    # The trained controller is the upright recipe's: its headline is upright (metric.md §2).
    add_success_option(p, default="upright")
    add_integrator_options(p, default=DEFAULT_INTEGRATOR)
    for action in p._actions:
        if action.dest == "integrator":
            action.help = (
                "adaptive (default): the event-locating Dormand-Prince 5(4) for the training "
                "(objective.integrator or ppo.integrator, with --rtol and --atol; a PPO "
                "recipe's checkpoint selection keeps its own) and every measurement (also "
                "--max-step), the budget's steps then only grids, the dt/2 check tightening "
                "the tolerances 32 times; or rk4: the budget's steps and the training "
                "configurations' own integrator"
            )
        elif action.dest == "max_step":
            action.help = (
                "adaptive: largest step [s] of the measurements (default 0.05; the training "
                "configurations have no such key and keep 0.05)"
            )
    add_disturbance_options(p, supported=False)
    p.add_argument(
        "--fresh-references", action="store_true",
        help="measure Raibert's controller and learned in full instead of taking the package's "
        "reference evaluations (used only where a re-simulated sample of their starts gives "
        "the same bits)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


def _settings(args: argparse.Namespace) -> Any:
    from hopper.evalset import EVAL_SET_SIZE
    from hopper.reproduce import BUDGETS, METHODS, PRESET, ReproduceSettings

    refuse_world_options(
        args, "reproduce", f"it trains and measures on the {PRESET} preset, flat ground, no pushes"
    )
    if args.budget not in BUDGETS:
        raise CLIError("--budget", args.budget, f"allowed: {', '.join(BUDGETS)}")
    if args.method not in METHODS:
        raise CLIError("--method", args.method, f"allowed: {', '.join(METHODS)}")
    if args.seed < 0:
        raise CLIError("--seed", args.seed, "must be a non-negative integer")
    if args.n_eval is not None and not 1 <= args.n_eval <= EVAL_SET_SIZE:
        raise CLIError(
            "--n-eval", args.n_eval, f"must be a number of starts from 1 to {EVAL_SET_SIZE:,}"
        )
    if args.workers < 0:
        raise CLIError("--workers", args.workers, "must be 0 (every core) or a positive count")
    integrator = integrator_options(args)
    check_output_dir("--out", args.out, command="reproduce")
    return ReproduceSettings(
        method=args.method,
        budget=args.budget,
        seed=args.seed,
        n_eval=args.n_eval,
        workers=args.workers,
        success=args.success,
        references=not args.fresh_references,
        **integrator,
    )


def run(args: argparse.Namespace) -> int:
    from hopper.reproduce import network_train_config

    settings = _settings(args)
    if settings.method == "ppo":
        from hopper.rl.ppo import RL_EXTRA_MESSAGE, require_rl

        try:
            require_rl()
        except ImportError:
            raise CLIError("--method", "ppo", RL_EXTRA_MESSAGE) from None
    else:
        from hopper.config import ConfigError

        # The training configuration is checked in full before anything runs.
        try:
            network_train_config(settings)
        except ConfigError as exc:
            raise CLIError(f"config key {exc.key}", repr(exc.value), exc.allowed) from None
        except ValueError as exc:
            raise CLIError("--method", settings.method, str(exc)) from None
    out = Path(args.out)
    # One run at a time in an output directory: a second gets an error, not mixed files.
    with output_lock("--out", out):
        return _run(args, settings, out)


def _run(args: argparse.Namespace, settings: Any, out: Path) -> int:
    from hopper.analysis.ros import json_ready
    from hopper.io import to_json
    from hopper.reproduce import reproduce, wall_time
    from hopper.train import TrainingInterrupted

    try:
        report = reproduce(
            settings, out, progress=_StderrProgress(), train_progress=sys.stderr.isatty()
        )
    except TrainingInterrupted as exc:
        print(f"hopper reproduce: {exc}; run the same command again to continue", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(
            "hopper reproduce: interrupted; finished steps are kept, run the same command again "
            "to continue",
            file=sys.stderr,
        )
        return 130
    headline = report["headline"]
    if args.json:
        keys = ("n", "successes", "ros", "ros_ci_low", "ros_ci_high", "rmst", "body_clear_ros")
        summary = {
            "out": str(out),
            "report": str(out / "report.md"),
            "settings": report["settings"],
            "headline": {k: {key: v[key] for key in keys} for k, v in headline.items()},
            "by_horizon": {
                c["label"]: {f"{h['horizon']:g}": h["ros"] for h in c["by_horizon"]}
                for c in report["controllers"]
            },
            "steps_wall_s": wall_time(report),
        }
        print(to_json(json_ready(summary), indent=None))
        return 0
    T = report["plan"]["horizons"][0]
    print(f"hopper reproduce: {settings.method}, budget {settings.budget}, seed {settings.seed}")
    for label, s in headline.items():
        print(
            f"  {label:8s} ROS@{T:g}s {100 * s['ros']:6.2f}% "
            f"[{100 * s['ros_ci_low']:.2f}%, {100 * s['ros_ci_high']:.2f}%]  "
            f"({s['successes']}/{s['n']}), RMST {s['rmst']:.3f} s"
        )
    print(f"  steps took {wall_time(report):.0f} s in all (when computed)")
    print(f"wrote {out / 'report.md'}")
    return 0
