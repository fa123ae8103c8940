"""Pretraining (paper §5.1): back-propagated gradient, imitation data, error reduction."""

from __future__ import annotations

import numpy as np
import pytest

from hopper.controllers import NetworkSpec, RaibertController, controls
from hopper.controllers.network import forward_numpy
from hopper.initial_conditions import sample_starts
from hopper.params import ModelParams
from hopper.pretrain import (
    PretrainSettings,
    imitation_data,
    initial_weights,
    mse_and_gradient,
    pretrain,
)
from hopper.state import mirror

SETTINGS = PretrainSettings(horizon=1.0, max_iter=150)


@pytest.fixture(scope="module")
def starts() -> np.ndarray:
    return sample_starts(4, np.random.default_rng(2))[2]


def test_gradient_matches_central_differences() -> None:
    spec = NetworkSpec(n_hidden=3)
    rng = np.random.default_rng(0)
    S = rng.uniform(-0.95, 0.95, size=(40, 9))  # angles stay inside [-pi, pi): no wrapping
    T = rng.uniform(size=(40, 2))
    w = rng.normal(size=spec.n_params)
    E, g = mse_and_gradient(w, S, T, spec)
    h = 1e-6
    fd = np.empty_like(w)
    for i in range(w.size):
        e = np.zeros_like(w)
        e[i] = h
        fd[i] = (
            mse_and_gradient(w + e, S, T, spec)[0] - mse_and_gradient(w - e, S, T, spec)[0]
        ) / (2 * h)
    assert np.allclose(g, fd, rtol=1e-5, atol=1e-9)
    # E is the mean squared error of the network's normalised outputs (independent forward).
    lo = np.array([spec.u0_range[0], spec.u1_range[0]])
    span = np.array([spec.u0_range[1], spec.u1_range[1]]) - lo
    states = np.zeros((40, 12))
    states[:, [1, 2, 3, 4, 5, 6, 7, 8, 9]] = S * np.array(spec.input_scale) + np.array(
        spec.input_shift
    )
    out = (forward_numpy(states, w, spec) - lo) / span
    assert np.isclose(E, np.mean((out - T) ** 2), rtol=1e-10)


def test_imitation_data_are_visited_states_with_raibert_targets(starts: np.ndarray) -> None:
    spec, model = NetworkSpec(), ModelParams()
    plain = PretrainSettings(horizon=1.0, mirror=False)
    X, Y, info = imitation_data(starts, spec=spec, model=model, settings=plain)
    assert np.all(np.isfinite(X)) and X.shape[0] > 0
    assert np.all((Y >= 0.0) & (Y <= 1.0))
    # Targets are the Raibert controls, mapped from the actuator ranges to [0, 1].
    u = controls(RaibertController(), X, model.to_array())
    expected = np.clip((u - [-300.0, -0.5]) / [600.0, 1.0], 0.0, 1.0)
    assert np.allclose(Y, expected, rtol=0, atol=1e-12)
    # The first recorded state of each rollout is its start.
    for x0 in starts:
        assert np.any(np.all(X == x0, axis=1))
    X2, _, _ = imitation_data(starts, spec=spec, model=model, settings=SETTINGS)
    assert X2.shape[0] == 2 * X.shape[0]
    assert np.array_equal(X2[X.shape[0] :], mirror(X))
    assert info["n_rollouts"] == 4


def test_pretraining_reduces_the_imitation_error(starts: np.ndarray) -> None:
    spec = NetworkSpec()
    w, report = pretrain(starts, rng=np.random.default_rng(0), settings=SETTINGS)
    assert w.shape == (302,)
    X, Y, _ = imitation_data(starts, spec=spec, model=ModelParams(), settings=SETTINGS)
    # Stated threshold: MSE below 0.005 in normalised units (RMS error ~7% of the range), and
    # well below that of the best constant prediction (the targets' variance).
    baseline = float(np.mean(np.var(Y, axis=0)))
    assert report.mse_after < 0.005
    assert report.mse_after < 0.25 * baseline
    assert report.mse_after < report.mse_before / 5
    assert report.n_states == X.shape[0]
    # The reported error is the network's error on these data, recomputed independently.
    lo = np.array([-300.0, -0.5])
    out = (forward_numpy(X, w, spec) - lo) / np.array([600.0, 1.0])
    assert np.isclose(report.mse_after, np.mean((out - Y) ** 2), rtol=1e-9)
    # Deterministic given the generator's state.
    w2, _ = pretrain(starts, rng=np.random.default_rng(0), settings=SETTINGS)
    assert np.array_equal(w, w2)


def test_initial_weights_and_argument_checks() -> None:
    spec = NetworkSpec()
    w = initial_weights(spec, np.random.default_rng(1))
    parts = spec.unflatten(w)
    assert np.all(parts["b1"] == 0) and np.all(parts["b2"] == 0)
    assert 0.2 < np.std(parts["W1"]) * 3 < 2.0  # ~ 1/sqrt(9)
    with pytest.raises(ValueError, match="record_every"):
        PretrainSettings(record_every=0)
    with pytest.raises(TypeError, match="Generator"):
        pretrain(np.zeros((1, 12)), rng=0)  # type: ignore[arg-type]
