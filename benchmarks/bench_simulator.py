"""Simulator speed and accuracy, measured as ratios within one run.

Speed: simulated seconds per core-second for the Raibert controller and for a 9-25-2 sigmoid
network with random weights in the loop, for batches of 1, 50 and 1,000 starts, serially and on
all cores, at several step sizes.  In the same run, scipy's ``solve_ivp`` (RK45 with a fall
event, the first thing a user would write) integrates the same compiled vector field, as the
baseline of the ratio.

Accuracy: the fraction of 2,000 random starts (paper §5.3 distribution) whose outcome at 5 s
(fell or not) differs from RK4 at dt = 1e-4, for each larger step.

Usage::

    python benchmarks/bench_simulator.py            # full run (several minutes)
    python benchmarks/bench_simulator.py --quick    # smaller batches, fewer step sizes

Prints one JSON object per measurement, then a summary table.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from hopper._jit import MAX_THREADS
from hopper.controllers import Controller, NetworkController, NetworkSpec, controls, make_controller
from hopper.dynamics import vector_field
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.state import com_position


def _controllers(rng: np.random.Generator) -> dict[str, Controller]:
    spec = NetworkSpec()
    # Random weights of the scale a pretrained network has; the forward pass costs the same
    # whatever the values.
    return {
        "raibert": make_controller("raibert"),
        "network": NetworkController(rng.normal(0.0, 0.5, spec.n_params), spec=spec),
    }


def _rate(controller: Controller, X: np.ndarray, dt: float, threads: int) -> dict[str, float]:
    simulate(X[:1], controller, dt=dt, horizon=10 * dt, threads=threads)  # compile / warm up
    t0 = time.perf_counter()
    res = simulate(X, controller, dt=dt, horizon=5.0, threads=threads)
    wall = time.perf_counter() - t0
    cores = 1 if threads == 1 else MAX_THREADS
    simulated = float(res.reward_plain.sum())
    return {
        "wall_s": wall,
        "simulated_s": simulated,
        "sim_s_per_core_s": simulated / (wall * cores),
        "sim_s_per_wall_s": simulated / wall,
    }


def _solve_ivp_rate(controller: Controller, X: np.ndarray, params: ModelParams) -> dict[str, float]:
    from scipy.integrate import solve_ivp

    p = params.to_array()

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        u = controls(controller, x[None, :], p)
        return vector_field(x, u[0], p)

    def fall(_t: float, x: np.ndarray) -> float:
        return com_position(x, p)[1]

    fall.terminal = True  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    simulated = 0.0
    for x0 in X:
        sol = solve_ivp(rhs, (0.0, 5.0), x0, events=fall, rtol=1e-6, atol=1e-8)
        simulated += float(sol.t[-1])
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "simulated_s": simulated, "sim_s_per_core_s": simulated / wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller batches and fewer step sizes")
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    ctrls = _controllers(rng)
    batches = (1, 50, 200) if args.quick else (1, 50, 1000)
    dts = (1e-4, 1e-3) if args.quick else (1e-4, 2e-4, 5e-4, 1e-3)
    n_acc = 500 if args.quick else 2000
    _, _, X = sample_starts(max(batches + (n_acc,)), rng)
    rows = []

    def emit(row: dict[str, object]) -> None:
        rows.append(row)
        print(json.dumps(row), flush=True)

    emit({"cpu_count": os.cpu_count(), "numba_threads": MAX_THREADS})
    base = {}
    for name, c in ctrls.items():
        n_ivp = 3 if args.quick else 10
        r = _solve_ivp_rate(c, X[:n_ivp], ModelParams())
        base[name] = r["sim_s_per_core_s"]
        emit({"what": "solve_ivp RK45 rtol=1e-6", "controller": name, "batch": n_ivp, **r})
    for name, c in ctrls.items():
        for dt in dts:
            for b in batches:
                for threads in (1, 0):
                    if b == 1 and threads == 0:
                        continue
                    r = _rate(c, X[:b], dt, threads)
                    emit(
                        {
                            "what": "rk4",
                            "controller": name,
                            "dt": dt,
                            "batch": b,
                            "threads": "all" if threads == 0 else 1,
                            **r,
                            "ratio_vs_solve_ivp": r["sim_s_per_core_s"] / base[name],
                        }
                    )
    for name, c in ctrls.items():
        ref = simulate(X[:n_acc], c, dt=1e-4, horizon=5.0, threads=0)
        for dt in dts[1:]:
            res = simulate(X[:n_acc], c, dt=dt, horizon=5.0, threads=0)
            flips = int(np.count_nonzero(res.fell != ref.fell))
            emit(
                {
                    "what": "accuracy",
                    "controller": name,
                    "dt": dt,
                    "n": n_acc,
                    "survivors_ref": int(np.count_nonzero(~ref.fell)),
                    "flips": flips,
                    "flip_fraction": flips / n_acc,
                }
            )


if __name__ == "__main__":
    main()
