"""The ceiling study's results: one start's, which failures are searched, and the figures.

:class:`StartResult` is what the search found for one start (JSON round trip, used by the
progress file); :func:`select_failures` draws the failures to study; :func:`summarise` gives
the saved fraction with its Wilson interval, the end states of the saving schedules and the
ceiling implied for the pool of starts (see :mod:`hopper.analysis.ceiling`).  Data only.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ceiling_settings import CeilingSettings
from hopper.analysis.stats import wilson_interval
from hopper.integrate import CAUSE_NAMES
from hopper.io import to_json, write_json, write_npz

__all__ = [
    "StartResult",
    "result_arrays",
    "select_failures",
    "start_records",
    "summarise",
    "write_results",
]


@dataclass(frozen=True, eq=False)
class StartResult:
    """What the search found for one start.

    Attributes
    ----------
    position : index of the start in the states searched.
    seed : seed of the start's own generator (replays the search with :func:`search_start`).
    saved : a schedule survived the horizon at ``dt_confirm`` (the count that matters).
    saved_search : a schedule survived at ``dt_search``.
    t_fall_search : best time to fall reached by any candidate at ``dt_search`` [s].
    t_fall : time to fall of the reported schedule at ``dt_confirm`` [s] (``horizon`` if saved).
    shaped : its shaped reward at ``dt_confirm`` [s].
    min_body_height : its lowest hip or body-COM height at ``dt_confirm`` [m] (> 0: body clear).
    cause : its fall cause at ``dt_confirm`` (:data:`hopper.integrate.CAUSE_NAMES` index).
    end_body_angle, end_body_rate : its body angle wrapped to [-pi, pi) [rad] and body rate
        [rad/s] at the end (T, or the fall), at ``dt_confirm``.
    end_com : its whole-robot COM ``(x, y)`` [m] at the end (the drop is at (0, 2)).
    end_com_velocity : its whole-robot COM velocity ``(x_dot, y_dot)`` [m/s] at the end.
    zero_t_fall : time to fall of the zero schedule at ``dt_search`` [s].
    warm_t_fall : time to fall of the warm start at ``dt_search`` [s], NaN without one.
    evaluations : rollouts at ``dt_search``.
    confirmations : rollouts at ``dt_confirm`` (the final check of an unsaved start included).
    generations : CMA-ES generations told (all restarts).
    restarts : CMA-ES restarts.
    wall_time : seconds spent on this start (shared generations split evenly); not reproducible.
    controls : (n_knots, 2) the reported schedule [N m, m/s]: the first confirmed one if saved,
        else the best-scoring candidate (under ``upright``, the open-loop prefix; the
        controller follows it).

    Under ``upright`` and ``clear``, the times to fall are times of the criterion's first
    violation (metric.md §2) and ``cause`` is that of the run's end.
    """

    position: int
    seed: int
    saved: bool
    saved_search: bool
    t_fall_search: float
    t_fall: float
    shaped: float
    min_body_height: float
    cause: int
    end_body_angle: float
    end_body_rate: float
    end_com: tuple[float, float]
    end_com_velocity: tuple[float, float]
    zero_t_fall: float
    warm_t_fall: float
    evaluations: int
    confirmations: int
    generations: int
    restarts: int
    wall_time: float
    controls: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """JSON-able fields (floats round-trip exactly through Python's ``json``)."""
        d: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            d[f.name] = (
                v.tolist() if isinstance(v, np.ndarray) else list(v) if isinstance(v, tuple) else v
            )
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StartResult:
        names = [f.name for f in dataclasses.fields(cls)]
        missing = sorted(set(names) - set(d))
        if missing:
            raise ValueError(f"a start result is missing {missing}")

        def _float(v: Any) -> float:
            # hopper.io.to_json writes non-finite floats as "inf"/"nan", which float() reads.
            return float(v)

        return cls(
            position=int(d["position"]),
            seed=int(d["seed"]),
            saved=bool(d["saved"]),
            saved_search=bool(d["saved_search"]),
            t_fall_search=_float(d["t_fall_search"]),
            t_fall=_float(d["t_fall"]),
            shaped=_float(d["shaped"]),
            min_body_height=_float(d["min_body_height"]),
            cause=int(d["cause"]),
            end_body_angle=_float(d["end_body_angle"]),
            end_body_rate=_float(d["end_body_rate"]),
            end_com=(_float(d["end_com"][0]), _float(d["end_com"][1])),
            end_com_velocity=(_float(d["end_com_velocity"][0]), _float(d["end_com_velocity"][1])),
            zero_t_fall=_float(d["zero_t_fall"]),
            warm_t_fall=_float(d["warm_t_fall"]),
            evaluations=int(d["evaluations"]),
            confirmations=int(d["confirmations"]),
            generations=int(d["generations"]),
            restarts=int(d["restarts"]),
            wall_time=_float(d["wall_time"]),
            controls=np.array(d["controls"], dtype=np.float64).reshape(-1, 2),
        )

    def same_search(self, other: StartResult) -> bool:
        """Equal in everything but the wall time (which no run reproduces)."""
        a, b = self.to_dict(), other.to_dict()
        a.pop("wall_time")
        b.pop("wall_time")
        # Compared as text: NaN (no warm start) equals itself there, and floats are exact.
        return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def select_failures(success: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` failures (``success`` false) drawn without replacement, sorted.

    All of them if there are at most ``n``.  ``success`` is (N,) bool.
    """
    ok = np.asarray(success, dtype=np.bool_)
    if ok.ndim != 1:
        raise ValueError(f"success has shape {ok.shape}; expected (N,)")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n={n!r} must be a positive integer")
    failures = np.flatnonzero(~ok)
    if failures.size <= n:
        return failures
    return np.sort(rng.choice(failures, size=int(n), replace=False))


def _end_state_summary(rs: list[StartResult]) -> dict[str, Any] | None:
    """How the saved schedules end: speed, posture, distance (medians and counts)."""
    if not rs:
        return None
    speed = np.abs([r.end_com_velocity[0] for r in rs])
    angle = np.abs([r.end_body_angle for r in rs])
    rate = np.abs([r.end_body_rate for r in rs])
    x = np.abs([r.end_com[0] for r in rs])
    return {
        "median_abs_com_x_velocity": float(np.median(speed)),
        "median_abs_body_angle": float(np.median(angle)),
        "median_abs_body_rate": float(np.median(rate)),
        "median_abs_com_x": float(np.median(x)),
        "body_above_hip": int(np.count_nonzero(angle < math.pi / 2)),
        "com_x_velocity_below_1": int(np.count_nonzero(speed < 1.0)),
    }


def summarise(
    results: Iterable[StartResult],
    settings: CeilingSettings,
    *,
    controller_t_fall: np.ndarray | None = None,
    pool_successes: int | None = None,
    pool_size: int | None = None,
    confidence: float = 0.95,
) -> dict[str, Any]:
    """The figures of the study: the saved fraction with its Wilson interval, and more.

    Parameters
    ----------
    results : the searched starts.
    settings : the search settings (for the horizon).
    controller_t_fall : (n,) the controller's own fall times on the same starts [s], optional.
    pool_successes, pool_size : the controller's successes among the starts the failures were
        drawn from; with them the summary gives the ceiling implied for the whole pool,
        ``(successes + saved fraction * failures) / pool size``, a lower bound on the best
        ROS@T any controller can reach on it (the saved fraction estimated from the sample).
    confidence : coverage of the intervals.
    """
    rs = list(results)
    n = len(rs)
    if n == 0:
        raise ValueError("results is empty: nothing was searched")
    saved = np.array([r.saved for r in rs])
    saved_search = np.array([r.saved_search for r in rs])
    t_best = np.array([r.t_fall for r in rs])
    t_search = np.array([r.t_fall_search for r in rs])
    clear = np.array([r.min_body_height for r in rs]) > 0.0
    evals = np.array([r.evaluations for r in rs])
    k = int(saved.sum())
    lo, hi = wilson_interval(k, n, confidence=confidence)
    unsaved = ~saved
    out: dict[str, Any] = {
        "n": n,
        "horizon": settings.horizon,
        "criterion": settings.criterion,
        "success_criterion": settings.success_criterion,
        "saved": k,
        "saved_fraction": k / n,
        "saved_ci_low": lo,
        "saved_ci_high": hi,
        "saved_at_dt_search": int(saved_search.sum()),
        "saved_search_not_confirmed": int((saved_search & ~saved).sum()),
        "not_saved": int(unsaved.sum()),
        "saved_body_clear": int((saved & clear).sum()),
        "saved_end_state": _end_state_summary([r for r in rs if r.saved]),
        "not_saved_best_t_fall": {
            "median": float(np.median(t_best[unsaved])) if unsaved.any() else None,
            "min": float(t_best[unsaved].min()) if unsaved.any() else None,
            "max": float(t_best[unsaved].max()) if unsaved.any() else None,
            "max_at_dt_search": float(t_search[unsaved].max()) if unsaved.any() else None,
        },
        "evaluations": {
            "median": float(np.median(evals)),
            "max": int(evals.max()),
            "total": int(evals.sum()),
            "confirmations_total": int(sum(r.confirmations for r in rs)),
            "median_of_saved": float(np.median(evals[saved])) if saved.any() else None,
        },
        "wall_time_s": {
            "total": float(sum(r.wall_time for r in rs)),
            "per_start": float(sum(r.wall_time for r in rs) / n),
        },
        "confidence": confidence,
    }
    if controller_t_fall is not None:
        tc = np.asarray(controller_t_fall, dtype=np.float64)
        if tc.shape != (n,):
            raise ValueError(f"controller_t_fall has shape {tc.shape}; expected ({n},)")
        out["controller_t_fall_median"] = float(np.median(tc))
        out["open_loop_longer_than_controller"] = int(np.count_nonzero(t_best > tc))
    if pool_successes is not None and pool_size is not None:
        failures = pool_size - pool_successes
        est = (pool_successes + k / n * failures) / pool_size
        out["pool"] = {
            "size": int(pool_size),
            "controller_successes": int(pool_successes),
            "controller_ros": pool_successes / pool_size,
            "ceiling_ros_estimate": est,
            "ceiling_ros_ci_low": (pool_successes + lo * failures) / pool_size,
            "ceiling_ros_ci_high": (pool_successes + hi * failures) / pool_size,
        }
    return out


def result_arrays(results: list[StartResult]) -> dict[str, np.ndarray]:
    """The fields of ``n`` results as arrays, in the order of ``ceiling.npz``.

    Every field but ``position`` (the row itself): ``(n,)`` (``cause`` int8, ``seeds`` int64,
    the flags bool), ``end_com`` and ``end_com_velocity`` ``(n, 2)``, ``controls``
    ``(n, n_knots, 2)`` [N m, m/s].
    """
    rs = results
    return {
        "saved": np.array([r.saved for r in rs]),
        "saved_search": np.array([r.saved_search for r in rs]),
        "t_fall": np.array([r.t_fall for r in rs]),
        "t_fall_search": np.array([r.t_fall_search for r in rs]),
        "shaped": np.array([r.shaped for r in rs]),
        "min_body_height": np.array([r.min_body_height for r in rs]),
        "cause": np.array([r.cause for r in rs], dtype=np.int8),
        "end_body_angle": np.array([r.end_body_angle for r in rs]),
        "end_body_rate": np.array([r.end_body_rate for r in rs]),
        "end_com": np.array([r.end_com for r in rs]),
        "end_com_velocity": np.array([r.end_com_velocity for r in rs]),
        "zero_t_fall": np.array([r.zero_t_fall for r in rs]),
        "warm_t_fall": np.array([r.warm_t_fall for r in rs]),
        "evaluations": np.array([r.evaluations for r in rs]),
        "confirmations": np.array([r.confirmations for r in rs]),
        "generations": np.array([r.generations for r in rs]),
        "restarts": np.array([r.restarts for r in rs]),
        "seeds": np.array([r.seed for r in rs], dtype=np.int64),
        "wall_time": np.array([r.wall_time for r in rs]),
        "controls": np.stack([r.controls for r in rs]),
    }


def start_records(
    results: list[StartResult],
    index: np.ndarray,
    body_angle: np.ndarray,
    hip_angle: np.ndarray,
    controller_t_fall: np.ndarray,
) -> list[dict[str, Any]]:
    """One JSON-able record per result: its start (pool ``index``, angles [rad], the
    controller's time to fall [s]), the name of its fall cause, and its fields."""
    return [
        {
            "index": int(index[r.position]),
            "body_angle": float(body_angle[r.position]),
            "hip_angle": float(hip_angle[r.position]),
            "controller_t_fall": float(controller_t_fall[r.position]),
            "cause_name": CAUSE_NAMES[r.cause],
            **r.to_dict(),
        }
        for r in results
    ]


def write_results(
    npz_path: Path,
    json_path: Path,
    *,
    config: dict[str, Any],
    summary: dict[str, Any],
    results: list[StartResult],
    index: np.ndarray,
    body_angle: np.ndarray,
    hip_angle: np.ndarray,
    controller_t_fall: np.ndarray,
    settings: CeilingSettings,
) -> tuple[Path, Path]:
    """Write the study's arrays (``.npz``) and its document (``.json``); returns both paths.

    ``config`` is JSON-ready (also stored in the ``.npz`` as ``config``); ``index`` (n,) are
    the starts' positions in the pool, ``body_angle``, ``hip_angle`` (n,) [rad] and
    ``controller_t_fall`` (n,) [s] theirs; the ``.json`` holds ``config``, ``summary`` and
    :func:`start_records`.  Both are written atomically.
    """
    starts = start_records(results, index, body_angle, hip_angle, controller_t_fall)
    npz = write_npz(
        npz_path,
        index=index,
        body_angle=body_angle,
        hip_angle=hip_angle,
        controller_t_fall=controller_t_fall,
        **result_arrays(results),
        knot_times=settings.knot_times(),
        config=np.array(to_json(config, indent=None)),
    )
    js = write_json(json_path, {"config": config, "summary": summary, "starts": starts})
    return npz, js
