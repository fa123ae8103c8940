"""Evaluations as files and as a page: labelled controllers, start sets, tables, Markdown/HTML.

What ``hopper evaluate``, ``hopper report``, ``hopper reproduce`` and the training reports share:

* :class:`NamedController` (a controller with its label and weight file) and :class:`StartSet`
  (initial states with where they came from);
* :func:`write_evaluation`: ``results.npz`` (per start), ``config.json`` and ``summary.json``;
* the page model :class:`Block` with its Markdown and HTML writers, and the tables of
  metric.md §3 (:func:`metric_rows`, :func:`criteria_rows`, :func:`paired_table`): the one
  model of every report page (``hopper report``: :mod:`hopper.analysis.region_page`;
  ``hopper reproduce``: :mod:`hopper.reproduce.report`; ``hopper train``: :mod:`hopper.train`).

Data in, files out; nothing prints.
"""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ros import (
    Evaluation,
    compare_evaluations,
    json_ready,
    revolution_counts,
)
from hopper.io import atomic_path, provenance, to_json, write_json, write_npz
from hopper.named import NamedController
from hopper.starts import StartSet


def paired_dicts(a: Evaluation, b: Evaluation) -> list[dict[str, Any]]:
    out = []
    for T in a.horizons:
        d = compare_evaluations(a, b, T).to_dict()
        d["horizon"] = T
        out.append(d)
    return out


def write_evaluation(
    directory: Path,
    evaluations: list[tuple[NamedController, Evaluation]],
    starts: StartSet,
    summary: dict[str, Any],
    extra_config: dict[str, Any] | None = None,
) -> None:
    """Write ``results.npz`` (per start; B's arrays end in ``_b``), config and summary JSON."""
    arrays: dict[str, np.ndarray] = {
        "body_angle": starts.body_angle,
        "hip_angle": starts.hip_angle,
    }
    for k, (_, ev) in enumerate(evaluations):
        suffix = "" if k == 0 else "_b" if k == 1 else f"_{k}"
        for name, value in ev.arrays().items():
            arrays[name + suffix] = value
    first = evaluations[0][1]
    # A survival curve at 10 ms resolution up to the longest horizon, ready to plot.
    times = np.linspace(0.0, first.max_horizon, int(round(first.max_horizon * 100)) + 1)
    arrays["survival_times"] = times
    for k, (_, ev) in enumerate(evaluations):
        suffix = "" if k == 0 else "_b" if k == 1 else f"_{k}"
        arrays["survival" + suffix] = ev.survival(times)
    config: dict[str, Any] = {
        "command": "evaluate",
        "controllers": [nc.describe() for nc, _ in evaluations],
        "model": first.model,
        "integrator": "RK4, fixed step"
        if first.numerics is None or first.numerics.get("integrator") == "rk4"
        else "Dormand-Prince 5(4), error-controlled, events located",
        "numerics": first.numerics or {"integrator": "rk4", "dt": first.dt},
        "dt": first.dt,
        "horizons": list(first.horizons),
        "success_criterion": first.criterion,
        "dt_check": first.success_half is not None,
        "threads": first.threads,
        "starts": starts.source,
        "states_sha256": first.states_sha256,
        "confidence": first.confidence,
        "provenance": provenance(),
    }
    if extra_config:
        config.update(extra_config)
    config = json_ready(config)
    arrays["config"] = np.array(to_json(config, indent=None))
    write_npz(directory / "results.npz", **arrays)
    write_json(directory / "config.json", config)
    write_json(directory / "summary.json", json_ready(summary))


@dataclass(frozen=True)
class Block:
    """One element of the page: ``kind`` in heading, para, table, image, code."""

    kind: str
    text: str = ""
    level: int = 2
    header: tuple[str, ...] = ()
    rows: tuple[tuple[str, ...], ...] = ()
    src: str = ""


def to_markdown(blocks: Sequence[Block]) -> str:
    out: list[str] = []
    for b in blocks:
        if b.kind == "heading":
            out.append(f"{'#' * b.level} {b.text}")
        elif b.kind == "para":
            out.append(b.text)
        elif b.kind == "table":
            out.append("| " + " | ".join(b.header) + " |")
            out.append("|" + "|".join("---" for _ in b.header) + "|")
            out.extend("| " + " | ".join(r) + " |" for r in b.rows)
        elif b.kind == "image":
            out.append(f"![{b.text}]({b.src})")
        elif b.kind == "code":
            out.append("```\n" + b.text + "\n```")
        out.append("")
    return "\n".join(out)


def to_html(blocks: Sequence[Block], title: str) -> str:
    e = html.escape
    body: list[str] = []
    for b in blocks:
        if b.kind == "heading":
            body.append(f"<h{b.level}>{e(b.text)}</h{b.level}>")
        elif b.kind == "para":
            body.append(f"<p>{e(b.text)}</p>")
        elif b.kind == "table":
            head = "".join(f"<th>{e(h)}</th>" for h in b.header)
            rows = "".join(
                "<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in b.rows
            )
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif b.kind == "image":
            body.append(f'<figure><img src="{e(b.src)}" alt="{e(b.text)}"><figcaption>'
                        f"{e(b.text)}</figcaption></figure>")  # fmt: skip
        elif b.kind == "code":
            body.append(f"<pre>{e(b.text)}</pre>")
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
        "padding:0.25em 0.6em;text-align:right}th{background:#eee}img{max-width:100%}"
        "figcaption{font-size:small;color:#444}pre{background:#f6f6f6;padding:0.5em}"
    )
    return (
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{e(title)}</title>"
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
        os.chmod(tmp, 0o644)


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def _ros_cell(s: dict[str, Any]) -> str:
    return f"{_pct(s['ros'])} [{_pct(s['ros_ci_low'])}, {_pct(s['ros_ci_high'])}]"


def metric_rows(
    evaluations: Sequence[tuple[NamedController, Evaluation]],
) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    """The table of metric.md §3: one row per controller."""
    first = evaluations[0][1]
    head = first.horizon
    extra = [T for T in first.horizons if T != head]
    header = (
        "controller",
        f"ROS@{head:g}s [95% CI]",
        "area [rad²]",
        f"RMST@{head:g}s [s]",
        *(f"ROS@{T:g}s [95% CI]" for T in extra),
        *(f"{c}@{head:g}s" for c in first.criteria if c != first.criterion),
        "failures by cause",
        "dt/2 flips",
    )
    rows = []
    for nc, ev in evaluations:
        s = ev.summary()
        causes = s["failures_by_cause"]
        flips = s.get("dt_flips")
        rows.append(
            (
                nc.label,
                f"{_ros_cell(s)} ({s['successes']}/{s['n']})",
                f"{s['area']:.3f} [{s['area_ci_low']:.3f}, {s['area_ci_high']:.3f}]",
                f"{s['rmst']:.3f}",
                *(_ros_cell(ev.summary(T)) for T in extra),
                *(
                    _pct(s["criteria"][c]["ros"])
                    for c in ev.criteria
                    if c != ev.criterion and c in s["criteria"]
                ),
                ", ".join(f"{k} {v}" for k, v in causes.items() if v) or "none",
                "not checked" if flips is None else f"{flips} ({_pct(s['dt_flip_fraction'])})",
            )
        )
    return header, rows


def criteria_rows(
    evaluations: Sequence[tuple[NamedController, Evaluation]],
) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    """ROS under ``com``, ``clear`` and ``upright`` at every horizon side by side, and the
    body's net turns over the run (metric.md §2): one row per controller."""
    first = evaluations[0][1]
    crits = first.criteria
    header = (
        "controller",
        *(f"{c}@{T:g}s" for T in first.horizons for c in crits),
        "median |body turns|",
        "runs with ≥ 1 turn",
    )
    rows = []
    for nc, ev in evaluations:
        cells = [
            _pct(ev.criterion_summary(c, T)["ros"]) if c in ev.criteria else "–"
            for T in first.horizons
            for c in crits
        ]
        rev = None if ev.revolutions is None else revolution_counts(ev.revolutions)
        rows.append(
            (
                nc.label,
                *cells,
                "–" if rev is None else f"{rev['median_abs']:.2f}",
                "–" if rev is None else _pct(rev["fraction_at_least_one_turn"]),
            )
        )
    return header, rows


def paired_table(paired: dict[str, list[dict[str, Any]]]) -> Block:
    """The table of paired comparisons: per ``"A vs B"`` label, one row per horizon."""
    rows = [
        (
            name,
            f"{d['horizon']:g}",
            str(d["both"]),
            str(d["only_a"]),
            str(d["only_b"]),
            str(d["neither"]),
            f"{d['mcnemar_p']:.3g}",
        )
        for name, tables in paired.items()
        for d in tables
    ]
    return Block(
        "table",
        header=("A vs B", "T [s]", "both", "only A", "only B", "neither", "McNemar p"),
        rows=tuple(rows),
    )
