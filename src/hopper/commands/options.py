"""Options, checks and terminal output shared by the commands that simulate.

``hopper evaluate``, ``map``, ``report``, ``robustness``, ``ceiling``, ``simulate`` and ``export``
take their controller, start, numerics and backend options from here, with the checks that turn
bad values into :class:`~hopper.commands.common.CLIError`, the progress bar on stderr and the
text tables of an evaluation.  Command modules import these from here, never from one another.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hopper import named
from hopper.adaptive import DEFAULT_INTEGRATOR
from hopper.analysis.drop import Drop, DropSettings, Pictures, simulate_drop
from hopper.analysis.ros import Evaluation, Simulator, revolution_counts
from hopper.commands.common import (
    CLIError,
    add_controller_options,
    add_model_options,
    add_workers_option,
    check_count,
    check_horizon,
    check_output_file,
    check_workers,
    check_world_controller,
    controller_errors,
    model_from_args,
    param_changes_from_args,
    positive_float,
    require_dask,
    resolve_controller,
    warn,
    world_from_args,
)
from hopper.controllers import Controller
from hopper.evalset import frozen_starts
from hopper.initial_conditions import BODY_ANGLE_RANGE, HIP_ANGLE_RANGE
from hopper.integrate import horizon_steps
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.starts import StartSet, random_starts, read_starts
from hopper.weights import SHIPPED_WEIGHTS

#: Default step for measurements: the accuracy reference of model.md §9.
DEFAULT_DT = 1e-4


# --------------------------------------------------------------------------- controllers


def named_controller(name: str | None, weights: str | None) -> NamedController:
    """``--controller`` / ``--weights`` as a labelled controller."""
    with controller_errors("--controller", name, weights):
        return named.named_controller(name, weights)


def controller_from_spec(text: str, *, option: str) -> NamedController:
    """A controller named by ``NAME`` or given by a weights file (``FILE.npz``, ``network:FILE``).

    Used by ``--compare NAME_OR_FILE`` and ``hopper report --controllers``.
    """
    try:
        return named.controller_from_spec(text)
    except ValueError as exc:
        raise CLIError(option, text, str(exc)) from None


# --------------------------------------------------------------------------- starts


def add_start_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("starts (default: the frozen evaluation set of 10,000 starts)")
    g.add_argument(
        "--starts", default=None, metavar="FILE",
        help="start angles: .npz with 1-D arrays body_angle, hip_angle [rad], or .csv with "
        "those columns",
    )  # fmt: skip
    g.add_argument(
        "--n", type=int, default=None, help="draw N fresh starts from the paper's distribution"
    )
    g.add_argument("--seed", type=int, default=None, help="seed for --n (default: 0)")


def starts_from_args(args: argparse.Namespace, model: ModelParams) -> StartSet:
    if args.starts is not None and args.n is not None:
        raise CLIError("--starts", args.starts, "give either --starts FILE or --n N, not both")
    if args.seed is not None and args.n is None:
        raise CLIError("--seed", args.seed, "only used with --n N (fresh random starts)")
    if args.starts is not None:
        try:
            st = read_starts(args.starts, model)
        except ValueError as exc:
            raise CLIError("--starts", args.starts, str(exc)) from None
        if st.n_hip_out_of_range:
            warn(
                f"{st.n_hip_out_of_range} of {st.n} starts have hip angles outside the paper's "
                "range; the area in rad² assumes the paper's rectangle"
            )
        return st
    if args.n is not None:
        check_count("--n", args.n)
        seed = 0 if args.seed is None else args.seed
        if seed < 0:
            raise CLIError("--seed", seed, "must be a non-negative integer")
        return random_starts(args.n, seed, model)
    try:
        return frozen_starts(model=model)
    except ValueError as exc:
        raise CLIError("--starts", "(frozen evaluation set)", str(exc)) from None


# --------------------------------------------------------------------------- options


def parse_horizons(text: str | None, option: str = "--horizons") -> tuple[float, ...]:
    if text is None or not text.strip():
        return ()
    out = []
    for part in text.split(","):
        try:
            v = float(part)
        except ValueError:
            raise CLIError(option, text, "must be comma-separated seconds, e.g. 5,10,20") from None
        out.append(positive_float(option, v))
    return tuple(out)


class _StepOption(argparse.Action):
    """``--dt``: its value, and the note that it was given (alone, it selects RK4)."""

    def __call__(  # type: ignore[override]
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: float,
        option_string: str | None = None,
    ) -> None:  # fmt: skip
        setattr(namespace, self.dest, values)
        namespace.dt_given = True


def add_step_option(p: argparse.ArgumentParser, *, what: str) -> None:
    """``--dt``, for commands whose integrator defaults to :data:`DEFAULT_INTEGRATOR`."""
    p.add_argument(
        "--dt", type=float, default=DEFAULT_DT, action=_StepOption,
        help=f"RK4 step [s] (default: {DEFAULT_DT:g}, the accuracy reference); given without "
        f"--integrator it selects rk4; under adaptive only the grid of {what}",
    )  # fmt: skip


def add_numerics_options(p: argparse.ArgumentParser) -> None:
    add_step_option(p, what="the horizons and of recorded samples")
    add_integrator_options(p, default=DEFAULT_INTEGRATOR)
    add_workers_option(p)
    p.add_argument(
        "--backend",
        choices=("local", "dask"),
        default="local",
        help="where to simulate: local (threads of this process, default) or dask "
        "(a Dask cluster; same bits)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="Dask scheduler for --backend dask (default: start a local cluster)",
    )


def add_integrator_options(p: argparse.ArgumentParser, *, default: str = "rk4") -> None:
    """``--integrator``, ``--rtol``, ``--atol``, ``--max-step`` (read by
    :func:`integrator_options`); ``default``: the integrator when none of them, nor a ``--dt``
    of :func:`add_step_option`, is given."""
    p.set_defaults(integrator_default=default)
    rk4, adaptive = (
        ("rk4 (default)", "adaptive") if default == "rk4" else ("rk4", "adaptive (default)")
    )
    p.add_argument(
        "--integrator", choices=("rk4", "adaptive"), default=None,
        help=f"{rk4}: fixed step --dt; {adaptive}: error-controlled Dormand-Prince 5(4) that "
        "stops exactly at every contact and switch (--rtol, --atol, --max-step)",
    )  # fmt: skip
    p.add_argument(
        "--rtol", type=float, default=None,
        help="adaptive: relative error tolerance (default 1e-7)",
    )  # fmt: skip
    p.add_argument(
        "--atol", type=float, default=None,
        help="adaptive: absolute error tolerance of positions and angles, m and rad (default "
        "1e-9; the five rates' is 1000/s times it)",
    )  # fmt: skip
    p.add_argument(
        "--max-step", type=float, default=None,
        help="adaptive: largest step [s] (default 0.05)",
    )  # fmt: skip


@contextmanager
def simulation_backend(args: argparse.Namespace) -> Iterator[Simulator | None]:
    """The simulator the options ask for: None (in-process) or a Dask cluster's ``simulate``."""
    if args.backend != "dask":
        if args.scheduler:
            raise CLIError("--scheduler", args.scheduler, "needs --backend dask")
        yield None
        return
    require_dask("--backend", "dask")
    from hopper.evaluate.dask_backend import DaskBackend

    try:
        backend = DaskBackend(args.scheduler or None, workers=args.workers or None)
    except ConnectionError as exc:
        raise CLIError("--scheduler", args.scheduler or "(local cluster)", str(exc)) from None
    with backend:
        yield backend.simulate


def resolve_integrator(args: argparse.Namespace) -> str:
    """``args.integrator``, set when the command line left it out: ``rk4`` if ``--dt`` is
    given (a step asks for the fixed-step scheme), else the command's default."""
    name = getattr(args, "integrator", None)
    if name is None:
        name = (
            "rk4"
            if getattr(args, "dt_given", False)
            else getattr(args, "integrator_default", "rk4")
        )
        if hasattr(args, "integrator"):
            args.integrator = name
    return str(name)


def integrator_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``integrator``, ``rtol``, ``atol``, ``max_step`` keywords the options ask for."""
    integrator = resolve_integrator(args)
    out: dict[str, Any] = {"integrator": integrator}
    for opt, name in (("--rtol", "rtol"), ("--atol", "atol"), ("--max-step", "max_step")):
        v = getattr(args, name, None)
        if v is None:
            continue
        if integrator != "adaptive":
            raise CLIError(opt, v, "applies to --integrator adaptive only")
        out[name] = positive_float(opt, v)
    return out


def check_numerics(
    args: argparse.Namespace, horizons: tuple[float, ...], *, horizon_option: str = "--horizon"
) -> None:
    positive_float("--dt", args.dt)
    integrator_options(args)
    check_workers(args)
    for T in horizons:
        check_horizon(horizon_option, T, args.dt)
        try:
            horizon_steps(T, args.dt)
        except ValueError:
            raise CLIError(
                "--dt", args.dt, f"horizon {T:g} s must be a whole number of steps"
            ) from None


@contextmanager
def progress_bar(
    total: int, *, enabled: bool, desc: str
) -> Iterator[Callable[[int], object] | None]:
    """A tqdm bar on stderr when it is a terminal and ``enabled``; else no callback."""
    if not (enabled and sys.stderr.isatty()):
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit="sim", file=sys.stderr, dynamic_ncols=True) as bar:
        yield bar.update


# --------------------------------------------------------------------------- text output


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def format_evaluation(label: str, ev: Evaluation) -> list[str]:
    """Human-readable table of an evaluation, one line per horizon.

    The headline columns are under the evaluation's criterion; the last columns give ROS under
    each of the three criteria side by side (metric.md §2).
    """
    crits = ev.criteria
    lines = [
        f"{label} (success: {ev.criterion}):",
        f"  {'T [s]':>6}  {'succ':>6}  {'ROS@T [95% Wilson]':<28}  {'area [rad²]':<21}  "
        f"{'RMST [s]':>8}  " + "  ".join(f"{c:>8}" for c in crits),
    ]
    for T in ev.horizons:
        s = ev.summary(T)
        lines.append(
            f"  {T:>6g}  {s['successes']:>6d}  {_pct(s['ros']):>7} "
            f"[{_pct(s['ros_ci_low'])}, {_pct(s['ros_ci_high'])}]".ljust(47)
            + f"  {s['area']:.3f} [{s['area_ci_low']:.3f}, {s['area_ci_high']:.3f}]"
            + f"  {s['rmst']:>8.4f}  "
            + "  ".join(f"{_pct(s['criteria'][c]['ros']):>8}" for c in crits)
        )
    if ev.revolutions is not None:
        rev = revolution_counts(ev.revolutions)
        lines.append(
            f"  body turns over the run: median |turns| {rev['median_abs']:.2f}, "
            f"{_pct(rev['fraction_at_least_one_turn'])} of runs turn at least once"
        )
    head = ev.summary()
    causes = ", ".join(f"{k} {v}" for k, v in head["failures_by_cause"].items())
    lines.append(f"  failures by T = {ev.horizon:g} s: {head['failures']} ({causes})")
    if ev.success_half is not None:
        flips = ", ".join(
            f"T={T:g}s {ev.flips(T)} ({_pct((ev.flips(T) or 0) / ev.n)})" for T in ev.horizons
        )
        lines.append(f"  outcome flips at dt/2 = {ev.dt / 2:g} s: {flips}")
    lines.append(f"  wall time {ev.wall_time:.1f} s")
    return lines


def format_paired(label_a: str, label_b: str, paired: list[dict[str, Any]]) -> list[str]:
    lines = [f"paired ({label_a} = A, {label_b} = B):"]
    for d in paired:
        lines.append(
            f"  T={d['horizon']:g} s: both {d['both']}, only A {d['only_a']}, only B "
            f"{d['only_b']}, neither {d['neither']}; exact McNemar p = {d['mcnemar_p']:.3g}"
        )
    return lines


# --------------------------------------------------------------------------- one drop

#: Picture formats accepted by ``--strobe`` (matplotlib's Agg canvas).
STROBE_FORMATS = (".png", ".pdf", ".svg")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """Options of one run and its pictures, shared by ``simulate`` and ``strobe``."""
    add_controller_options(p)
    p.add_argument(
        "--body-angle", type=float, required=True, metavar="PHI",
        help="body angle phi from vertical [rad]; the paper draws it from [-pi, pi]",
    )  # fmt: skip
    p.add_argument(
        "--hip-angle", type=float, required=True, metavar="ALPHA",
        help="hip angle phi - theta [rad]; the paper draws it from [-pi/2 + 0.25, pi/2 - 0.25]",
    )  # fmt: skip
    p.add_argument("--horizon", type=float, default=5.0, help="simulated time T [s] (default: 5)")
    add_step_option(p, what="the recorded samples; T must be a multiple")
    add_integrator_options(p, default=DEFAULT_INTEGRATOR)
    add_model_options(p)
    p.add_argument(
        "--interval", type=float, default=0.1,
        help="time between robots drawn in the strobe [s] (default: 0.1)",
    )  # fmt: skip
    p.add_argument("--animate", default=None, metavar="FILE.gif", help="also write an animated GIF")
    p.add_argument("--fps", type=int, default=30, help="frames per second of the GIF (default: 30)")
    p.add_argument(
        "--speed", type=float, default=1.0,
        help="simulated seconds per second of GIF playback (default: 1, real time)",
    )  # fmt: skip


def check_run_options(
    args: argparse.Namespace,
) -> tuple[DropSettings, Pictures, ModelParams, Controller]:
    """The options of :func:`add_run_options`, checked before anything is simulated or written
    (errors: :class:`CLIError`)."""
    dt = positive_float("--dt", args.dt)
    horizon = positive_float("--horizon", args.horizon)
    try:
        horizon_steps(horizon, dt)
    except ValueError:
        raise CLIError(
            "--horizon", horizon, f"must be a whole number of --dt {dt:g} s steps"
        ) from None
    # Bounds the recording too: at most MAX_HORIZON / RECORD_PERIOD samples (or MAX_STEPS).
    check_horizon("--horizon", horizon, dt)
    for option, value in (("--body-angle", args.body_angle), ("--hip-angle", args.hip_angle)):
        if not math.isfinite(value):
            raise CLIError(option, value, "must be a finite angle in radians")
    interval = positive_float("--interval", args.interval)
    if args.fps < 1:
        raise CLIError("--fps", args.fps, "must be a positive whole number of frames per second")
    fps = int(args.fps)
    speed = positive_float("--speed", args.speed)
    strobe = Path(args.strobe) if getattr(args, "strobe", None) else None
    strobe_option = getattr(args, "strobe_option", "--strobe")
    if strobe is not None and strobe.suffix.lower() not in STROBE_FORMATS:
        raise CLIError(strobe_option, strobe, f"the file must end in one of {STROBE_FORMATS}")
    if strobe is not None:
        check_output_file(strobe_option, strobe)
    animate = Path(args.animate) if args.animate else None
    if animate is not None and animate.suffix.lower() != ".gif":
        raise CLIError("--animate", animate, "the file must end in .gif")
    if animate is not None:
        check_output_file("--animate", animate)
    if animate is not None:
        from hopper.viz.strobe import MAX_FRAMES

        frames = math.floor(horizon * fps / speed + 1e-9) + 1
        if frames > MAX_FRAMES:
            raise CLIError(
                "--speed", speed, f"--horizon {horizon:g} s at --fps {fps} and --speed {speed:g} "
                f"needs {frames} frames; at most {MAX_FRAMES} (raise --speed or lower --fps)",
            )  # fmt: skip
    model = model_from_args(args)
    world = world_from_args(args)
    controller = resolve_controller(args.controller, args.weights)
    check_world_controller(args, world, controller, args.controller)
    # Starts outside the paper's distribution are allowed (warned once everything else is valid).
    lo, hi = HIP_ANGLE_RANGE
    if not lo <= args.hip_angle <= hi:
        warn(
            f"--hip-angle {args.hip_angle:g} lies outside the paper's range "
            f"[{lo:.4f}, {hi:.4f}] rad (pi/2 - 0.25, paper §5.3); simulating anyway"
        )
    lo, hi = BODY_ANGLE_RANGE
    if not lo <= args.body_angle <= hi:
        warn(
            f"--body-angle {args.body_angle:g} lies outside [-pi, pi] rad (paper §5.3); "
            "simulating anyway"
        )
    if args.controller in SHIPPED_WEIGHTS:
        from hopper.weights import shipped_weights_path

        weights_file: str | None = str(shipped_weights_path(args.controller))
    else:
        weights_file = args.weights if controller.name in ("network", "mlp") else None
    settings = DropSettings(
        controller_name=args.controller if args.controller in SHIPPED_WEIGHTS else controller.name,
        weights=weights_file,
        body_angle=float(args.body_angle),
        hip_angle=float(args.hip_angle),
        horizon=horizon,
        dt=dt,
        preset=args.preset,
        integrator=tuple(integrator_options(args).items()),
        world=world,
        plant_changes=tuple(param_changes_from_args(args)),
    )
    pictures = Pictures(interval=interval, strobe=strobe, animate=animate, fps=fps, speed=speed)
    return settings, pictures, model, controller


def drop_from_args(args: argparse.Namespace) -> tuple[Drop, Pictures]:
    """Check the options of :func:`add_run_options` and simulate the drop they describe."""
    settings, pictures, model, controller = check_run_options(args)
    return simulate_drop(settings, model, controller), pictures
