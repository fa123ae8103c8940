"""Rollouts of open-loop hold schedules for the ceiling study (:mod:`hopper.analysis.ceiling`).

:func:`rollout` simulates ``B`` zero-order-hold schedules (each segment one call of
:func:`hopper.integrate.simulate` with :class:`hopper.controllers.HeldControls`; under
``upright`` the controller takes over after the open-loop prefix) and reports their outcomes
under the settings' criterion (:class:`ScheduleOutcome`); :func:`replay` records one schedule;
:func:`warm_start_actions` turns a controller's own closed-loop run into a schedule.  The
schedule and the criteria are described in :mod:`hopper.analysis.ceiling_settings`.

Data only: nothing here prints or writes files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper.analysis.ceiling_settings import CeilingSettings, controls_to_actions
from hopper.controllers import Controller, controls, ranges
from hopper.hold import hold_step
from hopper.integrate import CAUSE_NONE, SuccessParams, horizon_steps, record_every_for, simulate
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
    com_velocity,
    wrap_angle,
)
from hopper.world import Push, World

__all__ = [
    "UPRIGHT_WATCH_PERIOD",
    "ScheduleOutcome",
    "check_states",
    "replay",
    "rollout",
    "warm_start_actions",
]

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
    if world.sensing and steps > 0:
        # The noise is keyed to the start of a run and its samples counted from it.
        raise ValueError("observation noise and delay apply from a run's start only; the "
                         "ceiling's rollouts restart runs from later states")  # fmt: skip
    if steps == 0 or not world.pushes:
        return world
    pushes = []
    for q in world.pushes:
        k = math.ceil(q.time / dt - 1e-9)  # as hopper.integrate._push_step
        if k >= steps:
            pushes.append(Push(time=(k - steps) * dt, dv=q.dv))
    shifted = World(terrain=world.terrain, pushes=tuple(pushes))
    return None if shifted.nominal else shifted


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
    settings : the schedule's horizon, knots, criterion, reward and integrator.
    dt : RK4 step [s] (adaptive: the grid of the segments); must divide the segment length.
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
        check_controller(settings, controller)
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
        res = hold_step(
            state[rows], U[rows, k], period=seg, dt=dt, threads=threads, model=model,
            world=_world_from_step(world, k * n_seg, dt), reward=settings.reward,
            record_every=record_every, stop_on=stop_on, **settings.simulate_options,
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


def check_controller(settings: CeilingSettings, controller: Controller | None) -> None:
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
        success=sp, stop_on="clear", **settings.simulate_options,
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
        reward=settings.reward, record_every=rec, **settings.simulate_options,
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


def check_states(states: np.ndarray) -> np.ndarray:
    X = np.ascontiguousarray(np.asarray(states, dtype=np.float64))
    if X.ndim == 1:
        X = X[None, :]
    if X.ndim != 2 or X.shape[1] != N_STATE or X.shape[0] == 0:
        raise ValueError(f"states has shape {np.shape(states)}; expected (n, {N_STATE}), n >= 1")
    if not np.all(np.isfinite(X)):
        raise ValueError("states must be finite")
    return X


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
    X = check_states(x0)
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
