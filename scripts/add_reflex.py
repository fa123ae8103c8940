"""Write an MLP controller's weight file with the righting reflex in front of its networks.

The shipped ``learned`` is the gated pair shipped before it (now ``learned-pair``) with the
reflex of :mod:`hopper.controllers.reflex` at its default settings, written this way::

    .venv/bin/python scripts/add_reflex.py src/hopper/data/learned_pair.npz \\
        docs/results/righting_reflex/learned.npz

The weights are unchanged; only the specification gains ``reflex``: in a drop's first flight,
with the body more than ``engage_angle`` from upright, the reflex turns the body with the leg
and lands with the foot under the lean; everywhere else the networks act as before.  ``--set
NAME=VALUE`` (repeatable) changes a field of :class:`hopper.controllers.reflex.RightingReflex`.
The sidecar keeps the source's training record and says where the file came from.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from hopper.controllers import MlpSpec
from hopper.controllers.reflex import RightingReflex
from hopper.weights import load_any_weights, save_derived_weights


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("source", help="weight file of an MLP controller")
    p.add_argument("out", help="the new weight file (.npz; a .json sidecar beside)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a field of RightingReflex (repeatable)")  # fmt: skip
    args = p.parse_args(argv)
    fields = {f.name for f in dataclasses.fields(RightingReflex)}
    changes: dict[str, float] = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            print(f"add_reflex: --set {item!r}: expected NAME=VALUE with NAME one of "
                  f"{sorted(fields)}", file=sys.stderr)  # fmt: skip
            return 2
        try:
            changes[name] = float(value)
        except ValueError:
            print(f"add_reflex: --set {item!r}: {value!r} is not a number", file=sys.stderr)
            return 2
    try:
        w, spec, meta = load_any_weights(args.source)
        reflex = RightingReflex(**changes)
    except (OSError, ValueError) as exc:
        print(f"add_reflex: {exc}", file=sys.stderr)
        return 2
    if not isinstance(spec, MlpSpec):
        print(f"add_reflex: source {args.source}: not an MLP controller", file=sys.stderr)
        return 2
    note = {
        "what": "the same weights; the righting reflex of hopper.controllers.reflex acts first "
        "in a drop's first flight; the networks act everywhere else"
    }
    path = save_derived_weights(
        args.out, args.source, w, dataclasses.replace(spec, reflex=reflex), meta,
        note_key="reflex_added", note=note,
    )  # fmt: skip
    print(f"wrote {path} and its .json sidecar")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
