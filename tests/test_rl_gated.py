"""PPO for the outer network of a gated pair (hopper.rl.gated)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from hopper.controllers import MlpController
from hopper.rl.gated import inner_controller, mask_callback, pair_controller
from hopper.rl.ppo import PPOSettings, export_controller, train_ppo
from hopper.weights import load_controller, shipped_weights_path

INNER = str(shipped_weights_path("learned-com"))


def test_settings_need_a_gate_and_an_inner_network_together() -> None:
    with pytest.raises(ValueError, match="needs both"):
        PPOSettings(gate=2.0)
    with pytest.raises(ValueError, match="needs both"):
        PPOSettings(inner=INNER)
    with pytest.raises(ValueError, match="gate"):
        PPOSettings(gate=math.pi, inner=INNER)
    with pytest.raises(ValueError, match="no such weight file"):
        PPOSettings(gate=2.0, inner="missing.npz").inner_controller()
    with pytest.raises(ValueError, match="net_arch"):
        PPOSettings(gate=2.0, inner=INNER, net_arch=(32,)).inner_controller()
    # Left out of the record at their defaults: older records and their hashes stay the same.
    assert not {"gate", "inner", "reset_noise"} & set(PPOSettings().to_dict())
    assert PPOSettings(gate=2.0, inner=INNER).to_dict()["gate"] == 2.0


def test_the_mask_zeroes_the_inner_steps_and_normalises_the_others() -> None:
    rng = np.random.default_rng(0)
    adv = rng.normal(3.0, 2.0, size=(6, 4)).astype(np.float32)
    masks = rng.random((6, 4)) < 0.4
    venv = SimpleNamespace(inner_mask=None)
    cb = mask_callback(venv)
    cb.model = SimpleNamespace(rollout_buffer=SimpleNamespace(advantages=adv))
    cb._on_rollout_start()
    for m in masks:
        venv.inner_mask = m
        cb._on_step()
    before = adv.copy()
    cb._on_rollout_end()
    assert np.all(adv[masks] == 0.0)
    own = adv[~masks]
    np.testing.assert_allclose(own.mean(), 0.0, atol=1e-6)
    np.testing.assert_allclose(own.std(), 1.0, atol=1e-5)
    np.testing.assert_allclose(
        own, (before[~masks] - before[~masks].mean()) / before[~masks].std(), rtol=1e-5
    )


def test_a_gated_run_exports_the_pair_with_the_inner_network_unchanged() -> None:
    s = PPOSettings.smoke(gate=2.0, inner=INNER, hard_starts=1.0, hard_start_angle=2.2,
                          horizon=1.0)  # fmt: skip
    model, record = train_ppo(s)
    assert record["gated"]["gate"] == 2.0 and record["gated"]["inner"] == INNER
    pair = export_controller(model, record)
    assert isinstance(pair, MlpController) and pair.spec.gate == 2.0
    inner, outer = pair.spec.networks(pair.weights[0])
    np.testing.assert_array_equal(inner, load_controller(INNER).weights[0])
    # The outer network is the trained actor, exported as for an ungated run.
    plain = export_controller(model, {**record, "settings": PPOSettings.smoke().to_dict()})
    np.testing.assert_array_equal(outer, plain.weights[0])
    # A changed inner file is refused rather than paired with the wrong network.
    bad = {**record, "gated": {**record["gated"], "inner_sha256": "0" * 64}}
    with pytest.raises(ValueError, match="changed since the run"):
        export_controller(model, bad)


def test_pair_controller_refuses_a_mismatched_actor() -> None:
    inner = inner_controller(INNER, 2.0, (64, 64))
    other = MlpController(np.zeros(inner.controller.spec.n_params), spec=inner.controller.spec)
    assert pair_controller(inner, other).spec.gated
    from dataclasses import replace

    shifted = replace(inner.controller.spec, u1_range=(-0.4, 0.4))
    with pytest.raises(ValueError, match="differ"):
        pair_controller(inner, MlpController(np.zeros(shifted.n_params), spec=shifted))


def test_inside_the_gate_the_environment_applies_the_inner_network() -> None:
    """Stepping the wrapped batch under random actions = stepping a plain batch under the
    actions with the inner network's put in for the hoppers inside the gate."""
    from hopper.controllers import NetworkSpec
    from hopper.gym import HopperEnvConfig
    from hopper.gym.vector import make_sb3_vec_env
    from hopper.rl.gated import wrap_env

    cfg = HopperEnvConfig(control_dt=0.01, sim_dt=5e-4, horizon=2.0)
    inner = inner_controller(INNER, 1.0, (64, 64))
    a = make_sb3_vec_env(16, config=cfg, scale_inputs=NetworkSpec())
    b = make_sb3_vec_env(16, config=cfg, scale_inputs=NetworkSpec())
    gated = wrap_env(a, inner)
    for v in (a, b):
        v.seed(5)
        v.reset()
    rng = np.random.default_rng(1)
    seen = np.zeros(16, dtype=bool)
    for _ in range(30):
        act = rng.uniform(-1, 1, size=(16, 2))
        inside = inner.inside(b.batch.states)
        ref = act.copy()
        ref[inside] = inner.actions(b.batch.states[inside])
        gated.step_async(act)
        gated.step_wait()
        b.step_async(ref)
        b.step_wait()
        np.testing.assert_array_equal(gated.inner_mask, inside)
        np.testing.assert_array_equal(a.batch.states, b.batch.states)
        seen |= inside
    assert seen.any() and not gated.inner_mask.all()


def test_a_mirrored_pair_trains_on_reflected_observations() -> None:
    """ppo.mirror: where the observed body angle is below -gate the policy sees the reflected
    observation and its hip torque is reflected back, as the mirrored pair acts in the kernel."""
    from hopper.controllers import NetworkSpec
    from hopper.gym import HopperEnvConfig
    from hopper.gym.env import observe
    from hopper.gym.vector import make_sb3_vec_env, scale_observations
    from hopper.rl.gated import wrap_env
    from hopper.state import MIRROR_SIGNS, PHI
    from hopper.state import wrap_angles as wrap

    spec = NetworkSpec()
    cfg = HopperEnvConfig(control_dt=0.01, sim_dt=5e-4, horizon=2.0, hard_starts=1.0,
                          hard_start_angle=1.6)  # fmt: skip
    inner = inner_controller(INNER, 1.5, (64, 64), mirror=True)
    a = make_sb3_vec_env(16, config=cfg, scale_inputs=spec)
    b = make_sb3_vec_env(16, config=cfg, scale_inputs=spec)
    gated = wrap_env(a, inner, spec)
    a.seed(3)
    b.seed(3)
    obs = gated.reset()
    b.reset()
    rng = np.random.default_rng(2)
    seen = 0
    for _ in range(20):
        phi = wrap(a.batch.states[:, PHI])
        negative = phi < -inner.gate
        seen += int(negative.sum())
        expect = scale_observations(observe(a.batch.states * MIRROR_SIGNS), spec)
        np.testing.assert_allclose(obs[negative], expect[negative], rtol=1e-5, atol=1e-5)
        act = rng.uniform(-1, 1, size=(16, 2))
        ref = act.copy()
        ref[negative, 0] *= -1.0
        inside = inner.inside(b.batch.states)
        ref[inside] = inner.actions(b.batch.states[inside])
        gated.step_async(act)
        obs, _, _, _ = gated.step_wait()
        b.step_async(ref)
        b.step_wait()
        np.testing.assert_array_equal(a.batch.states, b.batch.states)
    assert seen > 0
    with pytest.raises(ValueError, match="mirror"):
        PPOSettings(mirror=True)
    with pytest.raises(ValueError, match="scaling"):
        wrap_env(a, inner)
