"""``hopper strobe``: the picture of one drop (the paper's Figure 2), optionally an animation.

The same run as ``hopper simulate`` (:mod:`hopper.analysis.drop`), with the
strobe as its output: the robot every ``--interval`` seconds, fill darkening with time.
"""

from __future__ import annotations

import argparse
from typing import Any

from hopper.analysis.drop import draw_drop
from hopper.commands.options import add_run_options, drop_from_args


def _run(args: argparse.Namespace) -> int:
    run, pictures = drop_from_args(args)
    written = draw_drop(run, pictures)
    s = run.summary()
    outcome = f"fell at {s['t_fall']:.4f} s ({s['cause']})" if s["fell"] else "did not fall"
    print(f"{s['controller']}: {outcome}")
    for path in written:
        print(f"wrote {path}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "strobe",
        help="draw one drop as a strobe picture (the paper's Figure 2)",
        description="Simulate one drop (as `hopper simulate`) and draw the robot at regular "
        "intervals, the fill darkening with time from white at the start.",
    )
    add_run_options(p)
    p.add_argument(
        "--out", dest="strobe", required=True, metavar="FILE.png",
        help="the strobe picture to write (.png, .pdf or .svg)",
    )  # fmt: skip
    # Errors about the picture path name the option the user typed.
    p.set_defaults(func=_run, strobe_option="--out")
