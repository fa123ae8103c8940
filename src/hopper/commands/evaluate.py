"""``hopper evaluate``: ROS@T of a controller on the frozen evaluation set (metric.md §1-§3).

Without ``--starts``/``--n`` the starts are the frozen held-out set of metric.md §1 (its SHA-256
is checked on load and printed).  The report: n, successes, ROS@T with its 95% Wilson interval,
the same as an area in rad², the restricted mean survival time, the stricter body-clear
success, failures by cause; ``--horizons`` adds longer horizons, ``--dt-check`` the fraction of
outcomes that flip at dt/2, ``--compare`` a second controller with the paired table and the
exact McNemar test.

The helpers here (controller labels, start selection, progress bars) are shared with
``hopper map`` and ``hopper report``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.pages import NamedController, paired_dicts, write_evaluation
from hopper.analysis.ros import (
    Evaluation,
    Simulator,
    evaluate_controller,
    json_ready,
    revolution_counts,
)
from hopper.commands.common import (
    CLIError,
    add_controller_options,
    add_model_options,
    add_success_option,
    add_workers_option,
    check_count,
    check_horizon,
    check_output_dir,
    check_workers,
    model_from_args,
    positive_float,
    require_dask,
    resolve_controller,
    warn,
    world_from_args,
)
from hopper.controllers import CONTROLLER_NAMES
from hopper.evalset import frozen_starts
from hopper.integrate import horizon_steps
from hopper.io import file_sha256, to_json
from hopper.params import ModelParams
from hopper.starts import StartSet, random_starts, read_starts
from hopper.weights import SHIPPED_WEIGHTS, load_controller

#: Default step for measurements: the accuracy reference of model.md §9.
DEFAULT_DT = 1e-4


# --------------------------------------------------------------------------- controllers


def named_controller(name: str | None, weights: str | None) -> NamedController:
    """``--controller`` / ``--weights`` as a labelled controller."""
    controller = resolve_controller(name, weights)
    if name in SHIPPED_WEIGHTS:
        from hopper.weights import shipped_weights_path

        path = str(shipped_weights_path(name))
        return NamedController(controller, name, path, file_sha256(path))
    if controller.name in ("network", "mlp") and weights is not None:
        return NamedController(
            controller, f"{controller.name}:{Path(weights).stem}", weights, file_sha256(weights)
        )
    return NamedController(controller, controller.name)


def controller_from_spec(text: str, *, option: str) -> NamedController:
    """A controller named by ``NAME`` or given by a weights file (``FILE.npz``, ``network:FILE``).

    Used by ``--compare NAME_OR_FILE`` and ``hopper report --controllers``.
    """
    spec = text.strip()
    path = spec.split(":", 1)[1] if spec.startswith("network:") else spec
    if spec in SHIPPED_WEIGHTS:
        return named_controller(spec, None)
    if spec in CONTROLLER_NAMES:
        return NamedController(resolve_controller(spec, None, option=option), spec)
    if spec.startswith("network:") or path.endswith(".npz") or Path(path).is_file():
        try:
            controller = load_controller(path)
        except ValueError as exc:
            raise CLIError(option, text, str(exc)) from None
        return NamedController(controller, f"network:{Path(path).stem}", path, file_sha256(path))
    raise CLIError(
        option,
        text,
        f"allowed: a controller name ({', '.join((*CONTROLLER_NAMES, *SHIPPED_WEIGHTS))}) "
        "or a weights file FILE.npz (also written network:FILE.npz)",
    )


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


def add_numerics_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--dt", type=float, default=DEFAULT_DT,
        help=f"RK4 step [s] (default: {DEFAULT_DT:g}, the accuracy reference); with "
        "--integrator adaptive only the grid of the horizons and of recorded samples",
    )  # fmt: skip
    add_integrator_options(p)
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


def add_integrator_options(p: argparse.ArgumentParser) -> None:
    """``--integrator``, ``--rtol``, ``--atol``, ``--max-step`` (read by
    :func:`integrator_options`)."""
    p.add_argument(
        "--integrator", choices=("rk4", "adaptive"), default="rk4",
        help="rk4 (default): fixed step --dt; adaptive: error-controlled Dormand-Prince 5(4) "
        "that stops exactly at every contact and switch (--rtol, --atol, --max-step)",
    )  # fmt: skip
    p.add_argument(
        "--rtol", type=float, default=None,
        help="adaptive: relative error tolerance (default 1e-7)",
    )  # fmt: skip
    p.add_argument(
        "--atol", type=float, default=None,
        help="adaptive: absolute error tolerance, state units (default 1e-9)",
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


def integrator_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``integrator``, ``rtol``, ``atol``, ``max_step`` keywords the options ask for."""
    integrator = getattr(args, "integrator", "rk4")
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


# --------------------------------------------------------------------------- command


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "evaluate",
        help="ROS@T of a controller on the frozen evaluation set",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    add_controller_options(p)
    p.add_argument(
        "--compare", default=None, metavar="NAME_OR_FILE",
        help="second controller on the same starts: a name or a weights file (.npz)",
    )  # fmt: skip
    add_start_options(p)
    p.add_argument("--horizon", type=float, default=5.0, help="headline horizon T [s] (default 5)")
    p.add_argument(
        "--horizons", default=None, metavar="T1,T2,...",
        help="further horizons [s], e.g. 5,10,20 (adds the survival curve to --out)",
    )  # fmt: skip
    p.add_argument("--dt-check", action="store_true", help="rerun at dt/2; report outcome flips")
    add_numerics_options(p)
    add_model_options(p)
    add_success_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object, no progress bar")
    p.add_argument(
        "--out", default=None, metavar="DIR",
        help="also write results.npz (per start), config.json, summary.json, survival.png",
    )  # fmt: skip
    p.set_defaults(func=run)


def _horizons(args: argparse.Namespace) -> tuple[float, ...]:
    head = positive_float("--horizon", args.horizon)
    hs = [head]
    for T in parse_horizons(args.horizons):
        if not any(math.isclose(T, u) for u in hs):
            hs.append(T)
    return tuple(hs)


def run(args: argparse.Namespace) -> int:
    model = model_from_args(args)
    world = world_from_args(args)
    a = named_controller(args.controller, args.weights)
    b = controller_from_spec(args.compare, option="--compare") if args.compare else None
    horizons = _horizons(args)
    check_numerics(args, horizons[:1])
    check_numerics(args, horizons[1:], horizon_option="--horizons")
    starts = starts_from_args(args, model)
    if args.out:
        check_output_dir("--out", args.out, command="evaluate")

    controllers = [a] if b is None else [a, b]
    total = starts.n * len(controllers) * (2 if args.dt_check else 1)
    evaluations: list[tuple[NamedController, Evaluation]] = []
    with (
        simulation_backend(args) as simulator,
        progress_bar(total, enabled=not args.json, desc="evaluate") as progress,
    ):
        for nc in controllers:
            ev = evaluate_controller(
                nc.controller, starts.states, model=model, world=world, dt=args.dt,
                horizons=horizons, threads=args.workers, progress=progress,
                dt_check=args.dt_check, simulator=simulator, criterion=args.success,
                **integrator_options(args),
            )  # fmt: skip
            evaluations.append((nc, ev))

    ev_a = evaluations[0][1]
    summary = ev_a.to_dict()
    summary["label"] = a.label
    summary["controller"] = a.describe()
    summary["starts"] = starts.source
    paired = None
    if b is not None:
        ev_b = evaluations[1][1]
        summary["compare"] = {**ev_b.to_dict(), "label": b.label, "controller": b.describe()}
        paired = paired_dicts(ev_a, ev_b)
        summary["paired"] = paired
    # S(t) every 0.25 s up to the longest horizon (metric.md §3); finer in results.npz.
    t_max = ev_a.max_horizon
    times = np.linspace(0.0, t_max, int(round(t_max * 4)) + 1)
    summary["survival"] = {
        "times": times.tolist(),
        **{nc.label: ev.survival(times).tolist() for nc, ev in evaluations},
    }
    if args.out:
        out = Path(args.out)
        write_evaluation(out, evaluations, starts, summary, {"world": world.to_dict()})
        from hopper.viz.maps import save_figure
        from hopper.viz.survival import plot_survival

        fine = np.linspace(0.0, t_max, int(round(t_max * 100)) + 1)
        curves = [(nc.label, fine, ev.survival(fine)) for nc, ev in evaluations]
        save_figure(plot_survival(curves, horizons=ev_a.horizons), out / "survival.png")

    if args.json:
        print(to_json(json_ready(summary), indent=None))
        return 0
    numerics = (
        f"dt {args.dt:g} s"
        if args.integrator == "rk4"
        else "adaptive, rtol {rtol:g}, atol {atol:g}".format(**ev_a.to_dict()["numerics"])
    )
    plant = f"preset {args.preset}" + ("" if not args.param else f" with {', '.join(args.param)}")
    disturbed = "" if world.nominal else f"; terrain {world.terrain_spec()}"
    disturbed += "".join(f", push {q.spec()}" for q in world.pushes)
    print(f"hopper evaluate: {starts.title}; {numerics}; {plant}{disturbed}")
    for nc, ev in evaluations:
        print("\n".join(format_evaluation(nc.label, ev)))
    if paired is not None and b is not None:
        print("\n".join(format_paired(a.label, b.label, paired)))
    if args.out:
        print(f"wrote {Path(args.out) / 'results.npz'}, config.json, summary.json, survival.png")
    return 0
