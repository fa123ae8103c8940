"""Speed of the Gymnasium environments, in env-steps per second, measured in one run.

Each measurement steps the environment with a fixed sequence of random actions in ``[-1, 1]``
(most drops then fall at the first landing, about 0.65 s in, so resets are part of the cost)
for about ``--seconds`` of wall time:

* ``single``: :class:`hopper.gym.RaibertHopperEnv` called directly;
* ``single+make``: the same through ``gymnasium.make`` (with Gymnasium's checking wrappers);
* ``vector B``: :class:`hopper.gym.RaibertHopperVectorEnv` with ``B`` = 1, 16, 256 hoppers in
  one simulator call per step (serial), and ``B`` = 256 on all cores.

The ceiling is the simulator alone: one :func:`hopper.integrate.simulate` call that integrates
256 trajectories over the whole horizon with the same held controls, expressed in the same unit
(control steps of ``control_dt`` per second).  All numbers come from the same run, so their
ratios are meaningful on a shared machine.

Usage::

    python benchmarks/bench_gym.py                    # control_dt = 1 ms
    python benchmarks/bench_gym.py --control-dt 0.01  # the PPO baseline's step
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hopper._jit import MAX_THREADS
from hopper.controllers import HeldControls
from hopper.gym import ENV_ID, RaibertHopperEnv, RaibertHopperVectorEnv
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate


def _actions(n: int, shape: tuple[int, ...]) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1, 1, (n, *shape)).astype(np.float32)


def bench_single(env, seconds: float) -> dict[str, float]:  # type: ignore[no-untyped-def]
    acts = _actions(4096, (2,))
    env.reset(seed=0)
    env.step(acts[0])  # warm up (compilation is cached on disk)
    env.reset(seed=0)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for k in range(256):
            _, _, term, trunc, _ = env.step(acts[(steps + k) % 4096])
            if term or trunc:
                env.reset()
        steps += 256
    wall = time.perf_counter() - t0
    return {"env_steps": steps, "wall_s": wall, "env_steps_per_s": steps / wall}


def bench_vector(B: int, seconds: float, control_dt: float, threads: int) -> dict[str, float]:
    venv = RaibertHopperVectorEnv(B, control_dt=control_dt, threads=threads)
    acts = _actions(64, (B, 2))
    venv.reset(seed=0)
    venv.step(acts[0])
    calls = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        venv.step(acts[calls % 64])
        calls += 1
    wall = time.perf_counter() - t0
    return {"env_steps": calls * B, "wall_s": wall, "env_steps_per_s": calls * B / wall}


def bench_simulator(control_dt: float, horizon: float) -> dict[str, float]:
    """The integrator alone: 256 trajectories, held controls, one call over the horizon."""
    B = 256
    _, _, X = sample_starts(B, np.random.default_rng(0))
    U = HeldControls(np.zeros((B, 2)))
    w = np.arange(B)
    simulate(X[:1], HeldControls(np.zeros((1, 2))), horizon=1e-3, weight_index=np.arange(1))
    t0 = time.perf_counter()
    res = simulate(X, U, horizon=horizon, weight_index=w)
    wall = time.perf_counter() - t0
    steps = float(res.reward_plain.sum()) / control_dt  # control steps' worth of simulated time
    return {"env_steps": steps, "wall_s": wall, "env_steps_per_s": steps / wall}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--control-dt", type=float, default=1e-3, help="control step [s]")
    p.add_argument("--seconds", type=float, default=2.0, help="wall time per measurement")
    args = p.parse_args(argv)
    import gymnasium as gym

    cdt = args.control_dt
    rows: list[tuple[str, dict[str, float]]] = []
    rows.append(("single", bench_single(RaibertHopperEnv(control_dt=cdt), args.seconds)))
    rows.append(("single+make", bench_single(gym.make(ENV_ID, control_dt=cdt), args.seconds)))
    for B in (1, 16, 256):
        rows.append((f"vector B={B}", bench_vector(B, args.seconds, cdt, threads=1)))
    rows.append(
        (f"vector B=256, {MAX_THREADS} threads", bench_vector(256, args.seconds, cdt, threads=0))
    )
    rows.append(("simulator alone (ceiling)", bench_simulator(cdt, 5.0)))
    base = rows[0][1]["env_steps_per_s"]
    for name, r in rows:
        print(
            json.dumps(
                {
                    "case": name,
                    "control_dt": cdt,
                    **r,
                    "ratio_to_single": r["env_steps_per_s"] / base,
                }
            )
        )
    print(f"\ncontrol_dt = {cdt:g} s ({round(cdt / 1e-4)} RK4 steps of 1e-4 s per env-step)")
    print(f"{'case':32s} {'env-steps/s':>12s} {'sim-s/s':>9s} {'x single':>9s}")
    for name, r in rows:
        rate = r["env_steps_per_s"]
        print(f"{name:32s} {rate:12.0f} {rate * cdt:9.1f} {rate / base:9.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
