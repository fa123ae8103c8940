"""Fixed-step RK4 over batches of trajectories, with fall detection and reward accumulation.

Each trajectory is integrated independently, from its start until it falls or reaches the
horizon (``spec/model.md`` §8-§9):

* the closed loop is an ODE: the controller is evaluated at every RK4 stage;
* after each step the actuator position is clipped to ``[a_min, a_max]`` and the state-machine
  mode (if any) is advanced on the step-end state;
* ``t_f`` is the first time the whole-robot COM height reaches ``y_com <= 0``, located within
  the step by linear interpolation of ``y_com``; the shaped reward integrand
  ``[1 - gamma (phi_w^2 + (y_com - d_height)^2 + (x_com_dot - d_hvel)^2)]^+`` is integrated by
  the trapezoidal rule on step ends, up to ``t_f`` (paper §3);
* a step whose result is not finite ends the trajectory as a fall at the end of that step with
  cause ``CAUSE_NONFINITE``; the last finite state is kept.  Nothing is shared between
  trajectories, so a diverging row never changes another row's numbers, and a batch gives the
  same bits as a loop of single simulations however it is split across threads or processes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit, njit_noalloc, prange, run_batch
from hopper.controllers import Controller
from hopper.controllers.kernel import (
    KIND_HELD,
    control,
    control_scratch_size,
    initial_mode,
    update_mode,
)
from hopper.dynamics import state_derivative
from hopper.observe import observe_state, watch_upright
from hopper.params import N_PARAMS, P_A_MAX, P_A_MIN, P_N_PUSHES, ModelParams
from hopper.sensing import check_packed_sensing, sampled_controls, sensing_history
from hopper.state import N_STATE
from hopper.world import World, pack, pack_rows

CAUSE_NONE = 0
CAUSE_COM_BELOW_GROUND = 1
CAUSE_NONFINITE = 2
#: The trajectory was stopped at the first violation of ``clear`` (``stop_on="clear"``).
CAUSE_BODY_BELOW_GROUND = 3
#: The adaptive integrator hit its cap on steps per trajectory (``AdaptiveSettings.max_steps``).
CAUSE_MAX_STEPS = 4
#: The adaptive integrator's error control asked for a step below ``AdaptiveSettings.min_step``.
CAUSE_MIN_STEP = 5
CAUSE_NAMES = (
    "none", "com_below_ground", "nonfinite", "body_below_ground", "max_steps", "min_step",
)  # fmt: skip

#: The success criteria of metric.md §2, weakest first.
CRITERIA = ("com", "clear", "upright")
#: What ends a trajectory early (``simulate(stop_on=...)``): the COM reaching the ground (the
#: paper's fall), or the first violation of ``clear``.
STOP_ON = ("com", "clear")


@dataclass(frozen=True)
class RewardParams:
    """Shaping of the paper's objective (§3)."""

    gamma: float = field(
        default=0.05, metadata={"unit": "1/(rad^2), 1/m^2, s^2/m^2", "source": "paper §3"}
    )
    d_height: float = field(default=2.0, metadata={"unit": "m", "source": "paper §3"})
    d_hvel: float = field(default=0.0, metadata={"unit": "m/s", "source": "paper §3"})

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ValueError(f"{f.name}={v!r} must be finite")
        if self.gamma < 0:
            raise ValueError(f"gamma={self.gamma!r} must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SuccessParams:
    """Thresholds of the ``upright`` success criterion (metric.md §2).

    ``upright`` at T asks, beyond ``clear`` on ``[0, T]``, that throughout the last
    ``window`` seconds the wrapped body angle and the whole-robot COM's horizontal speed stay
    within these bounds: the robot ends balanced, near upright, nearly in place.
    """

    window: float = field(default=1.0, metadata={"unit": "s", "source": "metric.md §2"})
    max_body_angle: float = field(default=0.5, metadata={"unit": "rad", "source": "metric.md §2"})
    max_com_speed: float = field(default=1.0, metadata={"unit": "m/s", "source": "metric.md §2"})

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{f.name}={v!r} must be a positive finite number")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Outcome of a batch of ``B`` simulations.

    Attributes
    ----------
    t_fall : (B,) fall time [s]; the horizon for trajectories that did not fall.
    fell : (B,) bool.
    cause : (B,) int8, one of ``CAUSE_*``.
    reward_plain : (B,) ``min(t_f, T)`` [s].
    reward_shaped : (B,) shaped reward of paper §3 [s].
    min_body_height : (B,) lowest hip or body-COM height over the run [m].
    t_clear : (B,) first time [s] the ``clear`` criterion is violated (the lowest of the COM,
        the hip and the body's far end at or below the ground, located within the step by
        linear interpolation), ``inf`` if never within the run.
    upright_horizons : (K,) the horizons T [s] whose ``upright`` windows were watched.
    t_upright : (B, K) first time [s] within ``[T_k - window, T_k]`` that the body angle or the
        COM speed left the ``upright`` bounds, ``inf`` if never (or not reached).
    final_state : (B, 12) state at the end (just past the fall, or the last finite state).
    final_mode : (B,) controller mode at the end.
    trajectory : (B, K, 12) states every ``record_every`` steps, NaN after the end, or None.
    times : (K,) times of the recorded samples [s], or None.
    dt, horizon : step and horizon [s] (``adaptive``: ``dt`` is the grid of the horizon, the
        windows and the recording, not a step).
    stop_on : what ended runs early (``"com"``: the COM's fall; ``"clear"``: the first
        ``clear`` violation, after which ``t_fall`` and ``fell`` describe that violation).
    integrator : ``"rk4"`` (fixed step ``dt``) or ``"adaptive"`` (:mod:`hopper.adaptive`).
    steps, evaluations : (B,) accepted steps and vector-field evaluations per trajectory
        (``adaptive`` only, else None).
    next_step : (B,) the step [s] the adaptive integrator would have tried next, to start a
        continuation of the run with (``initial_step``; ``adaptive`` only, else None).
    """

    t_fall: np.ndarray
    fell: np.ndarray
    cause: np.ndarray
    reward_plain: np.ndarray
    reward_shaped: np.ndarray
    min_body_height: np.ndarray
    final_state: np.ndarray
    final_mode: np.ndarray
    trajectory: np.ndarray | None
    times: np.ndarray | None
    dt: float
    horizon: float
    t_clear: np.ndarray
    upright_horizons: np.ndarray
    t_upright: np.ndarray
    stop_on: str = "com"
    integrator: str = "rk4"
    steps: np.ndarray | None = None
    evaluations: np.ndarray | None = None
    next_step: np.ndarray | None = None

    def failure_time(self, criterion: str, horizon: float | None = None) -> np.ndarray:
        """First violation [s] of ``criterion`` on ``[0, horizon]`` per trajectory (``inf``: none).

        ``horizon`` (default: the simulated one) must be one of ``upright_horizons`` for
        ``upright``.
        """
        T = self.horizon if horizon is None else float(horizon)
        if criterion == "com":
            if self.stop_on != "com":
                raise ValueError(
                    f"criterion 'com' is not known for a run stopped on {self.stop_on!r}"
                )
            return np.where(self.fell, self.t_fall, np.inf)
        if criterion == "clear":
            return np.minimum(self.t_clear, np.where(self.fell, self.t_fall, np.inf))
        if criterion == "upright":
            hs = np.atleast_1d(self.upright_horizons)
            k = np.flatnonzero(np.isclose(hs, T, rtol=1e-12, atol=1e-12))
            if k.size == 0:
                raise ValueError(
                    f"horizon={T!r} s: the upright window was watched only at {hs.tolist()} s"
                )
            clear = self.failure_time("clear")
            return np.where(clear <= T, clear, self.t_upright[..., int(k[0])])
        raise ValueError(f"criterion={criterion!r}; allowed: {', '.join(CRITERIA)}")

    def success(self, criterion: str = "com", horizon: float | None = None) -> np.ndarray:
        """Whether each trajectory meets ``criterion`` on ``[0, horizon]`` (bool, shape (B,))."""
        T = self.horizon if horizon is None else float(horizon)
        t = self.failure_time(criterion, T)
        return ~(t <= T * (1 + 1e-12))


@njit_noalloc
def _closed_loop(
    x: np.ndarray,
    mode: int,
    kind: int,
    gains: np.ndarray,
    w: np.ndarray,
    netspec: np.ndarray,
    n_hidden: int,
    p: np.ndarray,
    out: np.ndarray,
    scratch: np.ndarray,
) -> None:
    u0, u1 = control(kind, x, mode, gains, w, netspec, n_hidden, p, scratch)
    state_derivative(x, u0, u1, p, out)


@njit(cache=True)
def _simulate_one(
    x0: np.ndarray,
    kind: int,
    gains: np.ndarray,
    w: np.ndarray,
    netspec: np.ndarray,
    n_hidden: int,
    hold_steps: int,
    p: np.ndarray,
    dt: float,
    n_steps: int,
    reward: np.ndarray,
    watch: np.ndarray,
    win_lo: np.ndarray,
    win_hi: np.ndarray,
    stop_clear: bool,
    record_every: int,
    traj: np.ndarray,
    x_out: np.ndarray,
    t_upright: np.ndarray,
):  # type: ignore[no-untyped-def]
    """Integrate one trajectory.

    Returns ``(t_fall, cause, shaped, min_body, mode, fell, t_clear)``.  ``reward`` is
    ``(gamma, d_height, d_hvel)``; ``watch`` is ``(max_body_angle, max_com_speed)`` of the
    upright windows, which hold the step-end indices ``win_lo[k] <= i <= win_hi[k]``;
    ``stop_clear`` ends the run at the first ``clear`` violation instead of the COM's fall.
    ``traj`` (K, 12) receives every ``record_every``-th state (K = 0 records nothing);
    ``x_out`` (12,) the final state; ``t_upright`` (W,) the first violation in each window.
    """
    n = N_STATE
    x = x0.copy()
    xs = np.empty(n)
    xn = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    scratch = np.empty(control_scratch_size(kind, netspec))
    a_min = p[P_A_MIN]
    a_max = p[P_A_MAX]
    gamma = reward[0]
    d_height = reward[1]
    d_hvel = reward[2]
    max_phi = watch[0]
    max_vx = watch[1]
    half = 0.5 * dt
    sixth = dt / 6.0
    n_rec = traj.shape[0]
    t_upright[:] = math.inf
    # Pushes (model.md §11): (time, dv) pairs after the plant, applied at the first step
    # boundary at or after their time.
    n_push = int(p[P_N_PUSHES])
    i_push = 0
    push_step = _push_step(p, 0, dt) if n_push > 0 else n_steps + 1

    mode = initial_mode(kind, x, p)
    y_prev, g_prev, clear_min, c_prev, phi_w, vx = observe_state(x, p, gamma, d_height, d_hvel)
    watch_upright(0, 0.0, phi_w, vx, win_lo, win_hi, max_phi, max_vx, t_upright)
    t_clear = math.inf
    if c_prev <= 0.0:
        t_clear = 0.0
    if n_rec > 0:
        traj[0, :] = x
    if y_prev <= 0.0 or (stop_clear and t_clear == 0.0):
        x_out[:] = x
        c0 = CAUSE_COM_BELOW_GROUND if y_prev <= 0.0 else CAUSE_BODY_BELOW_GROUND
        return 0.0, c0, 0.0, clear_min, mode, True, t_clear

    shaped = 0.0
    t_fall = n_steps * dt
    cause = CAUSE_NONE
    fell = False
    # Sample-and-hold (hold_steps > 0): the controller is evaluated at the start of every
    # hold_steps-th step and its controls are held through the stages in between, as a
    # digital controller (or a Gymnasium environment's control step) applies them.
    held = np.zeros(2)
    # Observation noise and delay (hopper.sensing) act at the samples only.
    hist = sensing_history(p, hold_steps * dt)
    stage_kind = KIND_HELD if hold_steps > 0 else kind
    stage_w = held if hold_steps > 0 else w
    for i in range(n_steps):
        if push_step <= i:
            while i_push < n_push and push_step <= i:
                x[5] += p[N_PARAMS + 2 * i_push + 1]
                i_push += 1
                push_step = _push_step(p, i_push, dt) if i_push < n_push else n_steps + 1
            y_prev, g_prev, _, c_prev, phi_w, vx = observe_state(x, p, gamma, d_height, d_hvel)
        if hold_steps > 0 and i % hold_steps == 0:
            u0h, u1h = sampled_controls(
                kind, x, mode, gains, w, netspec, n_hidden, p, x0, i // hold_steps, hist, scratch
            )
            held[0] = u0h
            held[1] = u1h
        _closed_loop(x, mode, stage_kind, gains, stage_w, netspec, n_hidden, p, k1, scratch)
        for j in range(n):
            xs[j] = x[j] + half * k1[j]
        _closed_loop(xs, mode, stage_kind, gains, stage_w, netspec, n_hidden, p, k2, scratch)
        for j in range(n):
            xs[j] = x[j] + half * k2[j]
        _closed_loop(xs, mode, stage_kind, gains, stage_w, netspec, n_hidden, p, k3, scratch)
        for j in range(n):
            xs[j] = x[j] + dt * k3[j]
        _closed_loop(xs, mode, stage_kind, gains, stage_w, netspec, n_hidden, p, k4, scratch)
        finite = True
        for j in range(n):
            v = x[j] + sixth * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            if not math.isfinite(v):
                finite = False
            xn[j] = v
        if not finite:
            t_fall = (i + 1) * dt
            cause = CAUSE_NONFINITE
            fell = True
            t_clear = min(t_clear, t_fall)
            break
        # The actuator cannot leave its stroke (model.md §1).
        xn[10] = min(max(xn[10], a_min), a_max)
        y_new, g_new, clear, c_new, phi_w, vx = observe_state(xn, p, gamma, d_height, d_hvel)
        if not (math.isfinite(y_new) and math.isfinite(g_new) and math.isfinite(c_new)):
            t_fall = (i + 1) * dt
            cause = CAUSE_NONFINITE
            fell = True
            t_clear = min(t_clear, t_fall)
            break
        if c_new <= 0.0 and t_clear == math.inf:
            # The clear height crosses zero within the step: locate it as t_f (model.md §8).
            t_clear = (i + c_prev / (c_prev - c_new)) * dt
        if stop_clear and t_clear < math.inf:
            frac = t_clear / dt - i
            g_stop = g_prev + frac * (g_new - g_prev)
            shaped += 0.5 * (g_prev + g_stop) * frac * dt
            t_fall = t_clear
            cause = CAUSE_BODY_BELOW_GROUND
            fell = True
            clear_min = min(clear_min, clear)
            for j in range(n):
                x[j] = xn[j]
            break
        if y_new <= 0.0:
            # Linear interpolation of y_com within the step locates t_f (model.md §8).
            frac = y_prev / (y_prev - y_new)
            g_fall = g_prev + frac * (g_new - g_prev)
            shaped += 0.5 * (g_prev + g_fall) * frac * dt
            t_fall = (i + frac) * dt
            cause = CAUSE_COM_BELOW_GROUND
            fell = True
            clear_min = min(clear_min, clear)
            for j in range(n):
                x[j] = xn[j]
            break
        watch_upright(i + 1, (i + 1) * dt, phi_w, vx, win_lo, win_hi, max_phi, max_vx, t_upright)
        shaped += 0.5 * (g_prev + g_new) * dt
        clear_min = min(clear_min, clear)
        for j in range(n):
            x[j] = xn[j]
        y_prev = y_new
        g_prev = g_new
        c_prev = c_new
        mode = update_mode(kind, mode, x, p)
        if n_rec > 0 and (i + 1) % record_every == 0:
            traj[(i + 1) // record_every, :] = x
    x_out[:] = x
    return t_fall, cause, shaped, clear_min, mode, fell, t_clear


@njit_noalloc
def _push_step(p, k, dt):  # type: ignore[no-untyped-def]
    """The step index at whose start push ``k`` acts: the first boundary at or after its time."""
    return int(math.ceil(p[N_PARAMS + 2 * k] / dt - 1e-9))


@njit(cache=True)
def _run_row(b, inputs, outputs):  # type: ignore[no-untyped-def]
    """Simulate row ``b`` of a batch: ``inputs`` and ``outputs`` as packed by :func:`simulate`."""
    (X0, kind, gains, W, widx, netspec, n_hidden, hold_steps, P, pidx, dt, n_steps, reward,
     watch, win_lo, win_hi, stop_clear, record_every) = inputs  # fmt: skip
    traj, t_fall, cause, shaped, clear, x_final, mode_final, fell, t_clear, t_upright = outputs
    t, c, s, cl, md, f, tc = _simulate_one(
        X0[b], kind, gains, W[widx[b]], netspec, n_hidden, hold_steps, P[pidx[b]], dt, n_steps,
        reward,
        watch, win_lo, win_hi, stop_clear, record_every, traj[b], x_final[b], t_upright[b],
    )  # fmt: skip
    t_fall[b] = t
    cause[b] = c
    shaped[b] = s
    clear[b] = cl
    mode_final[b] = md
    fell[b] = f
    t_clear[b] = tc


@njit(cache=True)
def _simulate_serial(inputs, outputs):  # type: ignore[no-untyped-def]
    for b in range(inputs[0].shape[0]):
        _run_row(b, inputs, outputs)


@njit(cache=True, parallel=True)
def _simulate_threaded(inputs, outputs):  # type: ignore[no-untyped-def]
    for b in prange(inputs[0].shape[0]):
        _run_row(b, inputs, outputs)


#: Spacing of recorded trajectory samples for pictures and replays [s]: one per millisecond of
#: simulated time, fine enough for strobes and animations at any step.
RECORD_PERIOD = 1e-3


def record_every_for(dt: float, period: float = RECORD_PERIOD) -> int:
    """Steps of ``dt`` [s] between recorded samples, about one per ``period`` [s] (at least 1)."""
    return max(1, round(period / dt))


def integrator_keywords(integrator: str, rtol: float, atol: float) -> dict[str, Any]:
    """The keywords of :func:`simulate` (and of ``evaluate_controller``) for a configuration's
    integrator: none under ``"rk4"``, the default, else ``integrator``, ``rtol`` and ``atol``."""
    if integrator == "rk4":
        return {}
    return {"integrator": integrator, "rtol": rtol, "atol": atol}


def horizon_steps(horizon: float, dt: float) -> int:
    """Number of steps of size ``dt`` in ``horizon``; the horizon must be a multiple of dt."""
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} must be a positive finite number of seconds")
    if not (math.isfinite(horizon) and horizon >= 0):
        raise ValueError(f"horizon={horizon!r} must be a non-negative finite number of seconds")
    n = int(round(horizon / dt))
    if abs(n * dt - horizon) > 1e-9 * max(1.0, horizon):
        raise ValueError(f"horizon={horizon!r} must be a whole number of steps of dt={dt!r}")
    return n


def simulate(
    x0: np.ndarray,
    controller: Controller,
    *,
    model: ModelParams | Sequence[ModelParams] | None = None,
    world: World | None = None,
    packed: np.ndarray | None = None,
    plant_index: np.ndarray | None = None,
    dt: float = 1e-4,
    horizon: float = 5.0,
    reward: RewardParams | None = None,
    record_every: int = 0,
    weight_index: np.ndarray | None = None,
    threads: int = 1,
    upright_horizons: Sequence[float] | None = None,
    success: SuccessParams | None = None,
    stop_on: str = "com",
    integrator: str = "rk4",
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float | None = None,
    adaptive: Any = None,
    initial_step: np.ndarray | None = None,
) -> SimulationResult:
    """Simulate a batch of starts under one controller (or one population of networks).

    Parameters
    ----------
    x0 : (B, 12) or (12,) initial states.
    controller : a :class:`hopper.controllers.Controller`.  If its ``control_period`` [s] is
        positive (a sampled-data controller, e.g. :class:`hopper.controllers.MlpController`),
        its controls are computed every ``control_period`` and held in between; the period must
        be a whole number of steps of ``dt``.
    model : plant parameters (default: the ``tedrake`` preset), or a sequence of plants with
        ``plant_index`` choosing each trajectory's (model.md §11 plant changes).
    world : terrain, pushes, observation noise and delay (:class:`hopper.world.World`; default
        flat ground, no pushes, exact and immediate sensing).  Noise and delay need a sampled
        controller (``ValueError`` otherwise) and act at its samples (:mod:`hopper.sensing`).
    packed : instead of ``model`` and ``world``, their packed vectors, ``(K,)`` or ``(n, K)``
        (:func:`hopper.world.pack`, :func:`hopper.world.pack_rows`), for callers that step the
        same worlds many times.
    plant_index : (B,) row of ``model`` (or ``packed``) each trajectory sees, default 0.
    dt : RK4 step [s]; ``horizon`` : T [s], a whole number of steps.
    reward : shaping of the reward (paper §3).
    record_every : record every k-th state into ``trajectory`` (0: record nothing).
    weight_index : (B,) population row of each trajectory (network controllers), default 0.
    threads : 1 runs serially; ``n > 1`` runs the same kernel on ``n`` threads (numba prange);
        0 uses every core.  Results are bit-identical either way.
    upright_horizons : the horizons T [s] whose ``upright`` windows ``[T - window, T]`` are
        watched (default: ``horizon`` alone); each a whole number of steps, at most ``horizon``.
    success : thresholds of the ``upright`` criterion (metric.md §2).
    stop_on : ``"com"`` ends a run when the COM reaches the ground (the paper's fall);
        ``"clear"`` ends it at the first violation of ``clear`` (cause
        ``CAUSE_BODY_BELOW_GROUND``), for learning and measuring under the stricter criteria.
    integrator : ``"rk4"`` (default): fixed-step RK4 at ``dt``; ``"adaptive"``: the
        event-locating Dormand-Prince 5(4) of :mod:`hopper.adaptive`, error-controlled to
        ``rtol`` / ``atol`` with steps at most ``max_step`` [s] (defaults and the other
        settings in ``adaptive``, a :class:`hopper.adaptive.AdaptiveSettings`).  Under
        ``adaptive``, ``dt`` is only the grid of the horizon, the windows and the recording
        (``record_every`` samples the dense output every ``record_every * dt`` seconds), and a
        sampled controller's period is used as is.
    initial_step : (B,) adaptive only: the first step [s] to try per trajectory (0: 1e-4 s), e.g.
        ``next_step`` of the run this one continues; it changes the steps taken, not the
        accuracy asked for.

    Returns
    -------
    :class:`SimulationResult`.
    """
    reward = reward if reward is not None else RewardParams()
    success = success if success is not None else SuccessParams()
    if stop_on not in STOP_ON:
        raise ValueError(f"stop_on={stop_on!r}; allowed: {', '.join(STOP_ON)}")
    X0 = np.asarray(x0, dtype=np.float64)
    single = X0.ndim == 1
    X0 = np.ascontiguousarray(np.atleast_2d(X0))
    if X0.ndim != 2 or X0.shape[1] != N_STATE:
        raise ValueError(f"x0 has shape {np.shape(x0)}; expected (B, {N_STATE}) or ({N_STATE},)")
    n_steps = horizon_steps(horizon, dt)
    if not (isinstance(record_every, int | np.integer) and record_every >= 0):
        raise ValueError(f"record_every={record_every!r} must be a non-negative integer")
    period = float(getattr(controller, "control_period", 0.0))
    if period > 0.0:
        try:
            hold_steps = horizon_steps(period, dt)
        except ValueError:
            raise ValueError(
                f"the controller's control_period={period!r} s must be a whole number of steps "
                f"of dt={dt!r}"
            ) from None
        if hold_steps < 1:
            raise ValueError(f"control_period={period!r} s is shorter than dt={dt!r}")
    else:
        hold_steps = 0
    B = X0.shape[0]
    P, pidx = _packed_plants(model, world, packed, plant_index, B)
    check_packed_sensing(P, period)
    W = controller.weights_array()
    widx = _row_index("weight_index", weight_index, B, W.shape[0], "population size")
    hs = (float(horizon),) if upright_horizons is None else tuple(map(float, upright_horizons))
    win_hi = np.array([horizon_steps(T, dt) for T in hs], dtype=np.int64)
    if win_hi.size and win_hi.max() > n_steps:
        raise ValueError(f"upright_horizons={list(hs)!r} must not exceed horizon={horizon!r}")
    # The window [T - w, T] holds the step ends i dt with i >= (T - w) / dt.
    win_lo = np.array(
        [max(0, math.ceil((T - success.window) / dt - 1e-9)) for T in hs], dtype=np.int64
    )
    n_rec = n_steps // record_every + 1 if record_every else 0
    if integrator not in ("rk4", "adaptive"):
        raise ValueError(f"integrator={integrator!r}; allowed: rk4, adaptive")
    if integrator == "adaptive":
        return _simulate_adaptive(
            X0, controller, W, widx, P, pidx, reward, success, hs, stop_on, float(dt), n_steps,
            int(record_every), n_rec, threads, period, single,
            _adaptive_settings(adaptive, rtol, atol, max_step), initial_step,
        )  # fmt: skip
    if any(v is not None for v in (rtol, atol, max_step, adaptive, initial_step)):
        raise ValueError(
            "rtol, atol, max_step, adaptive and initial_step apply to integrator='adaptive' only"
        )
    traj = np.full((B, n_rec, N_STATE), np.nan)
    t_fall = np.empty(B)
    cause = np.empty(B, dtype=np.int8)
    shaped = np.empty(B)
    clear = np.empty(B)
    x_final = np.empty((B, N_STATE))
    mode_final = np.empty(B, dtype=np.int64)
    fell = np.empty(B, dtype=np.bool_)
    t_clear = np.empty(B)
    t_upright = np.empty((B, len(hs)))
    inputs = (
        X0,
        controller.kind,
        controller.gains_array(),
        W,
        widx,
        controller.netspec_array(),
        controller.n_hidden,
        hold_steps,
        P,
        pidx,
        float(dt),
        n_steps,
        np.array([reward.gamma, reward.d_height, reward.d_hvel]),
        np.array([success.max_body_angle, success.max_com_speed]),
        win_lo,
        win_hi,
        stop_on == "clear",
        int(record_every) if record_every else 1,
    )
    outputs = (traj, t_fall, cause, shaped, clear, x_final, mode_final, fell, t_clear, t_upright)
    run_batch(_simulate_serial, _simulate_threaded, inputs, outputs, threads=threads)
    horizon_f = n_steps * dt
    result = SimulationResult(
        t_fall=t_fall,
        fell=fell,
        cause=cause,
        reward_plain=np.minimum(t_fall, horizon_f),
        reward_shaped=shaped,
        min_body_height=clear,
        final_state=x_final,
        final_mode=mode_final,
        trajectory=traj if n_rec else None,
        times=np.arange(n_rec) * (record_every * dt) if n_rec else None,
        dt=float(dt),
        horizon=horizon_f,
        t_clear=t_clear,
        upright_horizons=np.asarray(hs, dtype=np.float64),
        t_upright=t_upright,
        stop_on=stop_on,
    )
    if single:
        return _squeeze(result)
    return result


def _packed_plants(
    model: ModelParams | Sequence[ModelParams] | None,
    world: World | None,
    packed: np.ndarray | None,
    plant_index: np.ndarray | None,
    B: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``(P (n, K), pidx (B,))``: the packed plants and worlds and each trajectory's row."""
    if packed is not None:
        if model is not None or world is not None:
            raise ValueError("give either packed or model/world, not both")
        P = np.asarray(packed, dtype=np.float64)
        if P.ndim == 1:
            P = P[None, :]
        if P.ndim != 2 or P.shape[1] < N_PARAMS:
            raise ValueError(f"packed has shape {np.shape(packed)}; expected (K,) or (n, K), K >= "
                             f"{N_PARAMS}")  # fmt: skip
    else:
        if world is not None and not isinstance(world, World):
            raise TypeError("world must be a hopper.world.World")
        if model is None:
            models: Sequence[ModelParams] = (ModelParams(),)
        elif isinstance(model, ModelParams):
            models = (model,)
        else:
            models = tuple(model)
            if not models or not all(isinstance(m, ModelParams) for m in models):
                raise TypeError("model must be a ModelParams or a non-empty sequence of them")
        rows = [pack(m, world) for m in models]
        P = rows[0][None, :] if len(rows) == 1 else pack_rows(rows)
    P = np.ascontiguousarray(P)
    return P, _row_index("plant_index", plant_index, B, P.shape[0], "number of plants")


def _row_index(name: str, index: np.ndarray | None, B: int, n: int, what: str) -> np.ndarray:
    """(B,) int64 rows into a table of ``n`` (default all 0), checked."""
    if index is None:
        return np.zeros(B, dtype=np.int64)
    idx = np.ascontiguousarray(np.asarray(index, dtype=np.int64))
    if idx.shape != (B,):
        raise ValueError(f"{name} has shape {idx.shape}; expected ({B},)")
    if B and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"{name} must lie in [0, {n}) ({what})")
    return idx


def _adaptive_settings(
    settings: Any, rtol: float | None, atol: float | None, max_step: float | None
) -> Any:
    from hopper.adaptive import AdaptiveSettings

    base = settings if settings is not None else AdaptiveSettings()
    changes = {
        k: float(v)
        for k, v in (("rtol", rtol), ("atol", atol), ("max_step", max_step))
        if v is not None
    }
    return dataclasses.replace(base, **changes) if changes else base


def _simulate_adaptive(
    X0: np.ndarray,
    controller: Controller,
    W: np.ndarray,
    widx: np.ndarray,
    P: np.ndarray,
    pidx: np.ndarray,
    reward: RewardParams,
    success: SuccessParams,
    hs: tuple[float, ...],
    stop_on: str,
    dt: float,
    n_steps: int,
    record_every: int,
    n_rec: int,
    threads: int,
    period: float,
    single: bool,
    settings: Any,
    initial_step: np.ndarray | None,
) -> SimulationResult:
    """The ``integrator="adaptive"`` branch of :func:`simulate` (same outputs)."""
    from hopper.adaptive import run_adaptive

    horizon_f = n_steps * dt
    out = run_adaptive(
        X0, controller, W, widx, P, pidx, period=period, horizon=horizon_f,
        reward=np.array([reward.gamma, reward.d_height, reward.d_hvel]),
        watch=np.array([success.max_body_angle, success.max_com_speed]),
        windows=[horizon_steps(T, dt) * dt for T in hs], window=success.window,
        stop_clear=stop_on == "clear", record_dt=record_every * dt, n_rec=n_rec,
        threads=threads, settings=settings, initial_step=initial_step,
    )  # fmt: skip
    t_fall = out["t_fall"]
    result = SimulationResult(
        t_fall=t_fall,
        fell=out["fell"],
        cause=out["cause"],
        reward_plain=np.minimum(t_fall, horizon_f),
        reward_shaped=out["shaped"],
        min_body_height=out["clear"],
        final_state=out["final_state"],
        final_mode=out["final_mode"],
        trajectory=out["trajectory"] if n_rec else None,
        times=np.arange(n_rec) * (record_every * dt) if n_rec else None,
        dt=float(dt),
        horizon=horizon_f,
        t_clear=out["t_clear"],
        upright_horizons=np.asarray(hs, dtype=np.float64),
        t_upright=out["t_upright"],
        stop_on=stop_on,
        integrator="adaptive",
        steps=out["steps"],
        evaluations=out["evaluations"],
        next_step=out["next_step"],
    )
    return _squeeze(result) if single else result


def _squeeze(res: SimulationResult) -> SimulationResult:
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        if isinstance(v, np.ndarray) and f.name not in ("times", "upright_horizons"):
            changes[f.name] = v[0]
    return dataclasses.replace(res, **changes)
