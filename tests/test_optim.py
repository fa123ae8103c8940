"""Tests of the ask/tell optimisers: the contract over every registered one, then each algorithm
against hand-computed steps and independent references (scipy's Nelder-Mead)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.optimize import minimize

from hopper.optim import (
    ARS,
    CMAES,
    OPTIMIZERS,
    LineSearch,
    LineSearchSettings,
    NelderMead,
    OpenAIES,
    Optimizer,
    SimplexSettings,
    coefficients,
    filter_line,
    load_state,
    make_optimizer,
    run,
    save_state,
    select_on_line,
)
from hopper.optim.simplex import STANDARD

N = 5

#: Small settings so that the registered optimisers stop within a few dozen batches. An optimiser
#: registered later and missing here runs with its defaults (the tests cap it by batches).
SMALL: dict[str, dict] = {
    "line-search": {"n_directions": 6, "n_samples": 9},
    "nelder-mead": {"max_iterations": 60},
}

NAMES = sorted(OPTIMIZERS)


def make(name: str, *, seed: int = 0, x0: np.ndarray | None = None, **kw) -> Optimizer:
    x = np.full(N, 0.3) if x0 is None else x0
    return make_optimizer(name, x, rng=np.random.default_rng(seed), **{**SMALL.get(name, {}), **kw})


_ROT = np.linalg.qr(np.random.default_rng(42).normal(size=(N, N)))[0]
_SCALES = np.linspace(1.0, 5.0, N)
_CENTRE = np.linspace(-0.4, 0.6, N)


def bumpy(X: np.ndarray) -> np.ndarray:
    """A rotated, anisotropic quadratic with a ripple: (k, N) -> (k,), row by row the same bits
    whatever the batch (no BLAS)."""
    Z = ((X - _CENTRE)[:, :, None] * _ROT[None]).sum(axis=1)
    return (_SCALES * Z**2).sum(axis=1) + 0.05 * np.sin(7.0 * X).sum(axis=1)


def drive(opt: Optimizer, f, rounds: int) -> list[np.ndarray]:
    """Up to ``rounds`` ask/tell rounds (fewer if it stops); returns the asked batches."""
    asks = []
    for _ in range(rounds):
        if opt.stop():
            break
        X = opt.ask()
        asks.append(X)
        opt.tell(X, f(X))
    return asks


def assert_states_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert isinstance(b[key], np.ndarray), key
            assert a[key].dtype == b[key].dtype, key
            assert np.array_equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key


# --------------------------------------------------------------------------------------------
# The contract, over every registered optimiser
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_ask_returns_a_batch_and_repeats_it_until_told(name):
    opt = make(name)
    X = opt.ask()
    assert X.dtype == np.float64 and X.ndim == 2 and X.shape[0] >= 1 and X.shape[1] == N
    assert np.all(np.isfinite(X))
    X[...] = 99.0  # the caller's copy; the pending batch must not change
    again = opt.ask()
    assert not np.array_equal(again, X)
    assert np.array_equal(again, opt.ask())
    opt.tell(again, bumpy(again))
    assert opt.n_evaluations == again.shape[0] and opt.n_batches == 1


@pytest.mark.parametrize("name", NAMES)
def test_tell_validates_its_arguments(name):
    opt = make(name)
    with pytest.raises(RuntimeError, match="without a pending ask"):
        opt.tell(np.zeros((1, N)), np.zeros(1))
    X = opt.ask()
    k = X.shape[0]
    f = bumpy(X)
    with pytest.raises(ValueError, match="shape"):
        opt.tell(np.vstack([X, X[:1]]), np.append(f, 0.0))
    changed = X.copy()
    changed[0, 0] += 1e-12
    with pytest.raises(ValueError, match="differs"):
        opt.tell(changed, f)
    with pytest.raises(ValueError, match=r"losses has shape"):
        opt.tell(X, np.append(f, 0.0))
    with pytest.raises(ValueError, match=r"losses has shape"):
        opt.tell(X, f[:, None])
    with pytest.raises(ValueError, match="-inf"):
        opt.tell(X, np.where(np.arange(k) == 0, -np.inf, f))
    with pytest.raises(ValueError, match="real numbers"):
        opt.tell(X, np.array(["a"] * k))
    # Failed tells change nothing: the batch is still pending and can be told.
    assert opt.n_evaluations == 0
    opt.tell(X, f)
    assert opt.n_evaluations == k
    assert opt.best[1] == f.min()


@pytest.mark.parametrize("name", NAMES)
def test_nan_losses_count_as_worst(name):
    opt = make(name)
    X = opt.ask()
    opt.tell(X, np.full(X.shape[0], np.nan))  # documented: NaN is +inf, not an error
    x, loss = opt.best
    assert loss == math.inf
    assert opt.n_evaluations == X.shape[0]
    X = opt.ask()
    f = np.full(X.shape[0], np.nan)
    f[-1] = 3.0
    opt.tell(X, f)
    x, loss = opt.best
    assert loss == 3.0 and np.array_equal(x, X[-1])


@pytest.mark.parametrize("name", NAMES)
def test_best_is_monotone_and_an_evaluated_point(name):
    opt = make(name)
    history: list[float] = []
    seen = []
    for _ in range(40):
        if opt.stop():
            break
        X = opt.ask()
        seen.append(X)
        opt.tell(X, bumpy(X))
        history.append(opt.best[1])
    assert len(history) >= 5
    assert np.all(np.diff(history) <= 0)
    x, loss = opt.best
    assert any(np.any(np.all(B == x, axis=1)) for B in seen)
    assert loss == bumpy(x[None])[0]
    assert loss == min(float(bumpy(B).min()) for B in seen)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("pause", ["after_tell", "after_ask"])
def test_saved_state_resumes_bit_identically(name, pause, tmp_path):
    rounds, split = 100, 4  # long enough for SMALL settings to stop after the resume
    reference = make(name, seed=7)
    ref_asks = drive(reference, bumpy, rounds)

    opt = make(name, seed=7)
    first = drive(opt, bumpy, split)
    if pause == "after_ask":
        opt.ask()  # saved with a batch pending: it must come back as the next ask
    path = save_state(tmp_path / "state", opt)
    assert path.suffix == ".npz" and path.exists()
    with np.load(path, allow_pickle=False) as z:  # plain arrays and JSON, no pickle
        json.loads(str(z["meta"][()]))
    resumed = load_state(path)
    assert type(resumed) is type(opt)
    assert_states_equal(resumed.state_dict(), opt.state_dict())
    del opt
    rest = drive(resumed, bumpy, rounds - split)

    asks = first + rest
    assert len(asks) == len(ref_asks)
    if name in SMALL:
        assert reference.stop() and resumed.stop() == reference.stop()
    assert all(np.array_equal(a, b) for a, b in zip(asks, ref_asks, strict=True))
    assert_states_equal(resumed.state_dict(), reference.state_dict())
    assert resumed.best[1] == reference.best[1]
    assert np.array_equal(resumed.best[0], reference.best[0])


@pytest.mark.parametrize("name", NAMES)
def test_state_dict_is_arrays_plus_plain_json(name):
    opt = make(name, seed=3)
    drive(opt, bumpy, 5)
    state = opt.state_dict()
    scalars = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    json.dumps(scalars)  # without a default hook: plain Python types only
    for key, value in state.items():
        if isinstance(value, np.ndarray):
            assert value.dtype.kind in "biuf", key
    twin = Optimizer.from_state_dict(state)
    assert type(twin).from_state_dict(state).name == name
    X, Y = twin.ask(), opt.ask()
    assert np.array_equal(X, Y)


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_run(name):
    a, b = make(name, seed=11), make(name, seed=11)
    asks_a, asks_b = drive(a, bumpy, 15), drive(b, bumpy, 15)
    assert all(np.array_equal(x, y) for x, y in zip(asks_a, asks_b, strict=True))
    assert a.best[1] == b.best[1] and a.n_evaluations == b.n_evaluations


@pytest.mark.parametrize("name", NAMES)
def test_stop_is_a_dict_and_ends_the_run(name):
    opt = make(name)
    assert opt.stop() == {}
    x, loss = run(opt, bumpy, max_evaluations=3000)
    reasons = opt.stop()
    assert (x, loss)[1] == opt.best[1]
    # Each reason names a criterion and its value.
    assert all(
        isinstance(k, str) and k and isinstance(v, str | int | float | bool)
        for k, v in reasons.items()
    ), reasons
    if name in SMALL:  # small settings: the optimiser's own criteria end the run
        assert reasons
    if reasons:  # a criterion ended the run before the budget, and no more can be asked
        with pytest.raises(RuntimeError, match="stopped"):
            opt.ask()
    else:  # only the budget ended it
        assert opt.n_evaluations >= 3000


@pytest.mark.parametrize("name", NAMES)
def test_run_respects_an_evaluation_budget(name):
    opt = make(name, seed=1)
    first = opt.ask().shape[0]
    budget = first + 1
    run(opt, bumpy, max_evaluations=budget)
    assert budget <= opt.n_evaluations < budget + max(first, N + 1)


def test_run_hands_the_batch_function_a_read_only_array():
    def evil(X):
        X[0, 0] = 5.0
        return bumpy(X)

    with pytest.raises(ValueError, match="read-only"):
        run(make("nelder-mead"), evil)


def test_registry_and_factory():
    assert OPTIMIZERS == {
        "line-search": LineSearch,
        "nelder-mead": NelderMead,
        "cma-es": CMAES,
        "openai-es": OpenAIES,
        "ars": ARS,
    }
    for name, cls in OPTIMIZERS.items():
        assert cls.name == name
        assert isinstance(make_optimizer(name, np.zeros(3), rng=np.random.default_rng(0)), cls)
    with pytest.raises(ValueError, match=r"'bfgs'.*line-search, nelder-mead"):
        make_optimizer("bfgs", np.zeros(3), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"unknown setting.*\['n_lines'\].*n_directions"):
        make_optimizer("line-search", np.zeros(3), rng=np.random.default_rng(0), n_lines=3)
    with pytest.raises(TypeError, match="rng"):
        NelderMead(np.zeros(3), rng=0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="SimplexSettings"):
        NelderMead(np.zeros(3), rng=np.random.default_rng(0), settings=LineSearchSettings())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x0"):
        NelderMead(np.array([0.0, np.nan]), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="x0"):
        NelderMead(np.zeros((2, 2)), rng=np.random.default_rng(0))


def test_load_state_rejects_other_files(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_state(tmp_path / "missing.npz")
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ValueError, match="needs 'meta'"):
        load_state(other)
    state = make("nelder-mead").state_dict()
    state["class"] = "simulated-annealing"
    with pytest.raises(ValueError, match="simulated-annealing"):
        Optimizer.from_state_dict(state)
    with pytest.raises(ValueError, match="not LineSearch"):
        LineSearch.from_state_dict(make("nelder-mead").state_dict())
    del state["best_x"]
    state["class"] = "nelder-mead"
    with pytest.raises(ValueError, match="best_x"):
        Optimizer.from_state_dict(state)


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------


def test_settings_errors_name_field_value_and_allowed():
    with pytest.raises(ValueError, match=r"n_samples = 40.*odd"):
        LineSearchSettings(n_samples=40)
    with pytest.raises(ValueError, match=r"filter_kernel = 'median'.*'gaussian', 'boxcar'"):
        LineSearchSettings(filter_kernel="median")
    with pytest.raises(ValueError, match=r"filter_width = 1.5.*whole number"):
        LineSearchSettings(filter_kernel="boxcar", filter_width=1.5)
    with pytest.raises(ValueError, match=r"step_max = 0.0.*> 0"):
        LineSearchSettings(step_max=0.0)
    with pytest.raises(ValueError, match=r"n_directions = True.*integer >= 1"):
        LineSearchSettings(n_directions=True)
    with pytest.raises(ValueError, match=r"xtol = -1.*>= 0"):
        SimplexSettings(xtol=-1)
    with pytest.raises(ValueError, match=r"max_iterations = 0.*integer >= 1 or None"):
        SimplexSettings(max_iterations=0)
    with pytest.raises(ValueError, match=r"adaptive = 'yes'.*True or False or None"):
        SimplexSettings(adaptive="yes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"initial_step = nan"):
        SimplexSettings(initial_step=float("nan"))


def test_settings_round_trip_and_presets():
    for s in (LineSearchSettings(n_samples=21, accept="improving"), SimplexSettings.strict()):
        assert type(s).from_dict(json.loads(json.dumps(s.to_dict()))) == s
        with pytest.raises(dataclasses.FrozenInstanceError):
            s.n_samples = 3  # type: ignore[misc, union-attr]
    assert SimplexSettings(max_iterations=np.int64(7)).max_iterations == 7
    assert type(SimplexSettings(xtol=1).xtol) is float
    loose, strict = SimplexSettings.loose(), SimplexSettings.strict()
    assert loose.xtol > strict.xtol and loose.ftol > strict.ftol
    assert loose.max_iterations is not None and strict.max_iterations is None
    assert SimplexSettings.loose(ftol=0.5, speculative=False).ftol == 0.5
    assert SimplexSettings().replace(xtol=0.25).xtol == 0.25
    with pytest.raises(ValueError, match="unknown setting"):
        SimplexSettings.strict(tolerance=1.0)


# --------------------------------------------------------------------------------------------
# Line search (§5.2)
# --------------------------------------------------------------------------------------------


def grid(n: int = 81) -> np.ndarray:
    m = (n - 1) // 2
    return (np.arange(n) - m) / m


def hump_and_spike(s: np.ndarray) -> np.ndarray:
    """Loss with a broad basin of depth 1 at s = 0.5 and a twice as deep one-sample spike at
    s = -0.5."""
    loss = -np.exp(-0.5 * ((s - 0.5) / 0.15) ** 2)
    loss[np.abs(s + 0.5) < 1e-9] = -2.0
    return loss


def test_select_on_line_prefers_a_broad_basin_to_a_narrow_spike():
    s = grid(81)
    loss = hump_and_spike(s)
    assert abs(s[np.argmin(loss)] + 0.5) < 1e-9  # the raw minimum is the spike
    j = select_on_line(s, loss, filter_width=3.0, neighbourhood=2)
    assert abs(s[j] - 0.5) < 1e-9  # the raw best near the filtered optimum: the basin's floor
    j = select_on_line(s, loss, filter_width=2.0, neighbourhood=1, kernel="boxcar")
    assert abs(s[j] - 0.5) < 1e-9
    # Without the filter the selection is the plain argmin: it is the filter that decides.
    assert select_on_line(s, loss, filter_width=0.0, neighbourhood=0) == np.argmin(loss)


def test_select_on_line_takes_the_raw_best_in_the_neighbourhood():
    s = grid(41)
    ripple = np.where(np.arange(41) % 3 == 0, -0.05, 0.0)  # a dip every third sample
    loss = (s - 0.31) ** 2 + ripple
    smooth = filter_line(loss, filter_width=2.0)
    j0 = int(np.argmin(smooth))
    for nb in (0, 1, 2, 4):
        lo, hi = max(0, j0 - nb), min(41, j0 + nb + 1)
        expected = lo + int(np.argmin(loss[lo:hi]))
        assert select_on_line(s, loss, filter_width=2.0, neighbourhood=nb) == expected


def test_select_on_line_handles_divergence_and_ties():
    s = grid(21)
    loss = (s - 0.5) ** 2
    loss[14:17] = np.nan  # diverged near the minimum: never selected, neighbours penalised
    j = select_on_line(s, loss, filter_width=1.0, neighbourhood=1)
    assert np.isfinite(loss[j]) and abs(j - 15) >= 2
    assert select_on_line(s, np.full(21, np.nan), filter_width=1.0, neighbourhood=1) == 10
    assert select_on_line(s, np.zeros(21), filter_width=1.0, neighbourhood=3) == 10  # stay put
    with pytest.raises(ValueError, match="equally spaced"):
        select_on_line(s**3, loss, filter_width=1.0, neighbourhood=1)
    with pytest.raises(ValueError, match="-inf"):
        select_on_line(s, -np.inf * np.ones(21), filter_width=1.0, neighbourhood=1)


def test_filter_line_against_direct_averages():
    rng = np.random.default_rng(0)
    L = rng.normal(size=15)
    assert np.allclose(filter_line(np.full(15, 2.5), filter_width=3.0), 2.5)
    box = filter_line(L, filter_width=1.0, kernel="boxcar")
    assert np.allclose(box[1:-1], (L[:-2] + L[1:-1] + L[2:]) / 3)
    assert np.isclose(box[0], L[:2].mean()) and np.isclose(box[-1], L[-2:].mean())
    sym = np.concatenate([L[:7], L[7:8], L[:7][::-1]])
    g = filter_line(sym, filter_width=2.0)
    assert np.allclose(g, g[::-1])
    w = np.exp(-0.5 * (np.arange(-6, 7) / 2.0) ** 2)
    assert np.isclose(g[7], (w * sym[1:14]).sum() / w.sum())  # 3 sigma = 6 samples each side
    assert np.array_equal(filter_line(L, filter_width=0.0), L)


def one_d_line_search(x0: float, loss_1d, **kw) -> LineSearch:
    opt = LineSearch(
        np.array([x0]),
        rng=np.random.default_rng(0),
        settings=LineSearchSettings(n_directions=1, n_samples=41, step_max=1.0, **kw),
    )
    run(opt, lambda X: loss_1d(X[:, 0]))
    return opt


@pytest.mark.parametrize("accept", ["selected", "improving"])
def test_line_search_in_one_dimension_moves_into_the_broad_basin(accept):
    opt = one_d_line_search(0.0, hump_and_spike, accept=accept, filter_width=2.0)
    assert abs(opt.current[0] - 0.5) < 1e-12
    assert opt.best[1] == -2.0  # the spike was evaluated, and is the best raw point ...
    assert opt.current_loss > opt.best[1]  # ... but not where the search went
    assert opt.stop() == {"n_directions": 1}


def test_accept_policies_differ_when_the_current_point_is_a_spike():
    def loss(w):
        return np.where(np.abs(w) < 1e-9, -2.0, -np.exp(-0.5 * ((w - 0.6) / 0.15) ** 2))

    selected = one_d_line_search(0.0, loss, accept="selected")
    improving = one_d_line_search(0.0, loss, accept="improving")
    assert abs(selected.current[0] - 0.6) < 1e-12 and selected.current_loss > -2.0
    assert improving.current[0] == 0.0 and improving.current_loss == -2.0
    assert selected.history["moved"].tolist() == [True]
    assert improving.history["moved"].tolist() == [False]


@pytest.mark.parametrize("accept", ["selected", "improving"])
def test_line_search_improves_a_quadratic_in_ten_dimensions(accept):
    rng = np.random.default_rng(5)
    centre = rng.normal(size=10) * 0.3
    scales = np.linspace(1.0, 3.0, 10)

    def f(X):
        return ((X - centre) ** 2 * scales).sum(axis=1)

    opt = make_optimizer("line-search", np.zeros(10), rng=rng, n_directions=40, accept=accept)
    _, loss = run(opt, f)
    start = f(np.zeros((1, 10)))[0]
    assert opt.current_loss < 0.25 * start
    assert loss <= opt.current_loss
    assert opt.n_evaluations == 40 * 41
    centre_losses = opt.history["losses"][:, 20]  # loss of the current point on each line
    if accept == "improving":
        assert np.all(np.diff(centre_losses) <= 0)


@pytest.mark.parametrize("mode", ["gaussian", "coordinate"])
@pytest.mark.parametrize("step_mode", ["absolute", "relative"])
def test_line_search_records_and_replays_its_lines(mode, step_mode):
    x0 = np.linspace(-1.0, 1.0, 7)
    opt = make_optimizer(
        "line-search",
        x0,
        rng=np.random.default_rng(2),
        n_directions=5,
        n_samples=11,
        step_max=0.5,
        direction=mode,
        step_mode=step_mode,
    )
    asks, starts = [], []
    while not opt.stop():
        starts.append(opt.current)
        X = opt.ask()
        asks.append(X)
        opt.tell(X, bumpy7(X))
    h = opt.history
    unit = (np.arange(11) - 5) / 5
    assert h["directions"].shape == (5, 7) and h["losses"].shape == (5, 11)
    for i, X in enumerate(asks):
        d = h["directions"][i]
        assert np.isclose(np.linalg.norm(d), 1.0)
        if mode == "coordinate":
            assert np.count_nonzero(d) == 1
        scale = 0.5 * (np.linalg.norm(starts[i]) if step_mode == "relative" else 1.0)
        assert np.isclose(h["scale"][i], scale)
        assert np.array_equal(X[5], starts[i])
        assert np.allclose(X, starts[i] + np.outer(scale * unit, d), rtol=0, atol=1e-15)
        assert np.array_equal(h["losses"][i], bumpy7(X))
        moved_to = X[h["selected"][i]]
        following = starts[i + 1] if i + 1 < len(asks) else opt.current
        assert np.array_equal(following, moved_to)
    assert opt.stop() == {"n_directions": 5}
    assert opt.n_evaluations == 55


def bumpy7(X: np.ndarray) -> np.ndarray:
    return ((X - 0.2) ** 2).sum(axis=1) + 0.1 * np.cos(5.0 * X).sum(axis=1)


# --------------------------------------------------------------------------------------------
# Downhill simplex (§5)
# --------------------------------------------------------------------------------------------


def rosenbrock(X: np.ndarray) -> np.ndarray:
    return 100.0 * (X[:, 1] - X[:, 0] ** 2) ** 2 + (1.0 - X[:, 0]) ** 2


ROSEN_X0 = np.array([-1.2, 1.0])


def simplex_path(opt: NelderMead, f) -> list[tuple[np.ndarray, np.ndarray]]:
    """Run to the end; the sorted simplex after every completed iteration."""
    path = []
    while not opt.stop():
        before = opt.n_iterations
        X = opt.ask()
        opt.tell(X, f(X))
        if opt.n_iterations != before:
            path.append(opt.simplex)
    return path


@pytest.mark.parametrize("speculative", [True, False])
def test_nelder_mead_solves_rosenbrock_within_a_few_times_scipys_evaluations(speculative):
    tol = {"xtol": 1e-8, "ftol": 1e-8}
    opt = make_optimizer(
        "nelder-mead", ROSEN_X0, rng=np.random.default_rng(0), speculative=speculative, **tol
    )
    x, loss = run(opt, rosenbrock)
    assert np.max(np.abs(x - 1.0)) < 1e-6 and loss < 1e-12
    assert opt.stop() == {"xtol": 1e-8, "ftol": 1e-8}
    ref = minimize(
        lambda z: rosenbrock(z[None])[0],
        ROSEN_X0,
        method="Nelder-Mead",
        options={"xatol": 1e-8, "fatol": 1e-8},
    )
    assert ref.success and np.max(np.abs(ref.x - 1.0)) < 1e-6
    if speculative:  # every iteration evaluates all four candidate points
        assert opt.n_evaluations <= 3 * ref.nfev and opt.n_evaluations <= 700
    else:
        assert opt.n_evaluations <= 1.2 * ref.nfev and opt.n_evaluations <= 300


def test_sequential_nelder_mead_follows_scipys_path_from_the_same_simplex():
    step = 0.1
    opt = NelderMead(
        ROSEN_X0,
        rng=np.random.default_rng(0),
        settings=SimplexSettings(initial_step=step, speculative=False, xtol=1e-8, ftol=1e-8),
    )
    ours = [v[0].copy() for v, _ in simplex_path(opt, rosenbrock)]
    theirs = []
    minimize(
        lambda z: rosenbrock(z[None])[0],
        ROSEN_X0,
        method="Nelder-Mead",
        callback=lambda intermediate_result: theirs.append(intermediate_result.x.copy()),
        options={
            "xatol": 1e-8,
            "fatol": 1e-8,
            "initial_simplex": np.vstack([ROSEN_X0, ROSEN_X0 + step * np.eye(2)]),
        },
    )
    assert len(ours) == len(theirs) > 50
    assert np.allclose(ours, theirs, rtol=0, atol=1e-10)


@pytest.mark.parametrize("n, f", [(2, rosenbrock), (12, lambda X: ((X - 0.3) ** 2).sum(1))])
def test_batched_and_sequential_simplices_are_bit_identical(n, f):
    x0 = np.full(n, -0.5) if n > 2 else ROSEN_X0
    runs = {}
    for speculative in (True, False):
        settings = SimplexSettings(speculative=speculative, xtol=1e-6, ftol=1e-9)
        opt = NelderMead(x0, rng=np.random.default_rng(0), settings=settings)
        runs[speculative] = (simplex_path(opt, f), opt)
    (path_b, batched), (path_s, sequential) = runs[True], runs[False]
    assert len(path_b) == len(path_s) > 20
    for (vb, fb), (vs, fs) in zip(path_b, path_s, strict=True):
        assert np.array_equal(vb, vs) and np.array_equal(fb, fs)
    assert batched.step_counts == sequential.step_counts
    shrinks = batched.step_counts["shrink"]
    assert batched.n_evaluations == (n + 1) + 4 * batched.n_iterations + n * shrinks
    assert sequential.n_evaluations < batched.n_evaluations


def crafted(speculative: bool) -> tuple[NelderMead, dict]:
    """A 2-D simplex (0,0), (1,0), (0,1) with losses 0, 1, 2 and its candidate points, by hand:
    centroid (0.5, 0), worst (0, 1)."""
    opt = NelderMead(
        np.zeros(2),
        rng=np.random.default_rng(0),
        settings=SimplexSettings(initial_step=1.0, speculative=speculative),
    )
    X = opt.ask()
    assert np.array_equal(X, [[0, 0], [1, 0], [0, 1]])
    opt.tell(X, np.array([0.0, 1.0, 2.0]))
    points = {"r": (1.0, -1.0), "e": (1.5, -2.0), "oc": (0.75, -0.5), "ic": (0.25, 0.5)}
    return opt, points


@pytest.mark.parametrize("speculative", [True, False])
@pytest.mark.parametrize(
    "values, step, new_vertex",
    [
        ({"r": -1.0, "e": -2.0}, "expand", (1.5, -2.0)),
        ({"r": -1.0, "e": -1.0}, "reflect", (1.0, -1.0)),  # expansion not better: reflection
        ({"r": 0.5}, "reflect", (1.0, -1.0)),
        ({"r": 0.0}, "reflect", (1.0, -1.0)),  # ties the best: accepted, ranked after it
        ({"r": 1.5, "oc": 1.5}, "outside_contraction", (0.75, -0.5)),  # f_oc <= f_r accepted
        ({"r": 1.0, "oc": 0.9}, "outside_contraction", (0.75, -0.5)),  # f_r ties f_n: contract
        ({"r": 2.5, "ic": 1.9}, "inside_contraction", (0.25, 0.5)),
        ({"r": 1.5, "oc": 1.6}, "shrink", None),
        ({"r": 2.0, "ic": 2.0}, "shrink", None),  # f_ic must be strictly below the worst
    ],
)
def test_nelder_mead_decision_logic_on_a_hand_computed_step(speculative, values, step, new_vertex):
    opt, points = crafted(speculative)
    table = {points[k]: v for k, v in values.items()}
    default = 50.0  # for speculative points the decision does not need
    shrunk = np.array([[0.5, 0.0], [0.0, 0.5]])  # halfway to the best vertex

    X = opt.ask()
    assert X.shape == ((4, 2) if speculative else (1, 2))
    assert np.array_equal(X, [points[k] for k in ("r", "e", "oc", "ic")][: len(X)])
    shrank = False
    while opt.n_iterations == 0:
        X = opt.ask()
        if np.array_equal(X, shrunk):
            opt.tell(X, np.array([0.7, 0.8]))
            shrank = True
            break
        rows = [tuple(x) for x in X]
        assert set(rows) <= set(points.values())
        if not speculative:  # the sequential method asks only for what it needs
            assert rows[0] in table
        opt.tell(X, np.array([table.get(r, default) for r in rows]))

    vertices, losses = opt.simplex
    assert shrank == (step == "shrink")
    if shrank:
        assert np.array_equal(vertices, [[0, 0], [0.5, 0], [0, 0.5]])
        assert np.array_equal(losses, [0.0, 0.7, 0.8])
    else:
        assert sorted(map(tuple, vertices)) == sorted([(0.0, 0.0), (1.0, 0.0), new_vertex])
        assert np.all(np.diff(losses) >= 0)
        assert tuple(vertices[0]) == (0.0, 0.0) or losses[0] < 0.0  # old vertex wins ties
    assert opt.n_iterations == 1
    assert opt.step_counts[step] == 1 and sum(opt.step_counts.values()) == 1


@pytest.mark.parametrize("adaptive", [False, True])
def test_nelder_mead_converges_on_a_convex_quadratic_in_ten_dimensions(adaptive):
    rng = np.random.default_rng(9)
    Q = np.linalg.qr(rng.normal(size=(10, 10)))[0]
    H = Q @ np.diag(np.linspace(1.0, 10.0, 10)) @ Q.T
    centre = rng.normal(size=10)

    def f(X):
        D = X - centre
        return 0.5 * np.einsum("ki,ij,kj->k", D, H, D)

    opt = make_optimizer(
        "nelder-mead", np.zeros(10), rng=rng, adaptive=adaptive, xtol=1e-8, ftol=1e-14
    )
    x, loss = run(opt, f)
    assert opt.adaptive is adaptive
    assert "xtol" in opt.stop() and "max_iterations" not in opt.stop()
    assert np.max(np.abs(x - centre)) < 1e-5 and loss < 1e-10


def test_nelder_mead_orders_ties_oldest_first():
    opt = NelderMead(
        np.zeros(3), rng=np.random.default_rng(0), settings=SimplexSettings(initial_step=1.0)
    )
    X = opt.ask()
    opt.tell(X, np.array([1.0, 0.5, 1.0, 0.5]))
    vertices, losses = opt.simplex
    assert np.array_equal(vertices, X[[1, 3, 0, 2]]) and np.array_equal(losses, [0.5, 0.5, 1, 1])


def test_nelder_mead_coefficients_and_initial_simplex():
    assert NelderMead(np.zeros(10), rng=np.random.default_rng(0)).coefficients == STANDARD
    big = NelderMead(np.zeros(302), rng=np.random.default_rng(0))
    n = 302
    assert big.adaptive
    assert big.coefficients == (1.0, 1.0 + 2 / n, 0.75 - 0.5 / n, 1.0 - 1 / n)
    assert coefficients(2, adaptive=True) == STANDARD  # Gao & Han reduce to the standard at n=2
    with pytest.raises(ValueError, match="n >= 2"):
        NelderMead(
            np.zeros(1), rng=np.random.default_rng(0), settings=SimplexSettings(adaptive=True)
        )
    x0 = np.array([1.0, -2.0, 3.0])
    opt = make_optimizer("nelder-mead", x0, rng=np.random.default_rng(0), initial_step=0.25)
    X = opt.ask()
    assert np.array_equal(X, np.vstack([x0, x0 + 0.25 * np.eye(3)]))


def test_nelder_mead_budgets_and_divergent_regions():
    opt = make_optimizer("nelder-mead", ROSEN_X0, rng=np.random.default_rng(0), max_iterations=5)
    run(opt, rosenbrock)
    assert opt.stop() == {"max_iterations": 5} and opt.n_iterations == 5
    opt = make_optimizer("nelder-mead", ROSEN_X0, rng=np.random.default_rng(0), max_evaluations=20)
    run(opt, rosenbrock)
    assert opt.stop() == {"max_evaluations": 20} and 20 <= opt.n_evaluations < 24

    def walled(X):  # a simulation "diverges" (NaN) beyond x_0 = 1.5; the minimum is inside
        out = ((X - 1.0) ** 2).sum(axis=1)
        out[X[:, 0] > 1.5] = np.nan
        return out

    opt = make_optimizer("nelder-mead", np.array([1.4, 0.0]), rng=np.random.default_rng(0))
    x, loss = run(opt, walled)
    assert "xtol" in opt.stop() and np.max(np.abs(x - 1.0)) < 1e-3 and loss < 1e-6
