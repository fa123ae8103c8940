"""ROS@T: the finite-time basin stability of a controller on a set of starts (metric.md §2-§3).

A start *succeeds at T* if the whole-robot COM stays strictly above the ground and the state
stays finite for all ``t`` in ``[0, T]`` (metric.md §2).  One simulation to the longest horizon
answers every shorter one: a start succeeds at ``T`` iff it did not fall within the simulated
horizon or fell after ``T`` (``t_f > T``).  The same rule gives the survival curve.

Three success criteria are measured on the same run (metric.md §2): ``com`` (the paper's),
``clear`` (also the hip and the body's far end above the ground) and ``upright`` (``clear``, and
near upright and nearly in place throughout the last second before T).  The simulator reports
the first ``clear`` violation and, for every horizon, the first ``upright`` violation within
that horizon's last second, so one run to the longest horizon decides all of them.  One of
them, ``criterion``, is the evaluation's own: ``success``, ``successes``, ``ros`` and ``rmst``
refer to it, and the summary gives all three side by side.

The older *body clear* figure (hip and body COM above the ground throughout ``[0, T]``) is kept
for comparison with earlier reports: the simulator reports the lowest body height over the whole
run, and the few successes whose body touched the ground at some time in the run are simulated
again to ``T`` to decide whether that happened before ``T``.

Work is done in chunks so that a progress bar can advance; the chunking does not change any
number, since the integrator treats every trajectory independently.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hopper.analysis.stats import PairedTable, paired_table, survival_curve, wilson_interval
from hopper.controllers import Controller
from hopper.initial_conditions import START_AREA
from hopper.integrate import (
    CAUSE_NAMES,
    CRITERIA,
    SimulationResult,
    SuccessParams,
    horizon_steps,
    simulate,
)
from hopper.params import ModelParams
from hopper.starts import states_sha256
from hopper.state import N_STATE
from hopper.world import FLAT, World

#: Starts per chunk between progress updates.
DEFAULT_CHUNK = 500

ProgressCallback = Callable[[int], object]


def json_ready(obj: Any) -> Any:
    """``obj`` with non-finite floats replaced by the strings ``"inf"``, ``"-inf"``, ``"nan"``.

    Python's ``json`` writes them as ``Infinity``/``NaN``, which strict JSON readers reject (a
    controller's unlimited torque is ``inf``).
    """
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v) for v in obj]
    if isinstance(obj, float | np.floating) and not math.isfinite(obj):
        return "nan" if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


#: One line per success criterion (metric.md §2), for reports.
CRITERION_TEXT = {
    "com": "the whole-robot COM stays above the ground and the state finite on [0, T]",
    "clear": "com, and the hip and the body's far end stay above the ground on [0, T]",
    "upright": "clear, and |φ| ≤ 0.5 rad and |ẋ_com| ≤ 1 m/s throughout [T − 1 s, T]",
}


def revolution_counts(revolutions: np.ndarray) -> dict[str, Any]:
    """Histogram of the body's net turns over a run (whole turns, rounded toward zero).

    ``revolutions`` (n,) net turns ``(phi_end - phi_0) / 2 pi``; returns the counts per whole
    number of turns (as strings, e.g. ``{"-3": 12, "0": 900}``), the median of the absolute
    turns and the fraction of runs with at least one whole turn: a body that spins around the
    hip shows up here at a glance.
    """
    rev = np.asarray(revolutions, dtype=np.float64)
    whole = np.trunc(rev).astype(np.int64)
    values, counts = np.unique(whole, return_counts=True)
    return {
        "counts": {str(int(v)): int(c) for v, c in zip(values, counts, strict=True)},
        "median_abs": float(np.median(np.abs(rev))) if rev.size else 0.0,
        "fraction_at_least_one_turn": float(np.mean(np.abs(rev) >= 1.0)) if rev.size else 0.0,
    }


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Outcomes of one controller on ``n`` starts, at ``H`` horizons.

    Attributes
    ----------
    controller, model : descriptions (``to_dict()``) of the controller and the plant.
    dt : RK4 step [s].
    horizons : the horizons T [s]; the first is the headline.
    t_fall : (n,) fall time [s], the longest horizon for starts that did not fall.
    fell : (n,) bool, fell within the longest horizon.
    cause : (n,) int8, :data:`hopper.integrate.CAUSE_NAMES` index of the fall.
    min_body_height : (n,) lowest hip or body-COM height over the run [m].
    success : (H, n) bool, success under ``criterion`` at each horizon.
    body_clear : (H, n) bool, ``com`` success with the hip and body COM clear of the ground.
    states_sha256 : hash of the initial states (pairs two evaluations).
    t_fall_half, fell_half, success_half : the same at ``dt / 2`` (``dt_check``), else None.
    criterion : the success criterion of ``success`` (:data:`hopper.integrate.CRITERIA`).
    t_clear : (n,) first violation of ``clear`` [s] (``inf``: none in the run), or None
        (an evaluation stored before the criteria existed).
    t_upright : (H, n) first violation of the ``upright`` bounds within each horizon's last
        second [s] (``inf``: none), or None.
    revolutions : (n,) net turns of the body over the run, ``(phi_end - phi_0) / 2 pi``, or None.
    confidence : coverage of the reported intervals.
    threads : threads used (0: all cores).
    wall_time : seconds spent simulating.
    """

    controller: dict[str, Any]
    model: dict[str, Any]
    dt: float
    horizons: tuple[float, ...]
    t_fall: np.ndarray
    fell: np.ndarray
    cause: np.ndarray
    min_body_height: np.ndarray
    success: np.ndarray
    body_clear: np.ndarray
    states_sha256: str
    t_fall_half: np.ndarray | None = None
    fell_half: np.ndarray | None = None
    success_half: np.ndarray | None = None
    confidence: float = 0.95
    threads: int = 0
    wall_time: float = 0.0
    criterion: str = "com"
    t_clear: np.ndarray | None = None
    t_upright: np.ndarray | None = None
    revolutions: np.ndarray | None = None
    #: The integrator and its settings (``{"integrator": "rk4", "dt": ...}`` or the adaptive
    #: tolerances), as recorded in the configuration of every output.
    numerics: dict[str, Any] | None = None
    #: The terrain and pushes (:meth:`hopper.world.World.to_dict`); None: flat, no pushes.
    world: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion={self.criterion!r}; allowed: {', '.join(CRITERIA)}")

    @property
    def criteria(self) -> tuple[str, ...]:
        """The criteria this evaluation can answer (all three unless stored without them)."""
        return CRITERIA if self.t_clear is not None and self.t_upright is not None else ("com",)

    def failure_time(self, criterion: str, horizon: float | None = None) -> np.ndarray:
        """First violation [s] of ``criterion`` on ``[0, T]`` per start, ``inf`` if none."""
        i = self.index(horizon)
        com = np.where(self.fell, self.t_fall, np.inf)
        if criterion == "com":
            return com
        if criterion not in CRITERIA:
            raise ValueError(f"criterion={criterion!r}; allowed: {', '.join(CRITERIA)}")
        if self.t_clear is None or self.t_upright is None:
            raise ValueError(f"criterion={criterion!r} was not measured in this evaluation")
        clear = np.minimum(self.t_clear, com)
        if criterion == "clear":
            return clear
        T = self.horizons[i]
        return np.where(clear <= T, clear, self.t_upright[i])

    def success_for(self, criterion: str, horizon: float | None = None) -> np.ndarray:
        """(n,) bool: success under ``criterion`` at ``horizon`` (default: the headline)."""
        i = self.index(horizon)
        if criterion == self.criterion:
            return self.success[i]
        T = horizon_steps(self.horizons[i], self.dt) * self.dt
        return ~(self.failure_time(criterion, self.horizons[i]) <= T)

    def criterion_summary(self, criterion: str, horizon: float | None = None) -> dict[str, Any]:
        """successes, ROS with its Wilson interval and RMST under one criterion at one horizon."""
        i = self.index(horizon)
        T = self.horizons[i]
        k = int(np.count_nonzero(self.success_for(criterion, T)))
        lo, hi = wilson_interval(k, self.n, confidence=self.confidence)
        t = np.minimum(self.failure_time(criterion, T), T)
        return {
            "successes": k,
            "ros": k / self.n,
            "ros_ci_low": lo,
            "ros_ci_high": hi,
            "rmst": float(np.mean(t)),
        }

    def failure_causes(self, horizon: float | None = None) -> dict[str, int]:
        """Failures under the evaluation's criterion at ``horizon``, by what failed first.

        ``com_below_ground`` and ``nonfinite`` are the simulator's causes of a fall; under
        ``clear`` and ``upright`` a failure whose hip or body reached the ground before the COM
        counts as ``body_below_ground``, and under ``upright`` one that stayed clear but was
        not upright and still through the last second as ``not_upright``.
        """
        i = self.index(horizon)
        T = self.horizons[i]
        failed = ~self.success[i]
        # The adaptive integrator's own causes (a step cap or the minimum step) appear only for
        # evaluations it ran.
        skip = {"none", "body_below_ground"}
        if (self.numerics or {}).get("integrator", "rk4") == "rk4":
            skip |= {"max_steps", "min_step"}
        names = [c for c in CAUSE_NAMES if c not in skip]
        if self.criterion == "com":
            return {
                name: int(np.count_nonzero(failed & (self.cause == CAUSE_NAMES.index(name))))
                for name in names
            }
        com = self.failure_time("com")
        clear = self.failure_time("clear")
        body = failed & (clear <= T) & (clear < com)
        out = {
            name: int(
                np.count_nonzero(
                    failed & ~body & (com <= T) & (self.cause == CAUSE_NAMES.index(name))
                )
            )
            for name in names
        }
        out["body_below_ground"] = int(np.count_nonzero(body))
        if self.criterion == "upright":
            out["not_upright"] = int(np.count_nonzero(failed & ~(clear <= T)))
        return out

    @property
    def n(self) -> int:
        return int(self.t_fall.shape[0])

    @property
    def horizon(self) -> float:
        """The headline horizon [s]."""
        return self.horizons[0]

    @property
    def max_horizon(self) -> float:
        return max(self.horizons)

    def index(self, horizon: float | None = None) -> int:
        """Row of ``horizon`` in the (H, n) arrays (default: the headline)."""
        if horizon is None:
            return 0
        for i, h in enumerate(self.horizons):
            if math.isclose(h, horizon, rel_tol=1e-12, abs_tol=1e-12):
                return i
        raise ValueError(f"horizon={horizon!r} was not evaluated; evaluated: {list(self.horizons)}")

    def successes(self, horizon: float | None = None) -> int:
        return int(np.count_nonzero(self.success[self.index(horizon)]))

    def flips(self, horizon: float | None = None) -> int | None:
        """Starts whose outcome at ``horizon`` changes when dt is halved (None: not checked)."""
        if self.success_half is None:
            return None
        i = self.index(horizon)
        return int(np.count_nonzero(self.success[i] != self.success_half[i]))

    def survival(self, times: np.ndarray) -> np.ndarray:
        """Survival ``S(t)`` at ``times`` (K,) [s], up to the longest horizon; returns (K,)."""
        grid = np.asarray(times, dtype=np.float64)
        if grid.size and grid.max() > self.max_horizon * (1 + 1e-12):
            raise ValueError(
                f"times reach {grid.max()} s, beyond the simulated horizon {self.max_horizon} s"
            )
        if self.criterion == "com":
            return survival_curve(self.t_fall, self.fell, grid)
        # Under clear and upright: the time until clear is first violated (upright's end
        # condition belongs to a horizon, not to a time on the curve).
        t = self.failure_time("clear")
        fell = np.isfinite(t)
        return survival_curve(np.where(fell, t, self.max_horizon), fell, grid)

    def summary(self, horizon: float | None = None) -> dict[str, Any]:
        """The figures of metric.md §3 at one horizon (default: the headline)."""
        i = self.index(horizon)
        T = self.horizons[i]
        n = self.n
        head = self.criterion_summary(self.criterion, T)
        k = head["successes"]
        lo, hi = head["ros_ci_low"], head["ros_ci_high"]
        k_clear = int(np.count_nonzero(self.body_clear[i]))
        c_lo, c_hi = wilson_interval(k_clear, n, confidence=self.confidence)
        failed = ~self.success[i]
        out: dict[str, Any] = {
            "horizon": T,
            "n": n,
            "successes": k,
            "ros": k / n,
            "ros_ci_low": lo,
            "ros_ci_high": hi,
            "area": k / n * START_AREA,
            "area_ci_low": lo * START_AREA,
            "area_ci_high": hi * START_AREA,
            "rmst": head["rmst"],
            "criterion": self.criterion,
            "criteria": {c: self.criterion_summary(c, T) for c in self.criteria},
            "body_clear_successes": k_clear,
            "body_clear_ros": k_clear / n,
            "body_clear_ci_low": c_lo,
            "body_clear_ci_high": c_hi,
            "failures": int(np.count_nonzero(failed)),
            "failures_by_cause": self.failure_causes(T),
        }
        if self.revolutions is not None:
            out["revolutions"] = revolution_counts(self.revolutions)
        flips = self.flips(T)
        if flips is not None:
            out["dt_flips"] = flips
            out["dt_flip_fraction"] = flips / n
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: the headline figures at the top, then every horizon."""
        head = self.summary()
        out: dict[str, Any] = dict(head)
        out.update(
            {
                "confidence": self.confidence,
                "start_area": START_AREA,
                "horizons": list(self.horizons),
                "by_horizon": [self.summary(T) for T in self.horizons],
                "dt": self.dt,
                "numerics": self.numerics or {"integrator": "rk4", "dt": self.dt},
                "dt_check": None
                if self.success_half is None
                else {
                    "dt_half": self.dt / 2,
                    "flips": [self.flips(T) for T in self.horizons],
                    "flip_fraction": [(self.flips(T) or 0) / self.n for T in self.horizons],
                },
                "controller": self.controller,
                "model": self.model,
                "world": self.world or FLAT.to_dict(),
                "states_sha256": self.states_sha256,
                "threads": self.threads,
                "wall_time_s": self.wall_time,
            }
        )
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Per-start arrays for ``results.npz``."""
        out = {
            "horizons": np.asarray(self.horizons, dtype=np.float64),
            "t_fall": self.t_fall,
            "fell": self.fell,
            "cause": self.cause,
            "min_body_height": self.min_body_height,
            "success": self.success,
            "body_clear": self.body_clear,
        }
        if self.t_clear is not None and self.t_upright is not None:
            out.update(t_clear=self.t_clear, t_upright=self.t_upright)
            for c in CRITERIA:
                out[f"success_{c}"] = np.stack([self.success_for(c, T) for T in self.horizons])
        if self.revolutions is not None:
            out["revolutions"] = self.revolutions
        if self.success_half is not None:
            assert self.t_fall_half is not None and self.fell_half is not None
            out.update(
                t_fall_half=self.t_fall_half,
                fell_half=self.fell_half,
                success_half=self.success_half,
            )
        return out


def _check_horizons(horizons: Sequence[float], dt: float) -> tuple[float, ...]:
    if len(horizons) == 0:
        raise ValueError("horizons=() must name at least one horizon [s]")
    out: list[float] = []
    for h in horizons:
        T = float(h)
        if not (math.isfinite(T) and T > 0):
            raise ValueError(f"horizon={h!r} must be a positive number of seconds")
        horizon_steps(T, dt)  # raises unless T is a whole number of steps
        if not any(math.isclose(T, u, rel_tol=1e-12) for u in out):
            out.append(T)
    return tuple(out)


#: Runs a batch of simulations: the signature of :func:`hopper.integrate.simulate`.
Simulator = Callable[..., SimulationResult]


def _simulate_chunked(
    states: np.ndarray,
    controller: Controller,
    *,
    model: ModelParams,
    dt: float,
    horizon: float,
    horizons: tuple[float, ...],
    threads: int,
    chunk_size: int,
    progress: ProgressCallback | None,
    simulator: Simulator,
    success: SuccessParams | None,
    numerics: dict[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    """Per-start outcomes: ``t_fall, fell, cause, clear, t_clear, t_upright (n, H), phi_end``."""
    n = states.shape[0]
    out = {
        "t_fall": np.empty(n),
        "fell": np.empty(n, dtype=np.bool_),
        "cause": np.empty(n, dtype=np.int8),
        "clear": np.empty(n),
        "t_clear": np.empty(n),
        "t_upright": np.empty((n, len(horizons))),
        "phi_end": np.empty(n),
    }
    for lo in range(0, n, chunk_size):
        hi = min(n, lo + chunk_size)
        res = simulator(
            states[lo:hi], controller, model=model, dt=dt, horizon=horizon, threads=threads,
            upright_horizons=horizons, success=success, **(numerics or {}),
        )  # fmt: skip
        out["t_fall"][lo:hi] = res.t_fall
        out["fell"][lo:hi] = res.fell
        out["cause"][lo:hi] = res.cause
        out["clear"][lo:hi] = res.min_body_height
        out["t_clear"][lo:hi] = res.t_clear
        out["t_upright"][lo:hi] = res.t_upright
        out["phi_end"][lo:hi] = res.final_state[:, 3]
        if progress is not None:
            progress(hi - lo)
    return out


def _success(
    t_fall: np.ndarray, fell: np.ndarray, horizons: tuple[float, ...], dt: float
) -> np.ndarray:
    # Compare with the horizon as the simulator forms it (a whole number of steps times dt), so
    # the longest horizon's successes are exactly the starts that did not fall.
    rows = [~fell | (t_fall > horizon_steps(T, dt) * dt) for T in horizons]
    return np.stack(rows).astype(np.bool_)


def _criterion_success(
    criterion: str, run: dict[str, np.ndarray], horizons: tuple[float, ...], dt: float
) -> np.ndarray:
    """(H, n) success under ``criterion`` from the outcomes of :func:`_simulate_chunked`."""
    if criterion == "com":
        return _success(run["t_fall"], run["fell"], horizons, dt)
    clear = np.minimum(run["t_clear"], np.where(run["fell"], run["t_fall"], np.inf))
    rows = []
    for i, T in enumerate(horizons):
        t_end = horizon_steps(T, dt) * dt
        t = (
            clear
            if criterion == "clear"
            else np.where(clear <= t_end, clear, run["t_upright"][:, i])
        )
        rows.append(~(t <= t_end))
    return np.stack(rows).astype(np.bool_)


def evaluate_controller(
    controller: Controller,
    states: np.ndarray,
    *,
    model: ModelParams | None = None,
    world: World | None = None,
    dt: float = 1e-4,
    horizons: Sequence[float] = (5.0,),
    threads: int = 0,
    progress: ProgressCallback | None = None,
    chunk_size: int = DEFAULT_CHUNK,
    dt_check: bool = False,
    confidence: float = 0.95,
    simulator: Simulator | None = None,
    criterion: str = "com",
    success: SuccessParams | None = None,
    integrator: str = "rk4",
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float | None = None,
    adaptive: Any = None,
) -> Evaluation:
    """Simulate ``controller`` from every start and measure ROS@T (metric.md §2-§3).

    Parameters
    ----------
    controller : the controller (one weight vector for a network).
    states : (n, 12) initial states.
    model : plant parameters (default: the ``tedrake`` preset).
    world : terrain and pushes (model.md §11; default flat ground, no pushes).
    dt : RK4 step [s]; every horizon must be a whole number of steps.
    horizons : horizons T [s]; the first is the headline, the longest is simulated once.
    threads : 0 uses every core, 1 runs serially (results are bit-identical).
    progress : called with the number of simulations finished after each chunk (in all ``n``,
        or ``2 n`` with ``dt_check``).
    chunk_size : starts per chunk.
    dt_check : also simulate at ``dt / 2`` and record the outcomes, for the flip fraction.
    confidence : coverage of the Wilson intervals.
    simulator : where the simulations run: a callable with the signature of
        :func:`hopper.integrate.simulate` (default), e.g. a Dask backend's ``simulate``, which
        returns the same bits.
    criterion : the success criterion of ``success`` and of the headline figures
        (``com``, ``clear``, ``upright``; metric.md §2); all three are measured.
    success : thresholds of ``upright`` (default :class:`hopper.integrate.SuccessParams`).
    integrator, rtol, atol, max_step, adaptive : as :func:`hopper.integrate.simulate`
        (``adaptive``: ``dt`` is then only the grid of the horizons; ``dt_check`` halves the
        tolerances).

    Returns
    -------
    :class:`Evaluation`.
    """
    numerics, extra = numerics_config(integrator, dt, rtol, atol, max_step, adaptive)
    if criterion not in CRITERIA:
        raise ValueError(f"criterion={criterion!r}; allowed: {', '.join(CRITERIA)}")
    model = model if model is not None else ModelParams()
    X = np.ascontiguousarray(np.asarray(states, dtype=np.float64))
    if X.ndim != 2 or X.shape[1] != N_STATE or X.shape[0] == 0:
        raise ValueError(f"states has shape {X.shape}; expected (n, {N_STATE}) with n >= 1")
    if controller.population_size != 1:
        raise ValueError(
            f"controller has a population of {controller.population_size} weight vectors; "
            "evaluate one at a time"
        )
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size={chunk_size!r} must be a positive integer")
    hs = _check_horizons(horizons, dt)
    t_max = max(hs)

    sim = simulator if simulator is not None else simulate
    start = time.perf_counter()
    if world is not None and not world.nominal:
        extra = {**extra, "world": world}
    run = _simulate_chunked(
        X, controller, model=model, dt=dt, horizon=t_max, horizons=hs, threads=threads,
        chunk_size=chunk_size, progress=progress, simulator=sim, success=success, numerics=extra,
    )  # fmt: skip
    t_fall, fell, cause, clear = run["t_fall"], run["fell"], run["cause"], run["clear"]
    com_success = _success(t_fall, fell, hs, dt)

    body_clear = com_success & (clear > 0.0)[None, :]
    for i, T in enumerate(hs):
        # Successes whose body touched the ground somewhere in the longer run: did it happen
        # before T?  Simulate those again to T.
        redo = np.flatnonzero(com_success[i] & ~(clear > 0.0))
        if redo.size and horizon_steps(T, dt) < horizon_steps(t_max, dt):
            res = sim(X[redo], controller, model=model, dt=dt, horizon=T, threads=threads, **extra)
            body_clear[i, redo] = ~res.fell & (res.min_body_height > 0.0)

    t_half = fell_half = success_half = None
    if dt_check:
        half_extra = dict(extra)
        adaptive = numerics.get("integrator") == "adaptive"
        if adaptive:
            # The adaptive check: the error tolerances a factor 2^5 tighter (one halving of a
            # fifth-order step).
            half_extra.update(rtol=numerics["rtol"] / 32, atol=numerics["atol"] / 32)
        half = _simulate_chunked(
            X, controller, model=model, dt=dt if adaptive else dt / 2, horizon=t_max, horizons=hs,
            threads=threads, chunk_size=chunk_size, progress=progress, simulator=sim,
            success=success, numerics=half_extra,
        )  # fmt: skip
        t_half, fell_half = half["t_fall"], half["fell"]
        success_half = _criterion_success(criterion, half, hs, dt / 2)
    wall = time.perf_counter() - start

    return Evaluation(
        controller=controller.to_dict(),
        model=model.to_dict(),
        dt=float(dt),
        horizons=hs,
        t_fall=t_fall,
        fell=fell,
        cause=cause,
        min_body_height=clear,
        success=_criterion_success(criterion, run, hs, dt),
        body_clear=body_clear,
        states_sha256=states_sha256(X),
        t_fall_half=t_half,
        fell_half=fell_half,
        success_half=success_half,
        confidence=confidence,
        threads=threads,
        wall_time=wall,
        criterion=criterion,
        t_clear=run["t_clear"],
        t_upright=np.ascontiguousarray(run["t_upright"].T),
        revolutions=(run["phi_end"] - X[:, 3]) / (2.0 * math.pi),
        numerics=numerics,
        world=None if world is None or world.nominal else world.to_dict(),
    )


def numerics_config(
    integrator: str,
    dt: float,
    rtol: float | None,
    atol: float | None,
    max_step: float | None,
    adaptive: Any = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The integrator's settings to record, and the keywords that ask ``simulate`` for them.

    ``rk4`` records ``dt`` and passes nothing (the default path); ``adaptive`` records every
    setting of :class:`hopper.adaptive.AdaptiveSettings` (``adaptive``, default its defaults,
    with ``rtol``, ``atol``, ``max_step`` replaced where given) and the output grid ``dt``.
    """
    if integrator == "rk4":
        if rtol is not None or atol is not None or max_step is not None or adaptive is not None:
            raise ValueError(
                "rtol, atol, max_step and adaptive apply to integrator='adaptive' only"
            )
        return {"integrator": "rk4", "dt": float(dt)}, {}
    if integrator != "adaptive":
        raise ValueError(f"integrator={integrator!r}; allowed: rk4, adaptive")
    from hopper.adaptive import AdaptiveSettings

    base = adaptive if adaptive is not None else AdaptiveSettings()
    settings = dataclasses.replace(
        base,
        rtol=base.rtol if rtol is None else float(rtol),
        atol=base.atol if atol is None else float(atol),
        max_step=base.max_step if max_step is None else float(max_step),
    )
    record = {"integrator": "adaptive", "grid_dt": float(dt), **settings.to_dict()}
    return record, {"integrator": "adaptive", "adaptive": settings}


#: The adaptive settings a command line may give (``--rtol``, ``--atol``, ``--max-step``).
ADAPTIVE_OPTIONS = ("rtol", "atol", "max_step")


def integrator_record(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """How an output's configuration records the integrator keywords ``options``
    (``integrator``, ``rtol``, ``atol``, ``max_step``; None: RK4).

    ``{"integrator": "rk4"}``, or ``{"integrator": "adaptive", "adaptive": {...}}`` with the
    settings given (the others are :class:`hopper.adaptive.AdaptiveSettings`' defaults).
    """
    kw = dict(options or {})
    name = str(kw.get("integrator", "rk4"))
    if name == "rk4":
        return {"integrator": "rk4"}
    return {
        "integrator": name,
        "adaptive": {k: kw[k] for k in ADAPTIVE_OPTIONS if kw.get(k) is not None},
    }


def integrator_text(options: Mapping[str, Any] | None) -> str:
    """The integrator keywords ``options`` in words: ``"RK4"`` or, e.g., ``"the adaptive
    integrator (rtol 1e-06)"``."""
    record = integrator_record(options)
    if record["integrator"] == "rk4":
        return "RK4"
    given = ", ".join(f"{k} {v:g}" for k, v in record["adaptive"].items())
    return f"the adaptive integrator ({given or 'default tolerances'})"


def integrator_key(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """What the integrator adds to a cache key or a step's configuration: nothing under RK4
    (so the keys written before the integrator was an option still match), else
    :func:`integrator_record`."""
    record = integrator_record(options)
    return {} if record["integrator"] == "rk4" else record


def compare_evaluations(a: Evaluation, b: Evaluation, horizon: float | None = None) -> PairedTable:
    """Paired 2x2 table (with exact McNemar p-value) of two evaluations on the same starts."""
    if a.states_sha256 != b.states_sha256 or a.n != b.n:
        raise ValueError(
            "the two evaluations were run on different starts; a paired comparison needs the "
            "same start set for both controllers"
        )
    if a.criterion != b.criterion:
        raise ValueError(
            f"the evaluations use different criteria ({a.criterion!r}, {b.criterion!r})"
        )
    T = a.horizons[a.index(horizon)]
    return paired_table(a.success[a.index(T)], b.success[b.index(T)])
