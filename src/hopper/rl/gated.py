"""PPO for the outer network of a gated pair (:class:`hopper.controllers.MlpSpec` ``gate``).

A fixed controller (the *inner* one, e.g. the upright-hopping ``learned``) acts while the body is
within ``gate`` of upright, ``|wrap(phi)| <= gate``; PPO learns the network that acts beyond,
for the drops near upside down that the inner one cannot recover, while the hopping it does
near upright stays exactly as it was.  One network could not learn the first without losing
the second (``docs/results/distill_recoveries/``, ``docs/results/ppo_upright_hard/``).

In training, the environment applies the inner controller's action (the NumPy reference of the
kernel's MLP) to every hopper inside the gate at the start of its control step, whatever the
policy sampled there.  Those steps still train the value function (it learns the value of the
pair), but their advantages are set to zero, so they move the policy not at all; the policy's
own steps have their advantages normalised among themselves (instead of PPO's per-minibatch
normalisation, which would give the zeroed ones a value).  The exported controller is the pair:
the inner weights, then the trained actor's, with the same gate, so the kernel runs exactly what
was trained.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.controllers import MlpController, MlpSpec, NetworkSpec
from hopper.controllers.mlp import mlp_actions_numpy, reflex_actions_numpy
from hopper.controllers.network import INPUT_MIRROR_SIGNS, INPUT_STATE_INDEX
from hopper.state import PHI, wrap_angles

__all__ = [
    "InnerController",
    "ReflexActs",
    "inner_controller",
    "mask_callback",
    "pair_controller",
    "wrap_env",
]


@dataclass(frozen=True)
class InnerController:
    """The fixed inner network of a gated pair and where it acts."""

    controller: MlpController
    gate: float
    source: str
    sha256: str
    mirror: bool = False

    def inside(self, states: np.ndarray) -> np.ndarray:
        """(n,) bool: the states (n, 12) where the inner network acts."""
        return np.abs(wrap_angles(states[:, PHI])) <= self.gate

    def actions(self, states: np.ndarray) -> np.ndarray:
        """Its actions in ``[-1, 1]`` (n, 2) at ``states`` (n, 12)."""
        return mlp_actions_numpy(states, self.controller.weights[0], self.controller.spec)

    def act(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(inside (n,), actions (k, 2))``: where it acts at ``states`` (n, 12), and its
        actions there (what :func:`wrap_env` applies at each control step)."""
        inside = self.inside(states)
        return inside, self.actions(states[inside]) if inside.any() else np.zeros((0, 2))

    def to_dict(self) -> dict[str, Any]:
        d = {"gate": self.gate, "inner": self.source, "inner_sha256": self.sha256}
        return {**d, "mirror": True} if self.mirror else d


@dataclass(frozen=True)
class ReflexActs:
    """The righting reflex as the fixed part of the controller in training
    (:attr:`hopper.rl.ppo.PPOSettings.reflex`): where it is engaged (a drop's first flight,
    beyond its engage angle) the environment applies its action, and those steps are masked
    out of the policy gradient as the inner network's are in a gated pair; everywhere else the
    policy acts.  ``spec`` is any :class:`MlpSpec` with the reflex and the environment's
    actuator ranges (the reflex's torque is scaled by them)."""

    spec: MlpSpec
    gate: float = 0.0
    mirror: bool = False

    def act(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(engaged (n,), actions (k, 2))``: where the reflex acts at ``states`` (n, 12), and
        its actions in ``[-1, 1]`` there (one pass over the states)."""
        engaged, actions = reflex_actions_numpy(states, self.spec)
        return engaged, actions[engaged]

    def to_dict(self) -> dict[str, Any]:
        assert self.spec.reflex is not None
        return self.spec.reflex.to_dict()


def inner_controller(
    source: str, gate: float, net_arch: tuple[int, ...], mirror: bool = False
) -> InnerController:
    """The inner network ``source`` (a weight file or a shipped name) for a pair gated at ``gate``
    (with ``mirror``, the outer network is mirrored: :class:`hopper.controllers.MlpSpec`).

    ``ValueError`` naming ``inner`` if it is not one MLP with the hidden sizes ``net_arch``.
    """
    from hopper.io import file_sha256
    from hopper.weights import SHIPPED_WEIGHTS, load_controller, shipped_weights_path

    path = shipped_weights_path(source) if source in SHIPPED_WEIGHTS else Path(source)
    if not path.is_file():
        raise ValueError(f"inner={source!r}: no such weight file (or shipped controller name)")
    controller = load_controller(path)
    if not isinstance(controller, MlpController) or controller.spec.gated:
        raise ValueError(f"inner={source!r} is not a weight file of one MLP")
    if controller.spec.hidden != tuple(net_arch):
        raise ValueError(
            f"inner={source!r} has hidden layers {list(controller.spec.hidden)}; the pair needs "
            f"net_arch={list(net_arch)}"
        )
    return InnerController(controller, float(gate), source, file_sha256(path), bool(mirror))


def pair_controller(inner: InnerController, outer: MlpController) -> MlpController:
    """The gated pair: ``inner`` within the gate, ``outer`` (the trained actor) beyond."""
    if outer.spec.single() != inner.controller.spec:
        raise ValueError(
            f"the trained actor ({outer.spec.to_dict()}) and inner={inner.source!r} "
            f"({inner.controller.spec.to_dict()}) differ in shape, scaling or ranges"
        )
    spec = dataclasses.replace(inner.controller.spec, gate=inner.gate, mirror=inner.mirror)
    return MlpController(np.concatenate([inner.controller.weights[0], outer.weights[0]]), spec=spec)


def mask_callback(venv: Any) -> Any:
    """An SB3 callback that zeroes the advantages of the steps ``venv`` gave to the inner
    network and normalises the others (module docstring); ``venv`` is a :func:`wrap_env`."""
    from stable_baselines3.common.callbacks import BaseCallback

    class MaskInner(BaseCallback):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__()
            self._masks: list[np.ndarray] = []

        def _on_rollout_start(self) -> None:
            self._masks = []

        def _on_step(self) -> bool:
            self._masks.append(venv.inner_mask.copy())
            return True

        def _on_rollout_end(self) -> None:
            adv = self.model.rollout_buffer.advantages  # type: ignore[attr-defined]
            inner = np.asarray(self._masks).reshape(adv.shape)
            own = ~inner
            if own.any():
                adv[own] = (adv[own] - adv[own].mean()) / (adv[own].std() + 1e-8)
            adv[inner] = 0.0

    return MaskInner()


def wrap_env(
    venv: Any, inner: InnerController | ReflexActs, scale: NetworkSpec | None = None
) -> Any:
    """``venv`` (a :func:`hopper.gym.vector.make_sb3_vec_env`) with the inner network acting
    inside the gate; ``.inner_mask`` (n_envs,) tells which hoppers it drove in the last step.

    With ``inner.mirror`` the policy sees the reflected observation of every hopper whose
    observed body angle is below ``-gate`` (and of such a terminal observation), and its hip
    torque is reflected back before it is applied, exactly as the mirrored pair acts in the
    kernel; ``scale`` is the observations' scaling (``venv``'s ``scale_inputs``).
    """
    from stable_baselines3.common.vec_env import VecEnvWrapper

    if inner.mirror and scale is None:
        raise ValueError("a mirrored pair needs the observations' scaling (scale=)")
    shift = np.asarray(scale.input_shift) if scale is not None else np.zeros(9)
    width = np.asarray(scale.input_scale) if scale is not None else np.ones(9)
    signs = INPUT_MIRROR_SIGNS
    phi_col = INPUT_STATE_INDEX.index(PHI)

    def negative(obs: np.ndarray) -> np.ndarray:
        return obs[..., phi_col] * width[phi_col] + shift[phi_col] < -inner.gate

    def reflect(obs: np.ndarray) -> np.ndarray:
        return ((signs * (obs * width + shift) - shift) / width).astype(obs.dtype)

    class InnerActs(VecEnvWrapper):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(venv)
            self.inner_mask = np.zeros(venv.num_envs, dtype=np.bool_)
            self._reflected = np.zeros(venv.num_envs, dtype=np.bool_)

        def _seen(self, obs: np.ndarray) -> np.ndarray:
            if not inner.mirror:
                return obs
            self._reflected = negative(obs)
            out = obs.copy()
            out[self._reflected] = reflect(obs[self._reflected])
            return out

        def step_async(self, actions: np.ndarray) -> None:
            inside, fixed = inner.act(venv.batch.states)
            a = np.array(actions, dtype=np.float64).reshape(venv.num_envs, 2)
            a[self._reflected & ~inside, 0] *= -1.0
            if inside.any():
                a[inside] = fixed
            self.inner_mask = inside
            venv.step_async(a)

        def step_wait(self) -> Any:
            obs, rewards, dones, infos = venv.step_wait()
            if inner.mirror:
                for info in infos:
                    final = info.get("terminal_observation")
                    if final is not None and negative(final):
                        info["terminal_observation"] = reflect(final)
            return self._seen(obs), rewards, dones, infos

        def reset(self) -> Any:
            return self._seen(venv.reset())

        @property
        def simulated_time(self) -> float:
            return float(venv.simulated_time)

    return InnerActs()
