"""Batched hopper environments: ``B`` hoppers advanced by one simulator call per control step.

* :class:`RaibertHopperVectorEnv` is a ``gymnasium.vector.VectorEnv``: the same spaces,
  rewards and episode rules as :class:`hopper.gym.env.RaibertHopperEnv`, for ``B`` copies at
  once, with autoreset (``NEXT_STEP``, Gymnasium's default, or ``SAME_STEP``/``DISABLED``).
  Sub-environment ``i`` reset with seed ``s + i`` produces exactly the bits of a single
  environment reset with that seed and given the same actions (the simulator integrates every
  row independently, and both draw their starts with the same code from the same generator).
* :func:`make_sb3_vec_env` adapts the same batch to Stable-Baselines3's own ``VecEnv``
  interface (its PPO does not take Gymnasium vector environments), optionally with the fixed
  input scaling of model.md §6 on the observations.
* :func:`rollout_policy` runs a deterministic policy from given starts to the horizon, each
  row until it falls, and returns the outcomes the ROS metric needs (``spec/metric.md`` §2).

Each simulator call has a fixed Python cost whatever the batch, on top of the integration per
hopper and control step: batching amortises the first (``benchmarks/bench_gym.py`` measures
both; see benchmarks/README.md, section "Gymnasium environment").
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hopper.adaptive import DEFAULT_INTEGRATOR
from hopper.controllers import NetworkSpec
from hopper.gym.env import (
    _DEFAULT_SPEC,
    OBSERVATION_HIGH,
    OBSERVATION_LOW,
    HopperBatch,
    HopperEnvConfig,
    draw_episode,
)
from hopper.gym.randomize import EpisodeWorld
from hopper.integrate import CAUSE_NAMES, RewardParams
from hopper.params import ModelParams
from hopper.state import N_STATE

__all__ = ["RaibertHopperVectorEnv", "make_sb3_vec_env", "rollout_policy"]

_CAUSE_NAMES = np.array(CAUSE_NAMES)


class _RowStarts:
    """One random generator per row, seeded as a single environment's ``reset(seed=...)``."""

    def __init__(self, n: int) -> None:
        self.rngs: list[np.random.Generator | None] = [None] * n

    def seed(self, seeds: Sequence[int | None]) -> None:
        for i, s in enumerate(seeds):
            if s is not None:
                self.rngs[i] = seeding.np_random(int(s))[0]

    def draw(
        self, i: int, options: Mapping[str, Any] | None, config: HopperEnvConfig, model: ModelParams
    ) -> tuple[np.ndarray, float, float, EpisodeWorld | None]:
        rng = self.rngs[i]
        if rng is None:
            rng = self.rngs[i] = seeding.np_random()[0]
        return draw_episode(config, options, rng, model)


def _seed_list(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    if isinstance(seed, int | np.integer):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed has {len(seeds)} entries; expected one per environment ({n})")
    return seeds


def _row_options(options: Mapping[str, Any] | None, n: int) -> list[dict[str, Any]]:
    """Split batched start options (entries of length ``n``, or scalars) into per-row dicts."""
    if not options:
        return [{} for _ in range(n)]
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in options.items():
        a = np.asarray(value, dtype=np.float64)
        if key == "state":
            a = np.broadcast_to(a, (n, N_STATE)) if a.ndim == 1 else a
            if a.shape != (n, N_STATE):
                raise ValueError(f"reset option state has shape {a.shape}; expected ({n}, 12)")
        else:
            a = np.broadcast_to(a, (n,))
        for i in range(n):
            out[i][key] = a[i]
    return out


class RaibertHopperVectorEnv(VectorEnv):  # type: ignore[misc]
    """``num_envs`` hoppers stepped together (a ``gymnasium.vector.VectorEnv``).

    Parameters
    ----------
    num_envs : number of hoppers ``B``.
    control_dt, sim_dt, horizon, preset, model, reward, u0_range, u1_range, terminate_on,
    upright_bonus, integrator, config : as for :class:`hopper.gym.env.RaibertHopperEnv`.
    autoreset_mode : ``AutoresetMode.NEXT_STEP`` (default: a finished sub-environment is
        reset by the following ``step``, whose action for it is ignored),
        ``AutoresetMode.SAME_STEP`` (reset within the step that ends the episode; the final
        observation and info are in ``info["final_obs"]``, ``info["final_info"]``) or
        ``AutoresetMode.DISABLED`` (reset with ``reset(options={"reset_mask": mask})``).
    threads : simulator threads (1: serial; 0: all cores; results are identical).

    Notes
    -----
    ``reset(seed=s)`` seeds sub-environment ``i`` with ``s + i`` (as Gymnasium's
    ``SyncVectorEnv`` does); a list gives one seed per sub-environment.  ``options`` may hold
    ``body_angle`` and ``hip_angle`` (scalars or ``(B,)``), or ``state`` (``(B, 12)``), and
    ``reset_mask`` (``(B,)`` bool) to reset only some sub-environments (start options are
    then per reset row, or ``(B,)`` of which the masked entries are used).  ``info`` holds arrays
    ``t``, ``t_fall`` (``inf`` until a fall) and ``cause`` (names), each with its ``_`` mask.
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        config: HopperEnvConfig | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        threads: int = 1,
        render_mode: str | None = None,
        control_dt: float = 1e-3,
        sim_dt: float = 1e-4,
        horizon: float = 5.0,
        preset: str = "tedrake",
        model: ModelParams | None = None,
        reward: RewardParams | None = None,
        u0_range: tuple[float, float] = _DEFAULT_SPEC.u0_range,
        u1_range: tuple[float, float] = _DEFAULT_SPEC.u1_range,
        terminate_on: str = "com",
        upright_bonus: float = 0.0,
        integrator: str = DEFAULT_INTEGRATOR,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r} is not supported; allowed: None")
        if config is None:
            config = HopperEnvConfig.from_options(
                control_dt=control_dt, sim_dt=sim_dt, horizon=horizon, preset=preset,
                model=model, reward=reward, u0_range=u0_range, u1_range=u1_range,
                terminate_on=terminate_on, upright_bonus=upright_bonus, integrator=integrator,
            )  # fmt: skip
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode={autoreset_mode!r} is not known; allowed "
                f"{[m.value for m in AutoresetMode]}"
            ) from None
        self.config = config
        self.num_envs = int(num_envs)
        self._batch = HopperBatch(config, self.num_envs, threads=threads)
        self._starts = _RowStarts(self.num_envs)
        self._autoreset = mode
        self._needs_reset = np.zeros(self.num_envs, dtype=np.bool_)
        self.render_mode = None
        self.metadata = {"render_modes": [], "autoreset_mode": mode}
        self.single_observation_space = spaces.Box(
            OBSERVATION_LOW, OBSERVATION_HIGH, dtype=np.float64
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    @property
    def batch(self) -> HopperBatch:
        """The underlying batch (states, step counters, outcomes)."""
        return self._batch

    def _reset_rows(
        self, rows: np.ndarray, options: list[dict[str, Any]]
    ) -> tuple[np.ndarray, np.ndarray]:
        X = np.empty((rows.size, N_STATE))
        angles = np.empty((rows.size, 2))
        worlds: list[EpisodeWorld | None] = []
        for j, i in enumerate(rows):
            X[j], angles[j, 0], angles[j, 1], ew = self._starts.draw(
                int(i), options[j], self.config, self._batch.model
            )
            worlds.append(ew)
        self._batch.set_starts(rows, X, worlds)
        self._needs_reset[rows] = False
        return X, angles

    def _info(self) -> dict[str, Any]:
        b = self._batch
        ones = np.ones(self.num_envs, dtype=np.bool_)
        return {
            "t": b.steps * self.config.control_dt,
            "_t": ones,
            "t_fall": b.t_fall.copy(),
            "_t_fall": ones.copy(),
            "cause": _CAUSE_NAMES[b.cause],
            "_cause": ones.copy(),
        }

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-environment (or those of ``options["reset_mask"]``)."""
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        if mask is None:
            rows = np.arange(self.num_envs)
        else:
            m = np.asarray(mask)
            if m.dtype != np.bool_ or m.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must be a ({self.num_envs},) bool array")
            rows = np.flatnonzero(m)
        seeds = _seed_list(seed, self.num_envs)
        if seed is not None:
            # VectorEnv's own generator, for users that draw from env.np_random.
            first = seeds[0]
            self._np_random, self._np_random_seed = seeding.np_random(first)
        # Only the rows being reset take their seed.
        in_reset = np.zeros(self.num_envs, dtype=np.bool_)
        in_reset[rows] = True
        self._starts.seed([s if in_reset[i] else None for i, s in enumerate(seeds)])
        if mask is not None:
            # Per-environment option arrays may be given for all B environments: keep the rows
            # being reset.
            for key, value in opts.items():
                a = np.asarray(value)
                if a.ndim >= 1 and a.shape[0] == self.num_envs and rows.size != self.num_envs:
                    opts[key] = a[rows]
        _, angles = self._reset_rows(rows, _row_options(opts, rows.size))
        info = self._info()
        body = np.full(self.num_envs, np.nan)
        hip = np.full(self.num_envs, np.nan)
        body[rows] = angles[:, 0]
        hip[rows] = angles[:, 1]
        reset_mask = np.zeros(self.num_envs, dtype=np.bool_)
        reset_mask[rows] = True
        info.update(body_angle=body, _body_angle=reset_mask, hip_angle=hip, _hip_angle=reset_mask)
        return self._batch.observe(), info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control step of every sub-environment under ``actions`` (B, 2)."""
        a = np.asarray(actions)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions has shape {a.shape}; expected ({self.num_envs}, 2)")
        B = self.num_envs
        reward = np.zeros(B)
        terminated = np.zeros(B, dtype=np.bool_)
        truncated = np.zeros(B, dtype=np.bool_)
        if self._autoreset is AutoresetMode.NEXT_STEP and np.any(self._needs_reset):
            resetting = self._needs_reset.copy()
            active = np.flatnonzero(~resetting)
            if active.size:
                r, te, tr = self._batch.step(a[active], active)
                reward[active], terminated[active], truncated[active] = r, te, tr
            reset_rows = np.flatnonzero(resetting)
            self._reset_rows(reset_rows, [{} for _ in reset_rows])
        else:
            if self._autoreset is AutoresetMode.DISABLED and np.any(self._batch.done):
                raise RuntimeError(
                    "step() with finished sub-environments "
                    f"{np.flatnonzero(self._batch.done).tolist()}; with autoreset disabled, "
                    "reset them with reset(options={'reset_mask': mask})"
                )
            reward[:], terminated[:], truncated[:] = self._batch.step(a)
        done = terminated | truncated
        info = self._info()
        if self._autoreset is AutoresetMode.SAME_STEP and np.any(done):
            rows = np.flatnonzero(done)
            final_obs = np.full(B, None, dtype=object)
            obs_done = self._batch.observe(rows)
            for j, i in enumerate(rows):
                final_obs[i] = obs_done[j]
            info["final_obs"] = final_obs
            info["_final_obs"] = done.copy()
            final_info: dict[str, Any] = {}
            for k in ("t", "t_fall", "cause"):
                final_info[k] = info[k].copy()
                final_info["_" + k] = done.copy()
            info["final_info"] = final_info
            info["_final_info"] = done.copy()
            self._reset_rows(rows, [{} for _ in rows])
            # The reset rows now show their new episode (time 0, no fall).
            fresh = self._info()
            for k in ("t", "t_fall", "cause"):
                info[k] = fresh[k]
        elif self._autoreset is AutoresetMode.NEXT_STEP:
            self._needs_reset = done
        return self._batch.observe(), reward, terminated, truncated, info


def rollout_policy(
    policy: Callable[[np.ndarray], np.ndarray],
    starts: np.ndarray,
    *,
    config: HopperEnvConfig | None = None,
    batch_size: int | None = None,
    threads: int = 1,
    progress: Callable[[int], object] | None = None,
) -> dict[str, np.ndarray]:
    """Run a deterministic policy from each start until it falls or reaches the horizon.

    Parameters
    ----------
    policy : maps observations ``(k, 9)`` float64 to actions ``(k, 2)`` in ``[-1, 1]``.
    starts : (n, 12) initial states.
    config : the environment's configuration (default :class:`HopperEnvConfig`).
    batch_size : hoppers simulated together (default: all ``n``).
    threads : simulator threads.
    progress : called with the number of starts finished after each batch.

    Returns
    -------
    dict with ``t_fall`` (n,) [s] (the horizon for starts that did not fall, as
    :func:`hopper.integrate.simulate` reports it), ``fell`` (n,) bool, ``cause`` (n,) int8,
    ``reward_shaped`` (n,) [s], ``min_body_height`` (n,) [m], ``t_clear`` (n,) [s] (first
    ``clear`` violation, ``inf`` if none) and ``upright`` (n,) bool (the ``upright`` criterion
    at the end of the episode).
    """
    cfg = config if config is not None else HopperEnvConfig()
    X = np.ascontiguousarray(np.asarray(starts, dtype=np.float64))
    if X.ndim != 2 or X.shape[1] != N_STATE:
        raise ValueError(f"starts has shape {X.shape}; expected (n, {N_STATE})")
    n = X.shape[0]
    size = n if batch_size is None else int(batch_size)
    if size < 1:
        raise ValueError(f"batch_size={batch_size!r} must be a positive integer")
    out = {
        "t_fall": np.empty(n),
        "fell": np.empty(n, dtype=np.bool_),
        "cause": np.empty(n, dtype=np.int8),
        "reward_shaped": np.zeros(n),
        "min_body_height": np.empty(n),
        "t_clear": np.empty(n),
        "upright": np.empty(n, dtype=np.bool_),
    }
    horizon = cfg.max_steps * cfg.control_dt
    for lo in range(0, n, size):
        hi = min(n, lo + size)
        batch = HopperBatch(cfg, hi - lo, threads=threads)
        batch.set_starts(None, X[lo:hi])
        shaped = np.zeros(hi - lo)
        while not np.all(batch.done):
            rows = np.flatnonzero(~batch.done)
            actions = np.asarray(policy(batch.observe(rows)), dtype=np.float64)
            if actions.shape != (rows.size, 2):
                raise ValueError(
                    f"policy returned actions of shape {actions.shape}; expected ({rows.size}, 2)"
                )
            r, _, _ = batch.step(actions, rows)
            shaped[rows] += r
        fell = np.isfinite(batch.t_fall)
        out["t_fall"][lo:hi] = np.where(fell, batch.t_fall, horizon)
        out["fell"][lo:hi] = fell
        out["cause"][lo:hi] = batch.cause
        out["reward_shaped"][lo:hi] = shaped
        out["min_body_height"][lo:hi] = batch.min_body_height
        out["t_clear"][lo:hi] = batch.t_clear
        out["upright"][lo:hi] = batch.upright() & ~fell
        if progress is not None:
            progress(hi - lo)
    return out


# --- Stable-Baselines3 --------------------------------------------------------------------


def scaled_observation_space(spec: NetworkSpec) -> spaces.Box:
    """Box of observations scaled as the network's inputs (model.md §6)."""
    shift = np.asarray(spec.input_shift)
    scale = np.asarray(spec.input_scale)
    lo = (OBSERVATION_LOW - shift) / scale
    hi = (OBSERVATION_HIGH - shift) / scale
    return spaces.Box(np.minimum(lo, hi), np.maximum(lo, hi), dtype=np.float64)


def scale_observations(obs: np.ndarray, spec: NetworkSpec) -> np.ndarray:
    """``(obs - input_shift) / input_scale``: the fixed input scaling of model.md §6."""
    return (np.asarray(obs, dtype=np.float64) - np.asarray(spec.input_shift)) / np.asarray(
        spec.input_scale
    )


@functools.cache
def _sb3_vec_env_class() -> type:
    from stable_baselines3.common.vec_env import VecEnv

    class HopperSB3VecEnv(VecEnv):  # type: ignore[misc]
        """Stable-Baselines3 ``VecEnv`` over :class:`HopperBatch` (same-step autoreset).

        Finished rows are reset at once; their last observation is in
        ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` tells a horizon
        from a fall, so PPO bootstraps the value of truncated episodes only.
        """

        def __init__(
            self,
            num_envs: int,
            config: HopperEnvConfig,
            *,
            scale: NetworkSpec | None,
            reward_scale: float,
            threads: int,
        ) -> None:
            self.render_mode = None
            self.config = config
            self.batch = HopperBatch(config, num_envs, threads=threads)
            self._starts = _RowStarts(num_envs)
            self._scale = scale
            self._reward_scale = float(reward_scale)
            self._actions: np.ndarray | None = None
            self.episodes = 0
            obs_space = (
                scaled_observation_space(scale)
                if scale is not None
                else spaces.Box(OBSERVATION_LOW, OBSERVATION_HIGH, dtype=np.float64)
            )
            act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
            super().__init__(num_envs, obs_space, act_space)

        @property
        def simulated_time(self) -> float:
            """Simulated time of every step taken so far [s]."""
            return self.batch.simulated_time

        def _obs(self, rows: np.ndarray | None = None) -> np.ndarray:
            o = self.batch.observe(rows)
            return scale_observations(o, self._scale) if self._scale is not None else o

        def _reset_rows(self, rows: np.ndarray) -> None:
            X = np.empty((rows.size, N_STATE))
            worlds: list[EpisodeWorld | None] = []
            for j, i in enumerate(rows):
                X[j], _, _, ew = self._starts.draw(
                    int(i), self._options[int(i)] or None, self.config, self.batch.model
                )
                worlds.append(ew)
            self.batch.set_starts(rows, X, worlds)

        def reset(self) -> np.ndarray:
            self._starts.seed(self._seeds)
            self._reset_rows(np.arange(self.num_envs))
            self._reset_seeds()
            self._reset_options()
            return self._obs()

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions)

        def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
            assert self._actions is not None, "step_async() must come first"
            r, fell, truncated = self.batch.step(self._actions.reshape(self.num_envs, 2))
            self._actions = None
            done = fell | truncated
            infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
            rows = np.flatnonzero(done)
            if rows.size:
                final = self._obs(rows)
                up = self.batch.upright(rows)
                for j, i in enumerate(rows):
                    infos[i] = {
                        "terminal_observation": final[j],
                        "TimeLimit.truncated": bool(truncated[i]),
                        "t_fall": float(self.batch.t_fall[i]),
                        "upright": bool(up[j]),
                    }
                self.episodes += rows.size
                self._reset_rows(rows)
            return self._obs(), (r * self._reward_scale).astype(np.float32), done, infos

        def close(self) -> None:
            pass

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            return [getattr(self, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            setattr(self, attr_name, value)

        def env_method(
            self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
        ) -> list[Any]:
            raise NotImplementedError(f"env_method({method_name!r}): the batch has no sub-envs")

        def env_is_wrapped(
            self, wrapper_class: type[gym.Wrapper], indices: Any = None
        ) -> list[bool]:
            return [False for _ in self._get_indices(indices)]

    return HopperSB3VecEnv


def make_sb3_vec_env(
    num_envs: int,
    *,
    config: HopperEnvConfig | None = None,
    scale_inputs: NetworkSpec | None = None,
    reward_scale: float = 1.0,
    threads: int = 1,
) -> Any:
    """A Stable-Baselines3 ``VecEnv`` of ``num_envs`` hoppers (needs ``stable_baselines3``).

    Parameters
    ----------
    num_envs : hoppers stepped together.
    config : environment configuration (default :class:`HopperEnvConfig`).
    scale_inputs : if given, observations are scaled with its ``input_shift``/``input_scale``
        (model.md §6), a fixed normalisation, so a saved policy needs no running statistics.
    reward_scale : factor on the rewards seen by the learner (e.g. ``1 / control_dt`` turns
        the per-step reward into the mean integrand over the step).
    threads : simulator threads.

    Seed it with ``venv.seed(s)`` (sub-environment ``i`` gets ``s + i``) before ``reset()``.
    """
    if not (math.isfinite(reward_scale) and reward_scale > 0):
        raise ValueError(f"reward_scale={reward_scale!r} must be a positive number")
    cfg = config if config is not None else HopperEnvConfig()
    return _sb3_vec_env_class()(
        int(num_envs), cfg, scale=scale_inputs, reward_scale=reward_scale, threads=threads
    )
