"""Write a gated pair's weight file with its outer network mirrored (MlpSpec.mirror).

The shipped ``learned`` is ``docs/results/ppo_recovery/best.npz`` (``hopper train --config
configs/ppo_recovery.toml``) written this way::

    .venv/bin/python scripts/mirror_pair.py docs/results/ppo_recovery/best.npz \\
        docs/results/ppo_recovery/learned.npz

The weights are unchanged; only the specification gains ``mirror = true``: beyond the gate on
the negative side (``wrap(phi) < -gate``) the outer network acts on the reflected state and its
hip torque is reflected back (``hopper.controllers.mlp``, "Mirror").  So the pair copies what
the outer network does on the positive side.  ``--copy-side negative`` copies its negative side
instead: the outer network is first replaced by its exact reflection
(``hopper.controllers.mlp.reflected_network``), which acts on the positive side as the original
does on the negative one.  The sidecar keeps the
training record and selection of the source and says where the file came from.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from hopper.controllers import MlpSpec
from hopper.controllers.mlp import reflected_network
from hopper.weights import load_any_weights, save_derived_weights


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("source", help="weight file of a gated pair (written by hopper train)")
    p.add_argument("out", help="the mirrored pair's weight file (.npz; a .json sidecar beside)")
    p.add_argument(
        "--copy-side",
        choices=("positive", "negative"),
        default="positive",
        help="the side of the outer network both sides get (default: positive)",
    )
    args = p.parse_args(argv)
    try:
        w, spec, meta = load_any_weights(args.source)
    except (OSError, ValueError) as exc:
        print(f"mirror_pair: source {args.source}: {exc}", file=sys.stderr)
        return 2
    if not isinstance(spec, MlpSpec) or not spec.gated:
        print(f"mirror_pair: source {args.source}: not a gated pair of MLPs", file=sys.stderr)
        return 2
    if args.copy_side == "negative":
        inner, outer = spec.networks(np.asarray(w, dtype=np.float64).reshape(-1))
        try:
            w = np.concatenate([inner, reflected_network(outer, spec)])
        except ValueError as exc:
            print(f"mirror_pair: source {args.source}: {exc}", file=sys.stderr)
            return 2
    note = {
        "what": "the same weights; the outer network acts on the reflected state where "
        "wrap(phi) < -gate (hopper.controllers.mlp, 'Mirror')",
        "copy_side": args.copy_side,
    }
    path = save_derived_weights(
        args.out, args.source, w, dataclasses.replace(spec, mirror=True), meta,
        note_key="mirror", note=note,
    )  # fmt: skip
    print(f"wrote {path} and its .json sidecar")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
