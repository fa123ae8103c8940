"""The robustness suite's measurement as a document, a page and a picture.

:func:`measure_robustness` runs controllers on conditions of the suite
(:func:`hopper.analysis.robustness.run_suite`) and builds the document written as
``robustness.json``: suite version and conditions; the configuration; per controller and
condition the successes, ROS and Wilson interval under com, clear and upright, the plant and the
world.  :func:`write_robustness` writes it with its page (``robustness.md``, ``robustness.html``:
tables of conditions x controllers) and ``robustness.png``; :func:`merge_measurements` puts the
controllers of several measurements side by side.  Nothing prints.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from hopper.analysis.pages import Block, to_html, to_markdown, write_text
from hopper.analysis.robustness import (
    SUITE_VERSION,
    Condition,
    run_suite,
    sensing_description,
    suite_description,
)
from hopper.analysis.ros import Evaluation, integrator_record, json_ready
from hopper.analysis.stats import wilson_interval
from hopper.integrate import CRITERIA
from hopper.io import provenance, write_json
from hopper.named import NamedController

JSON_FILE = "robustness.json"
PICTURE = "robustness.png"
#: The criteria of the page's tables, in their order.
TABLE_CRITERIA = ("upright", "com")


def measure_robustness(
    controllers: Sequence[NamedController],
    conditions: Sequence[Condition],
    n: int,
    horizon: float,
    dt: float,
    workers: int,
    starts: dict[str, Any],
    progress: Callable[[str, Condition, Evaluation | None], object] | None = None,
    integrator: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON-ready document of every controller on every condition.

    From the first ``n`` frozen starts (``starts``: their description), at horizon ``horizon``
    [s] with RK4 step ``dt`` [s] on ``workers`` cores (0: all); ``progress`` is called with the
    controller's label, the condition and its evaluation as each finishes (``None``: the
    condition does not apply to the controller, :meth:`Condition.not_applicable`, and is
    recorded as such).  ``integrator``: the integrator keywords of
    :func:`hopper.analysis.robustness.run_suite` (default RK4).
    """
    numerics = dict(integrator or {})
    t0 = time.perf_counter()
    results: dict[str, dict[str, Any]] = {}

    def reporter(label: str) -> Callable[[Condition, Evaluation], None]:
        rows = results.setdefault(label, {})

        def report(cond: Condition, ev: Evaluation) -> None:
            rows[cond.name] = condition_result(cond, ev)
            if progress is not None:
                progress(label, cond, ev)

        return report

    for nc in controllers:
        report = reporter(nc.label)
        for cond in conditions:
            why = cond.not_applicable(nc.controller)
            if why is None:
                run_suite(
                    nc.controller, [cond], n, horizon, dt, workers, report, integrator=numerics
                )
                continue
            results[nc.label][cond.name] = not_applicable_result(cond, why)
            if progress is not None:
                progress(nc.label, cond, None)
    wall = time.perf_counter() - t0
    prov = provenance()
    sensing = any(c.kind == "sensing" for c in conditions)
    doc = {
        "command": "robustness",
        "suite": {
            **suite_description(),
            **({"sensing": sensing_description()} if sensing else {}),
            "conditions": [c.to_dict() for c in conditions],
        },
        "config": {
            "n": n,
            "horizon": horizon,
            "dt": dt,
            **integrator_record(numerics),
            "threads": workers,
            "criteria": list(CRITERIA),
            "confidence": 0.95,
            "starts": {**starts, "used": f"the first {n}"},
            "hopper_version": prov["hopper_version"],
            "wall_time_s": wall,
            "provenance": prov,
        },
        "controllers": [nc.describe() for nc in controllers],
        "results": results,
    }
    out: dict[str, Any] = json_ready(doc)
    return out


def condition_result(cond: Condition, ev: Evaluation) -> dict[str, Any]:
    """The JSON record of one condition's evaluation: successes, ROS and Wilson interval per
    criterion, failures by cause, the plant and the world."""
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


def not_applicable_result(cond: Condition, why: str) -> dict[str, Any]:
    """The JSON record of a condition that does not apply to a controller (no evaluation)."""
    return {"condition": cond.name, "world": cond.world.to_dict(), "not_applicable": why}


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
    if any("not_applicable" in row for res in doc["results"].values() for row in res.values()):
        blocks.append(
            Block(
                "para",
                "n/a: the condition does not apply to the controller (observation noise and "
                "delay act at the samples of a sampled controller, control_period > 0).",
            )
        )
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
                *(_row_cell(doc["results"][lab].get(c["name"]), crit) for lab in labels),
            )
            for c in conditions
        )
        blocks += [
            Block("heading", f"{crit}@{cfg['horizon']:g}s"),
            Block("table", header=("condition", "what", *labels), rows=rows),
        ]
    blocks.append(Block("image", "ROS per condition, 95% Wilson intervals", src=PICTURE))
    return blocks


def _row_cell(res: dict[str, Any] | None, crit: str) -> str:
    if res is not None and "not_applicable" in res:
        return "n/a"
    return _cell(None if res is None else res.get("criteria", {}).get(crit))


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
                    na = names and all("not_applicable" in res.get(n, {}) for n in names)
                    cells.append("n/a" if na else "–")
                    continue
                worst = min(have, key=lambda n: res[n]["criteria"][crit]["ros"])
                cell = f"{100 * res[worst]['criteria'][crit]['ros']:.1f}%"
                cells.append(cell if kind == "nominal" else f"{cell} ({worst})")
            rows.append((crit, kind if kind == "nominal" else f"worst {kind}", *cells))
    return tuple(rows)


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
