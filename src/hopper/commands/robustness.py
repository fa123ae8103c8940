"""``hopper robustness``: controllers on the frozen robustness suite (plants, terrain, pushes).

Evaluates each ``--controller`` on every condition of the versioned suite of
:mod:`hopper.analysis.robustness` (``nominal``; M, m, J, J1, K_L, K_G, B_G, B_L2 at -20% and
+20% alone; 10 random plants within ±20%; step terrain of 2, 5, 8 cm; pushes of ±0.5 and
±1.0 m/s), from the first ``--n`` starts of the frozen evaluation set, the same angles for every
condition.  Writes under ``--out``: ``robustness.json`` (suite version; per controller and
condition the successes, ROS and Wilson interval under com, clear and upright, the plant and
the world; the configuration), ``robustness.md`` and ``robustness.html`` (tables: conditions x
controllers) and ``robustness.png``.  One line per finished (controller, condition) goes to
stderr.  ``--sensing`` adds four conditions outside the frozen suite: observation noise at 1 and
2 times the documented deviations, and actuation delays of 10 and 20 ms; they apply to sampled
controllers only and are reported as not applicable (n/a) for the others.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from hopper.analysis.robustness import Condition, select_conditions, sensing_conditions, suite
from hopper.analysis.robustness_report import (
    JSON_FILE,
    PICTURE,
    measure_robustness,
    merge_measurements,
    write_robustness,
)
from hopper.analysis.ros import Evaluation
from hopper.commands.common import (
    CLIError,
    add_workers_option,
    check_count,
    check_output_dir,
    output_lock,
    positive_float,
)
from hopper.commands.options import (
    add_integrator_options,
    check_numerics,
    controller_from_spec,
    integrator_options,
)
from hopper.evalset import EVAL_SET_SIZE, frozen_starts
from hopper.integrate import CRITERIA
from hopper.io import read_json
from hopper.named import NamedController

#: Default starts per condition: the 95% Wilson half-width is about ±1.9 points at ROS = 90%
#: (±3.1 points at 50%).
DEFAULT_N = 1000


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "robustness",
        help="controllers on the frozen robustness suite (plant changes, terrain, pushes)",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    p.add_argument(
        "--controller", action="append", default=None, metavar="NAME_OR_FILE",
        help="a controller name (raibert, learned, learned-com, paper-learned, ...) or a "
        "weights file FILE.npz; repeat for more controllers, side by side",
    )  # fmt: skip
    p.add_argument(
        "--n", type=int, default=DEFAULT_N,
        help=f"first N starts of the frozen evaluation set per condition (default {DEFAULT_N}: "
        "95%% Wilson half-width about ±2 points at ROS 90%%, ±3 points at 50%%)",
    )  # fmt: skip
    p.add_argument("--horizon", type=float, default=20.0, help="horizon T [s] (default 20)")
    p.add_argument("--dt", type=float, default=5e-4, help="RK4 step [s] (default 5e-4)")
    add_integrator_options(p)
    add_workers_option(p)
    p.add_argument(
        "--conditions", default=None, metavar="NAME,NAME,...",
        help="only these conditions of the suite (names or patterns such as steps-*, "
        "random-*, M*; default: all 41)",
    )  # fmt: skip
    p.add_argument(
        "--sensing", action="store_true",
        help="also the sensing conditions, outside the frozen suite: obs-noise-x1, "
        "obs-noise-x2 (Gaussian noise on the sampled state), delay-10ms, delay-20ms "
        "(actuation delay); n/a for controllers that are not sampled",
    )  # fmt: skip
    p.add_argument(
        "--merge", action="append", default=None, metavar="DIR",
        help="instead of measuring: put the controllers of earlier measurements (their --out "
        "directories, same suite, n, horizon and dt) side by side; repeatable",
    )  # fmt: skip
    p.add_argument(
        "--rename", action="append", default=[], metavar="OLD=NEW",
        help="with --merge: relabel a controller, e.g. learned='learned (first stage)', or "
        "only in the K-th --merge: K:OLD=NEW",
    )  # fmt: skip
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.set_defaults(func=run)


def _merge(args: argparse.Namespace) -> int:
    if args.controller:
        raise CLIError("--merge", args.merge[0], "measures nothing: give no --controller")
    renames: dict[tuple[int, str], str] = {}
    for text in args.rename:
        old, eq, new = text.partition("=")
        k, colon, name = old.partition(":")
        which = 0
        if colon and k.isdigit():
            which, old = int(k), name
            if not 1 <= which <= len(args.merge):
                raise CLIError("--rename", text, f"K:OLD=NEW needs K in 1..{len(args.merge)}")
        if not eq or not old or not new:
            raise CLIError("--rename", text, "expected OLD=NEW or K:OLD=NEW (K: the K-th --merge)")
        renames[(which, old)] = new
    docs = []
    for d in args.merge:
        try:
            docs.append(read_json(Path(d) / JSON_FILE))
        except (OSError, ValueError) as exc:
            raise CLIError("--merge", d, f"no readable {JSON_FILE} ({exc})") from None
    try:
        doc = merge_measurements(docs, renames)
    except (ValueError, KeyError) as exc:
        raise CLIError("--merge", ",".join(args.merge), str(exc)) from None
    out = check_output_dir("--out", args.out, command="robustness")
    with output_lock("--out", out):
        write_robustness(doc, out)
    print(f"wrote {out / JSON_FILE}, robustness.md, robustness.html, {PICTURE}")
    return 0


def _controllers(specs: list[str]) -> list[NamedController]:
    out: list[NamedController] = []
    for spec in specs:
        nc = controller_from_spec(spec, option="--controller")
        if any(nc.label == o.label for o in out):
            raise CLIError("--controller", spec, "is given twice")
        out.append(nc)
    return out


def _progress_line(
    k: int,
    total: int,
    label: str,
    cond: Condition,
    ev: Evaluation | None,
    t0: float,
    why: str | None = None,
) -> None:
    if ev is None:
        print(
            f"hopper robustness: [{k}/{total}] {label} {cond.name}: not applicable ({why})",
            file=sys.stderr,
            flush=True,
        )
        return
    crits = "  ".join(f"{c} {100 * ev.criterion_summary(c)['ros']:5.1f}%" for c in CRITERIA)
    print(
        f"hopper robustness: [{k}/{total}] {label} {cond.name}: {crits} "
        f"({ev.wall_time:.1f} s; {time.perf_counter() - t0:.0f} s in all)",
        file=sys.stderr,
        flush=True,
    )


def run(args: argparse.Namespace) -> int:
    if args.merge:
        return _merge(args)
    if not args.controller:
        raise CLIError("--controller", None, "give at least one controller (or --merge DIR)")
    if args.rename:
        raise CLIError("--rename", args.rename[0], "applies to --merge only")
    controllers = _controllers(args.controller)
    check_count("--n", args.n)
    if args.n > EVAL_SET_SIZE:
        raise CLIError("--n", args.n, f"the frozen evaluation set has {EVAL_SET_SIZE:,} starts")
    horizon = positive_float("--horizon", args.horizon)
    check_numerics(args, (horizon,))
    try:
        pool = suite() + (sensing_conditions() if args.sensing else ())
        conditions = select_conditions(args.conditions, pool)
    except ValueError as exc:
        raise CLIError("--conditions", args.conditions, str(exc)) from None
    out = check_output_dir("--out", args.out, command="robustness")
    try:
        starts = frozen_starts()
    except ValueError as exc:
        raise CLIError("--n", args.n, str(exc)) from None
    with output_lock("--out", out):
        return _measure(args, controllers, conditions, horizon, starts.describe(), out)


def _measure(
    args: argparse.Namespace,
    controllers: list[NamedController],
    conditions: tuple[Condition, ...],
    horizon: float,
    starts: dict[str, Any],
    out: Path,
) -> int:
    total = len(controllers) * len(conditions)
    t0 = time.perf_counter()
    done = 0

    by_label = {nc.label: nc.controller for nc in controllers}

    def progress(label: str, cond: Condition, ev: Evaluation | None) -> None:
        nonlocal done
        done += 1
        why = cond.not_applicable(by_label[label]) if ev is None else None
        _progress_line(done, total, label, cond, ev, t0, why)

    doc = measure_robustness(
        controllers, conditions, args.n, horizon, args.dt, args.workers, starts, progress,
        integrator=integrator_options(args),
    )  # fmt: skip
    write_robustness(doc, out)
    wall = doc["config"]["wall_time_s"]
    print(f"hopper robustness: {total} evaluations in {wall:.0f} s ({wall / 60:.1f} min)")
    print(f"wrote {out / JSON_FILE}, robustness.md, robustness.html, {PICTURE}")
    return 0
