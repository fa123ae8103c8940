"""The objective R(w, X0, T) (paper §3) over a population, and the network it evaluates (§4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopper.controllers import NetworkController, NetworkSpec, controls
from hopper.controllers.network import forward_numpy
from hopper.initial_conditions import sample_starts
from hopper.integrate import RewardParams, simulate
from hopper.objective import (
    ObjectiveConfig,
    Task,
    evaluate_population,
    reward_matrix,
    rewards_to_losses,
    sum_rewards,
)
from hopper.params import ModelParams

SPEC = NetworkSpec()


@pytest.fixture(scope="module")
def starts() -> np.ndarray:
    return sample_starts(5, np.random.default_rng(11))[2]


@pytest.fixture(scope="module")
def population() -> np.ndarray:
    rng = np.random.default_rng(3)
    W = rng.normal(0.0, 0.7, size=(4, SPEC.n_params))
    W[3] *= 6.0  # a wild controller, saturating its outputs
    return W


# --- the network (paper §4, model.md §6) ----------------------------------------------------


def test_the_paper_network_has_302_parameters() -> None:
    # 9 inputs x 25 hidden + 25 biases + 25 x 2 outputs + 2 biases (paper §4).
    assert SPEC.n_params == 9 * 25 + 25 + 25 * 2 + 2 == 302


def test_flatten_unflatten_round_trip() -> None:
    w = np.random.default_rng(0).normal(size=302)
    parts = SPEC.unflatten(w)
    assert parts["W1"].shape == (25, 9) and parts["W2"].shape == (2, 25)
    assert np.shares_memory(parts["W1"], w)  # views, not copies
    assert np.array_equal(SPEC.flatten(**parts), w)


def test_outputs_stay_in_range_for_extreme_inputs() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(0.0, 1e3, size=(200, 12))
    X[:5] = 1e12
    X[5:10] = -1e12
    w = rng.normal(0.0, 50.0, size=302)
    with np.errstate(over="ignore"):  # exp overflows to inf: the sigmoid is then exactly 0
        u_ref = forward_numpy(X, w, SPEC)
    u_kernel = controls(NetworkController(w), X, ModelParams().to_array())
    for u in (u_ref, u_kernel):
        assert np.all(np.isfinite(u))
        assert np.all((u[:, 0] >= -300.0) & (u[:, 0] <= 300.0))
        assert np.all((u[:, 1] >= -0.5) & (u[:, 1] <= 0.5))


# --- the objective --------------------------------------------------------------------------


def test_bounds_and_plain_reward_is_sum_of_capped_fall_times(
    starts: np.ndarray, population: np.ndarray
) -> None:
    T = 1.5
    for shaped in (True, False):
        task = Task(starts, T, ObjectiveConfig(shaped=shaped))
        R = evaluate_population(task, population)
        assert R.shape == (4,)
        assert np.all(R >= 0.0) and np.all(R <= task.max_reward + 1e-12)
        assert task.max_reward == 5 * T
    plain = evaluate_population(Task(starts, T, ObjectiveConfig(shaped=False)), population)
    shaped = evaluate_population(Task(starts, T, ObjectiveConfig(shaped=True)), population)
    # Shaping only removes reward: the integrand is at most 1 (paper §3).
    assert np.all(shaped <= plain + 1e-12)
    # Independent reference: one simulation per (weights, start), t_f read off, min(t_f, T).
    for p in range(4):
        ref = []
        for x0 in starts:
            res = simulate(x0, NetworkController(population[p]), dt=5e-4, horizon=T)
            ref.append(min(float(res.t_fall), T))
        assert plain[p] == math.fsum(ref)


def test_population_equals_a_loop_over_single_weight_vectors(
    starts: np.ndarray, population: np.ndarray
) -> None:
    task = Task(starts, 1.0, ObjectiveConfig())
    together = evaluate_population(task, population)
    one_by_one = np.concatenate([evaluate_population(task, w[None, :]) for w in population])
    assert np.array_equal(together, one_by_one)
    # And each start alone (the batch never mixes trajectories).
    M = reward_matrix(task, population)
    for j in range(task.n_starts):
        col = reward_matrix(task, population, starts=slice(j, j + 1))
        assert np.array_equal(col[:, 0], M[:, j])


def test_shaping_parameters_are_used(starts: np.ndarray, population: np.ndarray) -> None:
    a = evaluate_population(Task(starts, 1.0, ObjectiveConfig()), population[:2])
    b = evaluate_population(
        Task(starts, 1.0, ObjectiveConfig(reward=RewardParams(gamma=0.0))), population[:2]
    )
    c = evaluate_population(Task(starts, 1.0, ObjectiveConfig(shaped=False)), population[:2])
    # gamma = 0 makes the shaped integrand 1 up to the fall: the plain reward (up to the
    # trapezoidal integration of a constant, exact).
    assert np.allclose(b, c, rtol=0, atol=1e-9)
    assert np.all(a < b)


def test_sum_is_order_independent() -> None:
    rng = np.random.default_rng(5)
    M = rng.uniform(0, 5, size=(3, 50)) * 10.0 ** rng.integers(-8, 3, size=(3, 50))
    s = sum_rewards(M)
    perm = rng.permutation(50)
    assert np.array_equal(s, sum_rewards(M[:, perm]))
    assert np.array_equal(s, [math.fsum(r) for r in M])


def test_losses_are_negated_rewards() -> None:
    r = np.array([0.0, 1.5, 250.0])
    assert np.array_equal(rewards_to_losses(r), -r)


def test_task_checks_its_inputs(starts: np.ndarray) -> None:
    with pytest.raises(ValueError, match="whole number of steps"):
        Task(starts, 1.0001, ObjectiveConfig(dt=5e-4))
    with pytest.raises(ValueError, match="starts has shape"):
        Task(starts[:, :5], 1.0)
    with pytest.raises(ValueError, match=r"W has shape"):
        reward_matrix(Task(starts, 0.5), np.zeros((2, 10)))
    with pytest.raises(ValueError, match="non-finite"):
        reward_matrix(Task(starts, 0.5), np.full((1, 302), np.inf))
    task = Task(starts, 0.5)
    assert not task.starts.flags.writeable
    assert task.with_horizon(1.0).base_key() == task.base_key()
    assert Task(starts[:4], 0.5).base_key() != task.base_key()
