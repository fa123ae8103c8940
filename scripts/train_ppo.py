"""Deep-RL baseline: PPO on the hopper environment, then ROS@5s on the frozen evaluation set.

A command line over :mod:`hopper.rl.ppo` (the training, in the package) and an evaluation of the
trained torch policy itself. PPO (Schulman et al. 2017, the Stable-Baselines3 implementation, CPU
torch) learns a policy for ``hopper/RaibertHopper-v0`` within a stated budget of *simulated time*,
the currency in which the paper's recipe and CMA-ES are compared: the budget counts every simulated
second of every training episode, up to the falls. The paper's objective (§3) is the learner's
return: the shaped integrand integrated over each control step (here divided by the control step,
so the per-step reward is the step's mean integrand in ``[0, 1]`` whatever the step), episodes
ending at a fall or at T = 5 s (truncation, bootstrapped). Starts are drawn from the paper's
distribution (§5.3) with the training seed; nothing trains on the evaluation set.

The learned policy is a deterministic function of the observation (the mean action), sampled
every control step and held in between (zero-order hold), so it is evaluated by stepping the
batched environment from each frozen start to T = 5 s (``hopper.gym.vector.rollout_policy``);
the figures are computed by the same code as ``hopper evaluate`` (``hopper.analysis.ros``)
and written in its format (``summary.json``, ``config.json``, ``results.npz``).

Usage::

    .venv/bin/python scripts/train_ppo.py --sim-seconds 20000 --seed 0 --out runs/ppo-s0
    .venv/bin/python scripts/train_ppo.py --evaluate runs/ppo-s0/policy.zip --out runs/ppo-s0
    .venv/bin/python scripts/train_ppo.py --smoke --out /tmp/ppo-smoke     # seconds

Writes into ``--out``: ``policy.zip`` (the SB3 model), ``training.json`` (configuration, seed,
budget and simulated time used, learning curve, provenance), and the evaluation files.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from hopper.analysis.ros import Evaluation, json_ready, states_sha256
from hopper.controllers import NetworkSpec
from hopper.integrate import CAUSE_NAMES
from hopper.io import to_json
from hopper.rl.ppo import PPOSettings, load_run, save_run, train_ppo
from hopper.starts import StartSet, random_starts

HORIZON = 5.0  # paper §3: T = 5 s (default episode length)


@dataclass(frozen=True)
class PolicyDescription:
    """What a report records about the learned policy (stands in for a controller)."""

    info: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.info)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--sim-seconds", type=float, default=20000.0,
        help="training budget in simulated seconds (all episodes, up to the falls)",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="training seed (starts, PPO, torch)")
    p.add_argument("--n-envs", type=int, default=16, help="hoppers stepped together")
    p.add_argument(
        "--control-dt", type=float, default=0.01,
        help="control step [s] (the policy is sampled and held this long)",
    )  # fmt: skip
    p.add_argument("--sim-dt", type=float, default=1e-4, help="RK4 step [s] (model.md §9)")
    p.add_argument("--preset", default="tedrake", help="plant preset")
    p.add_argument(
        "--horizon", type=float, default=HORIZON,
        help="episode length [s] in training (truncation; the paper's T = 5 s by default); "
        "the evaluation runs to the same horizon",
    )  # fmt: skip
    p.add_argument("--gamma", type=float, default=0.99, help="discount per control step")
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--n-steps", type=int, default=256, help="rollout length per hopper")
    p.add_argument("--batch-size", type=int, default=512)
    p.add_argument("--n-epochs", type=int, default=10)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--clip-range", type=float, default=0.2)
    p.add_argument("--log-std-init", type=float, default=-1.0, help="initial log std of actions")
    p.add_argument("--net-arch", default="64,64", help="hidden layer sizes of policy and value")
    p.add_argument(
        "--workers", "--threads", dest="workers", type=int, default=1, metavar="N",
        help="cores the simulator uses (0: all cores; default 1; also spelt --threads)",
    )  # fmt: skip
    p.add_argument("--torch-threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument(
        "--n-eval", type=int, default=None,
        help="evaluate on the first N starts of the frozen set (default: all 10,000)",
    )  # fmt: skip
    p.add_argument("--eval-batch", type=int, default=2000, help="starts simulated together")
    p.add_argument(
        "--evaluate", type=Path, default=None, metavar="POLICY_ZIP",
        help="skip training; evaluate this saved policy (its training.json beside it is read)",
    )  # fmt: skip
    p.add_argument("--smoke", action="store_true", help="a tiny run (seconds) to test the script")
    p.add_argument("--quiet", action="store_true", help="print only the final JSON line")
    return p


def settings_from_args(args: argparse.Namespace) -> PPOSettings:
    """The options as :class:`hopper.rl.ppo.PPOSettings` (errors name the option)."""
    try:
        net_arch = tuple(int(h) for h in args.net_arch.split(","))
    except ValueError:
        _bad("--net-arch", args.net_arch, "must be comma-separated layer sizes, e.g. 64,64")
    values = {
        "sim_seconds": args.sim_seconds, "seed": args.seed, "n_envs": args.n_envs,
        "control_dt": args.control_dt, "sim_dt": args.sim_dt, "horizon": args.horizon,
        "preset": args.preset, "gamma": args.gamma, "gae_lambda": args.gae_lambda,
        "n_steps": args.n_steps, "batch_size": args.batch_size, "n_epochs": args.n_epochs,
        "learning_rate": args.learning_rate, "ent_coef": args.ent_coef,
        "clip_range": args.clip_range, "log_std_init": args.log_std_init, "net_arch": net_arch,
        "threads": args.workers, "torch_threads": args.torch_threads,
    }  # fmt: skip
    try:
        if args.smoke:
            keep = {k: v for k, v in values.items() if k not in _SMOKE_KEYS}
            return PPOSettings.smoke(**keep)
        return PPOSettings(**values)
    except ValueError as exc:
        name = str(exc).split("=", 1)[0]
        _bad("--" + name.replace("_", "-"), values.get(name), str(exc))


#: Settings that ``--smoke`` fixes (a tiny run, :meth:`PPOSettings.smoke`).
_SMOKE_KEYS = ("n_envs", "n_steps", "batch_size", "n_epochs", "sim_seconds")


def _bad(option: str, value: Any, allowed: str) -> NoReturn:
    raise SystemExit(f"train_ppo.py: error: {option}={value!r}: {allowed}")


def _check(args: argparse.Namespace) -> None:
    for name in ("eval_batch",):
        if getattr(args, name) < 1:
            _bad("--" + name.replace("_", "-"), getattr(args, name), "must be a positive integer")
    if args.n_eval is not None and args.n_eval < 1:
        _bad("--n-eval", args.n_eval, "must be a positive number of starts")


def train(args: argparse.Namespace, log: Any) -> tuple[Any, dict[str, Any]]:
    """Train PPO within the budget (:func:`hopper.rl.ppo.train_ppo`); model and record."""
    settings = settings_from_args(args)

    def report(row: dict[str, float]) -> None:
        log(
            f"  {row['simulated_s']:10.1f} sim-s  {int(row['episodes']):7d} episodes  "
            f"mean episode {row['mean_episode_s']:.3f} s  ({row['wall_s']:.0f} s wall)"
        )

    log(f"training PPO: budget {settings.sim_seconds:g} simulated s, {settings.n_envs} hoppers")
    return train_ppo(settings, progress=report)


def evaluate(model: Any, record: dict[str, Any], args: argparse.Namespace, log: Any) -> dict:
    """ROS@5s of the deterministic policy on the frozen evaluation set (or its first N)."""
    from hopper.gym import HopperEnvConfig
    from hopper.gym.vector import rollout_policy, scale_observations
    from hopper.params import preset

    env = record["env"]
    cfg = HopperEnvConfig(
        control_dt=env["control_dt"], sim_dt=env["sim_dt"], horizon=env["horizon"],
        preset=env["preset"],
    )  # fmt: skip
    model_params = preset(env["preset"])
    try:
        from hopper.evalset import frozen_starts

        starts = frozen_starts(model=model_params)
    except (ImportError, ValueError) as exc:
        # Without the frozen set, a fixed-seed sample of the same distribution (said so).
        log(f"frozen evaluation set unavailable ({exc}); using 10,000 starts of seed 20021005")
        drawn = random_starts(10_000, 20021005, model_params)
        starts = StartSet(
            drawn.body_angle, drawn.hip_angle, drawn.states,
            {"source": "sampled", "n": 10_000, "seed": 20021005},
        )  # fmt: skip
    starts = starts.first(starts.n if args.n_eval is None else min(args.n_eval, starts.n))
    n, states, source = starts.n, starts.states, starts.describe()
    source["sha256_states"] = states_sha256(states)
    spec = NetworkSpec(
        input_shift=tuple(record["observation_scaling"]["input_shift"]),
        input_scale=tuple(record["observation_scaling"]["input_scale"]),
    )

    def policy(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(scale_observations(obs, spec), deterministic=True)
        return np.asarray(action, dtype=np.float64)

    log(f"evaluating on {n} starts ({source['source']})")
    t0 = time.perf_counter()
    out = rollout_policy(
        policy, states, config=cfg, batch_size=args.eval_batch, threads=args.workers
    )
    wall = time.perf_counter() - t0
    success = (~out["fell"])[None, :]
    ev = Evaluation(
        controller={"name": "ppo"},
        model=model_params.to_dict(),
        dt=cfg.sim_dt,
        horizons=(cfg.horizon,),
        t_fall=out["t_fall"],
        fell=out["fell"],
        cause=out["cause"],
        min_body_height=out["min_body_height"],
        success=success,
        body_clear=success & (out["min_body_height"] > 0.0)[None, :],
        states_sha256=states_sha256(states),
        threads=args.workers,
        wall_time=wall,
    )
    description = PolicyDescription(
        {
            "name": "ppo",
            "policy_file": str(args.evaluate or args.out / "policy.zip"),
            "control_dt": cfg.control_dt,
            "sampled_data": "zero-order hold of the mean action every control_dt",
            "training_seed": record["seed"],
            "training_sim_seconds": record.get("simulated_seconds"),
        }
    )
    from hopper.analysis.pages import write_evaluation
    from hopper.named import NamedController

    named = NamedController(description, "ppo")  # type: ignore[arg-type]
    summary = ev.to_dict()
    summary["label"] = "ppo"
    summary["controller"] = named.describe()
    summary["starts"] = source
    summary["control_dt"] = cfg.control_dt
    write_evaluation(
        args.out, [(named, ev)], StartSet(starts.body_angle, starts.hip_angle, states, source),
        summary,
        extra_config={"command": "scripts/train_ppo.py", "control_dt": cfg.control_dt,
                      "training": {k: v for k, v in record.items() if k != "curve"}},
    )  # fmt: skip
    causes = {CAUSE_NAMES[c]: int(np.count_nonzero(out["cause"] == c)) for c in (1, 2)}
    log(
        f"ROS@5s {summary['ros']:.4f} [{summary['ros_ci_low']:.4f}, {summary['ros_ci_high']:.4f}]"
        f"  ({summary['successes']}/{n}), RMST {summary['rmst']:.3f} s, falls {causes}, "
        f"{wall:.1f} s wall"
    )
    return summary


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.smoke and args.n_eval is None:
        args.n_eval = 8
    if args.smoke:
        args.eval_batch = 8
    _check(args)
    settings_from_args(args)  # every option checked before anything runs
    args.out.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        if not args.quiet:
            print(msg, flush=True)

    if args.evaluate is not None:
        try:
            model, record = load_run(args.evaluate)
        except ValueError as exc:
            _bad("--evaluate", str(args.evaluate), str(exc))
    else:
        model, record = train(args, log)
        save_run(args.out, model, record)
        log(
            f"trained: {record['simulated_seconds']:.1f} simulated s, {record['env_steps']} steps, "
            f"{record['episodes']} episodes, {record['wall_s']:.1f} s wall"
        )
    import torch

    torch.set_num_threads(args.torch_threads)
    summary = evaluate(model, record, args, log)
    keys = ("n", "successes", "ros", "ros_ci_low", "ros_ci_high", "rmst")
    print(to_json(json_ready({k: summary[k] for k in keys}), indent=None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
