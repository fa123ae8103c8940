"""Tests of the population optimisers: CMA-ES (pycma), OpenAI-ES and ARS.

The ask/tell contract (batches, validation, NaN handling, resume, determinism, budgets) is
tested for every registered optimiser in ``test_optim.py``; here: each algorithm against an
independent re-computation of its update, on analytic functions with stated budgets, and the
properties of the pycma wrapper (the same run as pycma itself, exact resume by replay, no
global random state, no files, no warnings).
"""

from __future__ import annotations

import math
import os
import tempfile
import warnings

import cma
import numpy as np
import pytest
from scipy.stats import rankdata

from hopper.optim import (
    ARS,
    CMAES,
    ARSSettings,
    CMAESSettings,
    OpenAIES,
    OpenAIESSettings,
    Optimizer,
    centered_ranks,
    load_state,
    make_optimizer,
    run,
    save_state,
)

POPULATION = ("cma-es", "openai-es", "ars")


def sphere(X: np.ndarray) -> np.ndarray:
    return ((X - 0.5) ** 2).sum(axis=1)


def rosenbrock(X: np.ndarray) -> np.ndarray:
    return (100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1.0 - X[:, :-1]) ** 2).sum(axis=1)


_ROT10 = np.linalg.qr(np.random.default_rng(42).normal(size=(10, 10)))[0]
_COND10 = 10.0 ** (6.0 * np.arange(10) / 9)  # condition number 1e6


def ellipsoid(X: np.ndarray) -> np.ndarray:
    """Axis-parallel (separable) ellipsoid, condition 1e6, minimum 0 at 0.5."""
    return (_COND10 * (X - 0.5) ** 2).sum(axis=1)


def rotated_ellipsoid(X: np.ndarray) -> np.ndarray:
    """The same ellipsoid in a random rotation: not separable."""
    return (_COND10 * ((X - 0.5) @ _ROT10) ** 2).sum(axis=1)


_ROT5 = np.linalg.qr(np.random.default_rng(7).normal(size=(5, 5)))[0]


def rippled(X: np.ndarray) -> np.ndarray:
    """A rotated quadratic in 5-D (condition 100) with a ripple; both CMA-ES variants reach
    ``tolfun`` on it in 100-200 iterations."""
    quadratic = (np.logspace(0, 2, 5) * ((X - 0.3) @ _ROT5) ** 2).sum(axis=1)
    return quadratic + 0.01 * np.sin(5.0 * X).sum(axis=1)


def drive(opt: Optimizer, f, rounds: int) -> list[np.ndarray]:
    asks = []
    for _ in range(rounds):
        if opt.stop():
            break
        X = opt.ask()
        asks.append(X)
        opt.tell(X, f(X))
    return asks


def evaluations_to(opt: Optimizer, f, tol: float, budget: int) -> int | None:
    """Run until the best loss is below ``tol`` (then return the evaluations used), the budget
    is spent or the optimiser stops (then ``None``)."""
    while not opt.stop() and opt.n_evaluations < budget:
        X = opt.ask()
        opt.tell(X, f(X))
        if opt.best[1] < tol:
            return opt.n_evaluations
    return None


# --------------------------------------------------------------------------------------------
# CMA-ES
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("diagonal", [True, False])
def test_cma_es_is_pycma_itself_drawing_from_the_generator_passed_in(diagonal):
    # The reference drives pycma directly, with options written here, and its normal samples
    # from a twin generator: the wrapper must not change a single bit of the run.
    x0 = np.linspace(-0.5, 0.8, 6)
    opt = CMAES(
        x0,
        rng=np.random.default_rng(5),
        settings=CMAESSettings(sigma0=0.3, diagonal=diagonal),
    )
    twin = np.random.default_rng(5)
    es = cma.CMAEvolutionStrategy(
        x0,
        0.3,
        {
            "CMA_diagonal": diagonal,
            "CMA_mirrors": 0,
            "randn": lambda *shape: twin.standard_normal(shape),
            "seed": np.nan,
            "verbose": -9,
        },
    )
    for _ in range(40):
        X, Y = opt.ask(), np.array(es.ask())
        assert np.array_equal(X, Y)
        f = rosenbrock(X)
        opt.tell(X, f)
        es.tell(list(Y), f.tolist())
    assert np.array_equal(opt.current, es.mean) and opt.sigma == es.sigma
    assert opt.n_iterations == es.countiter == 40
    assert np.array_equal(opt.stds, es.stds)


@pytest.mark.parametrize("diagonal", [True, False])
@pytest.mark.parametrize("seed", [0, 1])
def test_cma_es_solves_the_sphere_in_ten_dimensions(diagonal, seed):
    opt = make_optimizer(
        "cma-es", np.full(10, -1.0), rng=np.random.default_rng(seed), sigma0=0.5, diagonal=diagonal
    )
    # f(x0) = 22.5; pycma needs about 1500 (diagonal) and 1700 (full) evaluations to 1e-10.
    assert evaluations_to(opt, sphere, 1e-10, budget=3000) is not None
    assert np.max(np.abs(opt.best[0] - 0.5)) < 1e-4


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_full_covariance_cma_es_solves_rosenbrock_in_five_dimensions(seed):
    opt = make_optimizer(
        "cma-es", np.zeros(5), rng=np.random.default_rng(seed), sigma0=0.5, diagonal=False
    )
    # f(0) = 4, a curved valley to (1, ..., 1); measured 1700-2200 evaluations to 1e-10.
    assert evaluations_to(opt, rosenbrock, 1e-10, budget=4000) is not None
    assert np.max(np.abs(opt.best[0] - 1.0)) < 1e-4


def test_diagonal_covariance_learns_separable_scales_but_not_correlations():
    # Separable CMA-ES learns one variance per coordinate with larger learning rates: on an
    # axis-parallel ellipsoid it is faster than the full covariance, on the rotated one it
    # cannot adapt at all (Ros & Hansen 2008).
    x0 = np.full(10, -1.0)

    def make(diagonal: bool, seed: int) -> Optimizer:
        return make_optimizer(
            "cma-es", x0, rng=np.random.default_rng(seed), sigma0=0.5, diagonal=diagonal
        )

    for seed in (0, 1):
        assert evaluations_to(make(True, seed), ellipsoid, 1e-10, budget=3500) is not None
        assert evaluations_to(make(False, seed), ellipsoid, 1e-10, budget=3500) is None
        full = make(False, seed)
        assert evaluations_to(full, rotated_ellipsoid, 1e-8, budget=6000) is not None
        diagonal = make(True, seed)
        assert evaluations_to(diagonal, rotated_ellipsoid, 1.0, budget=6000) is None


def test_cma_es_population_size_and_settings():
    for n in (2, 10, 302):  # pycma's default, 4 + floor(3 ln n): 6, 10, 21
        opt = make_optimizer("cma-es", np.zeros(n), rng=np.random.default_rng(0))
        assert opt.popsize == 4 + math.floor(3 * math.log(n)) == opt.ask().shape[0]
    opt = make_optimizer("cma-es", np.zeros(4), rng=np.random.default_rng(0), popsize=5)
    assert opt.ask().shape == (5, 4)
    assert CMAESSettings().diagonal is True and CMAESSettings().popsize is None
    with pytest.raises(ValueError, match=r"n = 1.*n >= 2"):
        make_optimizer("cma-es", np.zeros(1), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"CMAESSettings.popsize = 1: must be an integer >= 2"):
        CMAESSettings(popsize=1)
    with pytest.raises(ValueError, match=r"sigma0 = 0.0: must be a finite number > 0"):
        CMAESSettings(sigma0=0.0)
    with pytest.raises(ValueError, match=r"diagonal = 'full': must be True or False"):
        CMAESSettings(diagonal="full")  # type: ignore[arg-type]


def test_cma_es_stops_on_its_budgets_and_tolerances():
    f = sphere
    opt = make_optimizer("cma-es", np.zeros(4), rng=np.random.default_rng(0), max_iterations=7)
    run(opt, f)
    assert opt.stop() == {"max_iterations": 7} and opt.n_batches == 7
    opt = make_optimizer("cma-es", np.zeros(4), rng=np.random.default_rng(0), max_evaluations=20)
    run(opt, f)
    assert opt.stop() == {"max_evaluations": 20} and opt.n_evaluations == 24  # 3 batches of 8
    opt = make_optimizer("cma-es", np.zeros(4), rng=np.random.default_rng(0), tolx=1e-3)
    run(opt, f)
    assert opt.stop() == {"tolx": 1e-3}
    assert np.all(opt.stds < 1e-3)
    with pytest.raises(RuntimeError, match="stopped"):
        opt.ask()


def test_cma_es_is_invariant_to_increasing_transformations_of_the_loss():
    # CMA-ES uses only the ranking of a batch (tolfun off: it compares loss values).
    runs = []
    for g in (sphere, lambda X: np.exp(3.0 * sphere(X)) - 7.0):
        opt = make_optimizer("cma-es", np.zeros(5), rng=np.random.default_rng(3), tolfun=0.0)
        runs.append(drive(opt, g, 60))
    assert len(runs[0]) == len(runs[1]) == 60
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


@pytest.mark.parametrize("diagonal", [True, False])
@pytest.mark.parametrize("pause", ["after_tell", "after_ask"])
def test_cma_es_resumes_by_replay_bit_identically_to_its_stop(diagonal, pause, tmp_path):
    def make() -> Optimizer:
        settings = {"sigma0": 0.5, "diagonal": diagonal, "tolfun": 1e-6}
        return make_optimizer("cma-es", np.zeros(5), rng=np.random.default_rng(8), **settings)

    reference = make()
    ref_asks = drive(reference, rippled, 2000)
    assert reference.stop() == {"tolfun": 1e-6} and len(ref_asks) > 50

    opt = make()
    asks = drive(opt, rippled, 30)
    if pause == "after_ask":
        opt.ask()
    resumed = load_state(save_state(tmp_path / "cma", opt))
    assert np.array_equal(resumed.current, opt.current) and resumed.sigma == opt.sigma  # type: ignore[attr-defined]
    del opt
    asks += drive(resumed, rippled, 2000)
    assert len(asks) == len(ref_asks)
    assert all(np.array_equal(a, b) for a, b in zip(asks, ref_asks, strict=True))
    assert resumed.stop() == reference.stop()
    assert resumed.best[1] == reference.best[1]
    assert np.array_equal(resumed.current, reference.current)


def test_cma_es_refuses_a_state_that_does_not_replay(tmp_path):
    opt = make_optimizer("cma-es", np.zeros(5), rng=np.random.default_rng(2))
    drive(opt, rosenbrock, 12)
    state = opt.state_dict()
    assert state["told_losses"].shape == (opt.n_evaluations,)
    assert Optimizer.from_state_dict(state).state_dict()["ask_digest"] == state["ask_digest"]

    edited = dict(state, told_losses=state["told_losses"].copy())
    k = opt.popsize  # type: ignore[attr-defined]
    edited["told_losses"][:k] = state["told_losses"][:k][::-1]  # first batch ranked backwards
    with pytest.raises(ValueError, match=r"replaying.*different asked points.*cma"):
        Optimizer.from_state_dict(edited)
    with pytest.raises(ValueError, match=r"replaying.*different asked points"):
        Optimizer.from_state_dict(dict(state, ask_digest="0" * 64))
    other_rng = np.random.default_rng(99).bit_generator.state
    with pytest.raises(ValueError, match="replaying"):
        Optimizer.from_state_dict(dict(state, rng_initial=other_rng))
    with pytest.raises(ValueError, match="told_sizes"):
        Optimizer.from_state_dict(dict(state, told_sizes=state["told_sizes"][:-1]))
    path = save_state(tmp_path / "s", opt)
    assert load_state(path).n_evaluations == opt.n_evaluations


def test_cma_es_leaves_numpy_global_random_state_alone():
    np.random.seed(1234)  # noqa: NPY002 - the legacy global generator is what is checked
    before = np.random.get_state()  # noqa: NPY002
    opt = make_optimizer("cma-es", np.zeros(3), rng=np.random.default_rng(0), popsize=4)
    drive(opt, rosenbrock, 30)  # popsize < 6 would use pycma's mirrors, which draw globally
    Optimizer.from_state_dict(opt.state_dict())
    after = np.random.get_state()  # noqa: NPY002
    assert before[0] == after[0] and np.array_equal(before[1], after[1]) and before[2:] == after[2:]


def test_cma_es_writes_no_file_and_reads_no_signals_file(tmp_path, monkeypatch):
    work, tmp = tmp_path / "work", tmp_path / "tmp"
    work.mkdir()
    tmp.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setenv("TMPDIR", str(tmp))
    # pycma reads versatile options from ./cma_signals.in by default; this one would stop it.
    (work / "cma_signals.in").write_text("{'tolx': 1e9, 'maxiter': 2}\n")
    opt = make_optimizer("cma-es", np.zeros(4), rng=np.random.default_rng(0), diagonal=False)
    drive(opt, rosenbrock, 50)
    assert opt.n_batches == 50 and not opt.stop()
    Optimizer.from_state_dict(opt.state_dict())
    assert os.listdir(work) == ["cma_signals.in"]
    assert os.listdir(tmp) == []


def test_cma_es_emits_no_warning_where_pycma_warns():
    # Separable CMA-ES in the network's dimension on an ill-conditioned quadratic: here pycma
    # warns (about clipped diagonal-decoding updates, from about iteration 400); the wrapper
    # must not let it through.
    centre = np.random.default_rng(3).normal(size=302)
    scales = np.linspace(1.0, 100.0, 302)
    opt = make_optimizer("cma-es", np.zeros(302), rng=np.random.default_rng(1))
    assert opt.popsize == 21
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        drive(opt, lambda X: ((X - centre) ** 2 * scales).sum(axis=1), 450)
        opt.tell(X := opt.ask(), np.full(21, np.inf))  # all diverged: ranked last, no warning
    assert opt.n_batches == 451 and np.isfinite(opt.best[1]) and X.shape == (21, 302)


# --------------------------------------------------------------------------------------------
# Centred ranks, the antithetic batch
# --------------------------------------------------------------------------------------------


def test_centered_ranks_against_scipy():
    rng = np.random.default_rng(0)
    for L in (rng.normal(size=9), np.array([3.0, 1.0, 3.0, np.inf, 1.0, np.inf]), np.ones(4)):
        expected = (rankdata(L, method="average") - 1) / (L.size - 1) - 0.5
        assert np.allclose(centered_ranks(L), expected, rtol=0, atol=1e-15)
    u = centered_ranks(rng.normal(size=10))
    assert u.min() == -0.5 and u.max() == 0.5 and abs(u.sum()) < 1e-12
    with pytest.raises(ValueError, match="NaN"):
        centered_ranks(np.array([1.0, np.nan]))


@pytest.mark.parametrize("name", ["openai-es", "ars"])
def test_batches_are_the_mean_and_antithetic_pairs(name):
    opt = make_optimizer(name, np.linspace(-1, 1, 7), rng=np.random.default_rng(0))
    for _ in range(4):
        mean = opt.current
        X = opt.ask()
        pairs = opt.settings.to_dict().get("n_pairs") or opt.settings.to_dict()["n_directions"]
        assert X.shape == (2 * pairs + 1, 7)
        assert np.array_equal(X[0], mean)
        assert np.allclose(X[1::2] + X[2::2], 2 * mean, rtol=0, atol=1e-14)
        f = sphere(X)
        opt.tell(X, f)
        x, loss = opt.evaluated_mean  # type: ignore[attr-defined]
        assert np.array_equal(x, mean) and loss == f[0]
        assert not np.array_equal(opt.current, mean)  # the mean moved


# --------------------------------------------------------------------------------------------
# OpenAI-ES
# --------------------------------------------------------------------------------------------


def test_openai_es_update_matches_an_independent_computation():
    # Adam (Kingma & Ba 2015, Algorithm 1) on the estimator of the ES paper, recomputed from
    # the batch. The implementation uses the efficient form at the end of Kingma & Ba's §2 (as
    # Salimans et al.'s code does): epsilon is added to sqrt(v) before the bias correction, which
    # is Algorithm 1 with epsilon / sqrt(1 - beta2^t).
    s = OpenAIESSettings(n_pairs=6, sigma=0.1, learning_rate=0.03, weight_decay=0.01)
    opt = OpenAIES(np.linspace(0.0, 1.0, 5), rng=np.random.default_rng(4), settings=s)
    theta, m, v = opt.current, np.zeros(5), np.zeros(5)
    for t in range(1, 6):
        X = opt.ask()
        f = rosenbrock(X)
        opt.tell(X, f)
        eps = (X[1::2] - X[2::2]) / (2 * s.sigma)
        u = (rankdata(f[1:], method="average") - 1) / (2 * s.n_pairs - 1) - 0.5
        g = sum((u[2 * i] - u[2 * i + 1]) * eps[i] for i in range(s.n_pairs))
        g = g / (2 * s.n_pairs * s.sigma) + s.weight_decay * theta
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g**2
        m_hat, v_hat = m / (1 - 0.9**t), v / (1 - 0.999**t)
        eps_hat = 1e-8 / np.sqrt(1 - 0.999**t)
        theta = theta - s.learning_rate * m_hat / (np.sqrt(v_hat) + eps_hat)
        assert np.allclose(opt.current, theta, rtol=0, atol=1e-9)


def test_openai_es_sgd_update_and_invariance_to_the_loss_scale():
    s = OpenAIESSettings(n_pairs=4, sigma=0.05, learning_rate=0.01, update="sgd")
    opt = OpenAIES(np.zeros(3), rng=np.random.default_rng(1), settings=s)
    X = opt.ask()
    f = sphere(X)
    opt.tell(X, f)
    eps = (X[1::2] - X[2::2]) / (2 * s.sigma)
    u = (rankdata(f[1:]) - 1) / 7 - 0.5
    g = ((u[0::2] - u[1::2])[:, None] * eps).sum(axis=0) / (8 * s.sigma)
    assert np.allclose(opt.current, -s.learning_rate * g, rtol=0, atol=1e-12)
    # Fitness shaping by ranks: any increasing transformation of the loss gives the same run.
    runs = []
    for g_ in (sphere, lambda X: 1e6 * np.sqrt(sphere(X)) + 3.0):
        runs.append(
            drive(make_optimizer("openai-es", np.zeros(4), rng=np.random.default_rng(2)), g_, 20)
        )
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(
    "settings, iterations",
    [
        ({"n_pairs": 10, "sigma": 0.02, "learning_rate": 0.02}, 300),  # Adam: measured <= 150
        ({"n_pairs": 10, "sigma": 0.05, "learning_rate": 0.005, "update": "sgd"}, 300),  # <= 175
    ],
)
def test_openai_es_approaches_the_minimum_of_the_sphere_in_ten_dimensions(
    seed, settings, iterations
):
    opt = make_optimizer(
        "openai-es",
        np.full(10, -1.0),  # f = 22.5
        rng=np.random.default_rng(seed),
        max_iterations=iterations,
        **settings,
    )
    run(opt, sphere)
    assert opt.stop() == {"max_iterations": iterations}
    assert opt.n_evaluations == iterations * 21
    assert opt.best[1] < 1e-3
    assert opt.evaluated_mean[1] < 1e-3  # type: ignore[attr-defined]


def test_openai_es_settings_are_validated():
    with pytest.raises(ValueError, match=r"beta2 = 1.0: must be a number in \[0, 1\)"):
        OpenAIESSettings(beta2=1.0)
    with pytest.raises(ValueError, match=r"update = 'rmsprop'.*'adam', 'sgd'"):
        OpenAIESSettings(update="rmsprop")
    with pytest.raises(ValueError, match=r"n_pairs = 0: must be an integer >= 1"):
        OpenAIESSettings(n_pairs=0)
    with pytest.raises(ValueError, match=r"weight_decay = -0.1.*>= 0"):
        OpenAIESSettings(weight_decay=-0.1)


# --------------------------------------------------------------------------------------------
# ARS
# --------------------------------------------------------------------------------------------


def ars_step_by_hand(X: np.ndarray, f: np.ndarray, s: ARSSettings) -> np.ndarray:
    """Mania et al. 2018, Algorithm 1, V1-t, written for rewards r = -loss."""
    theta = X[0]
    delta = (X[1::2] - X[2::2]) / (2 * s.noise)
    r_plus, r_minus = -f[1::2], -f[2::2]
    b = s.n_directions if s.n_top is None else s.n_top
    order = sorted(range(s.n_directions), key=lambda k: -max(r_plus[k], r_minus[k]))[:b]
    sigma_r = np.std(np.concatenate([r_plus[order], r_minus[order]]))
    step = sum((r_plus[k] - r_minus[k]) * delta[k] for k in order)
    return theta + s.step_size / (b * sigma_r) * step


@pytest.mark.parametrize("n_top", [None, 3, 1])
def test_ars_update_matches_algorithm_1(n_top):
    s = ARSSettings(n_directions=6, n_top=n_top, step_size=0.05, noise=0.1)
    opt = ARS(np.linspace(-1.0, 0.5, 4), rng=np.random.default_rng(6), settings=s)
    for _ in range(5):
        X = opt.ask()
        f = rosenbrock(X)
        opt.tell(X, f)
        assert np.allclose(opt.current, ars_step_by_hand(X, f, s), rtol=0, atol=1e-12)


def test_ars_handles_diverged_and_equal_losses():
    s = ARSSettings(n_directions=3, step_size=0.1, noise=0.1)
    opt = ARS(np.zeros(2), rng=np.random.default_rng(0), settings=s)
    X = opt.ask()
    opt.tell(X, np.full(7, np.nan))  # nothing finite: no move
    assert np.array_equal(opt.current, np.zeros(2))
    X = opt.ask()
    opt.tell(X, np.full(7, 2.0))  # sigma_R = 0: every difference is 0, no move
    assert np.array_equal(opt.current, np.zeros(2))
    X = opt.ask()
    f = sphere(X)
    f_div = f.copy()
    f_div[[2, 5]] = np.inf  # diverged: counted as the worst finite perturbation loss
    opt.tell(X, f_div)
    f_fill = f.copy()
    f_fill[[2, 5]] = np.max(np.delete(f[1:], [1, 4]))
    assert np.allclose(opt.current, ars_step_by_hand(X, f_fill, s), rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(
    "settings, tol",
    [
        ({"n_directions": 10, "step_size": 0.05, "noise": 0.05}, 1e-3),  # V1: measured <= 61
        ({"n_directions": 10, "n_top": 5, "step_size": 0.02, "noise": 0.02}, 1e-2),  # <= 93
    ],
)
def test_ars_approaches_the_minimum_of_the_sphere_in_ten_dimensions(seed, settings, tol):
    opt = make_optimizer(
        "ars", np.full(10, -1.0), rng=np.random.default_rng(seed), max_iterations=150, **settings
    )
    run(opt, sphere)
    assert opt.stop() == {"max_iterations": 150} and opt.n_evaluations == 150 * 21
    assert opt.best[1] < tol


def test_ars_settings_are_validated():
    assert ARSSettings().top == 8 and ARSSettings(n_top=3).top == 3
    with pytest.raises(ValueError, match=r"n_top = 9: must be <= n_directions = 8 or None"):
        ARSSettings(n_top=9)
    with pytest.raises(ValueError, match=r"noise = -1.*> 0"):
        ARSSettings(noise=-1)


# --------------------------------------------------------------------------------------------
# All three
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", POPULATION)
def test_seeds_determine_the_run(name):
    def asks(seed: int) -> list[np.ndarray]:
        opt = make_optimizer(name, np.full(4, 0.2), rng=np.random.default_rng(seed))
        return drive(opt, rosenbrock, 12)

    a, b, c = asks(3), asks(3), asks(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("name", POPULATION)
def test_settings_round_trip_through_make_optimizer(name, tmp_path):
    cls = {"cma-es": CMAES, "openai-es": OpenAIES, "ars": ARS}[name]
    defaults = cls.settings_class()
    assert type(defaults).from_dict(defaults.to_dict()) == defaults
    changed = defaults.replace(max_evaluations=50)
    opt = make_optimizer(name, np.zeros(3), rng=np.random.default_rng(0), **changed.to_dict())
    assert isinstance(opt, cls) and opt.settings == changed
    run(opt, sphere)
    assert opt.stop() == {"max_evaluations": 50}
    assert load_state(save_state(tmp_path / name, opt)).stop() == {"max_evaluations": 50}
