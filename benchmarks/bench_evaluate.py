"""Speed of the two measurements of the region of stability (metric.md §1, §4).

* the default 180 x 90 map of the Raibert controller (16,200 drops, T = 5 s);
* the evaluation of the Raibert controller on the frozen 10,000-start set (T = 5 s);

both at the default dt = 1e-4 s, on all cores (``threads=0``), through the same code path as
``hopper map`` and ``hopper evaluate`` (chunks of 500 starts).  Targets on a 2-core machine: the
map in under 120 s, the evaluation in under 90 s.  In the same run the same work is timed on
one thread as the baseline of the ratio, and the two runs' outcomes are checked to be identical.

Usage::

    python benchmarks/bench_evaluate.py              # full run (several minutes)
    python benchmarks/bench_evaluate.py --quick      # 36 x 18 map, 1,000 starts
    python benchmarks/bench_evaluate.py --no-serial  # skip the one-thread baseline

Prints one JSON object per measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from hopper._jit import MAX_THREADS
from hopper.analysis.maps import compute_map
from hopper.analysis.ros import evaluate_controller
from hopper.controllers import make_controller
from hopper.evalset import frozen_starts
from hopper.integrate import simulate

DT = 1e-4
TARGETS = {"map": 120.0, "evaluate": 90.0}


def _emit(record: dict[str, object]) -> None:
    print(json.dumps(record), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small map and start set")
    parser.add_argument("--no-serial", action="store_true", help="skip the one-thread baseline")
    args = parser.parse_args()

    controller = make_controller("raibert")
    grid = (36, 18) if args.quick else (180, 90)
    states = frozen_starts(1000 if args.quick else None).states
    # Compile (or load the cached kernels) before timing.
    simulate(states[:4], controller, dt=DT, horizon=10 * DT, threads=0)
    simulate(states[:4], controller, dt=DT, horizon=10 * DT, threads=1)

    base = {"dt": DT, "cores": MAX_THREADS, "cpu_count": os.cpu_count(), "controller": "raibert"}
    thread_settings = [0] if args.no_serial else [0, 1]
    walls: dict[tuple[str, int], float] = {}
    results: dict[tuple[str, int], np.ndarray] = {}
    for threads in thread_settings:
        t0 = time.perf_counter()
        m = compute_map(controller, grid=grid, dt=DT, horizon=5.0, threads=threads)
        wall = time.perf_counter() - t0
        walls["map", threads] = wall
        results["map", threads] = m.t_fall
        _emit(
            {
                **base,
                "bench": f"map_{grid[0]}x{grid[1]}",
                "threads": threads,
                "starts": grid[0] * grid[1],
                "wall_s": round(wall, 2),
                "simulated_s": round(float(np.minimum(m.t_fall, 5.0).sum()), 1),
                "fraction": m.fraction,
                "target_s": TARGETS["map"] if not args.quick else None,
                "meets_target": (wall < TARGETS["map"])
                if not args.quick and threads == 0
                else None,
            }
        )
        t0 = time.perf_counter()
        ev = evaluate_controller(controller, states, dt=DT, horizons=(5.0,), threads=threads)
        wall = time.perf_counter() - t0
        walls["evaluate", threads] = wall
        results["evaluate", threads] = ev.t_fall
        s = ev.summary()
        _emit(
            {
                **base,
                "bench": "evaluate_frozen_set" if not args.quick else "evaluate_frozen_set_1000",
                "threads": threads,
                "starts": int(states.shape[0]),
                "wall_s": round(wall, 2),
                "simulated_s": round(float(np.minimum(ev.t_fall, 5.0).sum()), 1),
                "ros": s["ros"],
                "target_s": TARGETS["evaluate"] if not args.quick else None,
                "meets_target": (wall < TARGETS["evaluate"])
                if not args.quick and threads == 0
                else None,
            }
        )
    if not args.no_serial:
        for name in ("map", "evaluate"):
            _emit(
                {
                    "bench": f"{name}_speedup",
                    "serial_wall_s": round(walls[name, 1], 2),
                    "parallel_wall_s": round(walls[name, 0], 2),
                    "speedup": round(walls[name, 1] / walls[name, 0], 3),
                    "identical_results": bool(np.array_equal(results[name, 0], results[name, 1])),
                }
            )


if __name__ == "__main__":
    main()
