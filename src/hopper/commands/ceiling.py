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
    replay,
    search_ceiling,
    select_failures,
    summarise,
)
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
from hopper.controllers import Controller
from hopper.evalset import EVAL_SET_SIZE, load_eval_set
from hopper.initial_conditions import drop_states
from hopper.integrate import CAUSE_NAMES, SuccessParams
from hopper.io import provenance, read_json, read_npz, to_json, write_json, write_npz
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.runner import ItemStore, KeyMismatchError, read_record, write_record
from hopper.world import FLAT, World

#: Step of the controller's evaluation (the accuracy reference of model.md §9).
EVALUATION_DT = 1e-4
FORMAT = "hopper-ceiling-1"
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


class _Pool:
    """The starts the failures are drawn from, and the controller's outcomes on them."""

    def __init__(
        self,
        body_angle: np.ndarray,
        hip_angle: np.ndarray,
        states: np.ndarray,
        source: dict[str, Any],
    ) -> None:
        self.body_angle = body_angle
        self.hip_angle = hip_angle
        self.states = states
        self.source = source
        self.t_fall = np.zeros(0)
        self.success = np.zeros(0, dtype=np.bool_)

    @property
    def n(self) -> int:
        return int(self.states.shape[0])


def _criterion_t_fall(
    criterion: str,
    t_fall: np.ndarray,
    fell: np.ndarray,
    t_clear: np.ndarray,
    t_upright: np.ndarray,
    horizon: float,
) -> np.ndarray:
    """(n,) first violation [s] of a criterion other than ``com`` on ``[0, T]``, capped at T.

    ``t_upright`` (n,) is the first upright violation in T's last second (metric.md §2).
    """
    clear = np.minimum(t_clear, np.where(fell, t_fall, np.inf))
    t = clear if criterion == "clear" else np.where(clear <= horizon, clear, t_upright)
    return np.minimum(t, horizon)


def _from_evaluation(
    directory: str,
    nc: NamedController,
    model: ModelParams,
    horizon: float,
    criterion: str,
    world: World = FLAT,
) -> _Pool:
    d = Path(directory)
    try:
        arrays = read_npz(d / "results.npz")
        config = read_json(d / "config.json")
    except ValueError as exc:
        raise CLIError(
            "--evaluation", directory, f"needs hopper evaluate --out files: {exc}"
        ) from None
    try:
        first = config["controllers"][0]
        label = first.get("label")
        dt = float(config["dt"])
        horizons = [float(h) for h in arrays["horizons"]]
        phi = np.asarray(arrays["body_angle"], dtype=np.float64)
        alpha = np.asarray(arrays["hip_angle"], dtype=np.float64)
        success = np.asarray(arrays["success"], dtype=np.bool_)
        t_fall = np.asarray(arrays["t_fall"], dtype=np.float64)
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise CLIError("--evaluation", directory, f"not a hopper evaluate output ({exc})") from None
    if label != nc.label or first.get("weights_sha256") != nc.weights_sha256:
        raise CLIError(
            "--evaluation", directory,
            f"evaluates controller {label!r}, not --controller {nc.label!r}",
        )  # fmt: skip
    if json_ready(config.get("model")) != json_ready(model.to_dict()):
        raise CLIError(
            "--evaluation", directory, "was evaluated on another plant than --preset/--param"
        )
    # Evaluations written before the world was recorded were all on flat ground.
    if json_ready(config.get("world") or FLAT.to_dict()) != json_ready(world.to_dict()):
        raise CLIError(
            "--evaluation", directory, "was evaluated in another world than --terrain/--push"
        )
    rows = [i for i, h in enumerate(horizons) if math.isclose(h, horizon)]
    if not rows:
        raise CLIError(
            "--evaluation", directory, f"has horizons {horizons}; T = {horizon:g} s is needed"
        )
    if not math.isclose(dt, EVALUATION_DT):
        warn(f"--evaluation {directory} was simulated at dt {dt:g} s, not {EVALUATION_DT:g} s")
    states = drop_states(phi, alpha, model)
    pool = _Pool(phi, alpha, states, {"evaluation": str(d), **config.get("starts", {})})
    pool.success = success[rows[0]]
    pool.t_fall = t_fall
    own = config.get("success_criterion", "com")
    if criterion != "com" or own != "com":
        try:
            pool.success = np.asarray(arrays[f"success_{criterion}"], dtype=np.bool_)[rows[0]]
            if criterion != "com":
                pool.t_fall = _criterion_t_fall(
                    criterion, t_fall, np.asarray(arrays["fell"], dtype=np.bool_),
                    np.asarray(arrays["t_clear"], dtype=np.float64),
                    np.asarray(arrays["t_upright"], dtype=np.float64)[rows[0]], horizon,
                )  # fmt: skip
        except KeyError:
            raise CLIError(
                "--evaluation", directory, f"does not record the criterion --success {criterion}"
            ) from None
    pool.source["evaluation_dt"] = dt
    return pool


def _frozen_pool(size: int | None, model: ModelParams) -> _Pool:
    try:
        es = load_eval_set(model)
    except ValueError as exc:
        raise CLIError("--pool", "(frozen evaluation set)", str(exc)) from None
    n = es.n if size is None else size
    if not 1 <= n <= es.n:
        raise CLIError("--pool", size, f"must lie in [1, {es.n}]")
    source = {**es.describe(), "pool": n, "pool_rule": "the first N starts of the set"}
    return _Pool(es.body_angle[:n], es.hip_angle[:n], es.states[:n], source)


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


# --------------------------------------------------------------------------- pictures


def plot_ceiling(
    pool_body: np.ndarray,
    pool_hip: np.ndarray,
    pool_success: np.ndarray,
    body: np.ndarray,
    hip: np.ndarray,
    saved: np.ndarray,
    saved_search: np.ndarray,
    body_clear: np.ndarray,
    *,
    label: str,
    horizon: float,
    dt_search: float,
    dt_confirm: float,
    criterion: str = "com",
    open_loop: float | None = None,
) -> Any:
    """The studied failures on the (φ, φ − θ) plane of the Figure-3 map; returns the figure.

    Axes as :mod:`hopper.viz.maps` (radians, φ horizontal); the controller's own successes in
    the pool (under ``criterion``, metric.md §2) are the light gray background.  Saved starts
    are filled when the saving schedule also keeps the body clear of the ground, hollow when
    it does not.  ``open_loop`` [s]: the prefix before the controller takes over (``upright``).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from hopper.initial_conditions import BODY_ANGLE_RANGE, HIP_ANGLE_RANGE

    fig = Figure(figsize=(9.0, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ok = pool_success
    ax.scatter(
        pool_body[ok], pool_hip[ok], s=2, color="0.78", linewidths=0,
        label=f"{label} balances ({ok.mean():.1%} of {ok.size} starts)",
    )  # fmt: skip
    only_search = saved_search & ~saved
    lost = ~saved_search
    groups = (
        (saved & body_clear, "o", "tab:blue", "tab:blue", "saved, body clear"),
        (saved & ~body_clear, "o", "none", "tab:blue", "saved, body touches the ground"),
        (only_search, "s", "tab:orange", "tab:orange", f"saved at dt {dt_search:g} s only"),
        (lost, "x", "tab:red", "tab:red", "nothing found"),
    )
    for mask, marker, face, edge, text in groups:
        # A line marker ("x") has no face: it takes one colour.
        colours: dict[str, Any] = (
            {"color": edge} if marker == "x" else {"facecolors": face, "edgecolors": edge}
        )
        ax.scatter(
            body[mask], hip[mask], s=18, marker=marker, linewidths=1.0,
            label=f"{text} ({int(mask.sum())})", **colours,
        )  # fmt: skip
    ax.set_xlim(BODY_ANGLE_RANGE)
    ax.set_ylim(HIP_ANGLE_RANGE)
    ax.set_aspect("equal")
    ticks = np.arange(-4, 5) * math.pi / 4
    names = ["−π", "−3π/4", "−π/2", "−π/4", "0", "π/4", "π/2", "3π/4", "π"]
    ax.set_xticks(ticks, names)
    ax.set_yticks([-1.0, -0.5, 0.0, 0.5, 1.0])
    ax.set_xlabel("φ [rad]")
    ax.set_ylabel("φ − θ [rad]")
    if criterion == "upright":
        question = (
            f"does {open_loop or 0:g} s of open loop, then {label}, keep it clear and end upright"
        )
    elif criterion == "clear":
        question = "does an open-loop schedule keep the COM, hip and body clear"
    else:
        question = "does an open-loop schedule keep the COM up"
    ax.set_title(
        f"{saved.size} failures of {label} at T = {horizon:g} s under success '{criterion}':\n"
        f"{question} (at dt {dt_confirm:g} s)?",
        fontsize="medium",
    )
    ax.legend(
        loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False, fontsize="small"
    )
    return fig


def _strobe(
    results: list[StartResult],
    x0: np.ndarray,
    controller_t: np.ndarray,
    body: np.ndarray,
    hip: np.ndarray,
    settings: CeilingSettings,
    model: ModelParams,
    path: Path,
    label: str,
    controller: Controller | None = None,
    world: World | None = None,
) -> Path | None:
    """Replay one saved start as a strobe (Figure 2): the one the controller lost soonest
    among those saved with the body clear of the ground (any saved one if none is)."""
    saved = [i for i, r in enumerate(results) if r.saved]
    if not saved:
        return None
    from hopper.viz.strobe import plot_strobe, save_figure

    clear = [i for i in saved if results[i].min_body_height > 0.0]
    i = min(clear or saved, key=lambda j: (controller_t[j], j))
    out = replay(
        x0[i], results[i].controls, settings=settings, model=model, controller=controller,
        world=world,
    )  # fmt: skip
    assert out.trajectory is not None and out.times is not None
    r = results[i]
    crit = settings.success_criterion
    kept = {
        "com": "COM up",
        "clear": "COM, hip and body clear",
        "upright": f"clear and upright over the last {SuccessParams().window:g} s",
    }[crit]
    what = (
        f"{settings.open_loop:g} s of open loop, then {label},"
        if settings.upright
        else "open-loop schedule"
    )
    title = (
        f"{what} from φ = {body[i]:.2f} rad, φ − θ = {hip[i]:.2f} rad "
        f"({label} failed '{crit}' at {controller_t[i]:.2f} s):\n{kept} for "
        f"{settings.horizon:g} s; at T ẋ_com = {r.end_com_velocity[0]:+.1f} m/s, "
        f"φ = {r.end_body_angle:+.2f} rad"
    )
    fig = plot_strobe(out.times, out.trajectory[0], model, interval=0.25, title=title)
    return save_figure(fig, path)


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
    config: dict[str, Any] = {
        "command": "ceiling",
        "format": FORMAT,
        "controller": nc.describe(),
        "model": model.to_dict(),
        "preset": args.preset,
        "settings": settings.to_dict(),
        "seed": args.seed,
        "n_requested": args.n,
        "n": int(index.size),
        "selection": "numpy.random.default_rng(seed).choice of the failures at T, without "
        "replacement, sorted; then one search seed per start from the same generator",
        "pool": pool.source,
        "pool_size": pool.n,
        "pool_states_sha256": states_sha256(pool.states),
        "evaluation_dt": pool.source.get("evaluation_dt", EVALUATION_DT),
        "warm_start": settings.warm_start,
        "success_criterion": settings.success_criterion,
    }
    changes = dict(param_changes_from_args(args))
    # Flat runs keep the fingerprint they had before the world was recorded (their progress
    # files stay valid); the plant changes are in "model" already.
    if not world.nominal:
        config["world"] = world.to_dict()
    key = _fingerprint({**config, "index": index})
    config["world"] = world.to_dict()
    config["plant_changes"] = changes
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
    starts = [
        {
            "index": int(index[r.position]),
            "body_angle": float(body[r.position]),
            "hip_angle": float(hip[r.position]),
            "controller_t_fall": float(controller_t[r.position]),
            "cause_name": CAUSE_NAMES[r.cause],
            **r.to_dict(),
        }
        for r in found
    ]
    config["threads"] = args.workers
    config["concurrent"] = args.concurrent
    config["provenance"] = provenance()
    config = json_ready(config)
    document = {"config": config, "summary": summary, "starts": starts}
    npz = write_npz(
        out / NPZ_FILE,
        index=index,
        body_angle=body,
        hip_angle=hip,
        controller_t_fall=controller_t,
        saved=np.array([r.saved for r in found]),
        saved_search=np.array([r.saved_search for r in found]),
        t_fall=np.array([r.t_fall for r in found]),
        t_fall_search=np.array([r.t_fall_search for r in found]),
        shaped=np.array([r.shaped for r in found]),
        min_body_height=np.array([r.min_body_height for r in found]),
        cause=np.array([r.cause for r in found], dtype=np.int8),
        end_body_angle=np.array([r.end_body_angle for r in found]),
        end_body_rate=np.array([r.end_body_rate for r in found]),
        end_com=np.array([r.end_com for r in found]),
        end_com_velocity=np.array([r.end_com_velocity for r in found]),
        zero_t_fall=np.array([r.zero_t_fall for r in found]),
        warm_t_fall=np.array([r.warm_t_fall for r in found]),
        evaluations=np.array([r.evaluations for r in found]),
        confirmations=np.array([r.confirmations for r in found]),
        generations=np.array([r.generations for r in found]),
        restarts=np.array([r.restarts for r in found]),
        seeds=np.array([r.seed for r in found], dtype=np.int64),
        wall_time=np.array([r.wall_time for r in found]),
        controls=np.stack([r.controls for r in found]),
        knot_times=settings.knot_times(),
        config=np.array(to_json(config, indent=None)),
    )
    js = write_json(out / JSON_FILE, document)

    from hopper.viz.maps import save_figure

    fig = plot_ceiling(
        pool.body_angle, pool.hip_angle, pool.success, body, hip,
        np.array([r.saved for r in found]), np.array([r.saved_search for r in found]),
        np.array([r.min_body_height > 0.0 for r in found]), label=nc.label,
        horizon=settings.horizon, dt_search=settings.dt_search, dt_confirm=settings.dt_confirm,
        criterion=settings.success_criterion,
        open_loop=settings.open_loop if settings.upright else None,
    )  # fmt: skip
    pictures = [save_figure(fig, out / PNG_FILE)]
    strobe = _strobe(
        found, x0, controller_t, body, hip, settings, model, out / STROBE_FILE, nc.label,
        nc.controller, None if world.nominal else world,
    )  # fmt: skip
    if strobe is not None:
        pictures.append(strobe)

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
