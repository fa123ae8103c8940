"""The objective R(w, X0, T) (paper §3) over a population, and the network it evaluates (§4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopper.controllers import NetworkController, NetworkSpec, controls
from hopper.controllers.network import forward_numpy
from hopper.evaluate.backends import evaluate_population
from hopper.initial_conditions import sample_starts
from hopper.integrate import RewardParams, simulate
from hopper.objective import (
    ObjectiveConfig,
    Task,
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


def _network_by_hand(x: np.ndarray, w: np.ndarray, spec: NetworkSpec) -> tuple[float, float]:
    """The network of the module docstring written out with scalars (a third implementation)."""
    H = spec.n_hidden
    raw = [x[i] for i in (1, 2, 3, 4, 5, 6, 7, 8, 9)]
    for k in (1, 2):  # theta and phi, wrapped to [-pi, pi)
        raw[k] = (raw[k] + math.pi) % (2 * math.pi) - math.pi
    s = [(raw[i] - spec.input_shift[i]) / spec.input_scale[i] for i in range(9)]
    z = [w[12 * H], w[12 * H + 1]]
    for j in range(H):
        a = w[9 * H + j] + sum(w[9 * j + i] * s[i] for i in range(9))
        h = 1.0 / (1.0 + math.exp(-a))
        z[0] += w[10 * H + j] * h
        z[1] += w[11 * H + j] * h
    (lo0, hi0), (lo1, hi1) = spec.u0_range, spec.u1_range
    return (
        lo0 + (hi0 - lo0) / (1.0 + math.exp(-z[0])),
        lo1 + (hi1 - lo1) / (1.0 + math.exp(-z[1])),
    )


def _random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    X = rng.normal(0.0, 1.0, size=(n, 12)) * np.array(
        [1.0, 1.0, 1.0, 1.0, 0.2, 3.0, 5.0, 10.0, 10.0, 5.0, 1.0, 1.0]
    )
    X[:, 1] += 1.0
    X[:, 4] += 0.8
    # theta and phi far outside [-pi, pi): the kernel and the NumPy pass must wrap them alike.
    X[:, 2] = rng.uniform(-5 * math.pi, 5 * math.pi, n)
    X[:, 3] = rng.uniform(-5 * math.pi, 5 * math.pi, n)
    return X


@pytest.mark.parametrize(
    "spec",
    [
        SPEC,
        NetworkSpec(
            n_hidden=7,
            input_shift=(0.5, 0.1, -0.2, 0.7, 0.3, -0.1, 0.0, 0.4, -0.5),
            input_scale=(2.0, 1.0, 2.0, 0.5, 1.0, 3.0, 9.0, 4.0, 2.5),
            u0_range=(-120.0, 40.0),
            u1_range=(-0.1, 0.3),
        ),
    ],
    ids=["9-25-2", "9-7-2-shifted"],
)
def test_compiled_network_matches_its_numpy_forward_pass(spec: NetworkSpec) -> None:
    rng = np.random.default_rng(20021005)
    p = ModelParams().to_array()
    X = _random_states(rng, 300)
    W = rng.normal(0.0, 1.0, size=(4, spec.n_params)) * np.array([[0.1], [0.5], [1.0], [3.0]])
    for w in W:
        u_kernel = controls(NetworkController(w, spec=spec), X, p)
        u_numpy = forward_numpy(X, w, spec)
        np.testing.assert_allclose(u_kernel, u_numpy, rtol=1e-12, atol=1e-12)
        for x, u in zip(X[:20], u_kernel[:20], strict=True):
            np.testing.assert_allclose(u, _network_by_hand(x, w, spec), rtol=1e-12, atol=1e-12)
    # A population: each state reads its own row of weights.
    rows = rng.integers(0, W.shape[0], size=X.shape[0])
    u_pop = controls(NetworkController(W, spec=spec), X, p, weight_index=rows)
    u_ref = np.array([forward_numpy(x, W[r], spec) for x, r in zip(X, rows, strict=True)])
    np.testing.assert_allclose(u_pop, u_ref, rtol=1e-12, atol=1e-12)


def test_network_wraps_angles_and_maps_outputs_to_the_actuator_ranges() -> None:
    spec = NetworkSpec(u0_range=(-120.0, 40.0), u1_range=(-0.1, 0.3))
    p = ModelParams().to_array()
    rng = np.random.default_rng(7)
    w = rng.normal(0.0, 1.0, size=spec.n_params)
    X = _random_states(rng, 50)
    shifted = X.copy()
    shifted[:, 2] += 2 * math.pi * rng.integers(-3, 4, size=50)
    shifted[:, 3] += 2 * math.pi * rng.integers(-3, 4, size=50)
    for f in (
        lambda S: controls(NetworkController(w, spec=spec), S, p),
        lambda S: forward_numpy(S, w, spec),
    ):
        np.testing.assert_allclose(f(shifted), f(X), rtol=1e-9, atol=1e-9)
    # Output mapping: a zero output pre-activation is the middle of each range, a saturated one
    # its end.
    H = spec.n_hidden
    w0 = np.zeros(spec.n_params)
    for bias, expected in ((0.0, (-40.0, 0.1)), (60.0, (40.0, 0.3)), (-60.0, (-120.0, -0.1))):
        w0[12 * H :] = bias
        for u in (
            controls(NetworkController(w0, spec=spec), X[:3], p),
            forward_numpy(X[:3], w0, spec),
        ):
            np.testing.assert_allclose(u, np.tile(expected, (3, 1)), rtol=0, atol=1e-12)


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


# --- the integrator of the objective ------------------------------------------------------------


def test_rk4_objective_records_no_integrator_keys() -> None:
    # The default's description (and Task.base_key) is what it was before the option existed.
    assert set(ObjectiveConfig().to_dict()) == {"dt", "shaped", "reward", "model", "network"}
    d = ObjectiveConfig(integrator="adaptive", rtol=1e-8).to_dict()
    assert (d["integrator"], d["rtol"], d["atol"]) == ("adaptive", 1e-8, 1e-9)
    with pytest.raises(ValueError, match="integrator='euler'; allowed: rk4, adaptive"):
        ObjectiveConfig(integrator="euler")
    with pytest.raises(ValueError, match="rtol=0"):
        ObjectiveConfig(integrator="adaptive", rtol=0)


def test_adaptive_objective_is_closer_to_a_fine_reference_than_rk4(
    starts: np.ndarray, population: np.ndarray
) -> None:
    # The paper's network evaluated at every stage: R at T = 1 s (touchdown and stance) of the
    # adaptive objective against RK4 at dt = 1e-6 s, beside RK4 at the training step 5e-4 s.
    W = population[:3]
    T = 1.0
    fine = reward_matrix(Task(starts, T, ObjectiveConfig(dt=1e-6)), W)
    rk4 = reward_matrix(Task(starts, T, ObjectiveConfig(dt=5e-4)), W)
    adaptive = reward_matrix(Task(starts, T, ObjectiveConfig(integrator="adaptive")), W)
    err_adaptive = float(np.max(np.abs(adaptive - fine)))
    err_rk4 = float(np.max(np.abs(rk4 - fine)))
    assert err_adaptive < 1e-4
    assert err_adaptive < err_rk4


def test_adaptive_objective_is_bit_identical_on_every_backend(
    starts: np.ndarray, population: np.ndarray
) -> None:
    from hopper.evaluate import ProcessPoolBackend, SerialBackend
    from hopper.evaluate.backends import ThreadBackend

    task = Task(starts, 0.8, ObjectiveConfig(integrator="adaptive"))
    ref = SerialBackend().evaluate_matrix(task, population)
    with ThreadBackend(2) as threads:
        np.testing.assert_array_equal(threads.evaluate_matrix(task, population), ref)
    with ProcessPoolBackend(2) as pool:
        np.testing.assert_array_equal(pool.evaluate_matrix(task, population), ref)
