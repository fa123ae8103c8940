"""The Gymnasium environment, its batched variant and the PPO baseline script.

References are independent of the environment code: the simulator run in one piece
(:func:`hopper.integrate.simulate`), the initial-condition formulas, numpy's generator seeded as
Gymnasium documents, and single environments for the batched one.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

from hopper.controllers import HeldControls, NetworkSpec, ZeroController  # noqa: E402
from hopper.gym import ENV_ID, HopperEnvConfig, RaibertHopperEnv, RaibertHopperVectorEnv  # noqa: E402
from hopper.gym.vector import rollout_policy  # noqa: E402
from hopper.hold import hold_step  # noqa: E402
from hopper.initial_conditions import drop_states, sample_angles  # noqa: E402
from hopper.integrate import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# The two warnings check_env gives for unbounded observation entries, which are deliberate
# (lengths and rates are not bounded before a fall; see hopper.gym.env).
_EXPECTED_WARNINGS = ("minimum value is -infinity", "maximum value is infinity")


def _run_check_env(env: gym.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return [str(w.message) for w in caught]


def _unexpected(messages: list[str]) -> list[str]:
    return [m for m in messages if not any(e in m for e in _EXPECTED_WARNINGS)]


def test_import_hopper_does_not_need_gymnasium() -> None:
    code = "import sys, hopper, hopper.integrate, hopper.cli; print('gymnasium' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "False"


def test_check_env_passes() -> None:
    assert _unexpected(_run_check_env(RaibertHopperEnv())) == []
    env = gym.make(ENV_ID, control_dt=5e-3)
    assert _unexpected(_run_check_env(env.unwrapped)) == []
    assert env.spec is not None and env.spec.id == ENV_ID


def test_spaces_are_documented_boxes() -> None:
    env = RaibertHopperEnv()
    obs_space, act_space = env.observation_space, env.action_space
    assert obs_space.shape == (9,) and obs_space.dtype == np.float64
    np.testing.assert_array_equal(obs_space.low[1:3], [-math.pi, -math.pi])
    np.testing.assert_array_equal(obs_space.high[1:3], [math.pi, math.pi])
    assert np.all(np.isinf(np.delete(obs_space.low, [1, 2])))
    assert act_space.shape == (2,) and act_space.dtype == np.float32
    np.testing.assert_array_equal(act_space.low, [-1, -1])
    np.testing.assert_array_equal(act_space.high, [1, 1])


def test_action_mapping_is_linear_onto_the_network_ranges() -> None:
    spec = NetworkSpec()
    cfg = HopperEnvConfig()
    u = cfg.controls_from_action(np.array([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [3.0, -7.0]]))
    lo = [spec.u0_range[0], spec.u1_range[0]]
    hi = [spec.u0_range[1], spec.u1_range[1]]
    np.testing.assert_allclose(u[0], lo, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u[1], hi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u[2], 0.5 * (np.array(lo) + hi), rtol=0, atol=1e-12)
    np.testing.assert_allclose(u[3], [hi[0], lo[1]], rtol=0, atol=1e-12)  # clipped
    skew = HopperEnvConfig(u0_range=(-100.0, 300.0), u1_range=(0.0, 0.5))
    a = np.array([0.25, -0.5])
    np.testing.assert_allclose(
        skew.controls_from_action(a), [-100.0 + 0.625 * 400.0, 0.25 * 0.5], rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(skew.action_from_controls(skew.controls_from_action(a)), a)
    with pytest.raises(ValueError, match="control_dt"):
        HopperEnvConfig(control_dt=1.5e-4, sim_dt=1e-4)
    with pytest.raises(ValueError, match="horizon"):
        HopperEnvConfig(control_dt=3e-3, horizon=5.0)


def _random_rollout(env: gym.Env, seed: int, steps: int) -> list[np.ndarray]:
    rng = np.random.default_rng(1234)
    obs, _ = env.reset(seed=seed)
    seen = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        seen.append(np.append(obs, r))
        if term or trunc:
            obs, _ = env.reset()
            seen.append(obs)
    return seen


def test_seeding_is_reproducible() -> None:
    env = RaibertHopperEnv(control_dt=0.01, horizon=0.5)
    a = _random_rollout(env, 7, 120)
    b = _random_rollout(RaibertHopperEnv(control_dt=0.01, horizon=0.5), 7, 120)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = _random_rollout(env, 8, 5)
    assert not np.array_equal(a[0], c[0])


def test_random_starts_follow_the_paper_distribution_with_the_seed() -> None:
    # Gymnasium seeds np_random as numpy.random.default_rng(seed) (PCG64, SeedSequence).
    env = RaibertHopperEnv()
    for seed in (0, 5, 99):
        _, info = env.reset(seed=seed)
        phi, alpha = sample_angles(1, np.random.default_rng(seed))
        assert info["body_angle"] == phi[0] and info["hip_angle"] == alpha[0]
        np.testing.assert_array_equal(env.state, drop_states(phi[0], alpha[0]))


def test_pinned_start_reproduces_drop_states() -> None:
    env = RaibertHopperEnv()
    for phi, alpha in [(0.3, -0.6), (-3.0, 1.2), (2.9, 0.0)]:
        obs, info = env.reset(seed=1, options={"body_angle": phi, "hip_angle": alpha})
        x0 = drop_states(phi, alpha)
        np.testing.assert_array_equal(env.state, x0)
        expected = x0[1:10].copy()
        expected[1:3] = np.mod(expected[1:3] + math.pi, 2 * math.pi) - math.pi
        np.testing.assert_allclose(obs, expected, rtol=0, atol=1e-12)
        assert (info["body_angle"], info["hip_angle"], info["t"]) == (phi, alpha, 0.0)
    x = drop_states(0.2, 0.1).copy()
    x[3] += 4 * math.pi  # phi far outside [-pi, pi): the observation wraps it
    obs, info = env.reset(options={"state": x})
    assert obs[2] == pytest.approx(0.2, abs=1e-12)
    with pytest.raises(ValueError, match="together"):
        env.reset(options={"body_angle": 0.1})
    with pytest.raises(ValueError, match="not known"):
        env.reset(options={"phi": 0.1})


@pytest.mark.parametrize(("control_dt", "sim_dt"), [(1e-3, 1e-4), (5e-3, 2.5e-4)])
@pytest.mark.parametrize(("phi", "alpha"), [(0.3, -0.6), (0.0, 0.0)])
def test_zero_controls_match_the_simulator(control_dt, sim_dt, phi, alpha) -> None:
    env = RaibertHopperEnv(control_dt=control_dt, sim_dt=sim_dt, integrator="rk4")
    zero = env.config.action_from_controls(np.zeros(2))
    np.testing.assert_array_equal(env.config.controls_from_action(zero), [0.0, 0.0])
    env.reset(options={"body_angle": phi, "hip_angle": alpha})
    total, steps = 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(zero.astype(np.float32))
        total += r
        steps += 1
        if term or trunc:
            break
    ref = simulate(drop_states(phi, alpha), ZeroController(), dt=sim_dt, horizon=5.0)
    assert term == bool(ref.fell) and trunc == (not ref.fell)
    assert abs(total - ref.reward_shaped) <= 1e-9
    if ref.fell:
        assert info["cause"] == "com_below_ground"
        assert abs(info["t_fall"] - ref.t_fall) <= 1e-9
        assert info["t"] - control_dt < info["t_fall"] <= info["t"]
    else:
        assert info["t_fall"] == math.inf and info["t"] == pytest.approx(5.0)
        assert steps == round(5.0 / control_dt)
        np.testing.assert_array_equal(env.state, ref.final_state)


def test_held_actions_give_the_simulator_bits() -> None:
    # A constant action over many control steps is the same ODE as HeldControls over the
    # whole stretch: the same RK4 steps, so the same bits.
    env = RaibertHopperEnv(control_dt=2e-3, integrator="rk4")
    action = np.array([0.1, -0.4], dtype=np.float32)
    u = env.config.controls_from_action(action)
    env.reset(options={"body_angle": 0.05, "hip_angle": 0.02})
    for _ in range(150):
        env.step(action)
    ref = simulate(drop_states(0.05, 0.02)[None], HeldControls(u[None]), horizon=0.3,
                   weight_index=np.array([0]))  # fmt: skip
    assert not ref.fell[0]
    np.testing.assert_array_equal(env.state, ref.final_state[0])


def test_episode_ends_and_refuses_further_steps() -> None:
    env = RaibertHopperEnv(control_dt=0.01, horizon=0.2, integrator="rk4")
    env.reset(seed=0)
    for k in range(20):
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        assert not term
        assert trunc == (k == 19)
    assert info["t"] == pytest.approx(0.2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))


def _single_env_trace(seed, actions, horizon, control_dt):
    """Observations, rewards, flags of one env fed ``actions`` with next-step autoreset."""
    env = RaibertHopperEnv(control_dt=control_dt, horizon=horizon)
    obs, _ = env.reset(seed=seed)
    trace = [(obs, 0.0, False, False)]
    ended = False
    for a in actions:
        if ended:
            obs, _ = env.reset()
            trace.append((obs, 0.0, False, False))
            ended = False
            continue
        obs, r, term, trunc, _ = env.step(a)
        trace.append((obs, r, term, trunc))
        ended = term or trunc
    return trace


def test_batched_env_equals_single_envs_bit_for_bit() -> None:
    # Under random actions most drops fall at the first landing, about 0.65 s in: this
    # horizon gives episodes that end both ways.
    B, T, horizon, cdt = 5, 160, 0.65, 0.01
    actions = np.random.default_rng(3).uniform(-1, 1, (T, B, 2)).astype(np.float32)
    venv = RaibertHopperVectorEnv(B, control_dt=cdt, horizon=horizon)
    obs, _ = venv.reset(seed=40)
    traces = [_single_env_trace(40 + i, actions[:, i], horizon, cdt) for i in range(B)]
    n_term = n_trunc = 0
    for i in range(B):
        np.testing.assert_array_equal(obs[i], traces[i][0][0])
    for t in range(T):
        obs, rew, term, trunc, _ = venv.step(actions[t])
        for i in range(B):
            o, r, te, tr = traces[i][t + 1]
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r and term[i] == te and trunc[i] == tr
        n_term += int(term.sum())
        n_trunc += int(trunc.sum())
    assert n_term > 0 and n_trunc > 0  # both kinds of episode end were exercised
    assert venv.observation_space.contains(obs)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_batched_env_equals_gymnasium_sync_vector_env(mode) -> None:
    # Gymnasium's own SyncVectorEnv over single environments is the reference for the
    # autoreset rules, the seeds of the sub-environments and the info arrays.
    B, T, horizon, cdt = 3, 120, 0.65, 0.01
    actions = np.random.default_rng(9).uniform(-1, 1, (T, B, 2)).astype(np.float32)
    ref = gym.vector.SyncVectorEnv(
        [lambda: RaibertHopperEnv(control_dt=cdt, horizon=horizon) for _ in range(B)],
        autoreset_mode=mode,
    )
    venv = RaibertHopperVectorEnv(B, control_dt=cdt, horizon=horizon, autoreset_mode=mode)
    o_ref, _ = ref.reset(seed=21)
    o, _ = venv.reset(seed=21)
    np.testing.assert_array_equal(o, o_ref)
    for t in range(T):
        o_ref, r_ref, te_ref, tr_ref, i_ref = ref.step(actions[t])
        o, r, te, tr, info = venv.step(actions[t])
        np.testing.assert_array_equal(o, o_ref)
        np.testing.assert_array_equal(r, r_ref)
        np.testing.assert_array_equal(te, te_ref)
        np.testing.assert_array_equal(tr, tr_ref)
        for key in ("t", "t_fall"):
            np.testing.assert_array_equal(info[key], i_ref[key])
        assert list(info["cause"]) == list(i_ref["cause"])
        if "final_obs" in i_ref:
            mask = i_ref["_final_obs"]
            np.testing.assert_array_equal(info["_final_obs"], mask)
            for i in np.flatnonzero(mask):
                np.testing.assert_array_equal(info["final_obs"][i], i_ref["final_obs"][i])
                assert info["final_info"]["t_fall"][i] == i_ref["final_info"]["t_fall"][i]
    ref.close()


def test_same_step_autoreset_reports_final_observation() -> None:
    B, cdt, horizon = 3, 0.01, 0.3
    venv = RaibertHopperVectorEnv(
        B, control_dt=cdt, horizon=horizon, autoreset_mode=AutoresetMode.SAME_STEP
    )
    venv.reset(seed=11)
    single = [RaibertHopperEnv(control_dt=cdt, horizon=horizon) for _ in range(B)]
    for i, e in enumerate(single):
        e.reset(seed=11 + i)
    zero = np.zeros((B, 2), dtype=np.float32)
    for _ in range(30):
        obs, _, term, trunc, info = venv.step(zero)
        finals = [e.step(zero[0]) for e in single]
    assert np.all(trunc) and not np.any(term)
    for i, e in enumerate(single):
        np.testing.assert_array_equal(info["final_obs"][i], finals[i][0])
        new_obs, _ = e.reset()
        np.testing.assert_array_equal(obs[i], new_obs)
    assert np.all(info["t"] == 0.0)


def test_make_vec_builds_the_batched_env() -> None:
    venv = gym.make_vec(ENV_ID, num_envs=4, control_dt=0.01)
    assert isinstance(venv.unwrapped, RaibertHopperVectorEnv)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs, _ = venv.reset(seed=0, options={"body_angle": [0.1, 0.2, 0.3, 0.4], "hip_angle": 0.0})
    np.testing.assert_array_equal(obs, drop_states(np.array([0.1, 0.2, 0.3, 0.4]), 0.0)[:, 1:10])
    obs, _ = venv.reset(options={"reset_mask": np.array([True, False, False, False]),
                                 "body_angle": 0.5, "hip_angle": 0.0})  # fmt: skip
    assert obs[0, 2] == 0.5 and obs[1, 2] == 0.2
    mask = np.array([False, False, True, True])
    obs, _ = venv.reset(options={"reset_mask": mask, "body_angle": [9.0, 9.0, -0.1, -0.2],
                                 "hip_angle": np.zeros(4)})  # fmt: skip
    np.testing.assert_array_equal(obs[:, 2], [0.5, 0.2, -0.1, -0.2])
    venv.close()


def test_rollout_policy_matches_single_env_and_simulator() -> None:
    phi = np.array([0.3, 0.0, -1.0, 0.1])
    alpha = np.array([-0.6, 0.0, 0.4, 0.1])
    X = drop_states(phi, alpha)
    cfg = HopperEnvConfig(control_dt=5e-3, horizon=1.5, integrator="rk4")

    def policy(obs):
        # A simple deterministic feedback on body angle and rate, inside [-1, 1].
        return np.stack([np.tanh(2 * obs[:, 2] + 0.3 * obs[:, 7]), 0.2 * np.ones(len(obs))], 1)

    out = rollout_policy(policy, X, config=cfg, batch_size=3)
    env = RaibertHopperEnv(config=cfg)
    for i in range(len(phi)):
        obs, _ = env.reset(options={"body_angle": phi[i], "hip_angle": alpha[i]})
        total = 0.0
        while True:
            obs, r, term, trunc, info = env.step(policy(obs[None])[0])
            total += r
            if term or trunc:
                break
        assert out["fell"][i] == term
        assert out["t_fall"][i] == (info["t_fall"] if term else 1.5)
        assert out["reward_shaped"][i] == total
    zero = rollout_policy(lambda o: np.zeros((len(o), 2)), X, config=cfg)
    ref = simulate(X, ZeroController(), horizon=1.5)
    np.testing.assert_array_equal(zero["fell"], ref.fell)
    np.testing.assert_allclose(zero["t_fall"], ref.t_fall, rtol=0, atol=1e-9)
    np.testing.assert_allclose(zero["min_body_height"], ref.min_body_height, rtol=0, atol=0)


def test_sb3_adapter_autoresets_and_scales_observations() -> None:
    pytest.importorskip("stable_baselines3")
    from hopper.gym.vector import make_sb3_vec_env

    spec = NetworkSpec()
    cfg = HopperEnvConfig(control_dt=0.01, horizon=0.1)
    venv = make_sb3_vec_env(3, config=cfg, scale_inputs=spec, reward_scale=100.0)
    venv.seed(5)
    obs = venv.reset()
    single = RaibertHopperEnv(config=cfg)
    single.reset(seed=6)  # sub-environment 1 has seed 5 + 1
    np.testing.assert_allclose(obs[1], spec.scale_inputs(single.state), rtol=0, atol=1e-15)
    for _ in range(10):
        obs, rew, done, infos = venv.step(np.zeros((3, 2), dtype=np.float32))
        _, r, _, _, _ = single.step(np.zeros(2, dtype=np.float32))
        assert rew.dtype == np.float32 and rew[1] == np.float32(100.0 * r)
    assert np.all(done)
    assert all(i["TimeLimit.truncated"] for i in infos)
    np.testing.assert_allclose(
        infos[1]["terminal_observation"], spec.scale_inputs(single.state), rtol=0, atol=1e-15
    )
    assert venv.simulated_time == pytest.approx(3 * 0.1)


def test_train_ppo_smoke(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torch")
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train_ppo.py"), "--smoke", "--quiet",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    line = json.loads(out.stdout.strip().splitlines()[-1])
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("n", "successes", "ros", "ros_ci_low", "ros_ci_high", "rmst"):
        assert summary[key] == line[key]
    assert summary["n"] == 8 and summary["ros"] == summary["successes"] / summary["n"]
    assert summary["ros_ci_low"] <= summary["ros"] <= summary["ros_ci_high"]
    assert 0.0 < summary["rmst"] <= 5.0
    training = json.loads((tmp_path / "training.json").read_text())
    assert 0 < training["simulated_seconds"] <= training["budget_sim_seconds"]
    assert (tmp_path / "policy.zip").stat().st_size > 0
    with np.load(tmp_path / "results.npz", allow_pickle=False) as z:
        assert z["t_fall"].shape == (8,)


def test_hold_step_is_one_held_simulation_of_every_row() -> None:
    """The shared sample-and-hold step (hopper.hold) against a plain loop of one-row runs."""
    phi, alpha = sample_angles(3, np.random.default_rng(8))
    X = drop_states(phi, alpha)
    U = np.array([[50.0, 0.1], [-120.0, -0.3], [0.0, 0.5]])
    res = hold_step(X, U, period=0.05, dt=1e-4, stop_on="clear")
    for i in range(3):
        one = simulate(X[i], HeldControls(U[i][None, :]), dt=1e-4, horizon=0.05, stop_on="clear")
        np.testing.assert_array_equal(res.final_state[i], np.ravel(one.final_state))
        assert res.t_fall[i] == float(np.ravel(one.t_fall)[0])
        assert res.reward_shaped[i] == float(np.ravel(one.reward_shaped)[0])
