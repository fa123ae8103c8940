"""``hopper ceiling``: which of a controller's failures can any control sequence save?

Evaluates the controller on the frozen evaluation set at T = 5 s and dt = 1e-4 s (metric.md
§1-§2; or reuses a ``hopper evaluate --out`` directory), draws ``--n`` of its failures with
``--seed``, and searches each of them on its own for an open-loop schedule of the two controls
that keeps the robot balanced for T (:mod:`hopper.analysis.ceiling`: CMA-ES over a
zero-order hold, searched at ``--dt-search``, counted only if it also survives at
``--dt-confirm``).  Reports the fraction saved ("the controller could do better") and, for the
rest, the best time to fall reached ("nothing was found").

``--integrator adaptive`` (``--rtol``, ``--atol``, ``--max-step``) simulates the evaluation,
the searches and the confirmations with the event-locating adaptive integrator; the two steps
are then only the grids of the hold segments.

``--success`` names the criterion of metric.md §2 for the failures and the schedules: ``com``
(default), ``clear`` or ``upright`` (open loop for ``--open-loop`` seconds, then the controller
to T; :mod:`hopper.analysis.ceiling_settings`).  Writes under ``--out`` the results, pictures
and progress of :mod:`hopper.analysis.ceiling_study`; run again, the command continues where a
killed run stopped, with the same results.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from hopper.analysis import ceiling_study as cs
from hopper.analysis.ceiling import CeilingSettings
from hopper.analysis.ros import json_ready
from hopper.commands.common import (
    CLIError,
    add_controller_options,
    add_model_options,
    add_success_option,
    add_workers_option,
    check_output_dir,
    check_workers,
    model_from_args,
    output_lock,
    param_changes_from_args,
    warn,
    world_from_args,
)
from hopper.commands.options import (
    add_integrator_options,
    integrator_options,
    named_controller,
    progress_bar,
)
from hopper.evalset import EVAL_SET_SIZE
from hopper.integrate import SuccessParams
from hopper.io import to_json
from hopper.named import NamedController

_DEFAULTS = CeilingSettings()


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "ceiling",
        help="search each of a controller's failures for any control sequence that saves it",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    add_controller_options(p, required=False)
    p.set_defaults(controller="learned")
    for action in p._actions:
        if action.dest == "controller":
            action.help = f"{action.help} (default: learned, the shipped controller)"
    p.add_argument(
        "--n", type=int, default=200, help="failures to study, drawn with --seed (default: 200)"
    )
    p.add_argument(
        "--seed", type=int, default=0,
        help="seed of the draw of failures and of every search (default: 0)",
    )  # fmt: skip
    p.add_argument(
        "--evals-per-start", type=int, default=_DEFAULTS.max_evaluations, metavar="N",
        help="search budget per start, in 5-s rollouts at --dt-search; a confirmation at "
        f"--dt-confirm counts dt_search/dt_confirm (default: {_DEFAULTS.max_evaluations})",
    )  # fmt: skip
    p.add_argument(
        "--knots", type=int, default=_DEFAULTS.knots,
        help=f"hold segments over the horizon (default: {_DEFAULTS.knots}, i.e. "
        f"{_DEFAULTS.segment:g} s each)",
    )  # fmt: skip
    p.add_argument(
        "--popsize", type=int, default=_DEFAULTS.popsize,
        help=f"CMA-ES samples per generation (default: {_DEFAULTS.popsize})",
    )  # fmt: skip
    p.add_argument(
        "--sigma0", type=float, default=_DEFAULTS.sigma0,
        help="initial CMA-ES step, in units of half a control's range "
        f"(default: {_DEFAULTS.sigma0:g})",
    )  # fmt: skip
    p.add_argument(
        "--dt-search", type=float, default=_DEFAULTS.dt_search,
        help=f"RK4 step of the search [s] (default: {_DEFAULTS.dt_search:g})",
    )  # fmt: skip
    p.add_argument(
        "--dt-confirm", type=float, default=_DEFAULTS.dt_confirm,
        help="RK4 step a schedule must also survive at to count [s] "
        f"(default: {_DEFAULTS.dt_confirm:g})",
    )  # fmt: skip
    add_integrator_options(p)
    add_success_option(p)
    p.add_argument(
        "--horizon", type=float, default=_DEFAULTS.horizon, metavar="T",
        help=f"horizon T [s] of the failures and of the search (default: {_DEFAULTS.horizon:g})",
    )  # fmt: skip
    p.add_argument(
        "--open-loop", type=float, default=_DEFAULTS.open_loop, metavar="SECONDS",
        help="--success upright: open-loop prefix before the controller takes over [s] "
        f"(default: {_DEFAULTS.open_loop:g})",
    )  # fmt: skip
    p.add_argument(
        "--open-loop-knots", type=int, default=_DEFAULTS.open_loop_knots, metavar="K",
        help="--success upright: hold segments of the open-loop prefix "
        f"(default: {_DEFAULTS.open_loop_knots})",
    )  # fmt: skip
    p.add_argument(
        "--body-clear", action="store_true",
        help="require the stricter body-clear success (hip and body COM above the ground)",
    )  # fmt: skip
    p.add_argument(
        "--recovered", action="store_true",
        help="also require the robot to end recovered at T: |phi| <= "
        f"{_DEFAULTS.recovered_angle:g} rad, |phi_dot| <= {_DEFAULTS.recovered_rate:g} rad/s, "
        f"|x_com_dot| <= {_DEFAULTS.recovered_speed:g} m/s (much harder for open loop)",
    )  # fmt: skip
    p.add_argument(
        "--no-warm-start", action="store_true",
        help="start every search from zero controls, not from the controller's own controls",
    )  # fmt: skip
    p.add_argument(
        "--evaluation", default=None, metavar="DIR",
        help="reuse the results.npz of `hopper evaluate --out DIR` (same controller, T = 5 s "
        "among its horizons) instead of evaluating",
    )  # fmt: skip
    p.add_argument(
        "--pool", type=int, default=None, metavar="N",
        help=f"evaluate only the first N starts of the frozen set (default: all "
        f"{EVAL_SET_SIZE:,})",
    )  # fmt: skip
    add_workers_option(p)
    p.add_argument(
        "--concurrent", type=int, default=8,
        help="starts searched together in one simulation batch (speed only; default: 8)",
    )  # fmt: skip
    add_model_options(p, sensing=False)
    p.add_argument(
        "--out", default=None, metavar="DIR", help="output directory (default: out/ceiling_NAME)"
    )
    p.add_argument(
        "--fresh", action="store_true",
        help="discard the progress recorded in --out instead of resuming it",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print a JSON summary, no progress bar")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------- options


def _settings_from_args(args: argparse.Namespace) -> CeilingSettings:
    for option, value, low in (
        ("--n", args.n, 1),
        ("--evals-per-start", args.evals_per_start, 1),
        ("--knots", args.knots, 1),
        ("--popsize", args.popsize, 2),
        ("--concurrent", args.concurrent, 1),
        ("--open-loop-knots", args.open_loop_knots, 1),
    ):
        if value < low:
            raise CLIError(option, value, f"must be an integer >= {low}")
    if args.seed < 0:
        raise CLIError("--seed", args.seed, "must be a non-negative integer")
    check_workers(args)
    for option, value in (
        ("--sigma0", args.sigma0),
        ("--dt-search", args.dt_search),
        ("--dt-confirm", args.dt_confirm),
        ("--horizon", args.horizon),
        ("--open-loop", args.open_loop),
    ):
        if not (math.isfinite(value) and value > 0):
            raise CLIError(option, value, "must be a positive finite number")
    upright = args.success == "upright"
    if args.success != "com":
        for option, flag in (("--body-clear", args.body_clear), ("--recovered", args.recovered)):
            if flag:
                raise CLIError(option, "", f"applies to --success com only, not {args.success}")
    if upright and args.open_loop > args.horizon - SuccessParams().window:
        raise CLIError(
            "--open-loop", args.open_loop,
            f"must be at most --horizon - {SuccessParams().window:g} s "
            "(the upright window lies after the handover)",
        )  # fmt: skip
    integrator = integrator_options(args)
    if upright:
        segment = args.open_loop / args.open_loop_knots
        where = f"{args.open_loop:g} s / --open-loop-knots and --horizon - --open-loop"
    else:
        segment = args.horizon / args.knots
        where = f"{args.horizon:g} s / --knots"
    try:
        return CeilingSettings(
            knots=args.knots, horizon=args.horizon, popsize=args.popsize,
            max_evaluations=args.evals_per_start, sigma0=args.sigma0, dt_search=args.dt_search,
            dt_confirm=args.dt_confirm, body_clear=args.body_clear, recovered=args.recovered,
            warm_start=not args.no_warm_start, success_criterion=args.success,
            open_loop=args.open_loop, open_loop_knots=args.open_loop_knots, **integrator,
        )  # fmt: skip
    except ValueError as exc:
        option = "--dt-confirm" if "dt_confirm" in str(exc) else "--dt-search"
        value = args.dt_confirm if option == "--dt-confirm" else args.dt_search
        raise CLIError(
            option, value, f"must divide the hold segment {segment:g} s ({where})"
        ) from None


# --------------------------------------------------------------------------- command


def run(args: argparse.Namespace) -> int:
    settings = _settings_from_args(args)
    model = model_from_args(args)
    world = world_from_args(args)
    if world.sensing:
        option, value = (
            ("--obs-noise", args.obs_noise) if world.sensor_noise is not None
            else ("--delay", args.delay)
        )  # fmt: skip
        raise CLIError(
            option, value, "is not supported by hopper ceiling: its searches restart the "
            "controller from states along a run, where noise keyed to the start is not defined",
        )  # fmt: skip
    nc = named_controller(args.controller, args.weights)
    if args.evaluation is not None and args.pool is not None:
        raise CLIError("--pool", args.pool, "give either --evaluation DIR or --pool N, not both")
    period = float(getattr(nc.controller, "control_period", 0.0))
    if settings.upright and period > 0.0:
        n = settings.open_loop / period
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise CLIError(
                "--open-loop", args.open_loop,
                f"must be a whole number of {nc.label}'s control periods ({period:g} s)",
            )  # fmt: skip
    out = Path(args.out) if args.out else Path("out") / f"ceiling_{nc.label.replace(':', '_')}"
    check_output_dir("--out", out)

    def say(w: cs.StudyWarning) -> None:
        warn(f"--evaluation {w}" if isinstance(w, cs.EvaluationDirWarning) else str(w))

    # One run at a time in an output directory: a second gets an error, not mixed progress.
    with output_lock("--out", out):
        try:
            study = cs.run_study(
                nc, settings, model, out, n=args.n, seed=args.seed, preset=args.preset,
                plant_changes=dict(param_changes_from_args(args)), world=world,
                evaluation=args.evaluation, pool_size=args.pool, workers=args.workers,
                concurrent=args.concurrent, fresh=args.fresh, warn=say,
                bars=lambda desc, total: progress_bar(total, enabled=not args.json, desc=desc),
            )  # fmt: skip
        except cs.StudyError as exc:
            raise CLIError(*_option_of(exc, args, nc, out), str(exc)) from None
    if args.json:
        doc = {"summary": study.summary, "files": [str(p) for p in study.files]}
        print(to_json(json_ready(doc), indent=None))
    else:
        print("\n".join(cs.summary_lines(study, settings, label=nc.label, seed=args.seed)))
    return 0


def _option_of(
    exc: cs.StudyError, args: argparse.Namespace, nc: NamedController, out: Path
) -> tuple[str, object]:
    """The option (and its value) a study's error is about."""
    if isinstance(exc, cs.EvaluationDirError):
        return "--evaluation", args.evaluation
    if isinstance(exc, cs.FrozenSetError):
        return "--pool", "(frozen evaluation set)"
    if isinstance(exc, cs.PoolSizeError):
        return "--pool", args.pool
    if isinstance(exc, cs.NoFailuresError):
        return "--controller", nc.label
    return "--out", out  # cs.ProgressFileError
