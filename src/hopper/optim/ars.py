"""Augmented Random Search (Mania, Guy & Recht 2018, NeurIPS, arXiv:1803.07055), as ask/tell.

ARS V1-t of the paper's Algorithm 1, for losses (the paper maximises rewards ``r = -L``): draw
``N`` directions ``δ_k ~ N(0, I)``, evaluate ``θ ± ν δ_k``, keep the ``b`` directions whose better
side is best (smallest ``min(L_k⁺, L_k⁻)``), and step

    θ ← θ - α / (b σ_R) · Σ_{k in top b} (L_k⁺ - L_k⁻) δ_k

where ``σ_R`` is the standard deviation of the ``2b`` losses used. With ``b = N`` this is V1.
The V2 variants also whiten the policy's *observations* with running statistics; here the
optimiser sees only a weight vector, the observations exist only inside the objective (the
simulated hopper's states, which the network scales with its own ``input_shift``/
``input_scale``), so V2 does not apply and is not implemented.

Details the paper leaves open, and the choices made here:

* losses that are ``+inf`` (a diverged simulation) are replaced, for the update only, by the
  worst finite loss among the ``2N`` perturbations: as bad as anything seen, without making a
  difference infinite. If none is finite, or if ``σ_R = 0`` (the ``2b`` losses are all equal,
  so every difference is 0), the mean does not move;
* ties in the ranking of directions keep the lower index first (a stable sort);
* as in :mod:`hopper.optim.es`, every batch also evaluates the mean, as row 0:
  ``[θ, θ + ν δ_1, θ - ν δ_1, ..., θ + ν δ_N, θ - ν δ_N]`` (``2N + 1`` rows), for
  :attr:`~hopper.optim.base.Optimizer.best` and
  :attr:`~hopper.optim.es.AntitheticSearch.evaluated_mean`; its loss plays no part in the
  update.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from hopper.optim.base import Settings, _fail, check_float, check_int
from hopper.optim.es import AntitheticSearch


@dataclasses.dataclass(frozen=True)
class ARSSettings(Settings):
    """Hyper-parameters of :class:`ARS`.

    Attributes
    ----------
    n_directions : int >= 1, default 8
        Directions ``N`` per batch; a batch has ``2 N + 1`` rows (the mean first).
    n_top : int >= 1 or None, default None
        Directions ``b <= N`` used in the update; ``None``: all ``N`` (ARS V1).
    step_size : float > 0, default 0.02
        ``α`` (coordinate units: a step is ``α`` times a combination of unit-variance
        directions normalised by ``σ_R``).
    noise : float > 0, default 0.03
        Exploration noise ``ν``: standard deviation of the perturbations (coordinate units).
    max_iterations : int >= 1 or None, default 1000
        Batches (updates) before stopping; ``None``: no limit.
    max_evaluations : int >= 1 or None, default None
        Stop once this many losses have been told (checked between batches); ``None``: no
        limit.
    """

    n_directions: int = 8
    n_top: int | None = None
    step_size: float = 0.02
    noise: float = 0.03
    max_iterations: int | None = 1000
    max_evaluations: int | None = None

    def __post_init__(self) -> None:
        check_int(self, "n_directions", minimum=1)
        check_int(self, "n_top", minimum=1, allow_none=True)
        if self.n_top is not None and self.n_top > self.n_directions:
            _fail(self, "n_top", self.n_top, f"<= n_directions = {self.n_directions} or None")
        check_float(self, "step_size", positive=True)
        check_float(self, "noise", positive=True)
        check_int(self, "max_iterations", minimum=1, allow_none=True)
        check_int(self, "max_evaluations", minimum=1, allow_none=True)

    @property
    def top(self) -> int:
        """``b``, the directions used in each update."""
        return self.n_directions if self.n_top is None else self.n_top


class ARS(AntitheticSearch):
    """Augmented Random Search V1-t (see the module docstring)."""

    name: ClassVar[str] = "ars"
    settings_class: ClassVar[type[Settings]] = ARSSettings

    def __init__(
        self,
        x0: Any,
        *,
        rng: np.random.Generator,
        settings: ARSSettings | None = None,
    ) -> None:
        super().__init__(x0, rng=rng, settings=settings)

    @property
    def ars_settings(self) -> ARSSettings:
        """The settings, typed."""
        assert isinstance(self._settings, ARSSettings)
        return self._settings

    def _n_pairs(self) -> int:
        return self.ars_settings.n_directions

    def _scale(self) -> float:
        return self.ars_settings.noise

    def _step(self, plus: np.ndarray, minus: np.ndarray, noise: np.ndarray) -> None:
        S = self.ars_settings
        both = np.concatenate([plus, minus])
        finite = np.isfinite(both)
        if not finite.any():
            return
        both = np.where(finite, both, both[finite].max())
        plus, minus = both[: plus.size], both[plus.size :]
        top = np.argsort(np.minimum(plus, minus), kind="stable")[: S.top]
        sigma_r = float(np.std(np.concatenate([plus[top], minus[top]])))
        if sigma_r == 0.0:
            return
        direction = (plus[top] - minus[top]) @ noise[top]
        self._mean = self._mean - S.step_size / (S.top * sigma_r) * direction
