"""PPO on the hopper environment, within a budget of simulated time (optional extra ``hopper[rl]``).

PPO (Schulman et al. 2017, the Stable-Baselines3 implementation on CPU torch) learns a policy for
``hopper/RaibertHopper-v0`` (:mod:`hopper.gym`) within a stated budget of *simulated time*, the
currency in which it is compared with the paper's recipe and CMA-ES: the budget counts every
simulated second of every training episode, up to the falls.  The learner's return is the
paper's objective (§3): the shaped integrand integrated over each control step, divided by the
control step, so that the per-step reward is the step's mean integrand in ``[0, 1]`` whatever
the step; episodes end at a fall (termination) or at T = 5 s (truncation, bootstrapped).  Starts
are drawn from the paper's distribution (§5.3) with the training seed; nothing trains on the
evaluation set (metric.md §1).  Observations are scaled with the fixed shifts and scales of
model.md §6, so a saved policy needs no running statistics.

The deterministic policy (the mean action, clipped to ``[-1, 1]``, held for one control step)
is exactly an :class:`hopper.controllers.MlpController` with ``control_period`` = the control
step; :func:`export_controller` builds it, so the policy runs inside the compiled simulator like
any other controller.

This module prints nothing and writes nothing unless asked (:func:`save_run`); torch,
Stable-Baselines3 and Gymnasium are imported only when training or loading.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hopper.adaptive import DEFAULT_INTEGRATOR
from hopper.integrate import horizon_steps
from hopper.params import PRESETS

__all__ = [
    "RL_EXTRA_MESSAGE",
    "PPOSettings",
    "export_controller",
    "load_run",
    "require_rl",
    "save_run",
    "train_ppo",
]

#: What to do when torch / Stable-Baselines3 / Gymnasium are missing.
RL_EXTRA_MESSAGE = 'PPO needs the optional extra "rl": pip install "hopper[rl]"'
#: Files written by :func:`save_run`.
POLICY_FILE = "policy.zip"
RECORD_FILE = "training.json"

#: A learning-curve row (see :func:`train_ppo`), passed to the progress callback.
ProgressCallback = Callable[[dict[str, float]], object]


def require_rl() -> None:
    """Raise ``ImportError`` (:data:`RL_EXTRA_MESSAGE`) unless torch, SB3 and Gymnasium import."""
    try:
        import gymnasium  # noqa: F401
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"{RL_EXTRA_MESSAGE} ({exc})") from exc


def _positive_int(name: str, v: Any) -> None:
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
        raise ValueError(f"{name}={v!r} must be a positive integer")


def _finite(name: str, v: Any, *, low: float | None = None, strict: bool = False) -> None:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if ok and low is not None:
        ok = v > low if strict else v >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise ValueError(f"{name}={v!r} must be a finite number{bound}")


@dataclass(frozen=True)
class PPOSettings:
    """Everything that determines a PPO run (defaults: ``scripts/train_ppo.py``'s).

    The PPO hyper-parameters are Stable-Baselines3's defaults except ``n_steps``, ``batch_size``
    and ``log_std_init``, chosen for 16 hoppers and 10 ms control steps.
    """

    sim_seconds: float = field(
        default=20000.0,
        metadata={"unit": "s", "doc": "training budget: simulated time of all episodes"},
    )
    seed: int = field(default=0, metadata={"doc": "training seed (starts, PPO, torch)"})
    n_envs: int = field(default=16, metadata={"doc": "hoppers stepped together"})
    control_dt: float = field(
        default=0.01, metadata={"unit": "s", "doc": "control step: the action is held this long"}
    )
    sim_dt: float = field(default=1e-4, metadata={"unit": "s", "source": "model.md §9"})
    integrator: str = field(
        default=DEFAULT_INTEGRATOR,
        metadata={"doc": "simulator of the episodes: 'rk4' (fixed sim_dt) or 'adaptive' "
                  "(event-locating Dormand-Prince 5(4); sim_dt is then only its grid)"},
    )  # fmt: skip
    rtol: float = field(default=1e-7, metadata={"unit": "1", "doc": "adaptive: relative tolerance"})
    atol: float = field(default=1e-9, metadata={"doc": "adaptive: absolute tolerance"})
    horizon: float = field(default=5.0, metadata={"unit": "s", "source": "paper §3: T = 5 s"})
    preset: str = field(default="tedrake", metadata={"doc": "plant preset (model.md §4)"})
    plant: tuple[tuple[str, float], ...] = field(
        default=(),
        metadata={"doc": "changes to the preset's parameters, e.g. {M = 12.0} in TOML "
                  "(model.md §11); drops are computed for the changed plant"},
    )  # fmt: skip
    terrain: str = field(
        default="flat",
        metadata={"doc": "ground of every episode: 'flat' or 'steps:height=H,width=W,seed=S' "
                  "(model.md §11)"},
    )  # fmt: skip
    gamma: float = field(default=0.99, metadata={"doc": "discount per control step"})
    gae_lambda: float = field(default=0.95, metadata={"doc": "GAE lambda (SB3 default)"})
    n_steps: int = field(default=256, metadata={"doc": "rollout length per hopper"})
    batch_size: int = field(default=512, metadata={"doc": "minibatch size"})
    n_epochs: int = field(default=10, metadata={"doc": "epochs per rollout (SB3 default)"})
    learning_rate: float = field(default=3e-4, metadata={"doc": "Adam step (SB3 default)"})
    ent_coef: float = field(default=0.0, metadata={"doc": "entropy bonus (SB3 default)"})
    clip_range: float = field(default=0.2, metadata={"doc": "PPO clip (SB3 default)"})
    log_std_init: float = field(default=-1.0, metadata={"doc": "initial log std of actions"})
    net_arch: tuple[int, ...] = field(
        default=(64, 64), metadata={"doc": "hidden layer sizes of policy and value (tanh)"}
    )
    threads: int = field(default=1, metadata={"doc": "simulator threads (0: all cores)"})
    torch_threads: int = field(default=1, metadata={"doc": "torch intra-op threads"})
    terminate_on: str = field(
        default="com",
        metadata={"doc": "episode end: 'com' (the paper's fall) or 'clear' (body contact too)"},
    )
    upright_bonus: float = field(
        default=0.0, metadata={"doc": "extra reward per second inside the upright bounds"}
    )
    warm_start: str = field(
        default="",
        metadata={
            "doc": "start of the actor: '' (random), 'raibert' (behaviour cloning of the held "
            "Raibert controller, paper §5.1), an MLP weight file / shipped name (actor only), or "
            "a Stable-Baselines3 policy .zip (actor and critic)"
        },
    )
    dr_plant: float = field(
        default=0.0,
        metadata={"doc": "domain randomisation: each of M, m, J, J1, K_L, K_G, B_G, B_L2 scaled "
                  "by U[1 - f, 1 + f] per episode (0: the nominal plant)"},
    )  # fmt: skip
    dr_terrain: float = field(
        default=0.0, metadata={"doc": "share of episodes on random steps (model.md §11)"}
    )
    dr_terrain_height: float = field(
        default=0.08, metadata={"unit": "m", "doc": "step height H ~ U[0, dr_terrain_height]"}
    )
    dr_push: float = field(default=0.0, metadata={"doc": "share of episodes pushed once"})
    dr_push_dv: float = field(
        default=1.0, metadata={"unit": "m/s", "doc": "push |dv| ~ U[0, dr_push_dv] at U[1, 4] s"}
    )
    hard_starts: float = field(
        default=0.0,
        metadata={"doc": "share of episodes dropped with |phi| >= hard_start_angle (curriculum)"},
    )
    hard_start_angle: float = field(
        default=1.5, metadata={"unit": "rad", "doc": "least |phi| of the curriculum's drops"}
    )
    gate: float = field(
        default=0.0,
        metadata={"unit": "rad", "doc": "> 0: train the outer network of a gated pair: 'inner' "
                  "acts while |wrap(phi)| <= gate, PPO's actor beyond (hopper.rl.gated); 0: the "
                  "actor is the whole controller"},
    )  # fmt: skip
    inner: str = field(
        default="",
        metadata={"doc": "the fixed inner network of the gated pair: a weight file of one MLP "
                  "(or a shipped name) with the hidden sizes net_arch"},
    )  # fmt: skip
    mirror: bool = field(
        default=False,
        metadata={"doc": "gated pair: the outer network is mirrored (MlpSpec.mirror); in "
                  "training it sees the reflected observation where phi < -gate"},
    )  # fmt: skip
    reflex: bool = field(
        default=False,
        metadata={"doc": "the righting reflex (hopper.controllers.reflex) acts in training where "
                  "it is engaged, its steps masked out of the policy gradient (hopper.rl.gated."
                  "ReflexActs), and the exported controller has it in front of the actor"},
    )  # fmt: skip
    reset_noise: bool = field(
        default=False,
        metadata={"doc": "after a policy .zip warm start, set the action noise to log_std_init "
                  "(false: keep the file's)"},
    )  # fmt: skip
    bc_starts: int = field(default=2000, metadata={"doc": "drops demonstrated for 'raibert'"})
    bc_epochs: int = field(default=30, metadata={"doc": "epochs of behaviour cloning"})

    def __post_init__(self) -> None:
        _finite("sim_seconds", self.sim_seconds, low=0.0, strict=True)
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed={self.seed!r} must be a non-negative integer")
        for name in (
            "n_envs", "n_steps", "batch_size", "n_epochs", "torch_threads", "bc_starts", "bc_epochs"
        ):  # fmt: skip
            _positive_int(name, getattr(self, name))
        if not (isinstance(self.threads, int) and self.threads >= 0):
            raise ValueError(f"threads={self.threads!r} must be 0 (all cores) or a positive count")
        for name in ("control_dt", "sim_dt", "horizon", "learning_rate", "rtol", "atol"):
            _finite(name, getattr(self, name), low=0.0, strict=True)
        if self.integrator not in ("rk4", "adaptive"):
            raise ValueError(f"integrator={self.integrator!r}; allowed: rk4, adaptive")
        try:
            horizon_steps(self.control_dt, self.sim_dt)
        except ValueError:
            raise ValueError(
                f"control_dt={self.control_dt!r} must be a whole number of sim_dt={self.sim_dt!r}"
                " steps"
            ) from None
        try:
            horizon_steps(self.horizon, self.control_dt)
        except ValueError:
            raise ValueError(
                f"horizon={self.horizon!r} must be a whole number of control_dt="
                f"{self.control_dt!r} steps"
            ) from None
        if self.preset not in PRESETS:
            raise ValueError(f"preset={self.preset!r}; allowed: {', '.join(PRESETS)}")
        plant = self.plant.items() if isinstance(self.plant, dict) else self.plant
        object.__setattr__(self, "plant", tuple((str(k), float(v)) for k, v in plant))
        self.plant_and_world()  # raises naming the field
        if not (isinstance(self.gamma, int | float) and 0 < self.gamma <= 1):
            raise ValueError(f"gamma={self.gamma!r} must lie in (0, 1]")
        if not (isinstance(self.gae_lambda, int | float) and 0 <= self.gae_lambda <= 1):
            raise ValueError(f"gae_lambda={self.gae_lambda!r} must lie in [0, 1]")
        _finite("ent_coef", self.ent_coef, low=0.0)
        _finite("clip_range", self.clip_range, low=0.0, strict=True)
        _finite("log_std_init", self.log_std_init)
        from hopper.integrate import STOP_ON

        if self.terminate_on not in STOP_ON:
            raise ValueError(f"terminate_on={self.terminate_on!r}; allowed: {', '.join(STOP_ON)}")
        _finite("upright_bonus", self.upright_bonus, low=0.0)
        for name, hi in (("dr_plant", 0.9), ("dr_terrain", 1.0), ("dr_push", 1.0)):
            v = getattr(self, name)
            _finite(name, v, low=0.0)
            if v > hi:
                raise ValueError(f"{name}={v!r} must lie in [0, {hi}]")
        _finite("dr_terrain_height", self.dr_terrain_height, low=0.0)
        _finite("dr_push_dv", self.dr_push_dv, low=0.0)
        if not isinstance(self.warm_start, str):
            raise ValueError(f"warm_start={self.warm_start!r} must be '', 'raibert' or a file")
        arch = tuple(self.net_arch)
        if not arch or not all(isinstance(h, int) and h >= 1 for h in arch):
            raise ValueError(
                f"net_arch={self.net_arch!r} must be positive layer sizes, e.g. (64, 64)"
            )
        object.__setattr__(self, "net_arch", arch)
        _finite("gate", self.gate, low=0.0)
        if self.gate >= math.pi:
            raise ValueError(f"gate={self.gate!r} must lie in [0, pi) rad (0: no gated pair)")
        if not isinstance(self.inner, str):
            raise ValueError(f"inner={self.inner!r} must be a weight file or a shipped name")
        for name in ("reset_noise", "mirror", "reflex"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} must be true or false")
        if self.mirror and self.gate == 0.0:
            raise ValueError("mirror=true needs a gated pair (gate > 0 and inner)")
        if self.reflex and self.gate > 0.0:
            raise ValueError("reflex=true trains a whole controller behind the reflex, not a "
                             "gated pair's outer network (gate must be 0)")  # fmt: skip
        if (self.gate > 0.0) != bool(self.inner):
            raise ValueError(
                f"gate={self.gate!r} and inner={self.inner!r}: a gated pair needs both, a whole "
                "controller neither"
            )

    def inner_controller(self) -> Any:
        """What acts in training beside the policy: the pair's
        :class:`hopper.rl.gated.InnerController`, or with ``reflex`` a
        :class:`hopper.rl.gated.ReflexActs`; None for neither."""
        if self.reflex:
            from hopper.controllers import MlpSpec
            from hopper.controllers.reflex import RightingReflex
            from hopper.rl.gated import ReflexActs

            spec = MlpSpec(hidden=self.net_arch, control_period=self.control_dt,
                           reflex=RightingReflex())  # fmt: skip
            return ReflexActs(spec)
        if self.gate == 0.0:
            return None
        from hopper.rl.gated import inner_controller

        return inner_controller(self.inner, self.gate, self.net_arch, self.mirror)

    @classmethod
    def smoke(cls, **changes: Any) -> PPOSettings:
        """A run of a few seconds that exercises every path: 2 rollouts of 4 x 32 steps."""
        base: dict[str, Any] = {"n_envs": 4, "n_steps": 32, "batch_size": 64, "n_epochs": 1}
        base.update(changes)
        control_dt = base.get("control_dt", cls.control_dt)
        base.setdefault("sim_seconds", 2 * base["n_envs"] * base["n_steps"] * control_dt)
        return cls(**base)

    def replace(self, **changes: Any) -> PPOSettings:
        return dataclasses.replace(self, **changes)

    def plant_and_world(self) -> tuple[Any, Any]:
        """``(ModelParams, World)`` the episodes run on: the preset with ``plant``'s changes,
        and ``terrain`` (model.md §11); the run is measured there too."""
        from hopper.world import World, changed_plant, parse_terrain

        plant = changed_plant(PRESETS[self.preset], self.plant, option="plant")
        return plant, World(terrain=parse_terrain(self.terrain, option="terrain"))

    @property
    def rollout_steps(self) -> int:
        """Environment steps per PPO rollout (``n_envs * n_steps``)."""
        return self.n_envs * self.n_steps

    @property
    def env_steps(self) -> int:
        """Environment steps PPO is asked for: the whole rollouts that fit in the budget.

        PPO learns from whole rollouts; taking as many as fit (at least one) keeps the
        simulated time within the budget (an episode that falls mid-step simulates less than a
        whole step).
        """
        per_rollout = self.rollout_steps * self.control_dt
        return max(1, math.floor(self.sim_seconds / per_rollout + 1e-9)) * self.rollout_steps

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        d["plant"] = dict(self.plant)
        # Settings added later are left out at their defaults, so the records (and every hash
        # of them) of the runs before they existed stay as they were.
        for name in ("gate", "inner", "mirror", "reset_noise", "reflex"):
            if d[name] == _DEFAULTS[name]:
                del d[name]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PPOSettings:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown PPO setting(s) {unknown}; allowed {sorted(known)}")
        kw = dict(d)
        if "net_arch" in kw:
            kw["net_arch"] = tuple(int(h) for h in kw["net_arch"])
        return cls(**kw)


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(PPOSettings)}


def _env_config(settings: PPOSettings) -> Any:
    from hopper.adaptive import AdaptiveSettings
    from hopper.gym import HopperEnvConfig

    plant, world = settings.plant_and_world()
    return HopperEnvConfig(
        control_dt=settings.control_dt,
        sim_dt=settings.sim_dt,
        integrator=settings.integrator,
        adaptive=AdaptiveSettings(rtol=settings.rtol, atol=settings.atol)
        if settings.integrator == "adaptive"
        else None,
        horizon=settings.horizon,
        preset=settings.preset,
        model=plant if settings.plant else None,
        world=world,
        terminate_on=settings.terminate_on,
        upright_bonus=settings.upright_bonus,
        randomize=randomization(settings),
        hard_starts=settings.hard_starts,
        hard_start_angle=settings.hard_start_angle,
    )


def randomization(settings: PPOSettings) -> Any:
    """The episodes' domain randomisation of ``settings`` (None when every ``dr_*`` is off)."""
    from hopper.gym.randomize import Randomization

    r = Randomization(
        plant_fraction=settings.dr_plant,
        terrain_probability=settings.dr_terrain,
        terrain_height=settings.dr_terrain_height,
        push_probability=settings.dr_push,
        push_dv=settings.dr_push_dv,
    )
    return r if r.active else None


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    return {
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gymnasium.__version__,
    }


def train_ppo(
    settings: PPOSettings,
    *,
    progress: ProgressCallback | None = None,
    on_rollout: Callable[[Any, dict[str, Any]], object] | None = None,
    resume: dict[str, Any] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Train PPO within ``settings.sim_seconds`` of simulated time.

    Parameters
    ----------
    settings : the run.
    progress : called after every rollout with the learning-curve row: ``env_steps``,
        ``simulated_s`` [s], ``episodes``, ``mean_episode_s`` (mean length of the last 100
        episodes [s]), ``wall_s`` [s], ``total_env_steps`` (what the run will reach).
    on_rollout : called after every rollout with the model and the record so far (the
        learning curve, counters): where a caller writes checkpoints.
    resume : continue a run from a checkpoint: ``{"model": path of the saved PPO model,
        "record": the record at that point}``.  The policy, value function and optimiser state
        continue; the environments restart from fresh drops, so a resumed run is not
        bit-identical to an uninterrupted one.

    Returns
    -------
    ``(model, record)``: the SB3 ``PPO`` model and a JSON-ready record (settings, budget and
    simulated time used, episodes, wall time, learning curve, versions, provenance).

    Raises
    ------
    ImportError
        Without the ``rl`` extra (:data:`RL_EXTRA_MESSAGE`).
    """
    require_rl()
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor

    from hopper.controllers import NetworkSpec
    from hopper.gym.vector import make_sb3_vec_env
    from hopper.io import provenance

    torch.set_num_threads(settings.torch_threads)
    cfg = _env_config(settings)
    spec = NetworkSpec()  # model.md §6 input scaling, shared with the paper's network
    inner = settings.inner_controller()
    venv = make_sb3_vec_env(
        settings.n_envs,
        config=cfg,
        scale_inputs=spec,
        reward_scale=1.0 / cfg.control_dt,
        threads=settings.threads,
    )
    before: dict[str, Any] = (resume or {}).get("record") or {}
    # A resumed run draws its drops from another stream, derived from the steps done so far.
    venv.seed(settings.seed + 1_000_003 * int(before.get("env_steps", 0)))
    venv.batch.simulated_time = float(before.get("simulated_seconds", 0.0))
    venv.episodes = int(before.get("episodes", 0))
    if inner is not None:
        from hopper.rl.gated import mask_callback, wrap_env

        acting = wrap_env(venv, inner, spec)
        monitored = VecMonitor(acting)
    else:
        monitored = VecMonitor(venv)
    env_steps = settings.env_steps
    curve: list[dict[str, float]] = list(before.get("curve", []))
    wall_before = float(before.get("wall_s", 0.0))
    t_start = time.perf_counter() - wall_before
    record: dict[str, Any] = {}

    class Curve(BaseCallback):  # type: ignore[misc]
        """Records the learning curve after every rollout."""

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            lengths = [e["l"] * cfg.control_dt for e in self.model.ep_info_buffer or ()]
            row = {
                "env_steps": float(self.model.num_timesteps),
                "simulated_s": float(venv.simulated_time),
                "episodes": float(venv.episodes),
                "mean_episode_s": float(np.mean(lengths)) if lengths else float("nan"),
                "wall_s": time.perf_counter() - t_start,
            }
            curve.append(row)
            if progress is not None:
                progress({**row, "total_env_steps": float(env_steps)})
            if on_rollout is not None:
                record.update(_record(self.model, row["wall_s"]))
                on_rollout(self.model, record)

    if resume is not None:
        model = PPO.load(resume["model"], env=monitored, device="cpu")
        warm = before.get("warm_start", {"kind": "none"})
    else:
        model = PPO(
            "MlpPolicy",
            monitored,
            learning_rate=settings.learning_rate,
            n_steps=settings.n_steps,
            batch_size=settings.batch_size,
            n_epochs=settings.n_epochs,
            gamma=settings.gamma,
            gae_lambda=settings.gae_lambda,
            clip_range=settings.clip_range,
            ent_coef=settings.ent_coef,
            # A gated pair's advantages are normalised by its mask callback, over the actor's
            # own steps only (hopper.rl.gated).
            normalize_advantage=inner is None,
            policy_kwargs={
                "net_arch": {"pi": list(settings.net_arch), "vf": list(settings.net_arch)},
                "log_std_init": settings.log_std_init,
            },
            seed=settings.seed,
            device="cpu",
            verbose=0,
        )
        warm = _warm_start(model, settings, cfg, spec)

    def _record(model: Any, wall: float) -> dict[str, Any]:
        return {
            "algorithm": "PPO (stable-baselines3)",
            "settings": settings.to_dict(),
            "budget_sim_seconds": settings.sim_seconds,
            "simulated_seconds": float(venv.simulated_time),
            "env_steps": int(model.num_timesteps),
            "episodes": int(venv.episodes),
            "wall_s": wall,
            "seed": settings.seed,
            "n_envs": settings.n_envs,
            "env": cfg.to_dict(),
            "observation_scaling": {
                "input_shift": list(spec.input_shift),
                "input_scale": list(spec.input_scale),
                "source": "model.md §6",
            },
            "reward_scale": 1.0 / cfg.control_dt,
            "ppo": {
                "gamma": settings.gamma,
                "gae_lambda": settings.gae_lambda,
                "n_steps": settings.n_steps,
                "batch_size": settings.batch_size,
                "n_epochs": settings.n_epochs,
                "learning_rate": settings.learning_rate,
                "ent_coef": settings.ent_coef,
                "clip_range": settings.clip_range,
                "log_std_init": settings.log_std_init,
                "net_arch": list(settings.net_arch),
                "torch_threads": settings.torch_threads,
            },
            "warm_start": warm,
            **(
                {("reflex" if settings.reflex else "gated"): inner.to_dict()}
                if inner is not None
                else {}
            ),
            "resumed": resume is not None or bool(before.get("resumed")),
            "curve": curve,
            "versions": _versions(),
            "provenance": provenance(),
        }

    remaining = max(0, env_steps - int(model.num_timesteps))
    if remaining:
        from stable_baselines3.common.callbacks import CallbackList
        from stable_baselines3.common.logger import Logger

        callback = CallbackList([mask_callback(acting), Curve()]) if inner is not None else Curve()
        # A logger of our own that writes nowhere: stable-baselines3's default makes an empty
        # directory under the temporary directory (SB3-<date>) at every learn().
        model.set_logger(Logger(folder=None, output_formats=[]))
        model.learn(
            total_timesteps=remaining, callback=callback, reset_num_timesteps=resume is None
        )
    record = _record(model, time.perf_counter() - t_start)
    return model, record


def _warm_start(model: Any, settings: PPOSettings, cfg: Any, spec: Any) -> dict[str, Any]:
    """Set the actor before PPO runs (``settings.warm_start``); returns what was done."""
    import numpy as np

    from hopper.gym.env import observe
    from hopper.gym.vector import scale_observations
    from hopper.rl.warm_start import copy_actor, fit_actor, raibert_demonstrations

    if not settings.warm_start:
        return {"kind": "none"}
    if settings.warm_start == "raibert":
        # Its own stream, derived from the training seed: demonstrations never come from the
        # evaluation set and do not shift PPO's own random numbers.
        rng = np.random.default_rng([settings.seed, 515])
        states, actions = raibert_demonstrations(
            settings.bc_starts, rng, model=cfg.resolved_model, control_dt=cfg.control_dt,
            sim_dt=cfg.sim_dt, horizon=cfg.horizon, u_ranges=(cfg.u0_range, cfg.u1_range),
        )  # fmt: skip
        obs = scale_observations(observe(states), spec)
        rmse = fit_actor(
            model.policy, obs, actions, epochs=settings.bc_epochs, batch_size=1024,
            learning_rate=1e-3, rng=rng,
        )  # fmt: skip
        return {
            "kind": "behaviour cloning of the held Raibert controller (paper §5.1)",
            "starts": settings.bc_starts,
            "samples": int(states.shape[0]),
            "epochs": settings.bc_epochs,
            "action_rmse": rmse,
        }
    if settings.warm_start.endswith(".zip"):
        # A whole Stable-Baselines3 policy (actor, critic and action noise), e.g. the
        # ``policy.zip`` of an earlier run: fine-tuning keeps its value function, so the first
        # updates are not driven by an untrained critic.
        from stable_baselines3 import PPO

        source = Path(settings.warm_start)
        if not source.is_file():
            raise ValueError(f"warm_start={settings.warm_start!r}: no such policy file")
        donor = PPO.load(source, device="cpu")
        try:
            model.policy.load_state_dict(donor.policy.state_dict())
        except RuntimeError as exc:
            raise ValueError(
                f"warm_start={settings.warm_start!r} does not match net_arch="
                f"{list(settings.net_arch)}: {str(exc).splitlines()[0]}"
            ) from exc
        kind = "policy and value copied from a Stable-Baselines3 file"
        if settings.reset_noise:
            import torch

            with torch.no_grad():
                model.policy.log_std.fill_(settings.log_std_init)
            kind += f", action noise reset to log_std_init = {settings.log_std_init:g}"
        return {"kind": kind, "file": str(source)}
    from hopper.weights import SHIPPED_WEIGHTS, load_controller, shipped_weights_path

    path = (
        shipped_weights_path(settings.warm_start)
        if settings.warm_start in SHIPPED_WEIGHTS
        else Path(settings.warm_start)
    )
    from hopper.controllers import MlpController

    controller = load_controller(path)
    if not isinstance(controller, MlpController):
        raise ValueError(f"warm_start={settings.warm_start!r} is not an MLP weight file")
    copy_actor(model.policy, controller)
    return {"kind": "actor copied from a weight file", "file": str(path)}


def save_run(out: str | os.PathLike[str], model: Any, record: dict[str, Any]) -> dict[str, Path]:
    """Write ``policy.zip`` (the SB3 model) and ``training.json`` (the record) atomically.

    Returns ``{"policy": path, "record": path}``.
    """
    from hopper.analysis.ros import json_ready
    from hopper.io import atomic_path, write_json

    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    policy = d / POLICY_FILE
    with atomic_path(policy) as tmp:  # the temporary name keeps ".zip", so SB3 adds none
        model.save(tmp)
    rec = write_json(d / RECORD_FILE, json_ready(record))
    return {"policy": policy, "record": rec}


def load_run(path: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """Read ``(model, record)`` saved by :func:`save_run` (``path``: the directory or the zip)."""
    require_rl()
    from stable_baselines3 import PPO

    from hopper.io import read_json

    p = Path(path)
    zip_path = p / POLICY_FILE if p.is_dir() else p
    try:
        record = read_json(zip_path.parent / RECORD_FILE)
    except (OSError, ValueError) as exc:
        raise ValueError(
            f"{zip_path.parent / RECORD_FILE}: cannot read the record ({exc})"
        ) from None
    if not zip_path.is_file():
        raise ValueError(f"{zip_path}: no such policy file")
    return PPO.load(zip_path, device="cpu"), record


def export_controller(model: Any, record: dict[str, Any]) -> Any:
    """The deterministic policy as an :class:`hopper.controllers.MlpController`.

    The control period, the observation scaling and the actuator ranges come from the record,
    so the controller sees exactly what the policy saw in training (float64 in the kernel,
    float32 in torch: actions agree to about 1e-6).
    """
    from hopper.rl.export import mlp_controller_from_sb3

    env = record["env"]
    scaling = record["observation_scaling"]
    actor = mlp_controller_from_sb3(
        model,
        control_period=float(env["control_dt"]),
        input_shift=scaling["input_shift"],
        input_scale=scaling["input_scale"],
        u0_range=(float(env["u0_range"][0]), float(env["u0_range"][1])),
        u1_range=(float(env["u1_range"][0]), float(env["u1_range"][1])),
    )
    settings = PPOSettings.from_dict(record["settings"])
    if settings.reflex:
        return actor.behind_reflex()
    inner = settings.inner_controller()
    if inner is None:
        return actor
    # A gated pair: the record's inner network (checked against its hash) and the actor beyond.
    sha = record.get("gated", {}).get("inner_sha256")
    if sha is not None and sha != inner.sha256:
        raise ValueError(
            f"inner={settings.inner!r} has changed since the run (SHA-256 {inner.sha256[:12]}…, "
            f"recorded {sha[:12]}…)"
        )
    from hopper.rl.gated import pair_controller

    return pair_controller(inner, actor)
