"""The physical ceiling: can *any* control sequence keep a failed start balanced for T?

A controller's failures (metric.md §2) mix two kinds of start: those it handles badly and those
that no controller could save.  This module separates them with an existence proof per start:
it searches, for one start at a time, an open-loop schedule of the two controls (hip torque
``u0`` and leg-actuator velocity ``u1``, within the network's actuator ranges of model.md §6)
that keeps the whole-robot COM above the ground for the horizon.  A schedule found is a lower
bound on saveability (a closed-loop controller can do at least what an open-loop one does from a
known start); a start for which nothing is found is reported with the best time to fall reached,
which is evidence, not proof, that it is lost.

The schedule
    ``K`` knots of a zero-order hold: the controls are constant over each of ``K`` equal
    segments of the horizon.  Each segment is one call of :func:`hopper.integrate.simulate` with
    :class:`hopper.controllers.HeldControls`, restarted from the final state of the rows still
    alive, so the physics, the fall test and the shaped reward (paper §3) are those of every
    other part of the project; there is no second copy of the dynamics.  A zero-order hold is
    exact in this kernel, whereas a linear spline would have to be approximated by finer holds.
    The default ``K = 25`` (0.2 s segments, 50 parameters) is enough: a stance phase lasts
    about 0.4 s and a flight 0.6 s (model.md §5), so each phase gets two or three values of each
    control, and fewer parameters let CMA-ES find a schedule in fewer simulations (measured on
    10 failures of the shipped controller, without warm start: a median of 212 rollouts with
    25 knots, 408 with 50 and 582 with 100, and 3x and 7x less wall time; all three saved all
    10 starts).
The criterion (``CeilingSettings.success_criterion``, metric.md §2)
    ``com`` (the default, above); ``clear``: every segment is simulated with
    ``stop_on="clear"``, so a schedule counts only if the COM, the hip and the body's far end
    stay above the ground on ``[0, T]``; ``upright``: open-loop control cannot hold a state
    upright, so a candidate is a hold schedule over the first ``open_loop`` seconds
    (``open_loop_knots`` segments) followed by the controller itself from the handover state
    to T; it counts if ``clear`` holds on ``[0, T]`` and the body angle and COM speed stay
    within the upright bounds throughout ``[T - 1 s, T]``.  Under ``upright`` a candidate's
    score is the time ``clear`` held plus, once it held throughout, a bonus for the end: the
    fraction of the last second before the first upright violation and a graded distance from
    the bounds over that second.
The search
    CMA-ES (Hansen & Ostermeier 2001) through :class:`hopper.optim.cmaes.CMAES` (pycma, silent,
    drawing only from the start's own generator), over the schedule in normalised units: ``x``
    in ``[-1, 1]`` maps linearly onto each control's range (``x`` outside the box is clipped in
    the simulation and penalised quadratically in the loss, so the mean stays inside).  The
    first mean is the better of the zero schedule and, if a controller is given, a *warm
    start*: the segment averages of the controls the controller itself applied along its own
    (failing) closed-loop run.  When CMA-ES stops without success (a plateau, a converged
    step size), it restarts from the best schedule found with the initial step size, until the
    budget is spent.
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

What it found (tedrake plant, default settings, one core of a shared 2-core machine)
    Every one of 200 failures of Raibert's controller (drawn from the 8,923 on the frozen
    set) and of 200 failures of the shipped controller (drawn from its 1,048 among the first
    2,000 frozen-set starts) has a schedule that keeps the COM up for 5 s at dt = 1e-4 s (Wilson
    95% interval for the saved fraction [98.1%, 100%]), in a median of 178 and 130 rollouts,
    1.4 s and 0.9 s per start; with ``body_clear`` all 200 of the shipped controller's failures
    are still saved (1.4 s per start).  The saving schedules are mostly not balance: at T the
    median COM speed is 3.5-5 m/s and about half of the bodies are below their hips, the robot
    tumbling or cartwheeling along the ground on its foot.  ROS@5s alone therefore has no
    physical ceiling below 100% on these starts; the ``recovered`` criterion asks for balance
    proper, and an open-loop schedule rarely meets it (none found for 6 of the shipped
    controller's failures in 3000 rollouts each), which says more about open loop, which
    cannot correct drift over 5 s, than about the starts.

Data only: nothing here prints or writes files (:mod:`hopper.commands.ceiling` does).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np

from hopper.analysis.stats import wilson_interval
from hopper.controllers import Controller, HeldControls, NetworkSpec, controls, ranges
from hopper.integrate import (
    CAUSE_NONE,
    CRITERIA,
    RewardParams,
    SuccessParams,
    horizon_steps,
    record_every_for,
    simulate,
)
from hopper.optim.restart import RestartCMAES, RestartCMAESSettings
from hopper.params import P_M, ModelParams, P_m, P_r1, P_r2
from hopper.state import (
    N_STATE,
    PHI,
    PHI_DOT,
    R_DOT,
    THETA,
    THETA_DOT,
    X_FT_DOT,
    R,
    com_position,
    com_velocity,
    wrap_angle,
)
from hopper.world import Push, World

__all__ = [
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

_DEFAULT_SPEC = NetworkSpec()
#: Spacing of the recorded samples of the warm-start run and of :func:`replay` [s].
#: Spacing of the samples of the closed-loop part (``upright``) that grade its last second [s].
UPRIGHT_WATCH_PERIOD = 1e-2


def _world_from_step(world: World | None, steps: int, dt: float) -> World | None:
    """``world`` as seen by a simulation that starts ``steps`` steps of ``dt`` into the run.

    Each push keeps the step boundary it acts at (the first at or after its time, model.md
    §11), counted from the new start; pushes before it are dropped.  Terrain depends on position
    only.  ``None`` for the nominal world, so flat runs keep their bits.
    """
    if world is None or world.nominal:
        return None
    if steps == 0 or not world.pushes:
        return world
    pushes = []
    for q in world.pushes:
        k = math.ceil(q.time / dt - 1e-9)  # as hopper.integrate._push_step
        if k >= steps:
            pushes.append(Push(time=(k - steps) * dt, dv=q.dv))
    shifted = World(terrain=world.terrain, pushes=tuple(pushes))
    return None if shifted.nominal else shifted


def _fail(name: str, value: object, allowed: str) -> NoReturn:
    raise ValueError(f"CeilingSettings.{name} = {value!r}: must be {allowed}")


@dataclass(frozen=True)
class CeilingSettings:
    """How each failed start is searched (see the module docstring).

    Attributes
    ----------
    knots : segments of the zero-order-hold schedule over the horizon (``2 * knots``
        parameters); ``horizon / knots`` must be a whole number of both step sizes.  Not used
        under ``upright`` (``open_loop_knots`` instead).
    horizon : T [s] the schedule must keep the robot balanced for (paper §3: 5 s).
    popsize : CMA-ES samples per generation (λ).
    max_evaluations : budget per start, in rollouts at ``dt_search`` (a confirmation at
        ``dt_confirm`` costs ``dt_search / dt_confirm`` rollouts).
    sigma0 : initial CMA-ES step size in normalised units (1 = half a control's range).
    diagonal : separable CMA-ES (diagonal covariance) instead of the full covariance.
    dt_search : RK4 step of the search [s].
    dt_confirm : RK4 step a schedule must also survive at to count [s] (model.md §9 reference).
    shaped_weight : ``w`` in the score ``t_f + w R`` [dimensionless]; a small weight breaks ties
        between survivors towards upright, high, slow motion (paper §3) without competing with
        ``t_f``.
    penalty : weight of the quadratic penalty on normalised controls outside ``[-1, 1]`` [s].
    warm_start : start from the controller's own controls when that scores better than zeros.
    body_clear : require the stricter "body clear" success (metric.md §2: hip and body COM
        above the ground throughout) instead of the COM criterion alone.
    recovered : also require the robot to end *recovered* at T: body angle ``|phi_w| <=
        recovered_angle``, body rate ``|phi_dot| <= recovered_rate`` and whole-robot COM
        speed ``|x_com_dot| <= recovered_speed``.  Without it a schedule may keep the COM up by
        tumbling across the ground at many m/s, which the ROS@T criterion counts as balance.
    recovered_angle : [rad]; recovered_rate : [rad/s]; recovered_speed : [m/s].
    u0_range : hip-torque range [N m] (model.md §6, :class:`hopper.controllers.NetworkSpec`).
    u1_range : leg-actuator velocity range [m/s] (same source).
    reward : shaping of the reward (paper §3).
    success_criterion : what the schedule must achieve (metric.md §2, thresholds of
        :class:`hopper.integrate.SuccessParams`): ``"com"`` (default; refined by ``body_clear``
        and ``recovered``), ``"clear"`` (the COM, the hip and the body's far end above the
        ground on ``[0, T]``, an open-loop schedule over the whole horizon) or ``"upright"``
        (``clear`` on ``[0, T]`` and upright and nearly still throughout ``[T - 1 s, T]``: an
        open-loop schedule over the first ``open_loop`` seconds, then the controller itself
        from the handover state to T).
    open_loop : length of the open-loop prefix under ``upright`` [s]; at most ``T - 1 s`` (the
        upright window lies in the closed-loop part), a whole number of the controller's
        control periods.
    open_loop_knots : hold segments of the open-loop prefix under ``upright``
        (``2 * open_loop_knots`` parameters).
    """

    knots: int = field(default=25, metadata={"unit": "1"})
    horizon: float = field(default=5.0, metadata={"unit": "s", "source": "paper §3"})
    popsize: int = field(default=16, metadata={"unit": "1"})
    max_evaluations: int = field(default=3000, metadata={"unit": "rollouts at dt_search"})
    sigma0: float = field(default=0.3, metadata={"unit": "normalised control"})
    diagonal: bool = False
    dt_search: float = field(default=5e-4, metadata={"unit": "s"})
    dt_confirm: float = field(default=1e-4, metadata={"unit": "s", "source": "model.md §9"})
    shaped_weight: float = field(default=0.1, metadata={"unit": "1"})
    penalty: float = field(default=1.0, metadata={"unit": "s"})
    warm_start: bool = True
    body_clear: bool = False
    recovered: bool = False
    recovered_angle: float = field(default=0.5, metadata={"unit": "rad"})
    recovered_rate: float = field(default=2.0, metadata={"unit": "rad/s"})
    recovered_speed: float = field(default=1.0, metadata={"unit": "m/s"})
    u0_range: tuple[float, float] = field(
        default=_DEFAULT_SPEC.u0_range, metadata={"unit": "N m", "source": "model.md §6"}
    )
    u1_range: tuple[float, float] = field(
        default=_DEFAULT_SPEC.u1_range, metadata={"unit": "m/s", "source": "model.md §6"}
    )
    reward: RewardParams = field(default_factory=RewardParams)
    success_criterion: str = field(default="com", metadata={"source": "metric.md §2"})
    open_loop: float = field(default=2.0, metadata={"unit": "s"})
    open_loop_knots: int = field(default=10, metadata={"unit": "1"})

    def __post_init__(self) -> None:
        if self.success_criterion not in CRITERIA:
            _fail("success_criterion", self.success_criterion, f"one of {', '.join(CRITERIA)}")
        for name in ("knots", "popsize", "max_evaluations", "open_loop_knots"):
            v = getattr(self, name)
            low = 2 if name == "popsize" else 1
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
                _fail(name, v, f"an integer >= {low}")
            object.__setattr__(self, name, int(v))
        for name in (
            "horizon",
            "sigma0",
            "dt_search",
            "dt_confirm",
            "recovered_angle",
            "recovered_rate",
            "recovered_speed",
            "open_loop",
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not (math.isfinite(v) and v > 0)
            ):
                _fail(name, v, "a positive finite number")
            object.__setattr__(self, name, float(v))
        for name in ("shaped_weight", "penalty"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not (math.isfinite(v) and v >= 0)
            ):
                _fail(name, v, "a finite number >= 0")
            object.__setattr__(self, name, float(v))
        for name in ("diagonal", "warm_start", "body_clear", "recovered"):
            v = getattr(self, name)
            if not isinstance(v, bool | np.bool_):
                _fail(name, v, "True or False")
            object.__setattr__(self, name, bool(v))
        for name in ("u0_range", "u1_range"):
            v = getattr(self, name)
            try:
                lo, hi = (float(e) for e in v)
            except (TypeError, ValueError):
                _fail(name, v, "a pair (low, high)")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                _fail(name, v, "(low, high), finite, low < high")
            object.__setattr__(self, name, (lo, hi))
        if not isinstance(self.reward, RewardParams):
            _fail("reward", self.reward, "a hopper.integrate.RewardParams")
        if self.success_criterion != "com":
            for name in ("body_clear", "recovered"):
                if getattr(self, name):
                    _fail(name, True, f"False under success_criterion {self.success_criterion!r}")
        window = SuccessParams().window
        if self.success_criterion == "upright" and self.open_loop > self.horizon - window:
            _fail("open_loop", self.open_loop, f"at most horizon - {window:g} s")
        span = "open_loop / open_loop_knots" if self.upright else "horizon / knots"
        for name in ("dt_search", "dt_confirm"):
            try:
                horizon_steps(self.segment, getattr(self, name))
                if self.upright:
                    horizon_steps(self.horizon - self.open_loop, getattr(self, name))
            except ValueError:
                _fail(
                    name,
                    getattr(self, name),
                    f"a step that divides the segment {span} = {self.segment!r} s"
                    + (" and horizon - open_loop" if self.upright else ""),
                )

    @property
    def upright(self) -> bool:
        """Whether the schedule is an open-loop prefix followed by the controller."""
        return self.success_criterion == "upright"

    @property
    def n_knots(self) -> int:
        """Hold segments of the open-loop schedule (``knots``; ``open_loop_knots`` upright)."""
        return self.open_loop_knots if self.upright else self.knots

    @property
    def span(self) -> float:
        """Length of the open-loop schedule [s] (``horizon``; ``open_loop`` under upright)."""
        return self.open_loop if self.upright else self.horizon

    @property
    def segment(self) -> float:
        """Length of one hold segment [s]."""
        return self.span / self.n_knots

    @property
    def dimension(self) -> int:
        """Parameters of a schedule (``2 * n_knots``)."""
        return 2 * self.n_knots

    @property
    def criterion(self) -> str:
        """The success criterion in words."""
        if self.success_criterion == "clear":
            return "clear (COM, hip and the body's far end above the ground on [0, T])"
        if self.upright:
            sp = SuccessParams()
            return (
                f"upright (clear on [0, T], and |phi| <= {sp.max_body_angle:g} rad and "
                f"|x_com_dot| <= {sp.max_com_speed:g} m/s throughout [T - {sp.window:g} s, T]); "
                f"open loop for the first {self.open_loop:g} s, then the controller"
            )
        text = "body clear" if self.body_clear else "COM above ground"
        if self.recovered:
            text += (
                f", recovered at T (|phi| <= {self.recovered_angle:g} rad, |phi_dot| <= "
                f"{self.recovered_rate:g} rad/s, |x_com_dot| <= {self.recovered_speed:g} m/s)"
            )
        return text

    @property
    def confirm_cost(self) -> float:
        """Cost of one rollout at ``dt_confirm`` in rollouts at ``dt_search``."""
        return self.dt_search / self.dt_confirm

    def knot_times(self) -> np.ndarray:
        """``(n_knots + 1,)`` segment boundaries [s]."""
        return np.arange(self.n_knots + 1) * self.segment

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["u0_range"] = list(self.u0_range)
        d["u1_range"] = list(self.u1_range)
        d["reward"] = self.reward.to_dict()
        return d

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> CeilingSettings:
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise ValueError(f"CeilingSettings: unknown field(s) {unknown}; allowed: {allowed}")
        v = dict(values)
        if "reward" in v and isinstance(v["reward"], Mapping):
            v["reward"] = RewardParams(**v["reward"])
        for name in ("u0_range", "u1_range"):
            if name in v:
                v[name] = tuple(v[name])
        return cls(**v)

    def replace(self, **changes: Any) -> CeilingSettings:
        return dataclasses.replace(self, **changes)


def actions_to_controls(actions: np.ndarray, settings: CeilingSettings) -> np.ndarray:
    """Controls ``(..., 2)`` [N m, m/s] of normalised actions ``(..., 2)``, clipped to [-1, 1]."""
    a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
    return ranges.actions_to_controls(a, settings.u0_range, settings.u1_range)


def controls_to_actions(u: np.ndarray, settings: CeilingSettings) -> np.ndarray:
    """Normalised actions of controls ``(..., 2)``, clipped to [-1, 1] (the ranges' limits)."""
    a = ranges.controls_to_actions(
        np.asarray(u, dtype=np.float64), settings.u0_range, settings.u1_range
    )
    return np.clip(a, -1.0, 1.0)


# --------------------------------------------------------------------------- rollouts


@dataclass(frozen=True, eq=False)
class ScheduleOutcome:
    """Outcome of ``B`` schedules.

    Attributes
    ----------
    t_fall : (B,) time the success criterion first failed [s], ``horizon`` if it never did:
        the fall time (COM at the ground, or a non-finite state), or with ``body_clear`` the
        earlier of that and the start of the segment in which the body first touched; under
        ``clear`` the first ``clear`` violation; under ``upright`` that, or for the rows clear
        on ``[0, T]`` the first violation of the upright bounds in ``[T - 1 s, T]``.
    fell : (B,) bool, the COM reached the ground (or the state became non-finite); under
        ``clear`` and ``upright``: ``clear`` was violated.
    touched : (B,) bool, the hip or the body COM reached the ground before the end.
    survived : (B,) bool, the COM (with ``body_clear``: also the body; under ``clear`` and
        ``upright``: ``clear``) held up to the end.
    success : (B,) bool, survived, and with ``recovered`` ended recovered; under ``upright``:
        and stayed within the upright bounds throughout the last second.
    violation : (B,) how far the end state is from recovered: the sum over body angle, body
        rate and COM speed of the excess over its limit divided by the limit (0: recovered;
        0 too without ``recovered``; NaN for rows that did not survive).  Under ``upright``:
        the mean over the last second (samples every ``UPRIGHT_WATCH_PERIOD``, or every
        ``record_every`` step) of the relative excess of ``|phi_w|`` and ``|x_com_dot|`` over
        their bounds, a graded measure for the search (success is decided by ``t_upright``).
    cause : (B,) int8 cause of the fall (:data:`hopper.integrate.CAUSE_NAMES`).
    shaped : (B,) shaped reward of paper §3 up to ``t_fall`` [s].
    min_body_height : (B,) lowest hip or body-COM height up to the end [m].
    final_state : (B, 12) state at the end (just past the fall, or at T).
    t_upright : (B,) first time [s] in ``[T - 1 s, T]`` outside the upright bounds (``inf``:
        none, a run that ended before, or a criterion other than ``upright``).
    trajectory : (B, S, 12) states every ``record_every`` steps (NaN after the end), or None.
    times : (S,) times of the recorded samples [s], or None.
    """

    t_fall: np.ndarray
    fell: np.ndarray
    touched: np.ndarray
    survived: np.ndarray
    success: np.ndarray
    violation: np.ndarray
    cause: np.ndarray
    shaped: np.ndarray
    min_body_height: np.ndarray
    final_state: np.ndarray
    t_upright: np.ndarray
    trajectory: np.ndarray | None = None
    times: np.ndarray | None = None


def rollout(
    x0: np.ndarray,
    schedule: np.ndarray,
    *,
    settings: CeilingSettings,
    dt: float,
    model: ModelParams | None = None,
    threads: int = 1,
    record_every: int = 0,
    controller: Controller | None = None,
    world: World | None = None,
) -> ScheduleOutcome:
    """Simulate zero-order-hold control schedules, one segment per ``simulate`` call.

    Under ``upright`` the schedule covers the first ``open_loop`` seconds and ``controller``
    runs from the handover state to T (one more ``simulate`` call, stopped at the first
    ``clear`` violation, watching the upright bounds over the last second); a state machine's
    mode and a sampled controller's hold restart at the handover.

    Parameters
    ----------
    x0 : (B, 12) initial states (one per schedule).
    schedule : (B, n_knots, 2) controls [N m, m/s] held over each segment.
    settings : the schedule's horizon, knots, criterion and reward.
    dt : RK4 step [s]; must divide the segment length.
    model : the plant (default: the ``tedrake`` preset).
    threads : threads of :func:`hopper.integrate.simulate` (bit-identical for any value).
    record_every : record every k-th step into ``trajectory`` (0: nothing).
    controller : the controller after the handover (required under ``upright``, else unused).
    world : terrain and pushes (model.md §11; default flat ground, no pushes); push times count
        from the start of the schedule.

    Returns
    -------
    :class:`ScheduleOutcome`.
    """
    model = model if model is not None else ModelParams()
    X = np.ascontiguousarray(np.asarray(x0, dtype=np.float64))
    U = np.asarray(schedule, dtype=np.float64)
    K = settings.n_knots
    if settings.upright:
        _check_controller(settings, controller)
    if X.ndim != 2 or X.shape[1] != N_STATE:
        raise ValueError(f"x0 has shape {X.shape}; expected (B, {N_STATE})")
    B = X.shape[0]
    if U.shape != (B, K, 2):
        raise ValueError(f"schedule has shape {U.shape}; expected ({B}, {K}, 2)")
    seg = settings.segment
    n_seg = horizon_steps(seg, dt)
    T = settings.horizon
    state = X.copy()
    alive = np.ones(B, dtype=np.bool_)
    t_fall = np.full(B, T)
    fell = np.zeros(B, dtype=np.bool_)
    touched = np.zeros(B, dtype=np.bool_)
    cause = np.full(B, CAUSE_NONE, dtype=np.int8)
    shaped = np.zeros(B)
    clear = np.full(B, np.inf)
    t_upright = np.full(B, np.inf)
    stop_on = "com" if settings.success_criterion == "com" else "clear"
    n_tail = horizon_steps(T - settings.open_loop, dt) if settings.upright else 0
    traj = times = None
    if record_every:
        per = n_seg // record_every
        if per * record_every != n_seg or n_tail % record_every:
            raise ValueError(
                f"record_every={record_every!r} must divide the {n_seg} steps of a segment"
                + (f" and the {n_tail} steps after the handover" if n_tail else "")
            )
        n_samples = K * per + 1 + n_tail // record_every
        traj = np.full((B, n_samples, N_STATE), np.nan)
        traj[:, 0] = X
        times = np.arange(n_samples) * (record_every * dt)
    for k in range(K):
        rows = np.flatnonzero(alive)
        if rows.size == 0:
            break
        res = simulate(
            state[rows], HeldControls(U[rows, k]), model=model,
            world=_world_from_step(world, k * n_seg, dt), dt=dt, horizon=seg,
            reward=settings.reward, weight_index=np.arange(rows.size), threads=threads,
            record_every=record_every, stop_on=stop_on,
        )  # fmt: skip
        state[rows] = res.final_state
        shaped[rows] += res.reward_shaped
        np.minimum(clear[rows], res.min_body_height, out=res.min_body_height)
        clear[rows] = res.min_body_height
        if traj is not None and res.trajectory is not None:
            traj[rows, 1 + k * per : 1 + (k + 1) * per] = res.trajectory[:, 1:]
        f = rows[res.fell]
        t_fall[f] = k * seg + res.t_fall[res.fell]
        fell[f] = True
        cause[f] = res.cause[res.fell]
        alive[f] = False
        hit = rows[~res.fell & ~(res.min_body_height > 0.0)]
        touched[hit] = True
        touched[f] |= ~(res.min_body_height[res.fell] > 0.0)
        if settings.body_clear:
            # The criterion failed in this segment: end the row (its time, to segment
            # resolution, only ranks candidates; success is exact).
            t_fall[hit] = k * seg
            alive[hit] = False
            t_fall[f] = np.where(touched[f], np.minimum(t_fall[f], k * seg), t_fall[f])
    survived = ~fell & ~touched if settings.body_clear else ~fell
    violation = np.full(B, np.nan)
    if settings.upright:
        assert controller is not None
        rows = np.flatnonzero(alive)
        if rows.size:
            _closed_loop_tail(
                rows, state, controller, settings, dt, n_tail, model, threads, record_every,
                traj, K * (n_seg // record_every) if record_every else 0,
                t_fall, fell, touched, cause, shaped, clear, t_upright, violation,
                world=_world_from_step(world, K * n_seg, dt),
            )  # fmt: skip
        survived = ~fell
    else:
        violation[survived] = _violation(state[survived], settings, model.to_array())
    success = survived & (violation == 0.0)
    if settings.upright:
        success = survived & np.isinf(t_upright)
    return ScheduleOutcome(
        t_fall=t_fall,
        fell=fell,
        touched=touched,
        survived=survived,
        success=success,
        violation=violation,
        cause=cause,
        shaped=shaped,
        min_body_height=clear,
        final_state=state,
        t_upright=t_upright,
        trajectory=traj,
        times=times,
    )


def _check_controller(settings: CeilingSettings, controller: Controller | None) -> None:
    """The controller after the handover of an ``upright`` schedule: one, whose sampling
    period (if any) divides the open-loop prefix."""
    if controller is None:
        raise ValueError("success_criterion 'upright' needs the controller that takes over")
    if controller.population_size != 1:
        raise ValueError("the controller after the handover must be one weight vector")
    period = float(getattr(controller, "control_period", 0.0))
    if period > 0.0:
        n = settings.open_loop / period
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ValueError(
                f"open_loop={settings.open_loop!r} s must be a whole number of the controller's "
                f"control periods ({period!r} s)"
            )


def _com_x_velocity(states: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Whole-robot COM horizontal speed [m/s] of states (..., 12) (model.md §1)."""
    M, m, r1, r2 = p[P_M], p[P_m], p[P_r1], p[P_r2]
    th, ph, r = states[..., THETA], states[..., PHI], states[..., R]
    mu = m * r1 + M * r
    return states[..., X_FT_DOT] + (
        M * states[..., R_DOT] * np.sin(th)
        + mu * states[..., THETA_DOT] * np.cos(th)
        + M * r2 * states[..., PHI_DOT] * np.cos(ph)
    ) / (m + M)


def _closed_loop_tail(
    rows: np.ndarray,
    state: np.ndarray,
    controller: Controller,
    settings: CeilingSettings,
    dt: float,
    n_tail: int,
    model: ModelParams,
    threads: int,
    record_every: int,
    traj: np.ndarray | None,
    offset: int,
    t_fall: np.ndarray,
    fell: np.ndarray,
    touched: np.ndarray,
    cause: np.ndarray,
    shaped: np.ndarray,
    clear: np.ndarray,
    t_upright: np.ndarray,
    violation: np.ndarray,
    world: World | None = None,
) -> None:
    """The controller from the handover states ``state[rows]`` to T (``upright``), in place.

    Times are shifted by ``open_loop``; ``traj[:, offset + 1:]`` receives the recorded states;
    ``world``'s push times count from the handover.
    """
    sp = SuccessParams()
    T0 = settings.open_loop
    tail = n_tail * dt
    watch = record_every or max(1, round(UPRIGHT_WATCH_PERIOD / dt))
    while n_tail % watch:
        watch -= 1
    res = simulate(
        state[rows], controller, model=model, world=world, dt=dt, horizon=tail,
        reward=settings.reward, threads=threads, record_every=watch, upright_horizons=(tail,),
        success=sp, stop_on="clear",
    )  # fmt: skip
    assert res.trajectory is not None and res.times is not None
    state[rows] = res.final_state
    shaped[rows] += res.reward_shaped
    clear[rows] = np.minimum(clear[rows], res.min_body_height)
    if traj is not None:
        traj[rows, offset + 1 :] = res.trajectory[:, 1:]
    f = rows[res.fell]
    t_fall[f] = T0 + res.t_fall[res.fell]
    fell[f] = True
    cause[f] = res.cause[res.fell]
    touched[rows] |= ~(res.min_body_height > 0.0)
    ok = ~res.fell
    up = rows[ok]
    t_up = T0 + res.t_upright[ok, 0]
    t_upright[up] = t_up
    t_fall[up] = np.minimum(t_up, settings.horizon)
    # The graded distance from upright over the last second, on the recorded samples.
    sel = res.times >= tail - sp.window - 1e-9
    X = res.trajectory[ok][:, sel]
    p = model.to_array()
    phi = np.abs(np.mod(X[..., PHI] + math.pi, 2.0 * math.pi) - math.pi)
    vx = np.abs(_com_x_velocity(X, p))
    excess = (
        np.maximum(phi - sp.max_body_angle, 0.0) / sp.max_body_angle
        + np.maximum(vx - sp.max_com_speed, 0.0) / sp.max_com_speed
    )
    violation[up] = excess.mean(axis=1) if excess.shape[1] else 0.0


def _violation(states: np.ndarray, s: CeilingSettings, p: np.ndarray) -> np.ndarray:
    """Distance of end states (k, 12) from *recovered* (see :class:`CeilingSettings`)."""
    out = np.zeros(states.shape[0])
    if not s.recovered:
        return out
    for i, x in enumerate(states):
        vx, _ = com_velocity(x, p)
        out[i] = (
            max(abs(wrap_angle(x[PHI])) - s.recovered_angle, 0.0) / s.recovered_angle
            + max(abs(x[PHI_DOT]) - s.recovered_rate, 0.0) / s.recovered_rate
            + max(abs(vx) - s.recovered_speed, 0.0) / s.recovered_speed
        )
    return out


def warm_start_actions(
    controller: Controller,
    x0: np.ndarray,
    *,
    settings: CeilingSettings,
    model: ModelParams | None = None,
    world: World | None = None,
) -> np.ndarray:
    """The controller's own controls along its closed-loop run, as a normalised schedule.

    Simulates ``controller`` from ``x0`` (12,) at ``dt_confirm`` over the schedule's span (the
    horizon; the open-loop prefix under ``upright``), evaluates the
    controls on the recorded states (every ~1 ms) with :func:`hopper.controllers.controls` (the
    compiled evaluation of the simulator; a state machine's mode is read off each state's
    phase), and averages them over each segment.  Segments after the fall get zeros (nothing
    to copy).  Returns ``(n_knots, 2)`` actions in ``[-1, 1]`` (controls beyond the ranges, e.g.
    the unlimited torque of Raibert's controller, are clipped).
    """
    model = model if model is not None else ModelParams()
    dt = settings.dt_confirm
    n_seg = horizon_steps(settings.segment, dt)
    rec = record_every_for(dt)
    while n_seg % rec:
        rec -= 1
    res = simulate(
        np.asarray(x0, dtype=np.float64), controller, model=model,
        world=_world_from_step(world, 0, dt), dt=dt, horizon=settings.span,
        reward=settings.reward, record_every=rec,
    )  # fmt: skip
    assert res.trajectory is not None and res.times is not None
    states = res.trajectory
    finite = np.all(np.isfinite(states), axis=1)
    c, _ = ranges.centre_half(settings.u0_range, settings.u1_range)
    u = np.tile(c, (states.shape[0], 1))
    if finite.any():
        u[finite] = controls(controller, states[finite], model.to_array())
    # Samples at the end of a segment belong to it (the hold applies on [t_k, t_k+1)); the
    # first sample, at t = 0, opens the first segment.
    seg_of = np.clip(np.ceil(res.times / settings.segment - 1e-9).astype(np.int64) - 1, 0, None)
    seg_of[0] = 0
    out = np.tile(c, (settings.n_knots, 1))
    for k in range(settings.n_knots):
        sel = (seg_of == k) & finite
        if sel.any():
            out[k] = u[sel].mean(axis=0)
    return controls_to_actions(out, settings)


# --------------------------------------------------------------------------- one start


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


def _check_states(states: np.ndarray) -> np.ndarray:
    X = np.ascontiguousarray(np.asarray(states, dtype=np.float64))
    if X.ndim == 1:
        X = X[None, :]
    if X.ndim != 2 or X.shape[1] != N_STATE or X.shape[0] == 0:
        raise ValueError(f"states has shape {np.shape(states)}; expected (n, {N_STATE}), n >= 1")
    if not np.all(np.isfinite(X)):
        raise ValueError("states must be finite")
    return X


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
    X = _check_states(states)
    s = settings if settings is not None else CeilingSettings()
    model = model if model is not None else ModelParams()
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng={rng!r} must be a numpy.random.Generator")
    if isinstance(concurrent, bool) or not isinstance(concurrent, int) or concurrent < 1:
        raise ValueError(f"concurrent={concurrent!r} must be a positive integer")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads={threads!r} must be 0 (all cores) or a positive integer")
    if s.upright:
        _check_controller(s, controller)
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
    X = _check_states(x0)
    if X.shape[0] != 1:
        raise ValueError(f"x0 has shape {np.shape(x0)}; expected one state (12,)")
    s = settings if settings is not None else CeilingSettings()
    model = model if model is not None else ModelParams()
    if s.upright:
        _check_controller(s, controller)
    warm = None
    if controller is not None and s.warm_start:
        warm = warm_start_actions(controller, X[0], settings=s, model=model, world=world)
    q = _Search(0, X[0], int(seed), s, warm, controller)
    while not q.done:
        _step([q], model=model, threads=threads, world=world)
    return q.result(model=model, threads=threads, world=world)


def replay(
    x0: np.ndarray,
    schedule: np.ndarray,
    *,
    settings: CeilingSettings,
    model: ModelParams | None = None,
    dt: float | None = None,
    controller: Controller | None = None,
    world: World | None = None,
) -> ScheduleOutcome:
    """One schedule ``(n_knots, 2)`` [N m, m/s] from ``x0`` (12,), recorded about every 1 ms.

    ``dt`` defaults to ``dt_confirm``; ``controller`` takes over after the open-loop prefix
    under ``upright``.  The outcome's arrays have a leading axis of 1; its
    ``trajectory[0]`` and ``times`` are ready for :func:`hopper.viz.strobe.plot_strobe`.
    """
    X = _check_states(x0)
    step = settings.dt_confirm if dt is None else float(dt)
    n_seg = horizon_steps(settings.segment, step)
    n_tail = horizon_steps(settings.horizon - settings.open_loop, step) if settings.upright else 0
    rec = record_every_for(step)
    while n_seg % rec or n_tail % rec:
        rec -= 1
    U = np.asarray(schedule, dtype=np.float64).reshape(1, settings.n_knots, 2)
    return rollout(
        X, U, settings=settings, dt=step, model=model, record_every=rec, controller=controller,
        world=world,
    )  # fmt: skip


# --------------------------------------------------------------------------- selection, summary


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
