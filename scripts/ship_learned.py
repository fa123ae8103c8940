"""Ship a controller as the package's ``--controller learned`` (or ``robust``): weights,
configuration, scores.

Copies a weight file (a 9-H-2 network or an MLP, e.g. ``trained.npz`` of ``hopper reproduce``
or ``best.npz`` of a PPO run) to ``src/hopper/data/learned.npz`` (``--as robust``:
``robust.npz``) and writes its sidecar with the weights' own metadata (training configuration,
seed, provenance) plus the evaluation summaries given, and a copy of everything under
``docs/results/NAME/``.  Usage::

    .venv/bin/python scripts/ship_learned.py WEIGHTS.npz --name ppo_seed0 \\
        --evaluation out/eval_best/summary.json [--training runs/x/training.json] [--as robust]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from hopper.io import write_json
from hopper.weights import load_any_weights, save_weights

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("weights", type=Path, help="weight file (.npz) to ship")
    p.add_argument("--name", required=True, help="results directory name under docs/results/")
    p.add_argument("--evaluation", type=Path, action="append", default=[],
                   help="summary.json of a `hopper evaluate --out` run (repeatable)")  # fmt: skip
    p.add_argument("--training", type=Path, default=None, help="training record (JSON) to copy")
    p.add_argument("--as", dest="shipped", choices=("learned", "robust"), default="learned",
                   help="the shipped name it becomes (default: learned)")  # fmt: skip
    args = p.parse_args(argv)
    try:
        w, spec, meta = load_any_weights(args.weights)
    except ValueError as exc:
        raise SystemExit(f"ship_learned.py: error: {exc}") from None
    evaluations = [json.loads(e.read_text()) for e in args.evaluation]
    extra = {k: v for k, v in meta.items() if k not in ("format", "network", "model", "provenance")}
    # The file's name only: a path of the machine it was made on means nothing elsewhere.
    extra["shipped_from"] = args.weights.name
    if args.training is not None:
        record = json.loads(args.training.read_text())
        extra["training"] = {k: v for k, v in record.items() if k != "curve"}
    extra["evaluations"] = [
        {k: e.get(k) for k in ("label", "n", "dt", "ros", "ros_ci_low", "ros_ci_high", "rmst",
                               "by_horizon", "dt_check", "starts")}
        for e in evaluations
    ]  # fmt: skip
    results = ROOT / "docs" / "results" / args.name
    results.mkdir(parents=True, exist_ok=True)
    file = f"{args.shipped}.npz"
    for target in (ROOT / "src" / "hopper" / "data" / file, results / file):
        save_weights(target, w, spec, model=meta.get("model"), extra=extra)
    for e in args.evaluation:
        shutil.copyfile(e, results / f"evaluation_{e.parent.name}.json")
    if args.training is not None:
        write_json(results / "training.json", json.loads(args.training.read_text()))
    print(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
