"""``hopper robustness``: controllers on the frozen robustness suite (plants, terrain, pushes).

Evaluates each ``--controller`` on every condition of the versioned suite of
:mod:`hopper.analysis.robustness` (``nominal``; M, m, J, J1, K_L, K_G, B_G, B_L2 at -20% and
+20% alone; 10 random plants within ±20%; step terrain of 2, 5, 8 cm; pushes of ±0.5 and
±1.0 m/s), from the first ``--n`` starts of the frozen evaluation set, the same angles for every
condition.  Writes under ``--out``: ``robustness.json`` (suite version; per controller and
condition the successes, ROS and Wilson interval under com, clear and upright, the plant and
the world; the configuration), ``robustness.md`` and ``robustness.html`` (tables: conditions x
controllers) and ``robustness.png``.  One line per finished (controller, condition) goes to
stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hopper.analysis.pages import Block, NamedController, to_html, to_markdown, write_text
from hopper.analysis.robustness import (
    SUITE_VERSION,
    Condition,
    run_suite,
    select_conditions,
    suite_description,
)
from hopper.analysis.ros import Evaluation, json_ready
from hopper.analysis.stats import wilson_interval
from hopper.commands.common import (
    CLIError,
    add_workers_option,
    check_count,
    check_output_dir,
    output_lock,
    positive_float,
)
from hopper.commands.options import check_numerics, controller_from_spec
from hopper.evalset import EVAL_SET_SIZE, frozen_starts
from hopper.integrate import CRITERIA
from hopper.io import provenance, read_json, write_json

#: Default starts per condition: the 95% Wilson half-width is about ±1.9 points at ROS = 90%
#: (±3.1 points at 50%).
DEFAULT_N = 1000
JSON_FILE = "robustness.json"
PICTURE = "robustness.png"
#: The criteria of the page's tables, in their order.
TABLE_CRITERIA = ("upright", "com")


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
    add_workers_option(p)
    p.add_argument(
        "--conditions", default=None, metavar="NAME,NAME,...",
        help="only these conditions of the suite (names or patterns such as steps-*, "
        "random-*, M*; default: all 41)",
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


def _result(cond: Condition, ev: Evaluation) -> dict[str, Any]:
    T = ev.horizon
    return {
        "condition": cond.name,
        "plant": ev.model,
        "world": cond.world.to_dict(),
        "n": ev.n,
        "horizon": T,
        "states_sha256": ev.states_sha256,
        "criteria": {c: ev.criterion_summary(c, T) for c in ev.criteria},
        "failures_by_cause": ev.failure_causes(T),
        "wall_time_s": ev.wall_time,
    }


def _cell(s: dict[str, Any] | None) -> str:
    if s is None:
        return "–"
    return f"{100 * s['ros']:.1f}% [{100 * s['ros_ci_low']:.1f}, {100 * s['ros_ci_high']:.1f}]"


def page_blocks(doc: dict[str, Any]) -> list[Block]:
    """The page of a measurement: one table per criterion, rows = conditions."""
    cfg = doc["config"]
    labels = list(doc["results"])
    conditions = doc["suite"]["conditions"]
    lo, hi = wilson_interval(round(0.9 * cfg["n"]), cfg["n"])
    blocks = [
        Block("heading", f"Robustness suite v{doc['suite']['version']}", level=1),
        Block(
            "para",
            f"ROS@{cfg['horizon']:g}s of {', '.join(labels)} on {len(conditions)} conditions, "
            f"each from the first {cfg['n']} starts of the frozen evaluation set (sha256 "
            f"{cfg['starts']['sha256'][:12]}…; the same angles for every condition, the drop "
            f"start recomputed for its plant); RK4, dt {cfg['dt']:g} s; hopper "
            f"{cfg['hopper_version']}. Cells: ROS [95% Wilson interval], in percent; at "
            f"ROS 90% the interval is [{100 * lo:.1f}, {100 * hi:.1f}].",
        ),
    ]
    blocks += [
        Block("heading", "Summary: the nominal row and the worst condition of each kind"),
        Block(
            "para",
            "Per controller and criterion: ROS on the nominal plant, then the lowest ROS over "
            "each kind of condition, with the condition that gives it.",
        ),
        Block("table", header=("criterion", "kind", *labels), rows=summary_rows(doc)),
    ]
    for crit in TABLE_CRITERIA:
        rows = tuple(
            (
                c["name"],
                c["description"],
                *(
                    _cell(doc["results"][lab].get(c["name"], {}).get("criteria", {}).get(crit))
                    for lab in labels
                ),
            )
            for c in conditions
        )
        blocks += [
            Block("heading", f"{crit}@{cfg['horizon']:g}s"),
            Block("table", header=("condition", "what", *labels), rows=rows),
        ]
    blocks.append(Block("image", "ROS per condition, 95% Wilson intervals", src=PICTURE))
    return blocks


def summary_rows(doc: dict[str, Any]) -> tuple[tuple[str, ...], ...]:
    """Rows ``(criterion, kind, cell per controller)``: the nominal ROS, then for each kind of
    condition (one parameter, random plant, terrain, push) the lowest ROS and where."""
    labels = list(doc["results"])
    kinds: dict[str, list[str]] = {}
    for c in doc["suite"]["conditions"]:
        kinds.setdefault(c["kind"], []).append(c["name"])
    rows = []
    for crit in TABLE_CRITERIA:
        for kind, names in kinds.items():
            cells = []
            for lab in labels:
                res = doc["results"][lab]
                have = [n for n in names if crit in res.get(n, {}).get("criteria", {})]
                if not have:
                    cells.append("–")
                    continue
                worst = min(have, key=lambda n: res[n]["criteria"][crit]["ros"])
                cell = f"{100 * res[worst]['criteria'][crit]['ros']:.1f}%"
                cells.append(cell if kind == "nominal" else f"{cell} ({worst})")
            rows.append((crit, kind if kind == "nominal" else f"worst {kind}", *cells))
    return tuple(rows)


def _progress_line(
    k: int, total: int, label: str, cond: Condition, ev: Evaluation, t0: float
) -> None:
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
        conditions = select_conditions(args.conditions)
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
    results: dict[str, dict[str, Any]] = {}

    def reporter(label: str) -> Callable[[Condition, Evaluation], None]:
        rows = results.setdefault(label, {})

        def report(cond: Condition, ev: Evaluation) -> None:
            rows[cond.name] = _result(cond, ev)
            done = sum(len(r) for r in results.values())
            _progress_line(done, total, label, cond, ev, t0)

        return report

    for nc in controllers:
        run_suite(
            nc.controller, conditions, args.n, horizon, args.dt, args.workers, reporter(nc.label)
        )
    wall = time.perf_counter() - t0
    prov = provenance()
    doc = {
        "command": "robustness",
        "suite": {**suite_description(), "conditions": [c.to_dict() for c in conditions]},
        "config": {
            "n": args.n,
            "horizon": horizon,
            "dt": args.dt,
            "integrator": "rk4",
            "threads": args.workers,
            "criteria": list(CRITERIA),
            "confidence": 0.95,
            "starts": {**starts, "used": f"the first {args.n}"},
            "hopper_version": prov["hopper_version"],
            "wall_time_s": wall,
            "provenance": prov,
        },
        "controllers": [nc.describe() for nc in controllers],
        "results": results,
    }
    write_robustness(json_ready(doc), out)
    print(f"hopper robustness: {total} evaluations in {wall:.0f} s ({wall / 60:.1f} min)")
    print(f"wrote {out / JSON_FILE}, robustness.md, robustness.html, {PICTURE}")
    return 0


def write_robustness(doc: dict[str, Any], out: Path) -> None:
    """Write a measurement's JSON, its page (markdown and HTML) and its picture into ``out``."""
    from hopper.viz.maps import save_figure
    from hopper.viz.robustness import plot_robustness

    write_json(out / JSON_FILE, doc)
    blocks = page_blocks(doc)
    write_text(out / "robustness.md", to_markdown(blocks))
    write_text(out / "robustness.html", to_html(blocks, f"Robustness suite v{SUITE_VERSION}"))
    save_figure(plot_robustness(doc), out / PICTURE)


def merge_measurements(
    docs: list[dict[str, Any]], renames: dict[tuple[int, str], str] | None = None
) -> dict[str, Any]:
    """One measurement from several made on the same suite, starts, n, horizon and dt, their
    controllers side by side; ``renames`` relabels them: ``(k, old) -> new`` in the k-th
    document (1-based; 0: in every one).  ``ValueError`` if they differ."""
    if not docs:
        raise ValueError("nothing to merge")
    renames = renames or {}
    keys = ("n", "horizon", "dt", "integrator")
    first = docs[0]
    merged = {**first, "results": {}, "controllers": [], "merged_from": []}
    for k_doc, d in enumerate(docs, start=1):
        same = all(d["config"][k] == first["config"][k] for k in keys)
        if (
            not same
            or d["suite"]["version"] != first["suite"]["version"]
            or (d["config"]["starts"]["sha256"] != first["config"]["starts"]["sha256"])
        ):
            raise ValueError("the measurements differ in suite, starts, n, horizon or dt")
        names = [c["name"] for c in first["suite"]["conditions"]]
        if [c["name"] for c in d["suite"]["conditions"]] != names:
            raise ValueError("the measurements cover different conditions")
        merged["merged_from"].append(d["config"].get("provenance"))
        for desc in d["controllers"]:
            label = renames.get((k_doc, desc["label"]), renames.get((0, desc["label"])))
            label = label or desc["label"]
            if label in merged["results"]:
                raise ValueError(f"controller {label!r} appears twice; rename one")
            merged["controllers"].append({**desc, "label": label})
            merged["results"][label] = d["results"][desc["label"]]
    return merged
