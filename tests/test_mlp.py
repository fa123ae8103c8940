"""The MLP controller and sample-and-hold in the kernel (hopper.controllers.mlp)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hopper.controllers import HeldControls, MlpController, MlpSpec, controls
from hopper.controllers.mlp import mlp_action, mlp_actions_numpy, mlp_scratch_size
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.weights import load_controller, load_weights, save_controller

P = ModelParams()


def _controller(seed: int = 0, hidden: tuple[int, ...] = (16, 8), period: float = 0.01):
    spec = MlpSpec(hidden=hidden, control_period=period)
    rng = np.random.default_rng(seed)
    # Weights of the scale an initialised policy has, so the actions are not all saturated.
    w = rng.normal(size=spec.n_params) * 0.4
    return MlpController(w, spec=spec)


def test_layout_counts_and_round_trip() -> None:
    spec = MlpSpec(hidden=(5, 3))
    # 9 -> 5 -> 3 -> 2: 5*10 + 3*6 + 2*4 parameters.
    assert spec.n_params == 50 + 18 + 8
    w = np.arange(spec.n_params, dtype=float)
    layers = spec.unflatten(w)
    assert [W.shape for W, _ in layers] == [(5, 9), (3, 5), (2, 3)]
    np.testing.assert_array_equal(spec.flatten(layers), w)
    assert MlpSpec.from_dict(spec.to_dict()) == spec


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"hidden": (0,)}, "hidden"),
        ({"activation": "relu"}, "activation"),
        ({"control_period": -1.0}, "control_period"),
        ({"u0_range": (1.0, -1.0)}, "u0_range"),
    ],
)
def test_bad_specifications(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MlpSpec(**kwargs)


def test_wrong_weight_count_names_the_architecture() -> None:
    with pytest.raises(ValueError, match="9-4-2 MLP"):
        MlpController(np.zeros(3), spec=MlpSpec(hidden=(4,)))


def test_compiled_controls_match_numpy_reference() -> None:
    c = _controller(1)
    rng = np.random.default_rng(2)
    _, _, X = sample_starts(200, rng, P)
    X = X + rng.normal(size=X.shape) * 0.5
    X[:50, 2:4] += 2 * np.pi * rng.integers(-3, 4, size=(50, 2))  # angles beyond one turn
    u = controls(c, X, P.to_array())
    np.testing.assert_allclose(u, c.forward(X), rtol=0, atol=1e-10)
    # Actions are clipped to [-1, 1]: the controls stay within their ranges.
    assert np.all(np.abs(u[:, 0]) <= 300.0) and np.all(np.abs(u[:, 1]) <= 0.5)
    a = mlp_actions_numpy(X, c.weights[0], c.spec)
    assert np.any(np.abs(a) == 1.0)  # large weights saturate some outputs: clipping is exercised


@pytest.mark.parametrize("hidden", [(16, 8), (5, 7), (64, 64), (3,), (9, 6, 4)])
def test_kernel_sums_each_unit_in_input_order(hidden: tuple[int, ...]) -> None:
    """The compiled network sums several units at a time; each unit's sum must still be the
    literal one, ``((0 + w_1 x_1) + w_2 x_2) + ...`` then the bias and tanh, bit for bit (the
    shipped controllers' results depend on those bits).  Reference: a plain Python loop over
    units and inputs (layer sizes that are and are not multiples of the block)."""
    import math

    c = _controller(5, hidden=hidden)
    rng = np.random.default_rng(6)
    _, _, X = sample_starts(60, rng, P)
    X = X + rng.normal(size=X.shape) * 0.5
    ns = c.spec.network_spec()
    layers = c.spec.unflatten(c.weights[0])
    ref = np.empty((len(X), 2))
    for b, x in enumerate(X):
        cur = [float(v) for v in ns.scale_inputs(x)]
        for li, (Wl, bl) in enumerate(layers):
            nxt = []
            for j in range(Wl.shape[0]):
                z = 0.0
                for i in range(Wl.shape[1]):
                    z += float(Wl[j, i]) * cur[i]
                z += float(bl[j])
                nxt.append(z if li == len(layers) - 1 else math.tanh(z))
            cur = nxt
        ref[b] = [min(max(v, -1.0), 1.0) for v in cur]
    packed = c.netspec_array()
    scratch = np.full(mlp_scratch_size(packed), np.nan)  # the kernel overwrites what it reads
    kernel = np.array([mlp_action(x, c.weights[0], packed, scratch) for x in X])
    np.testing.assert_array_equal(kernel, ref)


def test_sample_and_hold_equals_stepping_held_controls() -> None:
    """The kernel's hold = what the Gymnasium environment does: simulate one control step at a
    time under controls computed from the state at its start (HeldControls)."""
    c = _controller(3, period=0.02)
    dt = 5e-4
    _, _, X = sample_starts(12, np.random.default_rng(4), P)
    ref = simulate(X, c, model=P, dt=dt, horizon=1.0)
    x = X.copy()
    alive = np.ones(len(X), dtype=bool)
    t_fall = np.full(len(X), np.inf)
    for k in range(50):
        rows = np.flatnonzero(alive)
        if rows.size == 0:
            break
        u = controls(c, x[rows], P.to_array())
        r = simulate(
            x[rows],
            HeldControls(u),
            model=P,
            dt=dt,
            horizon=0.02,
            weight_index=np.arange(rows.size),
        )
        x[rows] = r.final_state
        t_fall[rows[r.fell]] = k * 0.02 + r.t_fall[r.fell]
        alive[rows[r.fell]] = False
    assert ref.fell.any() and (~ref.fell).any()  # both outcomes are compared
    np.testing.assert_array_equal(ref.fell, ~alive)
    np.testing.assert_array_equal(ref.final_state, x)  # bit for bit
    np.testing.assert_allclose(ref.t_fall[ref.fell], t_fall[ref.fell], rtol=0, atol=1e-12)


def test_hold_changes_the_closed_loop() -> None:
    """A held controller is not the continuously evaluated one (the hold is really applied)."""
    X = sample_starts(4, np.random.default_rng(5), P)[2]
    held = simulate(X, _controller(6, period=0.05), model=P, dt=5e-4, horizon=0.5)
    cont = simulate(X, _controller(6, period=0.0), model=P, dt=5e-4, horizon=0.5)
    assert not np.array_equal(held.final_state, cont.final_state)


def test_threads_and_population_bit_identical() -> None:
    spec = MlpSpec(hidden=(8,), control_period=0.01)
    rng = np.random.default_rng(7)
    W = rng.normal(size=(3, spec.n_params)) * 0.4
    X = sample_starts(9, rng, P)[2]
    widx = np.arange(9) % 3
    pop = MlpController(W, spec=spec)
    a = simulate(X, pop, model=P, dt=5e-4, horizon=1.0, weight_index=widx, threads=1)
    b = simulate(X, pop, model=P, dt=5e-4, horizon=1.0, weight_index=widx, threads=2)
    np.testing.assert_array_equal(a.final_state, b.final_state)
    for i in range(9):
        one = simulate(X[i], MlpController(W[widx[i]], spec=spec), model=P, dt=5e-4, horizon=1.0)
        np.testing.assert_array_equal(one.final_state, a.final_state[i])


def test_control_period_must_be_whole_steps() -> None:
    c = _controller(0, period=0.0105)
    with pytest.raises(ValueError, match="control_period"):
        simulate(sample_starts(1, np.random.default_rng(0), P)[2], c, dt=1e-3, horizon=0.1)


def test_weight_file_round_trip(tmp_path: Path) -> None:
    c = _controller(8)
    path = save_controller(tmp_path / "mlp.npz", c, extra={"note": "test"})
    back = load_controller(path)
    assert isinstance(back, MlpController) and back.spec == c.spec
    np.testing.assert_array_equal(back.weights, c.weights)
    with pytest.raises(ValueError, match="MLP"):
        load_weights(path)  # the 9-H-2 reader refuses an MLP file


def test_export_from_stable_baselines3_matches_its_predictions() -> None:
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO

    from hopper.controllers import NetworkSpec
    from hopper.gym import HopperEnvConfig
    from hopper.gym.env import observe
    from hopper.gym.vector import make_sb3_vec_env, scale_observations
    from hopper.rl.export import mlp_controller_from_sb3

    torch.manual_seed(0)
    spec = NetworkSpec()
    venv = make_sb3_vec_env(2, config=HopperEnvConfig(), scale_inputs=spec)
    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": [12, 7]}, seed=0, device="cpu")
    # Random-looking weights: an initialised policy has a tiny output layer.
    with torch.no_grad():
        for prm in model.policy.parameters():
            prm.normal_(0.0, 0.5)
    c = mlp_controller_from_sb3(
        model,
        control_period=0.01,
        input_shift=spec.input_shift,
        input_scale=spec.input_scale,
    )
    assert c.spec.hidden == (12, 7)
    X = sample_starts(64, np.random.default_rng(9), P)[2]
    X = X + np.random.default_rng(10).normal(size=X.shape) * 0.3
    obs = scale_observations(observe(X), spec)
    predicted, _ = model.predict(obs, deterministic=True)
    mine = mlp_actions_numpy(X, c.weights[0], c.spec)
    # torch computes in float32.
    np.testing.assert_allclose(mine, predicted, rtol=0, atol=2e-5)
    np.testing.assert_allclose(controls(c, X, P.to_array()), c.forward(X), rtol=0, atol=1e-10)


def test_kernel_stays_inside_its_scratch_vector() -> None:
    """The MLP evaluates in the scratch its caller owns (the kernel allocates nothing): on the
    mirrored branch of the shipped gated pair, with the adaptive kernel's 13-entry state, it
    writes nothing past :func:`mlp_scratch_size` entries and gives the actions of a fresh one."""
    from hopper.controllers.mlp import mlp_gated_action
    from hopper.weights import load_controller, shipped_weights_path

    c = load_controller(shipped_weights_path("learned-pair"))
    packed = c.netspec_array()
    n = mlp_scratch_size(packed)
    rng = np.random.default_rng(3)
    for phi in (-2.8, -2.2, 0.1, 2.5):  # mirrored outer network, inner network, plain outer
        x = np.concatenate([rng.normal(0.0, 0.3, 12), [7.0]])
        x[1], x[3], x[4] = 1.2, phi, 0.9
        buf = np.full(n + 16, np.nan)
        got = mlp_gated_action(x, c.weights[0], packed, buf[:n])
        assert np.isnan(buf[n:]).all(), phi
        fresh = mlp_gated_action(x[:12].copy(), c.weights[0], packed, np.zeros(n))
        assert got == fresh, phi
