"""OpenAI-style evolution strategies (Salimans, Ho, Chen, Sidor & Sutskever 2017,
arXiv:1703.03864), as ask/tell.

A search gradient of the Gaussian-smoothed loss ``E_ε[L(θ + σ ε)]`` is estimated from
antithetic ("mirrored") pairs ``θ ± σ ε_i``, ``ε_i ~ N(0, I)``, ``i = 1 ... P``, with the losses
replaced by their centred ranks (fitness shaping), both as in the paper:

    u = centred ranks of the 2P losses, in [-0.5, 0.5]  (ties share their mean rank)
    g = 1 / (2 P σ) · Σ_i (u_i⁺ - u_i⁻) ε_i  +  weight_decay · θ

and ``θ`` follows Adam (Kingma & Ba 2015, the paper's choice) or plain SGD on ``g``. Ranks make
the step invariant to any increasing transformation of the loss and bound the influence of
outliers; ``+inf`` (a diverged simulation) is simply the worst rank. ``weight_decay`` is an L2
penalty on ``θ`` (the paper's implementation has one); it is 0 by default. The paper's code
folds the ``1/σ`` of the estimator into the learning rate; here it is explicit, which matters
only for ``update="sgd"`` (Adam's step does not depend on the scale of ``g``).

The mean itself is not one of the perturbations, so every batch also holds it, as row 0: the
batch is ``[θ, θ + σ ε_1, θ - σ ε_1, ..., θ + σ ε_P, θ - σ ε_P]`` (``2P + 1`` rows). Its loss
plays no part in the update; it keeps :attr:`~hopper.optim.base.Optimizer.best` honest (the mean
is often better than every perturbation) and is reported by
:attr:`AntitheticSearch.evaluated_mean`. :attr:`~AntitheticSearch.current` is the updated mean,
which the next batch will evaluate.

:class:`AntitheticSearch` holds what this and :class:`hopper.optim.ars.ARS` share: the batch
layout, the evaluated mean, the budgets and the state.
"""

from __future__ import annotations

import dataclasses
import math
from abc import abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from hopper.optim.base import Optimizer, Settings, _fail, check_choice, check_float, check_int

UPDATES = ("adam", "sgd")


def centered_ranks(losses: Any) -> np.ndarray:
    """Ranks of ``losses`` scaled to ``[-0.5, 0.5]``; equal losses share their mean rank.

    Parameters
    ----------
    losses : (m,) array_like, m >= 2
        Real values, ``+inf`` allowed (ranked last), no NaN.

    Returns
    -------
    (m,) float64
        ``rank / (m - 1) - 0.5`` with ranks ``0 ... m-1`` in increasing loss: the lowest loss
        gets ``-0.5``, the highest ``+0.5``; they sum to 0.
    """
    L = np.asarray(losses, dtype=np.float64)
    if L.ndim != 1 or L.size < 2 or np.any(np.isnan(L)):
        raise ValueError(f"losses must be 1-D, at least 2 values, no NaN; got shape {L.shape}")
    _, inverse, counts = np.unique(L, return_inverse=True, return_counts=True)
    first = np.cumsum(counts) - counts  # rank of the first member of each group of ties
    return (first + 0.5 * (counts - 1))[inverse] / (L.size - 1) - 0.5


class AntitheticSearch(Optimizer):
    """Shared part of :class:`OpenAIES` and :class:`~hopper.optim.ars.ARS` (abstract).

    Subclasses give ``_n_pairs()``, ``_scale()`` (the perturbation's standard deviation) and
    ``_step(plus, minus, noise)``, which moves ``self._mean`` from the ``(P,)`` losses of
    ``θ + scale·noise`` and ``θ - scale·noise``; their settings have ``max_iterations`` and
    ``max_evaluations``. ``stop()`` reports ``{"max_iterations": m}`` and/or
    ``{"max_evaluations": m}``.
    """

    def __init__(
        self, x0: Any, *, rng: np.random.Generator, settings: Settings | None = None
    ) -> None:
        super().__init__(x0, rng=rng, settings=settings)
        self._mean = self._x0.copy()
        self._noise: np.ndarray | None = None  # (P, n) of the pending batch
        self._last_mean = self._x0.copy()
        self._last_mean_loss = math.inf
        self._iterations = 0

    @abstractmethod
    def _n_pairs(self) -> int:
        """``P``, the antithetic pairs per batch."""

    @abstractmethod
    def _scale(self) -> float:
        """Standard deviation of the perturbations (coordinate units)."""

    @abstractmethod
    def _step(self, plus: np.ndarray, minus: np.ndarray, noise: np.ndarray) -> None:
        """Update ``self._mean`` from the losses ``(P,)`` of ``θ ± scale · noise``."""

    # -- results -----------------------------------------------------------------------------

    @property
    def current(self) -> np.ndarray:
        """``(n,)``: the mean ``θ`` (after the last update, so not yet evaluated)."""
        return self._mean.copy()

    @property
    def evaluated_mean(self) -> tuple[np.ndarray, float]:
        """``(x (n,), loss)``: the mean as evaluated in the last batch (row 0), i.e. before the
        last update; ``(x0, inf)`` before any batch."""
        return self._last_mean.copy(), self._last_mean_loss

    @property
    def n_iterations(self) -> int:
        """Updates of the mean so far (one per tell)."""
        return self._iterations

    # -- ask/tell ----------------------------------------------------------------------------

    def _ask(self) -> np.ndarray:
        noise = self._rng.standard_normal((self._n_pairs(), self.dimension))
        self._noise = noise
        delta = self._scale() * noise
        X = np.empty((2 * noise.shape[0] + 1, self.dimension))
        X[0] = self._mean
        X[1::2] = self._mean + delta
        X[2::2] = self._mean - delta
        return X

    def _tell(self, X: np.ndarray, losses: np.ndarray) -> None:
        assert self._noise is not None
        self._last_mean = X[0].copy()
        self._last_mean_loss = float(losses[0])
        self._step(losses[1::2], losses[2::2], self._noise)
        self._noise = None
        self._iterations += 1

    def _stop(self) -> dict[str, Any]:
        S: Any = self._settings
        reasons: dict[str, Any] = {}
        if S.max_iterations is not None and self._iterations >= S.max_iterations:
            reasons["max_iterations"] = S.max_iterations
        if S.max_evaluations is not None and self.n_evaluations >= S.max_evaluations:
            reasons["max_evaluations"] = S.max_evaluations
        return reasons

    # -- state -------------------------------------------------------------------------------

    def _state_extra(self) -> dict[str, Any]:
        return {
            "mean": self._mean.copy(),
            "noise": None if self._noise is None else self._noise.copy(),
            "last_mean": self._last_mean.copy(),
            "last_mean_loss": self._last_mean_loss,
            "n_iterations": self._iterations,
        }

    def _load_extra(self, state: Mapping[str, Any]) -> None:
        n = self.dimension
        self._mean = self._vector(state, "mean", (n,))
        self._last_mean = self._vector(state, "last_mean", (n,))
        self._noise = None if state["noise"] is None else self._vector(state, "noise", None)
        if (self._noise is None) != (self._pending is None) or (
            self._noise is not None and self._noise.shape != (self._n_pairs(), n)
        ):
            raise ValueError("optimiser state's noise does not match its pending batch")
        self._last_mean_loss = float(state["last_mean_loss"])
        self._iterations = int(state["n_iterations"])

    @staticmethod
    def _vector(state: Mapping[str, Any], key: str, shape: tuple[int, ...] | None) -> np.ndarray:
        a = np.array(state[key], dtype=np.float64)
        if shape is not None and a.shape != shape:
            raise ValueError(f"optimiser state has {key} of shape {a.shape}; expected {shape}")
        return a


@dataclasses.dataclass(frozen=True)
class OpenAIESSettings(Settings):
    """Hyper-parameters of :class:`OpenAIES`.

    Attributes
    ----------
    n_pairs : int >= 1, default 25
        Antithetic pairs ``P`` per batch; a batch has ``2 P + 1`` rows (the mean first).
    sigma : float > 0, default 0.02
        Perturbation standard deviation ``σ`` (coordinate units); 0.02 in the paper's MuJoCo
        runs (its code's ``noise_stdev``).
    learning_rate : float > 0, default 0.01
        Adam's step size ``α`` (0.01 in the paper's MuJoCo runs) or SGD's learning rate.
    update : {"adam", "sgd"}, default "adam"
        How the mean follows the estimated gradient: Adam, or ``θ -= learning_rate · g``.
    beta1, beta2 : float in [0, 1), defaults 0.9 and 0.999
        Adam's decay rates of the first and second moment estimates.
    epsilon : float > 0, default 1e-8
        Adam's denominator offset.
    weight_decay : float >= 0, default 0.0
        L2 coefficient: ``weight_decay · θ`` is added to the gradient estimate (the paper's
        code's ``l2coeff``, 0.005 in its MuJoCo runs).
    max_iterations : int >= 1 or None, default 1000
        Batches (updates) before stopping; ``None``: no limit.
    max_evaluations : int >= 1 or None, default None
        Stop once this many losses have been told (checked between batches); ``None``: no
        limit.
    """

    n_pairs: int = 25
    sigma: float = 0.02
    learning_rate: float = 0.01
    update: str = "adam"
    beta1: float = 0.9
    beta2: float = 0.999
    epsilon: float = 1e-8
    weight_decay: float = 0.0
    max_iterations: int | None = 1000
    max_evaluations: int | None = None

    def __post_init__(self) -> None:
        check_int(self, "n_pairs", minimum=1)
        check_float(self, "sigma", positive=True)
        check_float(self, "learning_rate", positive=True)
        check_choice(self, "update", UPDATES)
        for beta in ("beta1", "beta2"):
            check_float(self, beta, minimum=0.0)
            if getattr(self, beta) >= 1.0:
                _fail(self, beta, getattr(self, beta), "a number in [0, 1)")
        check_float(self, "epsilon", positive=True)
        check_float(self, "weight_decay", minimum=0.0)
        check_int(self, "max_iterations", minimum=1, allow_none=True)
        check_int(self, "max_evaluations", minimum=1, allow_none=True)


class OpenAIES(AntitheticSearch):
    """Evolution strategy of Salimans et al. 2017 (see the module docstring)."""

    name: ClassVar[str] = "openai-es"
    settings_class: ClassVar[type[Settings]] = OpenAIESSettings

    def __init__(
        self,
        x0: Any,
        *,
        rng: np.random.Generator,
        settings: OpenAIESSettings | None = None,
    ) -> None:
        super().__init__(x0, rng=rng, settings=settings)
        self._m = np.zeros(self.dimension)  # Adam's moment estimates
        self._v = np.zeros(self.dimension)

    @property
    def es_settings(self) -> OpenAIESSettings:
        """The settings, typed."""
        assert isinstance(self._settings, OpenAIESSettings)
        return self._settings

    def _n_pairs(self) -> int:
        return self.es_settings.n_pairs

    def _scale(self) -> float:
        return self.es_settings.sigma

    def _step(self, plus: np.ndarray, minus: np.ndarray, noise: np.ndarray) -> None:
        S = self.es_settings
        u = centered_ranks(np.concatenate([plus, minus]))
        P = plus.size
        g = (u[:P] - u[P:]) @ noise / (2 * P * S.sigma) + S.weight_decay * self._mean
        if S.update == "sgd":
            self._mean = self._mean - S.learning_rate * g
            return
        t = self._iterations + 1  # this update's number, from 1
        self._m = S.beta1 * self._m + (1.0 - S.beta1) * g
        self._v = S.beta2 * self._v + (1.0 - S.beta2) * g * g
        a = S.learning_rate * math.sqrt(1.0 - S.beta2**t) / (1.0 - S.beta1**t)
        self._mean = self._mean - a * self._m / (np.sqrt(self._v) + S.epsilon)

    def _state_extra(self) -> dict[str, Any]:
        return {**super()._state_extra(), "adam_m": self._m.copy(), "adam_v": self._v.copy()}

    def _load_extra(self, state: Mapping[str, Any]) -> None:
        super()._load_extra(state)
        n = self.dimension
        self._m = self._vector(state, "adam_m", (n,))
        self._v = self._vector(state, "adam_v", (n,))
