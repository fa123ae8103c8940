"""PPO's throughput on both cores: simulated seconds per wall-clock second, against the recipe.

Short PPO runs of the second stage of the upright recipe (``configs/ppo_upright_20s.toml``:
64 hoppers, 64-step rollouts, minibatch 1,024, 5 epochs, 20 s episodes, warm-started from
``docs/results/ppo_upright_seed0/policy.zip``) under several execution settings, each run in
turn with the recipe's own (RK4 at 2e-4 s, one simulator thread, one torch thread) in the same
process, round after round.  The figure to read is the ratio to the recipe's run of the same
round: the machine is shared.  Usage::

    python benchmarks/bench_ppo_cores.py [--sim-seconds 3000] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hopper.rl.ppo import PPOSettings, train_ppo

#: The variants measured, as changes to the recipe's settings.
VARIANTS: dict[str, dict[str, object]] = {
    "simulator on 2 threads": {"threads": 2},
    "torch on 2 threads": {"torch_threads": 2},
    "RK4 at 5e-4 s": {"sim_dt": 5e-4},
    "RK4 at 5e-4 s, simulator on 2 threads": {"sim_dt": 5e-4, "threads": 2},
    "adaptive, simulator on 2 threads": {"integrator": "adaptive", "threads": 2},
}


def _rate(settings: PPOSettings) -> float:
    t0 = time.perf_counter()
    _, record = train_ppo(settings)
    return float(record["simulated_seconds"]) / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sim-seconds", type=float, default=3000.0)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args()
    root = Path(__file__).resolve().parents[1]
    recipe = PPOSettings(
        sim_seconds=args.sim_seconds, n_envs=64, n_steps=64, batch_size=1024, n_epochs=5,
        sim_dt=2e-4, horizon=20.0, gamma=0.995, learning_rate=1e-4, terminate_on="clear",
        upright_bonus=1.0, log_std_init=-2.0,
        warm_start=str(root / "docs" / "results" / "ppo_upright_seed0" / "policy.zip"),
    )  # fmt: skip
    # Compile the kernel (or load its cache) and import torch before timing.
    train_ppo(PPOSettings(sim_seconds=2.56, n_envs=4, n_steps=32, batch_size=64, n_epochs=1))
    ratios: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for r in range(args.rounds):
        for name, changes in VARIANTS.items():
            base = _rate(recipe)
            rate = _rate(recipe.replace(**changes))
            ratios[name].append(rate / base)
            print(json.dumps({"round": r, "variant": name, "recipe_sim_s_per_s": round(base, 1),
                              "variant_sim_s_per_s": round(rate, 1),
                              "ratio": round(rate / base, 2)}), flush=True)  # fmt: skip
    print("| variant | ratio to the recipe (each round) |")
    print("|---|---|")
    for name, rs in ratios.items():
        print(f"| {name} | " + ", ".join(f"{x:.2f}" for x in rs) + " |")


if __name__ == "__main__":
    main()
