"""CMA-ES through pycma (Hansen), as ask/tell with exact resume and no global state.

The covariance matrix adaptation evolution strategy (Hansen & Ostermeier 2001, Evol. Comput.
9:159; the tutorial Hansen 2016, arXiv:1604.00772) samples ``popsize`` points from
``N(m, σ² C)``, ranks them and moves ``m``, ``σ`` and ``C`` towards the better ones. This module
wraps ``cma.CMAEvolutionStrategy`` of the ``cma`` package (pycma) without changing its algorithm;
it only fixes how pycma is driven:

* **Separable by default.** For the paper's 9-25-2 network (n = 302) a full ``C`` has 45 753
  free entries and learns slowly; ``diagonal=True`` (pycma's ``CMA_diagonal=True``, the
  separable CMA-ES of Ros & Hansen 2008, PPSN X) adapts one variance per weight, with a
  covariance learning rate (n + 2)/3 times larger, in linear time and memory.
  ``diagonal=False`` is the full covariance.
* **Randomness from the generator passed in.** pycma draws its standard normal samples from its
  option ``randn``; it is set to the optimiser's ``numpy.random.Generator``, and pycma's ``seed``
  is switched off, so pycma neither seeds nor draws from NumPy's global generator. Mirrored sampling
  (pycma's default for ``popsize < 6``) is switched off, because pycma rounds the number of
  mirrors with the global generator.
* **Silent.** ``verbose=-9``, no display, no data logger (``verb_log=0``; the logger writes only
  when ``optimize``/``fmin`` call it, which never happens here), no signals file read from the
  working directory (``signals_filename=''``). Nothing is printed and no file is written.
  pycma's warnings, which concern its own numerics (e.g. a clipped update of the diagonal
  decoding on an ill-conditioned problem), are silenced inside ask and tell.
* **One ``stop()`` per iteration.** pycma's termination check has side effects (it counts
  flat-fitness iterations), so it runs exactly once after every ``tell`` and is cached;
  :meth:`CMAES.stop` may be called any number of times.

Exact resume without pickle. pycma's state is a tree of Python objects that only pickle can
store, and a pickle file executes code when read. The state here is instead what *determines*
the run: ``x0``, the settings, the generator's state at construction and every told loss. On
load the strategy is rebuilt and the whole run replayed, ask by ask (the asks regenerate from the
generator; the told losses are fed back); a SHA-256 digest chained over every asked batch and the
generator's final state must then match the saved ones, so a replay that diverged (another pycma
or NumPy version, another BLAS) is an error, never a silent change of run. Replay costs one
pycma ask/tell per iteration, without evaluations (with the full covariance its
eigendecompositions dominate), small next to the simulations of a batch (``popsize``
candidates times every training start; see benchmarks/README.md, section "CMA-ES resume").
The state holds the ``n_evaluations`` told losses (8 bytes each), not the asked points.

Losses: ``+inf`` (a diverged simulation; the base class turns ``NaN`` into it) is passed to
pycma as is; pycma ranks it last. ``current`` is the distribution mean ``m``, which is not
evaluated (pycma's ``xfavorite``); :attr:`~hopper.optim.base.Optimizer.best` is the best
evaluated sample.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any, ClassVar, NoReturn

import numpy as np

from hopper.optim.base import (
    Optimizer,
    Settings,
    check_bool,
    check_float,
    check_int,
    rng_from_state,
    rng_state,
)

#: pycma's termination reasons renamed to this package's settings where they mean the same.
_RENAMED_REASONS = {"maxiter": "max_iterations"}

#: Start of the digest chain over the asked batches.
_DIGEST_SEED = hashlib.sha256(b"hopper-cma-es-asks").hexdigest()


def _cma() -> Any:
    """The ``cma`` module, imported on first use (only this optimiser needs it)."""
    try:
        import cma
    except ImportError:  # pragma: no cover - cma is a locked dependency
        raise ImportError(
            "optimizer 'cma-es' needs the 'cma' package (pycma): pip install cma"
        ) from None
    return cma


@contextmanager
def _quiet() -> Iterator[None]:
    """Silence pycma's warnings, which are about its own numerics (e.g. a clipped diagonal
    update) and give the caller of ask/tell nothing to act on."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", module=r"cma(\.|$)")
        yield


def _plain(value: Any) -> Any:
    """A pycma termination value as plain JSON-able Python."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    return repr(value)


def _chain(digest: str, X: np.ndarray) -> str:
    """The next digest: SHA-256 of the previous one and the batch's little-endian bytes."""
    data = np.ascontiguousarray(X, dtype="<f8")
    return hashlib.sha256(
        digest.encode("ascii") + repr(data.shape).encode() + data.tobytes()
    ).hexdigest()


@dataclasses.dataclass(frozen=True)
class CMAESSettings(Settings):
    """Hyper-parameters of :class:`CMAES`.

    Attributes
    ----------
    sigma0 : float > 0, default 0.1
        Initial step size ``σ`` (coordinate units): the first samples are ``x0 + σ0 z``,
        ``z ~ N(0, I)``. Hansen's advice: about a quarter of the range where the optimum may be.
    popsize : int >= 2 or None, default None
        Samples per iteration ``λ``; ``None``: pycma's default ``4 + ⌊3 ln n⌋`` (21 for
        n = 302, 10 for n = 10).
    diagonal : bool, default True
        Separable CMA-ES (pycma ``CMA_diagonal=True``): a diagonal covariance; ``False``: full.
    max_evaluations : int >= 1 or None, default None
        Stop once this many losses have been told (checked between batches); ``None``: no limit.
    max_iterations : int >= 1 or None, default None
        Iterations (batches) before stopping; ``None``: pycma's default
        ``100 + 150 (n + 3)² // √λ``.
    tolfun : float >= 0, default 1e-11
        pycma's ``tolfun``: stop when the range of the last batch's losses and the range of
        the best losses of the last ``10 + 30 n/λ`` iterations are both below it (loss units).
    tolx : float >= 0, default 1e-11
        pycma's ``tolx``: stop when every coordinate's standard deviation and evolution path
        are below ``tolx`` (coordinate units).
    tolflatfitness : int >= 0, default 1
        pycma's ``tolflatfitness``: stop after more than this many consecutive iterations whose
        best loss equals the loss at the 75th percentile of the batch (a plateau).

    pycma's other termination criteria keep their defaults and are reported under pycma's names
    (``tolstagnation``, ``tolfacupx``, ``noeffectcoord``, ...).
    """

    sigma0: float = 0.1
    popsize: int | None = None
    diagonal: bool = True
    max_evaluations: int | None = None
    max_iterations: int | None = None
    tolfun: float = 1e-11
    tolx: float = 1e-11
    tolflatfitness: int = 1

    def __post_init__(self) -> None:
        check_float(self, "sigma0", positive=True)
        check_int(self, "popsize", minimum=2, allow_none=True)
        check_bool(self, "diagonal")
        check_int(self, "max_evaluations", minimum=1, allow_none=True)
        check_int(self, "max_iterations", minimum=1, allow_none=True)
        check_float(self, "tolfun", minimum=0.0)
        check_float(self, "tolx", minimum=0.0)
        check_int(self, "tolflatfitness", minimum=0)


class CMAES(Optimizer):
    """CMA-ES (pycma) as ask/tell; see the module docstring for how pycma is driven.

    Every :meth:`ask` returns one pycma population ``(λ, n)``. ``stop()`` holds pycma's
    termination reasons (``{"tolfun": 1e-11}``, ``{"max_iterations": m}``, ...) and
    ``{"max_evaluations": m}``. :attr:`current` is the distribution mean.

    Needs ``n >= 2`` (pycma does not support one dimension).
    """

    name: ClassVar[str] = "cma-es"
    settings_class: ClassVar[type[Settings]] = CMAESSettings

    def __init__(
        self,
        x0: Any,
        *,
        rng: np.random.Generator,
        settings: CMAESSettings | None = None,
    ) -> None:
        super().__init__(x0, rng=rng, settings=settings)
        if self.dimension < 2:
            raise ValueError(
                f"x0 has dimension n = {self.dimension}; optimizer 'cma-es' needs n >= 2"
            )
        self._start()

    @property
    def cma_settings(self) -> CMAESSettings:
        """The settings, typed."""
        assert isinstance(self._settings, CMAESSettings)
        return self._settings

    def _start(self) -> None:
        """A fresh pycma strategy at ``x0``, drawing from ``self._rng`` from its current state."""
        S = self.cma_settings
        self._rng_initial = rng_state(self._rng)
        self._told: list[np.ndarray] = []
        self._digest = _DIGEST_SEED
        self._cma_reasons: dict[str, Any] = {}
        options: dict[str, Any] = {
            "CMA_diagonal": S.diagonal,
            "CMA_mirrors": 0,
            "tolfun": S.tolfun,
            "tolx": S.tolx,
            "tolflatfitness": S.tolflatfitness,
            "randn": self._randn,
            "seed": math.nan,  # pycma seeds NumPy's global generator unless told not to
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
            "verb_plot": 0,
            "signals_filename": "",
        }
        if S.popsize is not None:
            options["popsize"] = S.popsize
        if S.max_iterations is not None:
            options["maxiter"] = S.max_iterations
        cma = _cma()
        with _quiet():
            self._es = cma.CMAEvolutionStrategy(self._x0.copy(), S.sigma0, options)
        if not self._es.gp.isidentity:  # a bug: the genotype must be the point itself
            raise AssertionError("pycma uses a genotype-phenotype transformation")

    def _randn(self, *shape: int) -> np.ndarray:
        # pycma's ``randn(λ, n)``; looked up on self so that a reloaded generator is used.
        return self._rng.standard_normal(shape)

    # -- results -----------------------------------------------------------------------------

    @property
    def current(self) -> np.ndarray:
        """``(n,)``: the distribution mean ``m`` (``x0`` before the first tell); not evaluated."""
        return np.array(self._es.mean, dtype=np.float64)

    @property
    def sigma(self) -> float:
        """The current overall step size ``σ``."""
        return float(self._es.sigma)

    @property
    def popsize(self) -> int:
        """``λ``, the rows of every batch."""
        return int(self._es.popsize)

    @property
    def stds(self) -> np.ndarray:
        """``(n,)``: the sampling standard deviation of each coordinate, ``σ √C_ii``."""
        return np.array(self._es.stds, dtype=np.float64)

    @property
    def n_iterations(self) -> int:
        """pycma's iteration count (completed tells)."""
        return int(self._es.countiter)

    @property
    def strategy(self) -> Any:
        """The wrapped ``cma.CMAEvolutionStrategy``, for inspection only: asking or telling it
        directly breaks the replay that resumes a saved state."""
        return self._es

    # -- ask/tell ----------------------------------------------------------------------------

    def _ask(self) -> np.ndarray:
        with _quiet():
            return np.array(self._es.ask(), dtype=np.float64)

    def _tell(self, X: np.ndarray, losses: np.ndarray) -> None:
        with _quiet():
            self._es.tell(list(X), losses.tolist())
            # The one termination check of this iteration (it has side effects, see module doc).
            reasons = self._es.stop()
        self._told.append(losses.copy())
        self._digest = _chain(self._digest, X)
        self._cma_reasons = {_RENAMED_REASONS.get(k, k): _plain(v) for k, v in reasons.items()}

    def _stop(self) -> dict[str, Any]:
        reasons = dict(self._cma_reasons)
        limit = self.cma_settings.max_evaluations
        if limit is not None and self.n_evaluations >= limit:
            reasons["max_evaluations"] = limit
        return reasons

    # -- state -------------------------------------------------------------------------------

    def _state_extra(self) -> dict[str, Any]:
        told = np.concatenate(self._told) if self._told else np.zeros(0)
        return {
            "cma_version": str(_cma().__version__),
            "rng_initial": copy.deepcopy(self._rng_initial),
            "told_losses": told,
            "told_sizes": np.array([f.size for f in self._told], dtype=np.int64),
            "ask_digest": self._digest,
        }

    def _load_extra(self, state: Mapping[str, Any]) -> None:
        # Replay the run from the start (see the module docstring).
        losses = np.array(state["told_losses"], dtype=np.float64)
        sizes = np.array(state["told_sizes"], dtype=np.int64)
        if sizes.ndim != 1 or sizes.size != self.n_batches or int(sizes.sum()) != losses.size:
            raise ValueError(
                f"optimiser state has told_sizes {sizes.tolist()[:5]}... for "
                f"{losses.size} told losses; expected {self.n_batches} batches summing to it"
            )
        saved_rng = self._rng
        self._rng = rng_from_state(state["rng_initial"])
        self._start()
        saved_by = state["cma_version"]
        for f in np.split(losses, np.cumsum(sizes)[:-1]) if sizes.size else []:
            X = self._ask()
            if X.shape[0] != f.size:
                self._replay_failed(saved_by, f"a batch of {X.shape[0]} rows, not {f.size}")
            self._tell(X, f)
        if self._digest != state["ask_digest"]:
            self._replay_failed(saved_by, "different asked points")
        if self._pending is not None and not np.array_equal(self._ask(), self._pending):
            self._replay_failed(saved_by, "a different pending batch")
        if rng_state(self._rng) != rng_state(saved_rng):
            self._replay_failed(saved_by, "a different random generator state")

    @staticmethod
    def _replay_failed(saved_by: Any, what: str) -> NoReturn:
        raise ValueError(
            f"replaying the saved CMA-ES run gave {what}; it was saved with cma "
            f"{saved_by}, this is cma {_cma().__version__}: resume with the same versions"
        )
