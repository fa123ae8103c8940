"""Statistics of the region-of-stability measurement (``spec/metric.md`` §3).

Pure functions over outcome arrays; nothing here simulates.

* :func:`wilson_interval`: the Wilson score interval for a binomial proportion (Wilson, JASA 22,
  1927), which keeps its coverage near 0 and 1 where the normal ("Wald") interval collapses.
* :func:`paired_table` and :func:`mcnemar_exact`: two controllers on the *same* starts are a
  paired design; only the discordant pairs carry information about which is better (McNemar,
  Psychometrika 12, 1947), tested exactly with the binomial distribution.
* :func:`rmst` and :func:`survival_curve`: restricted mean survival time ``mean(min(t_f, T))``
  (the paper's unshaped objective of §3 divided by N) and the empirical survival function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as _sps


def _check_counts(k: int, n: int) -> None:
    for name, v in (("k", k), ("n", n)):
        if not isinstance(v, int | np.integer) or isinstance(v, bool):
            raise TypeError(f"{name}={v!r} must be an integer")
    if n < 1:
        raise ValueError(f"n={n!r} must be a positive integer")
    if not 0 <= k <= n:
        raise ValueError(f"k={k!r} must lie in [0, n={n}]")


def wilson_interval(k: int, n: int, *, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for ``k`` successes in ``n`` trials.

    Parameters
    ----------
    k, n : successes and trials, ``0 <= k <= n``, ``n >= 1``.
    confidence : two-sided coverage in (0, 1).

    Returns
    -------
    ``(low, high)`` in [0, 1].

    Notes
    -----
    With ``p = k/n`` and ``z`` the ``(1 + confidence)/2`` normal quantile, the interval is the set
    of proportions ``q`` with ``|p - q| <= z sqrt(q (1 - q) / n)``:
    ``(p + z^2/2n ± z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``.
    """
    _check_counts(k, n)
    if not (0.0 < confidence < 1.0):
        raise ValueError(f"confidence={confidence!r} must lie in (0, 1)")
    z = float(_sps.norm.ppf(0.5 + 0.5 * confidence))
    p = k / n
    z2n = z * z / n
    centre = (p + 0.5 * z2n) / (1.0 + z2n)
    half = z * math.sqrt(p * (1.0 - p) / n + 0.25 * z2n / n) / (1.0 + z2n)
    # Clip rounding only: mathematically the interval lies in [0, 1] and contains 0 (k = 0) or
    # 1 (k = n) exactly.
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p-value from the discordant counts.

    Under the null hypothesis that both controllers succeed equally often, each of the
    ``only_a + only_b`` discordant starts is equally likely to favour either, so ``only_a`` is
    Binomial(``only_a + only_b``, 1/2).  With no discordant pair the p-value is 1.
    """
    for name, v in (("only_a", only_a), ("only_b", only_b)):
        if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 0:
            raise ValueError(f"{name}={v!r} must be a non-negative integer")
    n = int(only_a) + int(only_b)
    if n == 0:
        return 1.0
    return float(_sps.binomtest(int(only_a), n, 0.5, alternative="two-sided").pvalue)


@dataclass(frozen=True)
class PairedTable:
    """The paired 2x2 table of two controllers on the same ``n`` starts (metric.md §3)."""

    both: int
    only_a: int
    only_b: int
    neither: int

    @property
    def n(self) -> int:
        return self.both + self.only_a + self.only_b + self.neither

    @property
    def p_value(self) -> float:
        """Exact McNemar p-value on the discordant pairs."""
        return mcnemar_exact(self.only_a, self.only_b)

    def to_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "both": self.both,
            "only_a": self.only_a,
            "only_b": self.only_b,
            "neither": self.neither,
            "mcnemar_p": self.p_value,
        }


def paired_table(success_a: np.ndarray, success_b: np.ndarray) -> PairedTable:
    """Count ``(both, only A, only B, neither)`` from two ``(n,)`` boolean outcome arrays."""
    a = np.asarray(success_a)
    b = np.asarray(success_b)
    if a.dtype != np.bool_ or b.dtype != np.bool_:
        raise TypeError("success_a and success_b must be boolean arrays")
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(
            f"success_a {a.shape} and success_b {b.shape} must be 1-D arrays of one length "
            "(outcomes on the same starts)"
        )
    return PairedTable(
        both=int(np.count_nonzero(a & b)),
        only_a=int(np.count_nonzero(a & ~b)),
        only_b=int(np.count_nonzero(~a & b)),
        neither=int(np.count_nonzero(~a & ~b)),
    )


def _check_fall_times(t_fall: np.ndarray) -> np.ndarray:
    t = np.asarray(t_fall, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t_fall has shape {t.shape}; expected a non-empty 1-D array")
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ValueError("t_fall must hold finite, non-negative times [s]")
    return t


def rmst(t_fall: np.ndarray, horizon: float) -> float:
    """Restricted mean survival time ``mean(min(t_f, T))`` [s].

    ``t_fall`` (n,) holds fall times, with any value ``>= T`` for a start that did not fall
    before ``T`` (the simulator stores its horizon there).
    """
    t = _check_fall_times(t_fall)
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon={horizon!r} must be a positive number of seconds")
    return float(np.mean(np.minimum(t, horizon)))


def survival_curve(t_fall: np.ndarray, fell: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Empirical survival ``S(t)``: the fraction of starts still up at each of ``times``.

    A start is up at ``t`` if it never fell within the simulated horizon or fell after ``t``
    (``t_f > t``), the same rule as success at a horizon.  ``times`` (K,) [s], no later than the
    simulated horizon; returns (K,).
    """
    t = _check_fall_times(t_fall)
    f = np.asarray(fell)
    if f.dtype != np.bool_ or f.shape != t.shape:
        raise ValueError(f"fell must be a boolean array of shape {t.shape}")
    grid = np.asarray(times, dtype=np.float64)
    if grid.ndim != 1 or not np.all(np.isfinite(grid)):
        raise ValueError("times must be a finite 1-D array [s]")
    # Sorting the fall times of the fallen starts turns S(t) into one search per time.
    fallen = np.sort(t[f])
    n_fallen_by = np.searchsorted(fallen, grid, side="right")
    return (t.size - n_fallen_by) / t.size
