"""The environment under RK4 and under the adaptive integrator, measured side by side in one run.

The shipped ``learned`` policy (its MLP evaluated in NumPy on the environment's observations,
as a PPO rollout does) drives ``--starts`` hoppers, drawn from the paper's drop distribution
with a fixed seed, through :func:`hopper.gym.vector.rollout_policy` for ``--horizon`` seconds
at 10 ms control steps (RK4 at ``--rk4-dt``).  The two integrators alternate ``--repeats``
times; the figure is the simulated seconds per CPU second (``time.process_time``) of the whole
rollout (policy, the environment's Python layer and the simulator), best of the repeats, and
the ratio of the two.  The outcomes of the two integrators are compared too (upright at the
horizon, fall times).

Usage::

    python benchmarks/bench_env_integrator.py --starts 256 --horizon 5
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hopper.controllers.mlp import mlp_actions_numpy
from hopper.controllers.network import INPUT_STATE_INDEX
from hopper.gym import HopperEnvConfig
from hopper.gym.vector import rollout_policy
from hopper.initial_conditions import sample_starts
from hopper.weights import load_any_weights, shipped_weights_path


def learned_policy() -> object:
    """Observations (k, 9) -> actions (k, 2) of the shipped ``learned`` MLP."""
    weights, spec, _ = load_any_weights(shipped_weights_path("learned"))

    def policy(obs: np.ndarray) -> np.ndarray:
        x = np.zeros((obs.shape[0], 12))
        x[:, list(INPUT_STATE_INDEX)] = obs
        return mlp_actions_numpy(x, weights, spec)  # type: ignore[arg-type]

    return policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=256)
    ap.add_argument("--horizon", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--rk4-dt", type=float, default=1e-4, help="RK4's step [s] (sim_dt)")
    args = ap.parse_args()
    _, _, starts = sample_starts(args.starts, np.random.default_rng(args.seed))
    policy = learned_policy()
    configs = {
        "rk4": HopperEnvConfig(control_dt=0.01, sim_dt=args.rk4_dt, horizon=args.horizon),
        "adaptive": HopperEnvConfig(control_dt=0.01, horizon=args.horizon, integrator="adaptive"),
    }
    # Warm up (numba compiles once, cached on disk).
    for cfg in configs.values():
        rollout_policy(policy, starts[:2], config=cfg)  # type: ignore[arg-type]
    best: dict[str, float] = {}
    outcomes: dict[str, dict[str, np.ndarray]] = {}
    for _ in range(args.repeats):
        for name, cfg in configs.items():
            t0 = time.process_time()
            out = rollout_policy(policy, starts, config=cfg)  # type: ignore[arg-type]
            cpu = time.process_time() - t0
            sim = float(np.minimum(out["t_fall"], args.horizon).sum())
            best[name] = max(best.get(name, 0.0), sim / cpu)
            outcomes[name] = out
    a, r = outcomes["adaptive"], outcomes["rk4"]
    report = {
        "starts": args.starts,
        "horizon": args.horizon,
        "rk4_dt": args.rk4_dt,
        "sim_s_per_cpu_s": best,
        "ratio_adaptive_over_rk4": best["adaptive"] / best["rk4"],
        "upright_at_horizon": {k: int(v["upright"].sum()) for k, v in outcomes.items()},
        "upright_flips": int(np.count_nonzero(a["upright"] != r["upright"])),
        "median_abs_t_fall_difference_s": float(
            np.median(
                np.abs(
                    np.minimum(a["t_fall"], args.horizon) - np.minimum(r["t_fall"], args.horizon)
                )
            )
        ),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
