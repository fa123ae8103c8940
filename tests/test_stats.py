"""Statistics of the ROS measurement against independent references (metric.md §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps
from statsmodels.stats.contingency_tables import mcnemar as sm_mcnemar
from statsmodels.stats.proportion import proportion_confint

from hopper.analysis.stats import (
    mcnemar_exact,
    paired_table,
    rmst,
    survival_curve,
    wilson_interval,
)
from hopper.initial_conditions import START_AREA


@pytest.mark.parametrize(
    ("k", "n"),
    [(0, 1), (1, 1), (0, 10), (3, 10), (10, 10), (1010, 10_000), (5, 200), (199, 200), (1, 3)],
)
@pytest.mark.parametrize("confidence", [0.95, 0.9, 0.99])
def test_wilson_matches_statsmodels(k: int, n: int, confidence: float) -> None:
    lo, hi = wilson_interval(k, n, confidence=confidence)
    ref_lo, ref_hi = proportion_confint(k, n, alpha=1 - confidence, method="wilson")
    assert lo == pytest.approx(ref_lo, abs=1e-12)
    assert hi == pytest.approx(ref_hi, abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_hand_case() -> None:
    # k = 5, n = 20, z = 1.959964: centre (0.25 + z²/40)/(1 + z²/20), worked by hand.
    z = 1.959963984540054
    p, n = 0.25, 20
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo, hi = wilson_interval(5, 20)
    assert (lo, hi) == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert (lo, hi) == pytest.approx((0.1119, 0.4687), abs=1e-4)


def test_wilson_half_width_at_frozen_set_size() -> None:
    # metric.md §3: about ±1 percentage point at N = 10,000 near 10%.
    lo, hi = wilson_interval(1000, 10_000)
    assert 0.5 * (hi - lo) == pytest.approx(0.00588, abs=2e-4)


@pytest.mark.parametrize(("k", "n"), [(-1, 10), (11, 10), (0, 0)])
def test_wilson_rejects_bad_counts(k: int, n: int) -> None:
    with pytest.raises(ValueError):
        wilson_interval(k, n)


def test_wilson_rejects_bad_confidence() -> None:
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 10, confidence=1.0)


@pytest.mark.parametrize(
    ("b", "c"), [(0, 0), (0, 5), (5, 0), (1, 9), (3, 4), (10, 30), (50, 52), (0, 1), (400, 120)]
)
def test_mcnemar_matches_statsmodels(b: int, c: int) -> None:
    table = np.array([[17, b], [c, 23]])
    ref = sm_mcnemar(table, exact=True).pvalue
    assert mcnemar_exact(b, c) == pytest.approx(min(1.0, ref), rel=1e-10, abs=1e-300)


def test_mcnemar_hand_cases() -> None:
    # All 5 discordant pairs favour one side: p = 2 * 0.5**5.
    assert mcnemar_exact(0, 5) == pytest.approx(2 * 0.5**5)
    # 1 vs 9: p = 2 * P(X <= 1), X ~ Bin(10, 1/2) = 2 * 11 / 1024.
    assert mcnemar_exact(1, 9) == pytest.approx(22 / 1024)
    # A balanced split is no evidence at all.
    assert mcnemar_exact(7, 7) == pytest.approx(1.0)
    assert mcnemar_exact(0, 0) == 1.0


def test_mcnemar_rejects_negative() -> None:
    with pytest.raises(ValueError, match="only_a"):
        mcnemar_exact(-1, 3)


def test_paired_table_counts_by_loop() -> None:
    rng = np.random.default_rng(7)
    a = rng.random(500) < 0.3
    b = rng.random(500) < 0.5
    t = paired_table(a, b)
    counts = {"both": 0, "only_a": 0, "only_b": 0, "neither": 0}
    for x, y in zip(a, b, strict=True):
        key = "both" if x and y else "only_a" if x else "only_b" if y else "neither"
        counts[key] += 1
    assert t.to_dict()["both"] == counts["both"]
    assert (t.only_a, t.only_b, t.neither) == (
        counts["only_a"],
        counts["only_b"],
        counts["neither"],
    )
    assert t.n == 500
    assert t.p_value == pytest.approx(
        sps.binomtest(counts["only_a"], counts["only_a"] + counts["only_b"]).pvalue
    )


def test_paired_table_rejects_mismatch() -> None:
    with pytest.raises(ValueError, match="same starts"):
        paired_table(np.ones(3, bool), np.ones(4, bool))
    with pytest.raises(TypeError):
        paired_table(np.ones(3), np.ones(3))


def test_rmst_hand_case() -> None:
    # Two falls (1 s, 2 s), one survivor stored at the simulated 20 s horizon.
    t = np.array([1.0, 2.0, 20.0])
    assert rmst(t, 5.0) == pytest.approx((1 + 2 + 5) / 3)
    assert rmst(t, 1.5) == pytest.approx((1 + 1.5 + 1.5) / 3)
    assert rmst(t, 20.0) == pytest.approx(23 / 3)


def test_rmst_is_area_under_survival() -> None:
    rng = np.random.default_rng(3)
    t_fall = np.concatenate([rng.exponential(0.8, 800), np.full(200, 10.0)])
    fell = t_fall < 10.0
    grid = np.linspace(0.0, 5.0, 50_001)
    s = survival_curve(t_fall, fell, grid)
    area = float(np.sum(s[:-1]) * (grid[1] - grid[0]))  # left Riemann sum of a step function
    assert area == pytest.approx(rmst(t_fall, 5.0), abs=2e-4)


def test_survival_curve_rule() -> None:
    t_fall = np.array([0.5, 1.0, 1.0, 3.0, 5.0])
    fell = np.array([True, True, True, True, False])
    s = survival_curve(t_fall, fell, np.array([0.0, 0.5, 0.99, 1.0, 2.9, 3.0, 5.0]))
    # Up at t iff not fallen, or fell strictly after t.
    np.testing.assert_allclose(s, [1.0, 0.8, 0.8, 0.4, 0.4, 0.2, 0.2])
    assert np.all(np.diff(s) <= 0)


def test_start_area_conversion() -> None:
    # metric.md §3: 2 pi (pi - 0.5) ≈ 16.60 rad².
    assert START_AREA == pytest.approx(2 * math.pi * (math.pi - 0.5))
    assert START_AREA == pytest.approx(16.60, abs=0.005)
