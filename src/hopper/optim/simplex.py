"""Downhill simplex (Nelder & Mead 1965) as ask/tell, batched for a distributed evaluator.

Tedrake & Seung 2002 §5 find local optima with "the Downhill Simplex method [Numerical Recipes
§10.4] ... because we do not have analytical gradient information and because it can be
implemented efficiently with a distributed algorithm": once with "very loose convergence
criteria" at each horizon of the schedule, and finally at T = 5 s, forced "to truly converge".
:meth:`SimplexSettings.loose` and :meth:`SimplexSettings.strict` are those two presets.

Algorithm (the standard one of Lagarias, Reeds, Wright & Wright 1998, SIAM J. Optim. 9:112,
which is also scipy's): vertices sorted ``f_1 <= ... <= f_{n+1}``; centroid ``c`` of the best
``n``; with ``h = x_{n+1}``

=====================  ==========================  ============================================
point                  formula                     accepted when
=====================  ==========================  ============================================
reflection ``r``       ``c + α (c - h)``           ``f_1 <= f_r < f_n``
expansion ``e``        ``c + α β (c - h)``         ``f_r < f_1`` and ``f_e < f_r`` (else ``r``)
outside contraction    ``c + α γ (c - h)``         ``f_n <= f_r < f_{n+1}`` and ``f_oc <= f_r``
inside contraction     ``c - γ (c - h)``           ``f_r >= f_{n+1}`` and ``f_ic < f_{n+1}``
shrink                 ``x_1 + δ (x_i - x_1)``     when the contraction is not accepted
=====================  ==========================  ============================================

with the standard coefficients ``α, β, γ, δ = 1, 2, 1/2, 1/2``, or the dimension-adaptive ones
of Gao & Han 2012 (Comput. Optim. Appl. 51:259) ``1, 1 + 2/n, 3/4 - 1/(2n), 1 - 1/n``, which
keep the expansion and contraction from destroying the simplex's shape in high dimension: the
standard method stalls for n of a few tens, and the paper's network has n = 302. The default
(``adaptive=None``) uses them for ``n > 10``; for ``n = 2`` both sets coincide. After sorting,
ties keep the older vertex first (a stable sort with the new vertex last), Lagarias et al.'s
ordering rule.

Batching. With ``speculative=True`` (default) every iteration's :meth:`NelderMead.ask` returns
the four candidates ``r, e, oc, ic`` at once, so a parallel evaluator spends one round of wall
time per iteration instead of two; :meth:`NelderMead.tell` then applies exactly the decision
logic above (the extra values only feed :attr:`best`). This costs 4 evaluations per iteration
instead of 1 or 2. With ``speculative=False`` it asks one point at a time, as the sequential
method does. Both modes produce bit-identical simplices. A shrink is asked as its own batch of
the ``n`` new vertices. The first batch is the whole initial simplex: ``x0`` and
``x0 + initial_step e_i``.

Convergence (checked between iterations, as scipy does): ``max_i ||x_i - x_1||_inf <= xtol``
and ``max_i |f_i - f_1| <= ftol`` (both absolute, in coordinate and loss units).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple, Self

import numpy as np

from hopper.optim.base import Optimizer, Settings, check_bool, check_float, check_int

#: ``adaptive=None`` means adaptive coefficients for dimensions above this.
ADAPTIVE_ABOVE = 10

STEP_NAMES = ("reflect", "expand", "outside_contraction", "inside_contraction", "shrink")

_PHASES = ("initial", "iteration", "expand", "outside", "inside", "shrink")

#: Row of each second-step point in the batch of :meth:`NelderMead._candidates`.
_ROW = {"expand": 1, "outside": 2, "inside": 3}


class Coefficients(NamedTuple):
    """Nelder-Mead coefficients: reflection α, expansion β, contraction γ, shrink δ."""

    reflection: float
    expansion: float
    contraction: float
    shrink: float


STANDARD = Coefficients(1.0, 2.0, 0.5, 0.5)


def coefficients(n: int, *, adaptive: bool) -> Coefficients:
    """Standard coefficients, or Gao & Han's (2012) for dimension ``n >= 2``."""
    if not adaptive:
        return STANDARD
    if n < 2:
        raise ValueError(f"adaptive coefficients need dimension n >= 2; got n = {n}")
    return Coefficients(1.0, 1.0 + 2.0 / n, 0.75 - 1.0 / (2.0 * n), 1.0 - 1.0 / n)


@dataclasses.dataclass(frozen=True)
class SimplexSettings(Settings):
    """Hyper-parameters of :class:`NelderMead`.

    Attributes
    ----------
    initial_step : float, default 0.1
        Vertex ``i`` of the initial simplex is ``x0 + initial_step e_i`` (coordinate units).
    adaptive : bool or None, default None
        Gao & Han's dimension-adaptive coefficients; ``None``: iff ``n > 10``.
    speculative : bool, default True
        Ask reflection, expansion and both contractions as one batch of 4 (see module doc).
    xtol : float >= 0, default 1e-4
        Converged when every vertex is within ``xtol`` (max-norm) of the best one ...
    ftol : float >= 0, default 1e-4
        ... and every vertex loss within ``ftol`` of the best loss.
    max_iterations : int or None, default None
        Iterations (reflection steps, each possibly with a shrink) before stopping;
        ``None``: ``200 n``, scipy's default.
    max_evaluations : int or None, default None
        Stop once this many losses have been told (checked between batches, so the last batch
        may overshoot it); ``None``: no limit.
    """

    initial_step: float = 0.1
    adaptive: bool | None = None
    speculative: bool = True
    xtol: float = 1e-4
    ftol: float = 1e-4
    max_iterations: int | None = None
    max_evaluations: int | None = None

    def __post_init__(self) -> None:
        check_float(self, "initial_step", positive=True)
        check_bool(self, "adaptive", allow_none=True)
        check_bool(self, "speculative")
        check_float(self, "xtol", minimum=0.0)
        check_float(self, "ftol", minimum=0.0)
        check_int(self, "max_iterations", minimum=1, allow_none=True)
        check_int(self, "max_evaluations", minimum=1, allow_none=True)

    @classmethod
    def loose(cls, **overrides: Any) -> Self:
        """The paper's "very loose convergence criteria" (§5), run at every horizon.

        ``xtol = ftol = 1e-2`` and at most 1000 iterations (about 3 replacements per vertex
        for n = 302); the tolerances are absolute, so set them for the loss's scale.
        """
        return cls.from_dict({"xtol": 1e-2, "ftol": 1e-2, "max_iterations": 1000, **overrides})

    @classmethod
    def strict(cls, **overrides: Any) -> Self:
        """ "Force it to truly converge" (§5): ``xtol = 1e-8``, ``ftol = 1e-10``, 200 n
        iterations."""
        return cls.from_dict({"xtol": 1e-8, "ftol": 1e-10, "max_iterations": None, **overrides})


class NelderMead(Optimizer):
    """Downhill simplex minimiser (see the module docstring for the algorithm and batching).

    ``stop()`` reports ``{"xtol": xtol, "ftol": ftol}`` on convergence,
    ``{"max_iterations": m}`` or ``{"max_evaluations": m}`` on a budget (several at once if
    they coincide). :attr:`current` is the best vertex.
    """

    name: ClassVar[str] = "nelder-mead"
    settings_class: ClassVar[type[Settings]] = SimplexSettings

    def __init__(
        self,
        x0: Any,
        *,
        rng: np.random.Generator,
        settings: SimplexSettings | None = None,
    ) -> None:
        super().__init__(x0, rng=rng, settings=settings)
        self._derive()
        n = self.dimension
        sim = np.tile(self._x0, (n + 1, 1))
        i = np.arange(n)
        sim[i + 1, i] = self._x0 + self.nm_settings.initial_step
        self._sim = sim
        self._fsim = np.full(n + 1, np.inf)
        self._phase = "initial"
        self._xr: np.ndarray | None = None  # reflection point, while a second step is pending
        self._fr = np.inf
        self._iterations = 0
        self._counts = dict.fromkeys(STEP_NAMES, 0)

    def _derive(self) -> None:
        # Quantities fixed by the settings and the dimension (recomputed on load).
        S = self.nm_settings
        n = self.dimension
        self._adaptive = (n > ADAPTIVE_ABOVE) if S.adaptive is None else S.adaptive
        if self._adaptive and n < 2:
            raise ValueError(
                f"SimplexSettings.adaptive = {S.adaptive!r}: adaptive coefficients need n >= 2; "
                f"x0 has n = {n}"
            )
        self._coef = coefficients(n, adaptive=self._adaptive)
        self._max_iterations = 200 * n if S.max_iterations is None else S.max_iterations

    @property
    def nm_settings(self) -> SimplexSettings:
        """The settings, typed."""
        assert isinstance(self._settings, SimplexSettings)
        return self._settings

    # -- results -----------------------------------------------------------------------------

    @property
    def current(self) -> np.ndarray:
        """``(n,)``: the best vertex (``x0`` before the initial simplex is evaluated)."""
        return self._sim[0].copy()

    @property
    def simplex(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices (n+1, n), losses (n+1,))``, best first once evaluated (losses ``inf``
        before)."""
        return self._sim.copy(), self._fsim.copy()

    @property
    def spread(self) -> tuple[float, float]:
        """``(max_i ||x_i - x_1||_inf, max_i |f_i - f_1|)``, the quantities tested against
        ``xtol`` and ``ftol``."""
        with np.errstate(invalid="ignore"):  # inf - inf: not converged, reported as NaN
            return (
                float(np.max(np.abs(self._sim[1:] - self._sim[0]))),
                float(np.max(np.abs(self._fsim[1:] - self._fsim[0]))),
            )

    @property
    def n_iterations(self) -> int:
        """Completed iterations (the initial simplex's evaluation is not one)."""
        return self._iterations

    @property
    def step_counts(self) -> dict[str, int]:
        """How many iterations ended in each step (``STEP_NAMES``)."""
        return dict(self._counts)

    @property
    def adaptive(self) -> bool:
        """Whether the Gao & Han coefficients are in use."""
        return self._adaptive

    @property
    def coefficients(self) -> Coefficients:
        """The coefficients in use."""
        return self._coef

    # -- ask/tell ----------------------------------------------------------------------------

    def _candidates(self) -> np.ndarray:
        """``(4, n)``: reflection, expansion, outside and inside contraction of the worst vertex.

        Both batching modes take their points from here, so they agree to the bit.
        """
        a, b, g, _ = self._coef
        n = self.dimension
        c = self._sim[:-1].sum(axis=0) / n
        toward = c - self._sim[-1]
        return np.stack(
            [c + a * toward, c + (a * b) * toward, c + (a * g) * toward, c - g * toward]
        )

    def _ask(self) -> np.ndarray:
        phase = self._phase
        if phase == "initial":
            return self._sim.copy()
        if phase == "shrink":
            delta = self._coef.shrink
            return self._sim[0] + delta * (self._sim[1:] - self._sim[0])
        C = self._candidates()
        if phase == "iteration":
            return C if self.nm_settings.speculative else C[:1]
        row = _ROW[phase]
        return C[row : row + 1]

    def _tell(self, X: np.ndarray, losses: np.ndarray) -> None:
        phase = self._phase
        if phase == "initial":
            self._fsim = losses.copy()
            self._sort()
            self._phase = "iteration"
        elif phase == "shrink":
            self._sim[1:] = X
            self._fsim[1:] = losses
            self._counts["shrink"] += 1
            self._end_iteration()
        elif phase == "iteration":
            xr, fr = X[0].copy(), float(losses[0])
            f = self._fsim
            # The decision after the reflection (Lagarias et al. 1998, steps 2-4).
            if fr < f[0]:
                step = "expand"
            elif fr < f[-2]:
                self._replace_worst(xr, fr, "reflect")
                return
            elif fr < f[-1]:
                step = "outside"
            else:
                step = "inside"
            if self.nm_settings.speculative:
                row = _ROW[step]
                self._resolve(step, X[row].copy(), float(losses[row]), xr, fr)
            else:
                self._xr, self._fr, self._phase = xr, fr, step
        else:
            assert self._xr is not None
            self._resolve(phase, X[0].copy(), float(losses[0]), self._xr, self._fr)

    def _resolve(self, step: str, x: np.ndarray, fx: float, xr: np.ndarray, fr: float) -> None:
        if step == "expand":
            if fx < fr:
                self._replace_worst(x, fx, "expand")
            else:
                self._replace_worst(xr, fr, "reflect")
        elif step == "outside":
            if fx <= fr:
                self._replace_worst(x, fx, "outside_contraction")
            else:
                self._start_shrink()
        elif fx < self._fsim[-1]:  # inside
            self._replace_worst(x, fx, "inside_contraction")
        else:
            self._start_shrink()

    def _replace_worst(self, x: np.ndarray, fx: float, step: str) -> None:
        self._sim[-1] = x
        self._fsim[-1] = fx
        self._counts[step] += 1
        self._end_iteration()

    def _start_shrink(self) -> None:
        self._phase = "shrink"
        self._xr, self._fr = None, np.inf

    def _sort(self) -> None:
        # Stable: among equal losses the older vertex (lower index) stays ahead.
        order = np.argsort(self._fsim, kind="stable")
        self._sim = self._sim[order]
        self._fsim = self._fsim[order]

    def _end_iteration(self) -> None:
        self._sort()
        self._iterations += 1
        self._phase = "iteration"
        self._xr, self._fr = None, np.inf

    def _stop(self) -> dict[str, Any]:
        S = self.nm_settings
        reasons: dict[str, Any] = {}
        if self._phase == "iteration":
            x_spread, f_spread = self.spread
            if x_spread <= S.xtol and f_spread <= S.ftol:
                reasons["xtol"] = S.xtol
                reasons["ftol"] = S.ftol
        if self._iterations >= self._max_iterations:
            reasons["max_iterations"] = self._max_iterations
        if S.max_evaluations is not None and self.n_evaluations >= S.max_evaluations:
            reasons["max_evaluations"] = S.max_evaluations
        return reasons

    # -- state -------------------------------------------------------------------------------

    def _state_extra(self) -> dict[str, Any]:
        return {
            "simplex": self._sim.copy(),
            "simplex_losses": self._fsim.copy(),
            "phase": self._phase,
            "reflection": None if self._xr is None else self._xr.copy(),
            "reflection_loss": float(self._fr),
            "n_iterations": self._iterations,
            "step_counts": dict(self._counts),
        }

    def _load_extra(self, state: Mapping[str, Any]) -> None:
        self._derive()
        n = self.dimension
        self._sim = np.array(state["simplex"], dtype=np.float64)
        self._fsim = np.array(state["simplex_losses"], dtype=np.float64)
        if self._sim.shape != (n + 1, n) or self._fsim.shape != (n + 1,):
            raise ValueError(
                f"optimiser state has a simplex of shape {self._sim.shape} and losses "
                f"{self._fsim.shape}; expected ({n + 1}, {n}) and ({n + 1},)"
            )
        phase = state["phase"]
        if phase not in _PHASES:
            raise ValueError(f"optimiser state has phase {phase!r}; allowed: {_PHASES}")
        self._phase = str(phase)
        xr = state["reflection"]
        self._xr = None if xr is None else np.array(xr, dtype=np.float64)
        self._fr = float(state["reflection_loss"])
        self._iterations = int(state["n_iterations"])
        counts = dict(state["step_counts"])
        self._counts = {k: int(counts[k]) for k in STEP_NAMES}
