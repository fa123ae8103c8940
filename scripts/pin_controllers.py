"""Pin the shipped controllers' outcomes on a fixed subset of the frozen evaluation set.

``tests/test_pins.py`` re-measures ``raibert``, ``paper-learned``, ``learned``, ``learned-pair``,
``learned-com`` and ``robust`` on the same starts and fails when anything differs from
``tests/data/controller_pins.json``.  After a change that is meant to alter a controller's
behaviour (a new shipped ``learned``, a change to the kernel, the MLP, sample-and-hold or the
plant), explain the change and re-run::

    .venv/bin/python scripts/pin_controllers.py

Measurement: 40 starts (every 250th of the 10,000, indices 0, 250, ..., 9750), RK4 at
dt = 1e-4 s, T = 5 s, the ``tedrake`` plant, the paper's fall (the COM reaches the ground).
Recorded per controller: the number of starts that do not fall, the fall times and their sum
(the checksum), the sum of the 40 final states (the state at T, or at the fall), and the
SHA-256 of the weight file.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PIN_FILE = ROOT / "tests" / "data" / "controller_pins.json"
CONTROLLERS = ("raibert", "paper-learned", "learned", "learned-pair", "learned-com", "robust")
DT = 1e-4
HORIZON = 5.0
PRESET = "tedrake"
#: Every 250th start of the frozen set: 40 starts spread over the whole set.
INDICES = tuple(range(0, 10_000, 250))


def measure(name: str) -> dict[str, Any]:
    """Simulate ``name`` on the pinned starts; the record stored in the pin file."""
    from hopper.controllers import make_controller
    from hopper.evalset import frozen_starts
    from hopper.integrate import simulate
    from hopper.params import preset
    from hopper.weights import SHIPPED_WEIGHTS, load_controller, shipped_weights_path

    model = preset(PRESET)
    states = frozen_starts(model=model).states[list(INDICES)]
    weights_sha256 = None
    if name in SHIPPED_WEIGHTS:
        path = shipped_weights_path(name)
        controller = load_controller(path)
        weights_sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
    else:
        controller = make_controller(name)
    r = simulate(states, controller, model=model, dt=DT, horizon=HORIZON, threads=0)
    t_fall = np.minimum(np.asarray(r.t_fall, dtype=np.float64), HORIZON)
    fell = np.asarray(r.fell, dtype=np.bool_)
    return {
        "successes": int(np.count_nonzero(~fell)),
        "t_fall_sum": float(t_fall.sum()),
        "t_fall": [float(t) for t in t_fall],
        # Where every pinned start survives (robust), the fall times alone pin nothing: the
        # states at the end (or at the fall) do.
        "final_state_sum": float(np.sum(np.asarray(r.final_state, dtype=np.float64))),
        "weights_sha256": weights_sha256,
    }


def pins() -> dict[str, Any]:
    from hopper.evalset import EVAL_SET_SHA256

    return {
        "about": "outcomes of the shipped controllers on a fixed subset of the frozen set; "
        "written by scripts/pin_controllers.py, checked by tests/test_pins.py",
        "eval_set_sha256": EVAL_SET_SHA256,
        "indices": list(INDICES),
        "integrator": "RK4, fixed step",
        "dt": DT,
        "horizon": HORIZON,
        "preset": PRESET,
        "success": "the COM stays above the ground on [0, T] (no fall)",
        "controllers": {name: measure(name) for name in CONTROLLERS},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=PIN_FILE, help=f"default: {PIN_FILE}")
    args = p.parse_args(argv)
    from hopper.io import write_json

    doc = pins()
    write_json(args.out, doc)
    for name, rec in doc["controllers"].items():
        print(
            f"{name}: {rec['successes']}/{len(INDICES)} without a fall, "
            f"sum of t_fall {rec['t_fall_sum']:.9f} s"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
