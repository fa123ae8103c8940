"""What the disturbances of model.md §11 cost the kernel: ratios against the nominal world.

Runs the same batch of starts under the nominal world (flat ground, no pushes), under step
terrain of zero height (the terrain code path with h = 0), under 8 cm steps, and with two
pushes, interleaved over ``--repeats`` rounds in one process (the machines are shared and
noisy), and prints the median simulated seconds per CPU-second of each and its ratio to the
nominal one.

    python benchmarks/bench_world.py [--n 200] [--horizon 5] [--dt 5e-4] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from hopper.controllers import RaibertController
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.weights import load_controller, shipped_weights_path
from hopper.world import Push, StepTerrain, World

WORLDS = {
    "nominal": None,
    "steps, height 0": World(terrain=StepTerrain(height=0.0, width=0.5, seed=1)),
    "steps, 8 cm": World(terrain=StepTerrain(height=0.08, width=0.5, seed=1)),
    "two pushes": World(pushes=(Push(1.0, 0.5), Push(2.5, -0.5))),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--horizon", type=float, default=5.0)
    ap.add_argument("--dt", type=float, default=5e-4)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    model = ModelParams()
    _, _, X0 = sample_starts(args.n, np.random.default_rng(0), model)
    controllers = {
        "raibert": RaibertController(),
        "learned": load_controller(shipped_weights_path("learned")),
    }
    print(f"{args.n} starts, T = {args.horizon:g} s, dt = {args.dt:g} s, {args.repeats} rounds")
    print("| controller | world | simulated s per CPU-s (median) | ratio to nominal |")
    print("|---|---|---:|---:|")
    for cname, c in controllers.items():
        rates: dict[str, list[float]] = {w: [] for w in WORLDS}
        for w in WORLDS.values():  # compile every path first
            simulate(X0[:2], c, model=model, world=w, dt=args.dt, horizon=0.01)
        for _ in range(args.repeats):
            for wname, w in WORLDS.items():
                t0 = time.process_time()
                res = simulate(X0, c, model=model, world=w, dt=args.dt, horizon=args.horizon)
                cpu = time.process_time() - t0
                rates[wname].append(float(res.reward_plain.sum()) / cpu)
        base = statistics.median(rates["nominal"])
        for wname, r in rates.items():
            m = statistics.median(r)
            print(f"| {cname} | {wname} | {m:,.0f} | {m / base:.3f} |")


if __name__ == "__main__":
    main()
