"""CMA-ES restarted at the best point (``hopper.optim.restart``): the ask/tell contract, the
restart rule against a hand-written loop over :class:`hopper.optim.cmaes.CMAES`, resume."""

from __future__ import annotations

import numpy as np
import pytest

from hopper.optim import load_state, save_state
from hopper.optim.cmaes import CMAES, CMAESSettings
from hopper.optim.restart import RestartCMAES, RestartCMAESSettings

SETTINGS = RestartCMAESSettings(sigma0=0.3, popsize=4, diagonal=False)


def _plateau(X: np.ndarray) -> np.ndarray:
    """A loss flat away from the origin, so CMA-ES stops (flat fitness) and restarts."""
    r = np.sqrt(np.sum(X * X, axis=1))
    return np.where(r < 0.2, r, 1.0)


def _hand_loop(x0, warm, seed, batches):
    """The restart rule written out with CMAES (as the ceiling search did before)."""
    rng = np.random.default_rng(seed)
    first = np.stack([x0, warm])
    losses = _plateau(first)
    j = int(np.argmin(losses))
    best_x, best = first[j].copy(), float(losses[j])
    opt = CMAES(best_x, rng=rng, settings=CMAESSettings(sigma0=0.3, popsize=4, diagonal=False))
    asked, restarts = [first], 0
    for _ in range(batches):
        X = opt.ask()
        f = _plateau(X)
        asked.append(X)
        j = int(np.argmin(f))
        if f[j] < best:
            best_x, best = X[j].copy(), float(f[j])
        opt.tell(X, f)
        if opt.stop():
            opt = CMAES(best_x, rng=rng, settings=opt.cma_settings)
            restarts += 1
    return asked, restarts


def test_first_batch_is_the_starting_candidates_then_cma_es_restarts_at_the_best() -> None:
    x0 = np.array([1.0, -1.0, 0.5])
    warm = np.array([0.5, 0.5, 0.5])
    opt = RestartCMAES(x0, rng=np.random.default_rng(4), settings=SETTINGS, candidates=[warm])
    X = opt.ask()
    np.testing.assert_array_equal(X, np.stack([x0, warm]))
    opt.tell(X, _plateau(X))
    asked = [X]
    for _ in range(40):
        X = opt.ask()
        asked.append(X)
        opt.tell(X, _plateau(X))
    ref, restarts = _hand_loop(x0, warm, 4, 40)
    opt.ask()  # a restart starts at the next ask, once the stopped run has been told
    assert restarts >= 1 and opt.restarts == restarts and opt.generations == 40
    for a, b in zip(asked, ref, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("pause", [0, 1, 7])
def test_saved_state_resumes_bit_identically(pause: int, tmp_path) -> None:
    def make() -> RestartCMAES:
        return RestartCMAES(np.ones(3), rng=np.random.default_rng(9), settings=SETTINGS)

    a, b = make(), make()
    for _ in range(pause):
        X = a.ask()
        a.tell(X, _plateau(X))
        Y = b.ask()
        b.tell(Y, _plateau(Y))
    a.ask()  # a pending batch is part of the state
    resumed = load_state(save_state(tmp_path / "state", a))
    assert isinstance(resumed, RestartCMAES)
    for _ in range(12):
        X, Y = resumed.ask(), b.ask()
        np.testing.assert_array_equal(X, Y)
        resumed.tell(X, _plateau(X))
        b.tell(Y, _plateau(Y))
    assert resumed.restarts == b.restarts and resumed.best[1] == b.best[1]


def test_limits_and_validation() -> None:
    opt = RestartCMAES(
        np.ones(2), rng=np.random.default_rng(0), settings=SETTINGS.replace(max_evaluations=10)
    )
    while not opt.stop():
        X = opt.ask()
        opt.tell(X, _plateau(X))
    assert opt.stop() == {"max_evaluations": 10} and opt.n_evaluations >= 10
    with pytest.raises(ValueError, match="n >= 2"):
        RestartCMAES(np.ones(1), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="candidates"):
        RestartCMAES(np.ones(2), rng=np.random.default_rng(0), candidates=np.ones(3))
    with pytest.raises(ValueError, match="max_restarts"):
        RestartCMAESSettings(max_restarts=-1)
