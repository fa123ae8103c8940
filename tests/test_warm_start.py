"""Warm starts of PPO's actor (hopper.rl.warm_start): Raibert's demonstrations, cloning, copying."""

from __future__ import annotations

import numpy as np
import pytest

import reference_model as ref

pytest.importorskip("stable_baselines3")

from hopper.controllers import NetworkSpec
from hopper.gym.env import observe
from hopper.gym.vector import make_sb3_vec_env, scale_observations
from hopper.params import ModelParams
from hopper.rl.export import mlp_controller_from_sb3
from hopper.rl.warm_start import copy_actor, fit_actor, raibert_demonstrations
from hopper.weights import load_controller, shipped_weights_path

SPEC = NetworkSpec()
RANGES = (SPEC.u0_range, SPEC.u1_range)


def _demos(n: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    return raibert_demonstrations(
        n, np.random.default_rng(seed), model=ModelParams(), control_dt=0.01, sim_dt=5e-4,
        horizon=2.0, u_ranges=RANGES,
    )  # fmt: skip


def test_demonstrations_are_raiberts_actions_at_the_recorded_states() -> None:
    states, actions = _demos()
    assert states.ndim == 2 and states.shape[1] == 12 and actions.shape == (states.shape[0], 2)
    assert np.all(np.isfinite(states)) and np.all(np.abs(actions) <= 1.0)
    # Independently: model.md §5 transcribed in tests/reference_model.py, mapped onto [-1, 1].
    lo = np.array([RANGES[0][0], RANGES[1][0]])
    hi = np.array([RANGES[0][1], RANGES[1][1]])
    gains = ref.ReferenceGains()
    for i in np.linspace(0, states.shape[0] - 1, 50).astype(int):
        u = np.array(ref.raibert_controls(states[i], ModelParams(), gains))
        want = np.clip((u - 0.5 * (lo + hi)) / (0.5 * (hi - lo)), -1.0, 1.0)
        np.testing.assert_allclose(actions[i], want, atol=1e-9)
    # Every sample lies before its run's fall: the whole-robot COM is above the ground.
    p = ModelParams()
    for x in states[:: max(1, len(states) // 200)]:
        k = ref.body_kinematics(x, p)
        assert (p.m * k["p_leg"][1] + p.M * k["p_body"][1]) / (p.m + p.M) > 0.0


def _model() -> object:
    from stable_baselines3 import PPO

    venv = make_sb3_vec_env(2, scale_inputs=SPEC)
    return PPO("MlpPolicy", venv, n_steps=8, batch_size=16, seed=0, device="cpu")


def test_copy_actor_round_trips_a_weight_file() -> None:
    model = _model()
    shipped = load_controller(shipped_weights_path("learned-com"))
    copy_actor(model.policy, shipped)  # type: ignore[attr-defined]
    back = mlp_controller_from_sb3(
        model, control_period=shipped.control_period, input_shift=SPEC.input_shift,
        input_scale=SPEC.input_scale, u0_range=SPEC.u0_range, u1_range=SPEC.u1_range,
    )  # fmt: skip
    # torch holds float32: the weights come back rounded to it.
    np.testing.assert_allclose(back.weights, shipped.weights, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="not an MLP"):
        copy_actor(model.policy, load_controller(shipped_weights_path("paper-learned")))  # type: ignore[attr-defined]
    from hopper.controllers import MlpController, MlpSpec

    pair = MlpController(np.concatenate([shipped.weights[0]] * 2), spec=MlpSpec(gate=2.0))
    with pytest.raises(ValueError, match="gated pair"):
        copy_actor(model.policy, pair)  # type: ignore[attr-defined]


def test_behaviour_cloning_fits_raiberts_actions() -> None:
    import torch

    states, actions = _demos(60, seed=1)
    obs = scale_observations(observe(states), SPEC)
    model = _model()
    policy = model.policy  # type: ignore[attr-defined]

    def rmse() -> float:
        with torch.no_grad():
            o = torch.as_tensor(obs, dtype=torch.float32)
            f = policy.extract_features(o, policy.pi_features_extractor)
            a = policy.action_net(policy.mlp_extractor.forward_actor(f)).numpy()
        return float(np.sqrt(np.mean((a - actions) ** 2)))

    before = rmse()
    after = fit_actor(
        policy, obs, actions, epochs=20, batch_size=256, learning_rate=1e-3,
        rng=np.random.default_rng(0),
    )  # fmt: skip
    assert after == pytest.approx(rmse(), rel=1e-5)
    assert after < 0.5 * before
