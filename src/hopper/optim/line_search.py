"""Heuristic linear search for broad basins (Tedrake & Seung 2002 §5.2).

The paper's initialisation step, run "in 75 directions" at every horizon of the schedule (§5):
sample the line through the current point in discrete intervals, evaluate all samples at once
(in parallel), low-pass filter the curve, and move to the best raw sample in a small
neighbourhood of the filtered optimum. The filter favours optima with broad basins of
attraction over tall narrow spikes: "Not only will our hill-climbing algorithms perform best in
these regions, we are also rewarding control strategies that are less sensitive to the exact
control parameters." Sampling the whole line by brute force is "not as susceptible to local
minima as bracket- or gradient-based methods".

The paper maximises a reward; here losses are minimised (tell ``-R``), so the filter smooths
losses and the selection takes minima.

Details the paper leaves open, and the choices made here:

* directions: an isotropic Gaussian vector normalised to unit length (uniform on the sphere), or
  a random coordinate axis; each one drawn is recorded in :attr:`LineSearch.history`;
* the grid: ``n_samples`` (odd) equally spaced steps on ``[-step_max, +step_max]`` that contain
  ``s = 0`` exactly, in weight units or relative to ``||w||``;
* the filter: a Gaussian kernel (standard deviation ``filter_width`` samples, cut at 3σ) or a
  moving average (``2 filter_width + 1`` samples), normalised over the samples that exist, so
  the ends of the line are averages of fewer samples rather than padded;
* non-finite losses (a diverged simulation) are replaced, for filtering only, by the worst
  finite loss on the line: as bad as anything seen, without turning the whole neighbourhood
  infinite;
* ties go to the step closest to the current point (never move without a reason).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from hopper.optim.base import (
    Optimizer,
    Settings,
    check_choice,
    check_float,
    check_int,
)

KERNELS = ("gaussian", "boxcar")
DIRECTIONS = ("gaussian", "coordinate")
STEP_MODES = ("absolute", "relative")
ACCEPT_POLICIES = ("selected", "improving")


@dataclasses.dataclass(frozen=True)
class LineSearchSettings(Settings):
    """Hyper-parameters of :class:`LineSearch`.

    Attributes
    ----------
    n_directions : int, default 75
        Lines to search, one per ask/tell; the paper's "75 directions" (§5).
    n_samples : int, default 41
        Samples per line, odd and >= 3 so that the grid contains ``s = 0``.
    step_max : float, default 1.0
        Half-length of the line: steps run over ``[-step_max, step_max]``.
    step_mode : {"absolute", "relative"}, default "absolute"
        ``"absolute"``: steps in weight units along the unit direction; ``"relative"``: steps
        times ``||w||`` of the current point (times 1 if ``w = 0``).
    direction : {"gaussian", "coordinate"}, default "gaussian"
        Unit direction uniform on the sphere, or a uniformly chosen coordinate axis.
    filter_kernel : {"gaussian", "boxcar"}, default "gaussian"
        Low-pass filter of the losses along the line.
    filter_width : float, default 2.0
        In samples: the Gaussian's standard deviation, or the boxcar's half-width (an integer
        then; window ``2 filter_width + 1``). ``0`` disables filtering.
    neighbourhood : int, default 2
        The move goes to the raw best sample within this many samples of the filtered optimum.
    accept : {"selected", "improving"}, default "selected"
        ``"selected"``: always move to the selected sample, as the paper describes (may trade
        raw loss for a broader basin); ``"improving"``: only if its raw loss is not worse than
        the current point's on this line.
    """

    n_directions: int = 75
    n_samples: int = 41
    step_max: float = 1.0
    step_mode: str = "absolute"
    direction: str = "gaussian"
    filter_kernel: str = "gaussian"
    filter_width: float = 2.0
    neighbourhood: int = 2
    accept: str = "selected"

    def __post_init__(self) -> None:
        check_int(self, "n_directions", minimum=1)
        check_int(self, "n_samples", minimum=3)
        if self.n_samples % 2 == 0:
            raise ValueError(
                f"LineSearchSettings.n_samples = {self.n_samples}: must be odd, so that the "
                "grid contains the current point (s = 0)"
            )
        check_float(self, "step_max", positive=True)
        check_choice(self, "step_mode", STEP_MODES)
        check_choice(self, "direction", DIRECTIONS)
        check_choice(self, "filter_kernel", KERNELS)
        check_float(self, "filter_width", minimum=0.0)
        if self.filter_kernel == "boxcar" and not float(self.filter_width).is_integer():
            raise ValueError(
                f"LineSearchSettings.filter_width = {self.filter_width!r}: must be a whole "
                "number of samples for filter_kernel='boxcar'"
            )
        check_int(self, "neighbourhood", minimum=0)
        check_choice(self, "accept", ACCEPT_POLICIES)

    def unit_steps(self) -> np.ndarray:
        """``(n_samples,)`` steps on ``[-1, 1]``, symmetric, with exactly ``0`` in the middle."""
        m = (self.n_samples - 1) // 2
        return (np.arange(self.n_samples, dtype=np.float64) - m) / m


def filter_line(losses: Any, *, filter_width: float, kernel: str = "gaussian") -> np.ndarray:
    """Low-pass filter losses sampled on an equally spaced line.

    Parameters
    ----------
    losses : (k,) array_like
        Finite losses in grid order.
    filter_width : float
        In samples; Gaussian standard deviation or boxcar half-width (see
        :class:`LineSearchSettings`). ``0`` returns a copy.
    kernel : {"gaussian", "boxcar"}

    Returns
    -------
    (k,) float64
        ``sum_j K(i - j) L_j / sum_j K(i - j)`` over the samples ``j`` that exist: weights are
        renormalised at the ends instead of padding the line with invented values.
    """
    L = np.asarray(losses, dtype=np.float64)
    if L.ndim != 1 or L.size == 0:
        raise ValueError(f"losses must be a non-empty 1-D array; got shape {L.shape}")
    if not np.all(np.isfinite(L)):
        raise ValueError("losses must be finite (see select_on_line for non-finite handling)")
    if kernel not in KERNELS:
        raise ValueError(f"kernel = {kernel!r}: must be one of {', '.join(KERNELS)}")
    if not (math.isfinite(filter_width) and filter_width >= 0):
        raise ValueError(f"filter_width = {filter_width!r}: must be a finite number >= 0")
    if filter_width == 0:
        return L.copy()
    offset = np.abs(np.subtract.outer(np.arange(L.size), np.arange(L.size))).astype(np.float64)
    if kernel == "gaussian":
        K = np.where(
            offset <= math.ceil(3.0 * filter_width), np.exp(-0.5 * (offset / filter_width) ** 2), 0
        )
    else:
        K = (offset <= filter_width).astype(np.float64)
    return (K @ L) / K.sum(axis=1)


def _first_by(primary: np.ndarray, *tie_breakers: np.ndarray) -> int:
    # np.lexsort sorts by its last key first.
    return int(np.lexsort((*reversed(tie_breakers), primary))[0])


def select_on_line(
    steps: Any,
    losses: Any,
    *,
    filter_width: float,
    neighbourhood: int,
    kernel: str = "gaussian",
) -> int:
    """Index of the sample to move to along one line (§5.2).

    Low-pass filter the losses, find the filtered minimum, then return the raw best sample
    within ``neighbourhood`` samples of it.

    Parameters
    ----------
    steps : (k,) array_like
        Equally spaced, increasing steps ``s`` of the samples (any units).
    losses : (k,) array_like
        Raw losses at ``w + s d``; ``NaN`` and ``+inf`` mean "diverged" and are replaced by the
        worst finite loss before filtering (if none is finite, the step nearest 0 is returned).
    filter_width, kernel
        As in :func:`filter_line`.
    neighbourhood : int >= 0
        Half-width, in samples, of the window searched for the raw best.

    Returns
    -------
    int
        Index into ``steps``. Ties: nearest the filtered optimum, then smallest ``|s|``, then
        lowest index.
    """
    s = np.asarray(steps, dtype=np.float64)
    L = np.array(losses, dtype=np.float64)
    if s.ndim != 1 or s.size < 2 or L.shape != s.shape:
        raise ValueError(
            f"steps and losses must be 1-D of equal length >= 2; got {s.shape} and {L.shape}"
        )
    ds = np.diff(s)
    if not (np.all(ds > 0) and np.allclose(ds, ds[0], rtol=1e-9, atol=0.0)):
        raise ValueError("steps must be equally spaced and increasing")
    if isinstance(neighbourhood, bool) or int(neighbourhood) != neighbourhood or neighbourhood < 0:
        raise ValueError(f"neighbourhood = {neighbourhood!r}: must be an integer >= 0")
    index = np.arange(s.size)
    dist0 = np.abs(s)
    if np.any(L == -np.inf):
        raise ValueError("losses must not contain -inf")
    L[np.isnan(L)] = np.inf
    finite = np.isfinite(L)
    if not finite.any():
        return _first_by(dist0, index)
    L_filled = np.where(finite, L, L[finite].max())
    smooth = filter_line(L_filled, filter_width=filter_width, kernel=kernel)
    j = _first_by(smooth, dist0, index)
    lo, hi = max(0, j - int(neighbourhood)), min(s.size, j + int(neighbourhood) + 1)
    window = index[lo:hi]
    return int(window[_first_by(L[lo:hi], np.abs(window - j), dist0[lo:hi], window)])


class LineSearch(Optimizer):
    """Heuristic linear search (§5.2) as ask/tell: one line of ``n_samples`` points per batch.

    Each :meth:`ask` draws a unit direction ``d`` and returns ``w + s d`` for the grid of steps
    ``s`` (row ``n_samples // 2`` is ``w`` itself, ``s = 0``). :meth:`tell` selects a sample
    with :func:`select_on_line` and moves there (see ``accept``). It stops after
    ``n_directions`` lines: ``stop() == {"n_directions": n_directions}``.

    The point to continue from (the paper's next stage) is :attr:`current`, which under
    ``accept="selected"`` may have a higher raw loss than :attr:`best`.
    """

    name: ClassVar[str] = "line-search"
    settings_class: ClassVar[type[Settings]] = LineSearchSettings

    def __init__(
        self,
        x0: Any,
        *,
        rng: np.random.Generator,
        settings: LineSearchSettings | None = None,
    ) -> None:
        super().__init__(x0, rng=rng, settings=settings)
        self._w = self._x0.copy()
        self._w_loss = math.inf  # unknown until the first line has been evaluated
        self._direction: np.ndarray | None = None
        self._scale = math.nan
        self._k = 0
        self._allocate_history()

    @property
    def ls_settings(self) -> LineSearchSettings:
        """The settings, typed."""
        assert isinstance(self._settings, LineSearchSettings)
        return self._settings

    def _allocate_history(self) -> None:
        S = self.ls_settings
        self._h_dirs = np.zeros((S.n_directions, self.dimension))
        self._h_scale = np.zeros(S.n_directions)
        self._h_losses = np.zeros((S.n_directions, S.n_samples))
        self._h_selected = np.zeros(S.n_directions, dtype=np.int64)
        self._h_moved = np.zeros(S.n_directions, dtype=bool)

    # -- results -----------------------------------------------------------------------------

    @property
    def current(self) -> np.ndarray:
        """``(n,)``: the current point ``w`` (where the last accepted move went)."""
        return self._w.copy()

    @property
    def current_loss(self) -> float:
        """Raw loss of :attr:`current` as evaluated on the last line (``inf`` before any)."""
        return self._w_loss

    @property
    def steps(self) -> np.ndarray:
        """``(n_samples,)`` steps of the line being searched (or to be searched next).

        In weight units along the unit direction; for ``step_mode="relative"`` they depend on
        the current point.
        """
        return self.ls_settings.unit_steps() * self._line_scale()

    @property
    def n_lines(self) -> int:
        """Lines completed so far."""
        return self._k

    @property
    def history(self) -> dict[str, np.ndarray]:
        """Record of the completed lines, to inspect or replay a run.

        Returns
        -------
        dict with
            ``directions`` (m, n): unit directions; ``scale`` (m,): step scale (the batch of
            line ``i`` was ``w_i + outer(scale[i] * unit_steps, directions[i])``);
            ``losses`` (m, n_samples): raw losses told; ``selected`` (m,): index chosen by
            :func:`select_on_line`; ``moved`` (m,): whether ``w`` changed.
        """
        k = self._k
        return {
            "directions": self._h_dirs[:k].copy(),
            "scale": self._h_scale[:k].copy(),
            "losses": self._h_losses[:k].copy(),
            "selected": self._h_selected[:k].copy(),
            "moved": self._h_moved[:k].copy(),
        }

    # -- ask/tell ----------------------------------------------------------------------------

    def _line_scale(self) -> float:
        S = self.ls_settings
        if S.step_mode == "relative":
            norm = float(np.linalg.norm(self._w))
            return S.step_max * (norm if norm > 0 else 1.0)
        return S.step_max

    def _draw_direction(self) -> np.ndarray:
        n = self.dimension
        if self.ls_settings.direction == "coordinate":
            d = np.zeros(n)
            d[int(self._rng.integers(n))] = 1.0
            return d
        while True:  # a zero vector has probability 0; redraw rather than divide by it
            d = self._rng.standard_normal(n)
            norm = float(np.linalg.norm(d))
            if norm > 0:
                return d / norm

    def _ask(self) -> np.ndarray:
        self._direction = self._draw_direction()
        self._scale = self._line_scale()
        steps = self.ls_settings.unit_steps() * self._scale
        X = self._w[None, :] + steps[:, None] * self._direction[None, :]
        X[steps.size // 2] = self._w  # s = 0 is the current point exactly
        return X

    def _tell(self, X: np.ndarray, losses: np.ndarray) -> None:
        S = self.ls_settings
        assert self._direction is not None
        centre = S.n_samples // 2
        j = select_on_line(
            S.unit_steps(),
            losses,
            filter_width=S.filter_width,
            neighbourhood=S.neighbourhood,
            kernel=S.filter_kernel,
        )
        move = S.accept == "selected" or losses[j] <= losses[centre]
        k = self._k
        self._h_dirs[k] = self._direction
        self._h_scale[k] = self._scale
        self._h_losses[k] = losses
        self._h_selected[k] = j
        self._h_moved[k] = move and j != centre
        if move:
            self._w = X[j].copy()
            self._w_loss = float(losses[j])
        else:
            self._w_loss = float(losses[centre])
        self._k = k + 1
        self._direction = None
        self._scale = math.nan

    def _stop(self) -> dict[str, Any]:
        n = self.ls_settings.n_directions
        return {"n_directions": n} if self._k >= n else {}

    # -- state -------------------------------------------------------------------------------

    def _state_extra(self) -> dict[str, Any]:
        k = self._k
        return {
            "w": self._w.copy(),
            "w_loss": self._w_loss,
            "direction": None if self._direction is None else self._direction.copy(),
            "scale": self._scale if self._direction is not None else None,
            "n_lines": k,
            "history_directions": self._h_dirs[:k].copy(),
            "history_scale": self._h_scale[:k].copy(),
            "history_losses": self._h_losses[:k].copy(),
            "history_selected": self._h_selected[:k].copy(),
            "history_moved": self._h_moved[:k].copy(),
        }

    def _load_extra(self, state: Mapping[str, Any]) -> None:
        self._w = np.array(state["w"], dtype=np.float64)
        self._w_loss = float(state["w_loss"])
        d = state["direction"]
        self._direction = None if d is None else np.array(d, dtype=np.float64)
        self._scale = math.nan if state["scale"] is None else float(state["scale"])
        self._k = k = int(state["n_lines"])
        self._allocate_history()
        if not 0 <= k <= self.ls_settings.n_directions:
            raise ValueError(f"optimiser state has n_lines = {k}; n_directions is too small")
        self._h_dirs[:k] = state["history_directions"]
        self._h_scale[:k] = state["history_scale"]
        self._h_losses[:k] = state["history_losses"]
        self._h_selected[:k] = state["history_selected"]
        self._h_moved[:k] = state["history_moved"]
