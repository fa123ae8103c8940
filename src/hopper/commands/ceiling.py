"""``hopper ceiling``: which of a controller's failures can any control sequence save?

Evaluates the controller on the frozen evaluation set at T = 5 s and dt = 1e-4 s (metric.md
§1-§2; or reuses a ``hopper evaluate --out`` directory), draws ``--n`` of its failures with
``--seed``, and searches each of them on its own for an open-loop schedule of the two controls
that keeps the robot balanced for T (:mod:`hopper.analysis.ceiling`: CMA-ES over a
zero-order hold, searched at ``--dt-search``, counted only if it also survives at
``--dt-confirm``).  Reports the fraction saved ("the controller could do better") and, for the
rest, the best time to fall reached ("nothing was found").

``--success`` names the criterion of metric.md §2, both for the controller's failures and for
the schedules: ``com`` (the default), ``clear`` (an open-loop schedule over the horizon that
keeps the COM, the hip and the body's far end above the ground), or ``upright`` (an open-loop
schedule over the first ``--open-loop`` seconds, then the controller itself to T, which must
keep ``clear`` and end upright and nearly still through the last second: open loop alone cannot
hold a state upright).

Writes under ``--out``: ``ceiling.npz`` and ``ceiling.json`` (per start: frozen-set index,
body and hip angle, the controller's t_f, the best open-loop t_f, saved at each step size,
the schedule; the resolved configuration, seed and provenance), ``ceiling.png`` (the failures on
the (φ, φ − θ) plane of the Figure-3 map, saved or not) and ``ceiling_strobe.png`` (one saved
start replayed).  Each finished start is recorded atomically in ``ceiling.progress.json``; the
same command run again continues where a killed run stopped, with the same results.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ceiling import (
    CeilingSettings,
    StartResult,
    search_ceiling,
    select_failures,
    summarise,
)
from hopper.analysis.ceiling_pool import (
    EVALUATION_DT,
    FORMAT,
    frozen_pool,
    pool_from_evaluation,
    study_config,
)
from hopper.analysis.ceiling_pool import StartPool as _Pool
from hopper.analysis.ceiling_results import write_results
from hopper.analysis.ros import evaluate_controller, json_ready, states_sha256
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
from hopper.commands.options import named_controller, progress_bar
from hopper.evalset import EVAL_SET_SIZE, load_eval_set
from hopper.integrate import SuccessParams
from hopper.io import provenance, to_json
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.runner import ItemStore, KeyMismatchError, read_record, write_record
from hopper.world import FLAT, World

PROGRESS_FILE = "ceiling.progress.json"
EVALUATION_CACHE = "ceiling.evaluation.npz"
NPZ_FILE = "ceiling.npz"
JSON_FILE = "ceiling.json"
PNG_FILE = "ceiling.png"
STROBE_FILE = "ceiling_strobe.png"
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
    add_model_options(p)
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
            open_loop=args.open_loop, open_loop_knots=args.open_loop_knots,
        )  # fmt: skip
    except ValueError as exc:
        option = "--dt-confirm" if "dt_confirm" in str(exc) else "--dt-search"
        value = args.dt_confirm if option == "--dt-confirm" else args.dt_search
        raise CLIError(
            option, value, f"must divide the hold segment {segment:g} s ({where})"
        ) from None


# --------------------------------------------------------------------------- the pool


def _from_evaluation(
    directory: str,
    nc: NamedController,
    model: ModelParams,
    horizon: float,
    criterion: str,
    world: World = FLAT,
) -> _Pool:
    try:
        return pool_from_evaluation(
            directory, label=nc.label, weights_sha256=nc.weights_sha256, model=model,
            horizon=horizon, criterion=criterion, world=world, reference_dt=EVALUATION_DT,
            warn=lambda text: warn(f"--evaluation {text}"),
        )  # fmt: skip
    except ValueError as exc:
        raise CLIError("--evaluation", directory, str(exc)) from None


def _frozen_pool(size: int | None, model: ModelParams) -> _Pool:
    try:
        es = load_eval_set(model)
    except ValueError as exc:
        raise CLIError("--pool", "(frozen evaluation set)", str(exc)) from None
    n = es.n if size is None else size
    if not 1 <= n <= es.n:
        raise CLIError("--pool", size, f"must lie in [1, {es.n}]")
    return frozen_pool(es, n)


def _evaluate_pool(
    pool: _Pool,
    nc: NamedController,
    model: ModelParams,
    horizon: float,
    args: argparse.Namespace,
    out: Path,
    world: World = FLAT,
) -> None:
    """The controller's outcomes on the pool, from the cache in ``out`` when it matches."""
    what = {
        "controller": nc.describe(),
        "model": model.to_dict(),
        "states_sha256": states_sha256(pool.states),
        "dt": EVALUATION_DT,
        "horizon": horizon,
    }
    if args.success != "com":
        what["criterion"] = args.success
    if not world.nominal:
        what["world"] = world.to_dict()
    key = _fingerprint(what)
    cache = out / EVALUATION_CACHE
    c = read_record(cache, key, field="fingerprint")
    if c is not None and {"t_fall", "success"} <= c.keys():
        pool.t_fall = np.asarray(c["t_fall"], dtype=np.float64)
        pool.success = np.asarray(c["success"], dtype=np.bool_)
        return
    with progress_bar(pool.n, enabled=not args.json, desc="evaluate") as progress:
        ev = evaluate_controller(
            nc.controller, pool.states, model=model, world=world, dt=EVALUATION_DT,
            horizons=(horizon,), threads=args.workers, progress=progress, criterion=args.success,
        )  # fmt: skip
    pool.t_fall = ev.t_fall
    if args.success != "com":
        pool.t_fall = np.minimum(ev.failure_time(args.success, horizon), ev.horizons[0])
    pool.success = ev.success[0]
    write_record(cache, key, {"t_fall": pool.t_fall, "success": ev.success[0]}, field="fingerprint")


# --------------------------------------------------------------------------- progress file


def _fingerprint(obj: Any) -> str:
    return hashlib.sha256(to_json(json_ready(obj), indent=None).encode()).hexdigest()


def _progress_store(path: Path, key: str) -> ItemStore:
    return ItemStore(path, key, FORMAT, key_field="fingerprint", items_field="results")


def _load_progress(path: Path, key: str, fresh: bool) -> dict[int, StartResult]:
    if fresh:
        return {}
    try:
        items = _progress_store(path, key).load()
        return {i: StartResult.from_dict(r) for i, r in items.items()}
    except KeyMismatchError:
        raise CLIError(
            "--out", path.parent,
            "holds a run with other options (controller, seed, n, search settings or "
            "starts); use another --out, or --fresh to discard it",
        ) from None  # fmt: skip
    except (ValueError, KeyError, TypeError) as exc:
        raise CLIError(
            "--out", path.parent, f"{path.name} is unreadable ({exc}); --fresh discards it"
        ) from None


def _save_progress(path: Path, key: str, results: dict[int, StartResult]) -> None:
    _progress_store(path, key).save({i: results[i].to_dict() for i in results})


# --------------------------------------------------------------------------- command


def run(args: argparse.Namespace) -> int:
    settings = _settings_from_args(args)
    model = model_from_args(args)
    world = world_from_args(args)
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
    # One run at a time in an output directory: a second gets an error, not mixed progress.
    with output_lock("--out", out):
        return _study(args, settings, model, nc, out, world)


def _study(
    args: argparse.Namespace,
    settings: CeilingSettings,
    model: ModelParams,
    nc: NamedController,
    out: Path,
    world: World = FLAT,
) -> int:
    if args.evaluation is not None:
        pool = _from_evaluation(args.evaluation, nc, model, settings.horizon, args.success, world)
    else:
        pool = _frozen_pool(args.pool, model)
        _evaluate_pool(pool, nc, model, settings.horizon, args, out, world)

    rng = np.random.default_rng(args.seed)
    if pool.success.all():
        raise CLIError("--controller", nc.label, f"has no failure among the {pool.n} starts")
    index = select_failures(pool.success, args.n, rng)
    if index.size < args.n:
        warn(f"only {index.size} failures among the {pool.n} starts; studying all of them")
    x0 = pool.states[index]
    config, identity = study_config(
        pool, index, settings, seed=args.seed, n_requested=args.n, controller=nc.describe(),
        model=model, preset=args.preset, world=world,
        plant_changes=dict(param_changes_from_args(args)),
    )  # fmt: skip
    key = _fingerprint(identity)
    progress_path = out / PROGRESS_FILE
    done = _load_progress(progress_path, key, args.fresh)
    results: dict[int, StartResult] = dict(done)

    start = time.perf_counter()
    with progress_bar(int(index.size), enabled=not args.json, desc="ceiling") as bar:
        if bar is not None and done:
            bar(len(done))

        def record(r: StartResult) -> None:
            results[r.position] = r
            _save_progress(progress_path, key, results)
            if bar is not None:
                bar(1)

        found = search_ceiling(
            x0, rng=rng, settings=settings, model=model, controller=nc.controller,
            done=done, progress=record, concurrent=args.concurrent, threads=args.workers,
            world=None if world.nominal else world,
        )  # fmt: skip
    wall = time.perf_counter() - start

    controller_t = pool.t_fall[index]
    summary = summarise(
        found, settings, controller_t_fall=controller_t,
        pool_successes=int(pool.success.sum()), pool_size=pool.n,
    )  # fmt: skip
    summary["wall_time_s"]["this_run"] = wall
    summary["resumed_starts"] = len(done)
    body, hip = pool.body_angle[index], pool.hip_angle[index]
    config["threads"] = args.workers
    config["concurrent"] = args.concurrent
    config["provenance"] = provenance()
    config = json_ready(config)
    npz, js = write_results(
        out / NPZ_FILE, out / JSON_FILE, config=config, summary=summary, results=found,
        index=index, body_angle=body, hip_angle=hip, controller_t_fall=controller_t,
        settings=settings,
    )  # fmt: skip

    from hopper.viz.ceiling import plot_ceiling, plot_ceiling_strobe
    from hopper.viz.maps import save_figure

    saved = np.array([r.saved for r in found])
    fig = plot_ceiling(
        pool.body_angle, pool.hip_angle, pool.success, body, hip, saved,
        np.array([r.saved_search for r in found]),
        np.array([r.min_body_height > 0.0 for r in found]), label=nc.label,
        horizon=settings.horizon, dt_search=settings.dt_search, dt_confirm=settings.dt_confirm,
        criterion=settings.success_criterion,
        open_loop=settings.open_loop if settings.upright else None,
    )  # fmt: skip
    pictures = [save_figure(fig, out / PNG_FILE)]
    strobe = plot_ceiling_strobe(
        found, x0, controller_t, body, hip, settings, model, nc.label, nc.controller,
        None if world.nominal else world,
    )  # fmt: skip
    if strobe is not None:
        pictures.append(save_figure(strobe, out / STROBE_FILE))

    if args.json:
        print(
            to_json(
                json_ready(
                    {"summary": summary, "files": [str(npz), str(js)] + [str(p) for p in pictures]}
                ),
                indent=None,
            )
        )
        return 0
    s = summary
    print(
        f"hopper ceiling: {s['n']} failures of {nc.label} at T = {settings.horizon:g} s "
        f"(of {pool.n - int(pool.success.sum())} among {pool.n} starts; seed {args.seed})"
    )
    print(f"  criterion: {settings.criterion} for T = {settings.horizon:g} s")
    print(
        f"  saved (a schedule meets it at dt {settings.dt_confirm:g} s): {s['saved']} "
        f"({s['saved_fraction']:.1%}, 95% [{s['saved_ci_low']:.1%}, {s['saved_ci_high']:.1%}]); "
        f"at dt {settings.dt_search:g} s: {s['saved_at_dt_search']}"
    )
    ns = s["not_saved_best_t_fall"]
    if s["not_saved"]:
        print(
            f"  nothing found: {s['not_saved']} (best t_f median {ns['median']:.2f} s, "
            f"range {ns['min']:.2f}-{ns['max']:.2f} s)"
        )
    else:
        print("  nothing found: 0")
    print(f"  saved with the body clear of the ground: {s['saved_body_clear']}")
    e = s["saved_end_state"]
    if e is not None:
        print(
            f"  saved schedules at T: median |x_com_dot| {e['median_abs_com_x_velocity']:.2f} m/s, "
            f"median |phi| {e['median_abs_body_angle']:.2f} rad; body above hip in "
            f"{e['body_above_hip']}, |x_com_dot| < 1 m/s in {e['com_x_velocity_below_1']}"
        )
    pool_s = s["pool"]
    print(
        f"  implied ceiling on these {pool.n} starts: ROS@{settings.horizon:g}s >= "
        f"{pool_s['ceiling_ros_estimate']:.1%} (95% [{pool_s['ceiling_ros_ci_low']:.1%}, "
        f"{pool_s['ceiling_ros_ci_high']:.1%}]; the controller: {pool_s['controller_ros']:.1%})"
    )
    print(
        f"  rollouts per start: median {s['evaluations']['median']:.0f}; "
        f"search time {s['wall_time_s']['per_start']:.2f} s per start; this run {wall:.1f} s"
        + (f" ({len(done)} starts resumed)" if done else "")
    )
    print(f"wrote {npz}, {js}, " + ", ".join(str(p) for p in pictures))
    return 0
