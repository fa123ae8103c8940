"""``hopper simulate``: one drop from a given body and hip angle, its outcome, data and pictures.

The start is the paper's drop (§5.3, ``spec/model.md`` §7): the robot at rest with its COM at
2 m, body angle ``phi`` (``--body-angle``) and hip angle ``phi - theta`` (``--hip-angle``),
simulated and recorded by :mod:`hopper.analysis.drop`.  ``hopper strobe`` is the same run
focused on its picture.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hopper.analysis.drop import Drop, draw_drop, write_drop
from hopper.commands.common import check_output_dir
from hopper.commands.options import add_run_options, drop_from_args
from hopper.io import to_json


def format_summary(run: Drop) -> str:
    """A few lines for people: the start, the outcome, the rewards."""
    s = run.summary()
    lines = [
        f"{s['controller']} from phi = {s['body_angle']:g} rad, phi - theta = "
        f"{s['hip_angle']:g} rad (preset {s['preset']}, dt {s['dt']:g} s, "
        f"horizon {s['horizon']:g} s)",
    ]
    o = run.options
    if o.plant_changes or not o.world.nominal:
        changes = ", ".join(f"{k} = {v:g}" for k, v in dict(o.plant_changes).items())
        pushes = ", ".join(f"{q.dv:+g} m/s at {q.time:g} s" for q in o.world.pushes)
        parts = [
            f"plant changed: {changes}" if changes else "",
            f"terrain {o.world.terrain_spec()}",
        ]
        parts.append(f"pushes {pushes}" if pushes else "")
        parts.append(o.world.sensing_text())
        lines.append("  " + "; ".join(x for x in parts if x))
    if s["fell"]:
        lines.append(f"  fell at t_fall = {s['t_fall']:.4f} s (cause: {s['cause']})")
    else:
        lines.append(f"  did not fall: t_fall = horizon = {s['t_fall']:g} s")
    clear = "yes" if s["body_clear"] else "no"
    lines.append(f"  body clear: {clear} (lowest hip/body-COM height {s['min_body_height']:.3f} m)")
    lines.append(f"  reward: shaped {s['reward_shaped']:.4f} s, plain {s['reward_plain']:.4f} s")
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    out_dir = check_output_dir("--out", args.out, command="simulate") if args.out else None
    run, pictures = drop_from_args(args)
    written: list[Path] = []
    if out_dir is not None:
        written += write_drop(run, out_dir)
    written += draw_drop(run, pictures)
    if args.json:
        obj = run.summary()
        obj["outputs"] = [str(p) for p in written]
        print(to_json(obj, indent=None))
    else:
        print(format_summary(run))
        for path in written:
            print(f"wrote {path}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate one drop and report when (and why) it fell",
        description="Simulate one drop of the hopper from a body and hip angle (paper §5.3) "
        "under a controller; report t_fall, the cause and the rewards, and optionally save "
        "the trajectory, a strobe picture and an animation.",
    )
    add_run_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--out", default=None, metavar="DIR",
        help="write DIR/trajectory.npz and DIR/config.json",
    )  # fmt: skip
    p.add_argument(
        "--strobe", default=None, metavar="FILE.png",
        help="write a strobe picture (the paper's Figure 2)",
    )  # fmt: skip
    p.set_defaults(func=_run)
