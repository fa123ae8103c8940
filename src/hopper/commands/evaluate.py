"""``hopper evaluate``: ROS@T of a controller on the frozen evaluation set (metric.md §1-§3).

Without ``--starts``/``--n`` the starts are the frozen held-out set of metric.md §1 (its SHA-256
is checked on load and printed).  The report: n, successes, ROS@T with its 95% Wilson interval,
the same as an area in rad², the restricted mean survival time, the stricter body-clear
success, failures by cause; ``--horizons`` adds longer horizons, ``--dt-check`` the fraction of
outcomes that flip at dt/2, ``--compare`` a second controller with the paired table and the
exact McNemar test.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from hopper.analysis.pages import paired_dicts, write_evaluation
from hopper.analysis.ros import Evaluation, evaluate_controller, json_ready
from hopper.commands.common import (
    add_controller_options,
    add_model_options,
    add_success_option,
    check_output_dir,
    check_world_controller,
    model_from_args,
    positive_float,
    world_from_args,
)
from hopper.commands.options import (
    add_numerics_options,
    add_start_options,
    check_numerics,
    controller_from_spec,
    format_evaluation,
    format_paired,
    integrator_options,
    named_controller,
    parse_horizons,
    progress_bar,
    simulation_backend,
    starts_from_args,
)
from hopper.io import to_json
from hopper.named import NamedController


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
    for nc in (a,) if b is None else (a, b):
        check_world_controller(args, world, nc.controller, nc.label)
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
    disturbed += f", {world.sensing_text()}" if world.sensing else ""
    print(f"hopper evaluate: {starts.title}; {numerics}; {plant}{disturbed}")
    for nc, ev in evaluations:
        print("\n".join(format_evaluation(nc.label, ev)))
    if paired is not None and b is not None:
        print("\n".join(format_paired(a.label, b.label, paired)))
    if args.out:
        print(f"wrote {Path(args.out) / 'results.npz'}, config.json, summary.json, survival.png")
    return 0
