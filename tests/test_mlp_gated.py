"""The gated pair of MLPs (MlpSpec.gate): one network near upright, another beyond."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hopper.controllers import MlpController, MlpSpec, controls
from hopper.controllers.mlp import mlp_actions_numpy
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.state import PHI
from hopper.weights import load_controller, save_controller

P = ModelParams()
HIDDEN = (12, 6)


def _pair(gate: float = 1.5, seed: int = 0) -> tuple[MlpController, np.ndarray, np.ndarray]:
    one = MlpSpec(hidden=HIDDEN)
    rng = np.random.default_rng(seed)
    inner = rng.normal(size=one.net_params) * 0.4
    outer = rng.normal(size=one.net_params) * 0.4
    spec = MlpSpec(hidden=HIDDEN, gate=gate)
    return MlpController(np.concatenate([inner, outer]), spec=spec), inner, outer


def _states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = sample_starts(n, rng, P)[2] + rng.normal(size=(n, 12)) * 0.3
    X[:, PHI] = rng.uniform(-3 * math.pi, 3 * math.pi, n)  # both sides of the gate, many turns
    return X


def test_layout_and_round_trip() -> None:
    pair, inner, outer = _pair()
    one = MlpSpec(hidden=HIDDEN)
    assert pair.spec.n_params == 2 * one.n_params == 2 * pair.spec.net_params
    a, b = pair.spec.networks(pair.weights[0])
    np.testing.assert_array_equal(a, inner)
    np.testing.assert_array_equal(b, outer)
    assert MlpSpec.from_dict(pair.spec.to_dict()) == pair.spec
    assert pair.spec.single() == one
    # One network keeps the dictionary and the packed specification it had before.
    assert "gate" not in one.to_dict()
    assert one.to_array().size == pair.spec.to_array().size - 3
    assert pair.spec.architecture == "two 9-12-6-2 MLPs gated at |phi| = 1.5 rad"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gate": -0.1}, "gate"),
        ({"gate": math.pi}, "gate"),
        ({"gate": float("nan")}, "gate"),
        ({"gate": 1.0, "control_period": 0.0}, "sampled"),
    ],
)
def test_bad_gates(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MlpSpec(hidden=HIDDEN, **kwargs)


def test_each_side_of_the_gate_is_its_own_network() -> None:
    """Kernel and NumPy reference: inside the gate (wrapped |phi|) the inner network's controls,
    beyond it the outer's, each equal to that network alone."""
    pair, inner, outer = _pair()
    X = _states(400, 1)
    wrapped = np.abs((X[:, PHI] + math.pi) % (2 * math.pi) - math.pi)
    near = wrapped <= pair.spec.gate
    assert near.any() and (~near).any()
    one = MlpSpec(hidden=HIDDEN)
    u_in = controls(MlpController(inner, spec=one), X, P.to_array())
    u_out = controls(MlpController(outer, spec=one), X, P.to_array())
    u = controls(pair, X, P.to_array())
    np.testing.assert_array_equal(u[near], u_in[near])
    np.testing.assert_array_equal(u[~near], u_out[~near])
    a = mlp_actions_numpy(X, pair.weights[0], pair.spec)
    np.testing.assert_allclose(pair.forward(X), u, rtol=0, atol=1e-10)
    assert np.abs(a[near] - mlp_actions_numpy(X[near], outer, one)).max() > 0.01


def test_a_pair_of_equal_networks_is_that_network_bit_for_bit() -> None:
    _, inner, _ = _pair()
    one = MlpController(inner, spec=MlpSpec(hidden=HIDDEN))
    twin = MlpController(np.concatenate([inner, inner]), spec=MlpSpec(hidden=HIDDEN, gate=1.0))
    X = sample_starts(16, np.random.default_rng(2), P)[2]
    for integrator in ("rk4", "adaptive"):
        a = simulate(X, one, model=P, dt=5e-4, horizon=2.0, integrator=integrator)
        b = simulate(X, twin, model=P, dt=5e-4, horizon=2.0, integrator=integrator)
        np.testing.assert_array_equal(a.final_state, b.final_state)
        np.testing.assert_array_equal(a.t_fall, b.t_fall)


def test_the_switch_changes_the_closed_loop_and_threads_agree() -> None:
    pair, inner, _ = _pair(gate=0.3)
    X = sample_starts(24, np.random.default_rng(3), P)[2]
    alone = simulate(X, MlpController(inner, spec=MlpSpec(hidden=HIDDEN)), model=P, dt=5e-4,
                     horizon=1.0)  # fmt: skip
    a = simulate(X, pair, model=P, dt=5e-4, horizon=1.0, threads=1)
    b = simulate(X, pair, model=P, dt=5e-4, horizon=1.0, threads=2)
    np.testing.assert_array_equal(a.final_state, b.final_state)
    assert not np.array_equal(a.final_state, alone.final_state)


def test_weight_file_round_trip(tmp_path: Path) -> None:
    pair, _, _ = _pair()
    back = load_controller(save_controller(tmp_path / "pair.npz", pair))
    assert isinstance(back, MlpController) and back.spec == pair.spec
    np.testing.assert_array_equal(back.weights, pair.weights)


def test_a_single_network_vector_is_refused_by_the_pair() -> None:
    _, inner, _ = _pair()
    with pytest.raises(ValueError, match="two 9-12-6-2 MLPs"):
        MlpController(inner, spec=MlpSpec(hidden=HIDDEN, gate=1.0))


def _mirrored(gate: float = 1.5) -> MlpController:
    pair, _, _ = _pair(gate)
    return MlpController(pair.weights, spec=MlpSpec(hidden=HIDDEN, gate=gate, mirror=True))


def test_the_mirrored_outer_network_gives_reflected_controls() -> None:
    """Beyond the gate on the negative side, the controls are the reflection of those at the
    reflected state: (-u0, u1), bit for bit; the kernel equals the NumPy reference."""
    from hopper.state import MIRROR_SIGNS

    c = _mirrored()
    rng = np.random.default_rng(4)
    X = _states(300, 5)
    X[:, PHI] = rng.uniform(c.spec.gate + 1e-6, math.pi - 1e-6, 300)  # positive side, one turn
    u = controls(c, X, P.to_array())
    um = controls(c, X * MIRROR_SIGNS, P.to_array())
    np.testing.assert_array_equal(um[:, 0], -u[:, 0])
    np.testing.assert_array_equal(um[:, 1], u[:, 1])
    both = np.concatenate([X, X * MIRROR_SIGNS, _states(300, 6)])
    np.testing.assert_allclose(c.forward(both), controls(c, both, P.to_array()), atol=1e-10)
    # Not the unmirrored pair: the reflection really acts on the negative side.
    plain, _, _ = _pair()
    assert np.abs(controls(plain, X * MIRROR_SIGNS, P.to_array()) - um).max() > 1.0


def test_a_mirrored_pair_flies_the_mirror_image_of_a_drop() -> None:
    """The plant is symmetric under x -> -x (model.md §2), and so is a mirrored pair outside the
    gate: a drop beyond the gate and its reflection give reflected trajectories."""
    from hopper.initial_conditions import drop_states
    from hopper.state import MIRROR_SIGNS

    c = _mirrored(gate=1.0)
    X = drop_states(np.array([2.2, 2.8, 3.0]), np.array([0.4, -0.7, 1.1]))
    a = simulate(X, c, model=P, dt=5e-4, horizon=0.5, record_every=10)
    b = simulate(X * MIRROR_SIGNS, c, model=P, dt=5e-4, horizon=0.5, record_every=10)
    assert np.abs(a.trajectory[:, -1, PHI]).min() > 1.0  # still beyond the gate: outer only
    np.testing.assert_allclose(b.trajectory, a.trajectory * MIRROR_SIGNS, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"mirror": True}, "gated pair"), ({"gate": 1.0, "mirror": True, "u0_range": (-200.0, 300.0)},
                                        "symmetric")],
)  # fmt: skip
def test_bad_mirrors(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MlpSpec(hidden=HIDDEN, **kwargs)


def test_a_reflected_network_computes_the_reflection_exactly() -> None:
    """reflected_network(w) acts at x as w acts at the reflected state, the hip torque's sign
    changed, bit for bit; so a mirrored pair of the reflected outer network acts on the
    negative side exactly as the unmirrored pair does (it copies that side instead)."""
    from hopper.controllers.mlp import reflected_network
    from hopper.state import MIRROR_SIGNS

    plain, inner, outer = _pair(gate=1.5, seed=3)
    one = MlpSpec(hidden=HIDDEN)
    flipped = reflected_network(outer, plain.spec)
    assert np.abs(flipped - outer).max() > 0.1
    X = _states(400, 7)
    X[:, PHI] = np.random.default_rng(8).uniform(-math.pi + 1e-6, math.pi - 1e-6, 400)
    a = mlp_actions_numpy(X, flipped, one)
    b = mlp_actions_numpy(X * MIRROR_SIGNS, outer, one) * np.array([-1.0, 1.0])
    np.testing.assert_array_equal(a, b)
    mirrored = MlpController(
        np.concatenate([inner, flipped]), spec=MlpSpec(hidden=HIDDEN, gate=1.5, mirror=True)
    )
    neg = X[X[:, PHI] < -1.5]
    assert len(neg) > 50
    np.testing.assert_array_equal(
        controls(mirrored, neg, P.to_array()), controls(plain, neg, P.to_array())
    )
    # Twice is the identity.
    np.testing.assert_array_equal(reflected_network(flipped, plain.spec), outer)


def test_a_reflection_needs_unshifted_reflected_inputs() -> None:
    from hopper.controllers.mlp import reflected_network

    shifted = MlpSpec(hidden=HIDDEN, input_shift=(1.0, 0.1, 0.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="inputs \\[1\\] are reflected but shifted"):
        reflected_network(np.zeros(shifted.net_params), shifted)
