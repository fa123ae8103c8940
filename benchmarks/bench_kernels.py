"""Simulated seconds per CPU-second of both integrators' kernels, for comparing two versions.

Each controller's first frozen starts are simulated to T = 5 s on one thread, under RK4 at
dt = 1e-4 s and under the adaptive integrator at its defaults (compiled outside the timing).
Run it on two checkouts one after the other to time a change of the kernel, and compare the
printed sums, which must be equal to the last bit when the change keeps the arithmetic:

    PYTHONPATH=/path/to/other/checkout/src python benchmarks/bench_kernels.py --starts 300
    python benchmarks/bench_kernels.py --starts 300

Prints one JSON object per controller.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hopper.controllers import RaibertController
from hopper.evalset import frozen_starts
from hopper.integrate import simulate
from hopper.weights import load_controller, shipped_weights_path

CONTROLLERS = ("raibert", "learned", "paper-learned")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=300)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    args = ap.parse_args()
    if args.starts < 1:
        ap.error(f"--starts: {args.starts}; must be a positive count")
    X = frozen_starts().first(args.starts).states
    for name in filter(None, (c.strip() for c in args.controllers.split(","))):
        if name not in CONTROLLERS:
            ap.error(f"--controllers: {name!r} is not one of {', '.join(CONTROLLERS)}")
        if name == "raibert":
            c = RaibertController()
        else:
            c = load_controller(shipped_weights_path(name))
        row: dict[str, object] = {"controller": name, "starts": args.starts}
        for integrator in ("rk4", "adaptive"):
            simulate(X[:2], c, horizon=0.1, threads=1, integrator=integrator)
            t0 = time.process_time()
            r = simulate(X, c, horizon=5.0, threads=1, integrator=integrator)
            cpu = time.process_time() - t0
            row[integrator] = {
                "sim_s_per_cpu_s": float(np.minimum(r.t_fall, 5.0).sum()) / cpu,
                "sum_t_fall": float(r.t_fall.sum()),
                "sum_final_state": float(r.final_state.sum()),
            }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
