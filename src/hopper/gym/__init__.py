"""Gymnasium environments for the hopper (optional extra ``hopper[gym]``).

``import hopper.gym`` registers

* ``hopper/RaibertHopper-v0``: :class:`~hopper.gym.env.RaibertHopperEnv`, one hopper; with
  ``gymnasium.make_vec(ENV_ID, num_envs=B, vectorization_mode="vector_entry_point")`` it builds
  :class:`~hopper.gym.vector.RaibertHopperVectorEnv`, ``B`` hoppers stepped by one simulator
  call.

The rest of the package never imports this module, so ``import hopper`` does not need
Gymnasium.  Example::

    import gymnasium as gym
    import hopper.gym

    env = gym.make("hopper/RaibertHopper-v0", control_dt=1e-3)
    obs, info = env.reset(seed=0, options={"body_angle": 0.3, "hip_angle": -0.6})
"""

from __future__ import annotations

import gymnasium

from hopper.gym.env import HopperBatch, HopperEnvConfig, RaibertHopperEnv, observe
from hopper.gym.vector import RaibertHopperVectorEnv, rollout_policy

__all__ = [
    "ENV_ID",
    "HopperBatch",
    "HopperEnvConfig",
    "RaibertHopperEnv",
    "RaibertHopperVectorEnv",
    "observe",
    "register",
    "rollout_policy",
]

#: Identifier of the environment in Gymnasium's registry.
ENV_ID = "hopper/RaibertHopper-v0"


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (done on import; repeating it is harmless)."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="hopper.gym.env:RaibertHopperEnv",
        vector_entry_point="hopper.gym.vector:RaibertHopperVectorEnv",
        # The environment truncates at its own horizon (a configurable number of seconds), so
        # no TimeLimit wrapper is added.
        max_episode_steps=None,
        disable_env_checker=False,
    )


register()
