"""The physical ceiling: can *any* control sequence keep a failed start balanced for T?

A controller's failures (metric.md §2) mix two kinds of start: those it handles badly and those
that no controller could save.  This module separates them with an existence proof per start:
it searches, for one start at a time, an open-loop schedule of the two controls (hip torque
``u0`` and leg-actuator velocity ``u1``, within the network's actuator ranges of model.md §6)
that keeps the whole-robot COM above the ground for the horizon.  A schedule found is a lower
bound on saveability (a closed-loop controller can do at least what an open-loop one does from a
known start); a start for which nothing is found is reported with the best time to fall reached,
which is evidence, not proof, that it is lost.

What is searched (the hold schedule and the criteria) is :class:`CeilingSettings`
(:mod:`hopper.analysis.ceiling_settings`); the rollouts are
:mod:`hopper.analysis.ceiling_rollout`; one start's result, the selection and the summary
:mod:`hopper.analysis.ceiling_results`; the pool of starts the failures are drawn from
:mod:`hopper.analysis.ceiling_pool`.

The search
    CMA-ES (Hansen & Ostermeier 2001), restarted at the best schedule whenever it stops
    (:class:`hopper.optim.restart.RestartCMAES` over :class:`hopper.optim.cmaes.CMAES`:
    pycma, silent, drawing only from the start's own generator), over the schedule in
    normalised units: ``x`` in ``[-1, 1]`` maps linearly onto each control's range (``x``
    outside the box is clipped in the simulation and penalised quadratically in the loss, so
    the mean stays inside).  The first batch is the zero schedule and, if a controller is
    given, a *warm start*: the segment averages of the controls the controller itself applied
    along its own (failing) closed-loop run; CMA-ES starts at the better of the two.  When it
    stops without success (a plateau, a converged step size), it restarts from the best
    schedule found with the initial step size, until the budget is spent.
The objective and the two step sizes
    Every candidate is simulated at ``dt_search`` (default 5e-4 s, five times cheaper than the
    accuracy reference of model.md §9); the candidates that survive the horizon there are
    simulated again at ``dt_confirm`` (default 1e-4 s, the reference).  A start counts as
    *saved* only once a schedule survives at ``dt_confirm``; ``saved_search`` records that one
    survived at ``dt_search``.  Open-loop schedules are fragile (an unstable plant amplifies
    the integration error over 5 s), so confirmation is part of the search, not an afterthought:
    the score of a candidate is the average over both step sizes of ``t_f + w R`` (``t_f`` time
    to fall, ``R`` shaped reward of paper §3, ``w`` small), with the confirmation result equal
    to the search result for candidates that fell at ``dt_search``.  A schedule that survives
    only at the coarse step therefore scores below one that survives at both, and CMA-ES moves
    towards schedules that survive at the reference step.
The integrator
    ``CeilingSettings.integrator`` (default ``rk4``) is that of every simulation: the rollouts at
    both step sizes, the warm start and the controller's evaluation on the pool.  Under
    ``adaptive`` the two step sizes are only the grids of the hold segments (and of pushes and
    recorded samples), so on flat ground a confirmation repeats its search rollout bit for bit
    (its cost is still counted as above).
Budget
    ``max_evaluations`` counts the cost of simulations in units of one rollout at
    ``dt_search``: a confirmation costs ``dt_search / dt_confirm`` (5) of them.  The search
    of a start ends at its first confirmed schedule or when the budget is spent.
Determinism
    :func:`search_ceiling` draws one seed per start from the generator passed in, before
    anything else, and each start's search draws only from its own generator; simulations of
    different rows never interact.  A start's result therefore does not depend on which starts
    are searched together (``concurrent``), on the threads, or on whether the run was resumed,
    and :func:`search_start` with the recorded seed replays it alone.

What it found: see the README, section "The physical ceiling: which failures can be saved at
all", and ``docs/results/ceiling_*``.

Data only: nothing here prints or writes files (:mod:`hopper.analysis.ceiling_study` does).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from collections.abc import Callable, Mapping

import numpy as np

from hopper.analysis.ceiling_results import StartResult, select_failures, summarise
from hopper.analysis.ceiling_rollout import (
    UPRIGHT_WATCH_PERIOD,
    ScheduleOutcome,
    check_controller,
    check_states,
    replay,
    rollout,
    warm_start_actions,
)
from hopper.analysis.ceiling_settings import (
    CeilingSettings,
    actions_to_controls,
    controls_to_actions,
)
from hopper.controllers import Controller
from hopper.integrate import SuccessParams
from hopper.optim.restart import RestartCMAES, RestartCMAESSettings
from hopper.params import ModelParams
from hopper.state import PHI, PHI_DOT, com_position, com_velocity, wrap_angle
from hopper.world import World

__all__ = [
    "UPRIGHT_WATCH_PERIOD",
    "CeilingSettings",
    "ScheduleOutcome",
    "StartResult",
    "actions_to_controls",
    "controls_to_actions",
    "replay",
    "rollout",
    "search_ceiling",
    "search_start",
    "select_failures",
    "summarise",
    "warm_start_actions",
]


def _score(out: ScheduleOutcome, s: CeilingSettings) -> np.ndarray:
    """``t_f + w R``, plus with ``recovered`` a bonus ``1 / (1 + violation)`` in (0, 1] for
    the rows that survived: survivors always outrank the fallen, and among them the ones ending
    nearer to recovered rank higher.

    Under ``upright``: the time ``clear`` held (T for the rows clear throughout) ``+ w R``, and
    for the rows clear throughout a bonus in [0, 2]: the fraction of the last second before the
    first upright violation plus ``1 / (1 + violation)`` (the mean relative excess over the
    upright bounds in that second).  It is 2 exactly for the successes."""
    if s.upright:
        sp = SuccessParams()
        T = s.horizon
        frac = (np.minimum(out.t_upright, T) - (T - sp.window)) / sp.window
        bonus = np.clip(frac, 0.0, 1.0) + 1.0 / (1.0 + np.nan_to_num(out.violation))
        held = np.where(out.survived, T, out.t_fall)
        return held + s.shaped_weight * out.shaped + np.where(out.survived, bonus, 0.0)
    score = out.t_fall + s.shaped_weight * out.shaped
    if s.recovered:
        score = score + np.where(out.survived, 1.0 / (1.0 + np.nan_to_num(out.violation)), 0.0)
    return score


class _Search:
    """The search of one start, driven generation by generation by :func:`_step`."""

    def __init__(
        self,
        position: int,
        x0: np.ndarray,
        seed: int,
        settings: CeilingSettings,
        warm: np.ndarray | None,
        controller: Controller | None = None,
    ) -> None:
        self.position = position
        self.x0 = x0
        self.seed = seed
        self.s = settings
        # The controller after the handover (``upright``), else None: it plays no part.
        self.controller = controller if settings.upright else None
        n = settings.dimension
        self.opt = RestartCMAES(
            np.zeros(n),
            rng=np.random.default_rng(seed),
            settings=RestartCMAESSettings(
                sigma0=settings.sigma0, popsize=settings.popsize, diagonal=settings.diagonal
            ),
            candidates=None if warm is None else warm.reshape(1, n),
        )
        self.has_warm = warm is not None
        self.evaluations = 0
        self.confirmations = 0
        self.wall_time = 0.0
        self.t_fall_search = 0.0
        self.zero_t_fall = math.nan
        self.warm_t_fall = math.nan
        self.saved_search = False
        self.found: tuple[np.ndarray, ScheduleOutcome, int] | None = None
        self.done = False

    def ask(self) -> np.ndarray:
        return self.opt.ask()

    @property
    def cost(self) -> float:
        return self.evaluations + self.confirmations * self.s.confirm_cost

    @property
    def best_x(self) -> np.ndarray:
        return self.opt.best[0]

    @property
    def generations(self) -> int:
        return self.opt.generations

    @property
    def restarts(self) -> int:
        return self.opt.restarts

    def tell(self, X: np.ndarray, out_s: ScheduleOutcome, out_c: ScheduleOutcome) -> None:
        """Score a batch: ``out_s`` at ``dt_search``; ``out_c`` at ``dt_confirm`` for the rows
        that succeeded at ``dt_search`` (the others' rows of ``out_c`` are ignored)."""
        s = self.s
        surv = out_s.success
        self.evaluations += X.shape[0]
        self.confirmations += int(np.count_nonzero(surv))
        score_s = _score(out_s, s)
        score_c = np.where(surv, _score(out_c, s), score_s)
        excess = np.maximum(np.abs(X) - 1.0, 0.0)
        loss = -0.5 * (score_s + score_c) + s.penalty * np.sum(excess * excess, axis=1)
        self.t_fall_search = max(self.t_fall_search, float(out_s.t_fall.max()))
        self.saved_search |= bool(surv.any())
        if self.opt.n_batches == 0:
            # The first batch is the starting candidates: zeros, then the warm start.
            self.zero_t_fall = float(out_s.t_fall[0])
            if self.has_warm:
                self.warm_t_fall = float(out_s.t_fall[1])
        confirmed = np.flatnonzero(surv & out_c.success)
        if confirmed.size:
            # An existence proof needs one schedule: the best-scoring confirmed one.
            i = int(confirmed[np.argmin(loss[confirmed])])
            self.found = (X[i].copy(), out_c, i)
            self.done = True
            return
        # CMA-ES from the best schedule, restarted there when it stops (hopper.optim.restart).
        self.opt.tell(X, loss)
        if self.cost >= s.max_evaluations:
            self.done = True

    def result(
        self, *, model: ModelParams, threads: int, world: World | None = None
    ) -> StartResult:
        s = self.s
        if self.found is not None:
            x, out, i = self.found
        else:
            x, i = self.best_x, 0
            t0 = time.perf_counter()
            out = rollout(
                self.x0[None, :], actions_to_controls(x.reshape(1, s.n_knots, 2), s),
                settings=s, dt=s.dt_confirm, model=model, threads=threads,
                controller=self.controller, world=world,
            )  # fmt: skip
            self.wall_time += time.perf_counter() - t0
            self.confirmations += 1
        p = model.to_array()
        end = out.final_state[i]
        end_com = com_position(end, p)
        end_vel = com_velocity(end, p)
        return StartResult(
            position=self.position,
            seed=self.seed,
            saved=self.found is not None,
            saved_search=self.saved_search,
            t_fall_search=self.t_fall_search,
            t_fall=float(out.t_fall[i]),
            shaped=float(out.shaped[i]),
            min_body_height=float(out.min_body_height[i]),
            cause=int(out.cause[i]),
            end_body_angle=float(wrap_angle(end[PHI])),
            end_body_rate=float(end[PHI_DOT]),
            end_com=(float(end_com[0]), float(end_com[1])),
            end_com_velocity=(float(end_vel[0]), float(end_vel[1])),
            zero_t_fall=self.zero_t_fall,
            warm_t_fall=self.warm_t_fall,
            evaluations=self.evaluations,
            confirmations=self.confirmations,
            generations=self.generations,
            restarts=self.restarts,
            wall_time=self.wall_time,
            controls=actions_to_controls(x.reshape(s.n_knots, 2), s),
        )


def _take(out: ScheduleOutcome, rows: np.ndarray) -> ScheduleOutcome:
    return ScheduleOutcome(
        **{
            f.name: getattr(out, f.name)[rows]
            for f in dataclasses.fields(out)
            if f.name not in ("trajectory", "times")
        }
    )


def _step(
    searches: list[_Search], *, model: ModelParams, threads: int, world: World | None = None
) -> None:
    """One generation of every search: all candidates of all starts in one batch per segment."""
    s = searches[0].s
    t0 = time.perf_counter()
    asks = [q.ask() for q in searches]
    sizes = [a.shape[0] for a in asks]
    X = np.concatenate(asks)
    x0 = np.concatenate(
        [np.repeat(q.x0[None, :], k, axis=0) for q, k in zip(searches, sizes, strict=True)]
    )
    U = actions_to_controls(X.reshape(-1, s.n_knots, 2), s)
    ctrl = searches[0].controller
    out_s = rollout(
        x0, U, settings=s, dt=s.dt_search, model=model, threads=threads, controller=ctrl,
        world=world,
    )  # fmt: skip
    out_c = out_s
    surv = np.flatnonzero(out_s.success)
    if surv.size:
        conf = rollout(
            x0[surv], U[surv], settings=s, dt=s.dt_confirm, model=model, threads=threads,
            controller=ctrl, world=world,
        )  # fmt: skip
        fields = {}
        for f in dataclasses.fields(out_s):
            if f.name in ("trajectory", "times"):
                continue
            a = np.array(getattr(out_s, f.name))
            a[surv] = getattr(conf, f.name)
            fields[f.name] = a
        out_c = ScheduleOutcome(**fields)
    share = (time.perf_counter() - t0) / len(searches)
    lo = 0
    for q, k in zip(searches, sizes, strict=True):
        rows = np.arange(lo, lo + k)
        q.tell(X[rows], _take(out_s, rows), _take(out_c, rows))
        q.wall_time += share
        lo += k


def search_ceiling(
    states: np.ndarray,
    *,
    rng: np.random.Generator,
    settings: CeilingSettings | None = None,
    model: ModelParams | None = None,
    controller: Controller | None = None,
    done: Mapping[int, StartResult] | None = None,
    progress: Callable[[StartResult], object] | None = None,
    concurrent: int = 8,
    threads: int = 1,
    world: World | None = None,
) -> list[StartResult]:
    """Search every start for an open-loop schedule that keeps it balanced (module docstring).

    Parameters
    ----------
    states : (n, 12) initial states (e.g. a controller's failures on the frozen set).
    rng : the generator; exactly ``n`` seeds are drawn from it first, one per start.
    settings : the search (default :class:`CeilingSettings`).
    model : the plant (default: the ``tedrake`` preset).
    controller : the controller whose failures these are, for the warm start (None: zeros);
        under ``upright`` it also takes over after the open-loop prefix (required).
    done : results already computed, by position (a resumed run): those starts are skipped
        and returned as given.  Their seeds must match the ones drawn here.
    progress : called with each finished :class:`StartResult` (in finishing order).
    concurrent : starts searched together, one simulation batch per segment for all their
        candidates (speed only: results do not depend on it).
    threads : threads of the simulator (0: all cores; results do not depend on it).
    world : terrain and pushes (model.md §11; default flat ground, no pushes).

    Returns
    -------
    ``n`` :class:`StartResult`, in the order of ``states``.
    """
    X = check_states(states)
    s = settings if settings is not None else CeilingSettings()
    model = model if model is not None else ModelParams()
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng={rng!r} must be a numpy.random.Generator")
    if isinstance(concurrent, bool) or not isinstance(concurrent, int) or concurrent < 1:
        raise ValueError(f"concurrent={concurrent!r} must be a positive integer")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads={threads!r} must be 0 (all cores) or a positive integer")
    if s.upright:
        check_controller(s, controller)
    n = X.shape[0]
    seeds = [int(v) for v in np.asarray(rng.integers(0, 2**63 - 1, size=n, dtype=np.int64))]
    results: dict[int, StartResult] = {}
    for i, r in (done or {}).items():
        if not 0 <= int(i) < n:
            raise ValueError(f"done has a result for position {i}, outside [0, {n})")
        if r.seed != seeds[i] or r.position != int(i):
            raise ValueError(
                f"done[{i}] has seed {r.seed} at position {r.position}; this run draws seed "
                f"{seeds[i]} there (another seed or another start list)"
            )
        results[int(i)] = r
    queue = deque(i for i in range(n) if i not in results)
    active: list[_Search] = []
    while queue or active:
        while queue and len(active) < concurrent:
            i = queue.popleft()
            t0 = time.perf_counter()
            warm = None
            if controller is not None and s.warm_start:
                warm = warm_start_actions(controller, X[i], settings=s, model=model, world=world)
            q = _Search(i, X[i], seeds[i], s, warm, controller)
            q.wall_time += time.perf_counter() - t0
            active.append(q)
        _step(active, model=model, threads=threads, world=world)
        still: list[_Search] = []
        for q in active:
            if q.done:
                r = q.result(model=model, threads=threads, world=world)
                results[q.position] = r
                if progress is not None:
                    progress(r)
            else:
                still.append(q)
        active = still
    return [results[i] for i in range(n)]


def search_start(
    x0: np.ndarray,
    *,
    seed: int,
    settings: CeilingSettings | None = None,
    model: ModelParams | None = None,
    controller: Controller | None = None,
    threads: int = 1,
    world: World | None = None,
) -> StartResult:
    """Search one start with its own seed: replays one start of :func:`search_ceiling`.

    ``seed`` is :attr:`StartResult.seed`; the result equals that start's (but ``position`` 0
    and the wall time).
    """
    X = check_states(x0)
    if X.shape[0] != 1:
        raise ValueError(f"x0 has shape {np.shape(x0)}; expected one state (12,)")
    s = settings if settings is not None else CeilingSettings()
    model = model if model is not None else ModelParams()
    if s.upright:
        check_controller(s, controller)
    warm = None
    if controller is not None and s.warm_start:
        warm = warm_start_actions(controller, X[0], settings=s, model=model, world=world)
    q = _Search(0, X[0], int(seed), s, warm, controller)
    while not q.done:
        _step([q], model=model, threads=threads, world=world)
    return q.result(model=model, threads=threads, world=world)
