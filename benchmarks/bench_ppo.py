"""Where PPO's wall time goes: the simulator, the rollout layer, the gradient steps.

Profiles one short PPO run (:func:`hopper.rl.ppo.train_ppo`, the settings of
``configs/ppo.toml`` but a small budget and no warm start) with :mod:`cProfile` and prints the
share of the wall time spent in the compiled simulator (:func:`hopper.integrate.simulate`),
in the rest of the rollout collection (policy forward passes, the vector environment, the
rollout buffer) and in PPO's gradient steps.  Shares, not seconds, are the figures to compare:
the machine is shared.  Usage::

    python benchmarks/bench_ppo.py [--sim-seconds 1200] [--n-envs 64] [--sim-dt 2e-4]
                                   [--integrator rk4|adaptive]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from hopper.rl.ppo import PPOSettings, train_ppo


def _cumulative(stats: pstats.Stats, name: str) -> float:
    return sum(
        ct
        for (_file, _line, fn), (_cc, _nc, _tt, ct, _callers) in stats.stats.items()  # type: ignore[attr-defined]
        if fn == name
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sim-seconds", type=float, default=1200.0)
    p.add_argument("--n-envs", type=int, default=64)
    p.add_argument("--sim-dt", type=float, default=2e-4)
    p.add_argument("--n-epochs", type=int, default=5)
    p.add_argument(
        "--integrator", choices=("rk4", "adaptive"), default="rk4",
        help="the environment's integrator (adaptive: the event-locating one at its defaults)",
    )  # fmt: skip
    args = p.parse_args()
    settings = PPOSettings(
        sim_seconds=args.sim_seconds, n_envs=args.n_envs, n_steps=64, batch_size=1024,
        n_epochs=args.n_epochs, sim_dt=args.sim_dt, horizon=10.0, gamma=0.995,
        terminate_on="clear", upright_bonus=1.0, log_std_init=-2.0, integrator=args.integrator,
    )  # fmt: skip
    # Compile the kernel (or load its cache) and import torch before timing.
    train_ppo(PPOSettings(sim_seconds=2.56, n_envs=4, n_steps=32, batch_size=64, n_epochs=1))
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    _, record = train_ppo(settings)
    prof.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(prof)
    sim = _cumulative(st, "simulate")
    rollout = _cumulative(st, "collect_rollouts")
    grads = _cumulative(st, "train")
    print(
        f"PPO, {args.n_envs} hoppers, {args.integrator} (sim_dt {args.sim_dt:g} s), "
        f"{args.n_epochs} epochs: "
        f"{record['simulated_seconds']:.0f} simulated s in {wall:.1f} s wall "
        f"({record['simulated_seconds'] / wall:.0f} simulated s per s)"
    )
    print(f"  simulator (hopper.integrate.simulate) {100 * sim / wall:5.1f}%")
    print(f"  rest of the rollouts (policy, env)   {100 * (rollout - sim) / wall:5.1f}%")
    print(f"  PPO gradient steps                    {100 * grads / wall:5.1f}%")
    print(f"  other                                 {100 * (wall - rollout - grads) / wall:5.1f}%")


if __name__ == "__main__":
    main()
