"""The hopper as a Gymnasium environment, stepping the project's own compiled simulator.

One control step holds the action constant (zero-order hold) and integrates the plant with the
same RK4 kernel that every other part of the project uses (:func:`hopper.integrate.simulate`
with :class:`hopper.controllers.HeldControls`); there is no second copy of the physics.

* Observation: the paper's 9 network inputs (§4, ``spec/model.md`` §6), *unscaled*, in SI
  units, with the two angles wrapped to ``[-pi, pi)``::

      index  name       unit   Box bounds
      0      y_ft       m      (-inf, inf)
      1      theta      rad    [-pi, pi]
      2      phi        rad    [-pi, pi]
      3      r          m      (-inf, inf)
      4      x_ft_dot   m/s    (-inf, inf)
      5      y_ft_dot   m/s    (-inf, inf)
      6      theta_dot  rad/s  (-inf, inf)
      7      phi_dot    rad/s  (-inf, inf)
      8      r_dot      m/s    (-inf, inf)

  The lengths and rates are left unbounded: nothing in the plant bounds them before a fall
  (the foot sinks into the compliant ground, the leg is a spring), and a finite bound that a
  state can cross would make the observation leave its space.  ``dtype`` is float64, the
  simulator's own precision.
* Action: ``Box([-1, -1], [1, 1], float32)``, mapped linearly onto the actuator ranges of
  model.md §6 (defaults of :class:`hopper.controllers.NetworkSpec`): ``u0 = c0 + h0 a0`` hip
  torque in ``[-300, 300]`` N m and ``u1 = c1 + h1 a1`` leg-actuator velocity in
  ``[-0.5, 0.5]`` m/s, with ``c`` the centre and ``h`` the half-width of each range.  Actions
  outside the box are clipped to it.  With the default, symmetric ranges ``a = 0`` is
  ``u = 0``; in general :meth:`HopperEnvConfig.action_from_controls` gives the action of a
  control.
* Reward: the shaped integrand of paper §3 (model.md §8) integrated over the control step by
  the simulator, exactly as the objective integrates it (trapezoidal rule on the sub-steps,
  stopping at the fall).  The rewards of an episode therefore sum to the simulator's
  ``reward_shaped`` for the same controls (up to the order of the additions).
* Termination: a fall (whole-robot COM at or below the ground, or a non-finite state), or with
  ``terminate_on="clear"`` the first contact of the hip or the body's far end with the ground
  (metric.md §2 ``clear``); truncation: the horizon (5 s by default) reached without either.
  With ``upright_bonus > 0`` every control step that stays inside the ``upright`` bounds
  (|wrap(phi)| <= 0.5 rad, |x_dot_com| <= 1 m/s throughout the step) earns that much more reward
  per second; ``info["upright"]`` at the end of an episode says whether it met the ``upright``
  criterion (clear throughout, and upright through its last second).
* Starts: the paper's drop distribution (§5.3, :func:`hopper.initial_conditions.sample_angles`)
  drawn with the environment's ``np_random``; ``reset(options={"body_angle": phi,
  "hip_angle": alpha})`` pins a start (for maps and for the frozen evaluation set), and
  ``reset(options={"state": x0})`` starts from any full (12,) state.

The environment samples the policy every ``control_dt`` (default 1 ms, ten RK4 sub-steps of
``sim_dt = 1e-4`` s), whereas the paper's network is evaluated at every integrator stage; a
policy learned here is a sampled-data controller.

A ``world`` with observation noise or a delay (:class:`hopper.world.SensorNoise`,
``World.delay``, a whole number ``d`` of control steps) changes what the policy sees, as the
kernels do for a sampled controller (:mod:`hopper.sensing`): the observation after ``k``
control steps is that of the state at step ``max(k - d, 0)`` plus the noise of that sample,
drawn from the seed, the episode's start and the sample index, so a policy stepped here sees
the noise it sees as an :class:`hopper.controllers.MlpController` in the simulator.  The
plant, the reward and ``state`` are not affected.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hopper.adaptive import DEFAULT_INTEGRATOR, INTEGRATORS, AdaptiveSettings
from hopper.controllers import NetworkSpec
from hopper.controllers.network import INPUT_NAMES, INPUT_STATE_INDEX
from hopper.controllers.ranges import centre_half
from hopper.gym.randomize import EpisodeWorld, Randomization
from hopper.hold import hold_step
from hopper.initial_conditions import HIP_ANGLE_RANGE, drop_states, sample_angles
from hopper.integrate import (
    CAUSE_NAMES,
    CAUSE_NONE,
    STOP_ON,
    RewardParams,
    SuccessParams,
    horizon_steps,
)
from hopper.params import N_PARAMS, ModelParams
from hopper.params import preset as preset_params
from hopper.sensing import noisy_states
from hopper.state import N_STATE, wrap_angles
from hopper.world import FLAT, N_CELLS, World, pack

__all__ = [
    "OBSERVATION_HIGH",
    "OBSERVATION_LOW",
    "OBSERVATION_NAMES",
    "HopperBatch",
    "HopperEnvConfig",
    "RaibertHopperEnv",
    "observe",
    "start_from_options",
]

#: Names of the observation entries (the paper's network inputs, §4).
OBSERVATION_NAMES = INPUT_NAMES
# The inputs are the contiguous state entries 1..9 (hopper.state order): a slice, cheaper
# than fancy indexing at one state per call.
_OBS_SLICE = slice(INPUT_STATE_INDEX[0], INPUT_STATE_INDEX[-1] + 1)
assert tuple(range(N_STATE)[_OBS_SLICE]) == tuple(INPUT_STATE_INDEX)
# Positions of theta and phi among the observations: these are wrapped.
_ANGLES = slice(1, 3)
#: Bounds of the observation Box (see the module docstring).
OBSERVATION_LOW = np.array([-np.inf, -np.pi, -np.pi] + [-np.inf] * 6, dtype=np.float64)
OBSERVATION_HIGH = -OBSERVATION_LOW

_DEFAULT_SPEC = NetworkSpec()
_START_OPTIONS = ("body_angle", "hip_angle", "state")


def observe(states: np.ndarray) -> np.ndarray:
    """Observations of a batch of states: ``(..., 12) -> (..., 9)`` float64, a new array.

    The angles are wrapped to ``[-pi, pi)`` with the formula of :func:`hopper.state.wrap_angle`
    (the network's own input wrapping, model.md §6).  Rounding can put a wrapped value at
    exactly ``pi``, which the Box's closed bound still contains.
    """
    obs = np.array(np.asarray(states, dtype=np.float64)[..., _OBS_SLICE])
    obs[..., _ANGLES] = wrap_angles(obs[..., _ANGLES])
    return obs


@dataclass(frozen=True)
class HopperEnvConfig:
    """Configuration of the hopper environment (single or batched).

    Attributes
    ----------
    control_dt : control step [s]: the action is held this long (default 1 ms).
    sim_dt : RK4 step of the simulator [s]; must divide ``control_dt`` (under ``adaptive``,
        only the grid of the control steps).
    integrator : ``"adaptive"`` (the default, :data:`hopper.adaptive.DEFAULT_INTEGRATOR`: the
        event-locating Dormand-Prince 5(4) of :mod:`hopper.adaptive`, restarted at every
        control step, whose instants are exact step boundaries) or ``"rk4"`` (fixed step
        ``sim_dt``).
    adaptive : its settings (:class:`hopper.adaptive.AdaptiveSettings`; None: the defaults).
    horizon : episode length [s] before truncation (paper §3: T = 5 s); a whole number of
        control steps.
    preset : name of the plant preset (:data:`hopper.params.PRESETS`).
    model : explicit plant parameters; when given they replace ``preset``.
    reward : shaping of the reward (paper §3).
    u0_range : hip-torque range [N m] that the action's first entry spans.
    u1_range : leg-actuator velocity range [m/s] that the action's second entry spans.
    terminate_on : ``"com"`` (the paper's fall) or ``"clear"`` (also hip or body contact).
    upright_bonus : extra reward per second of a control step spent inside the ``upright``
        bounds (0: the paper's reward alone).
    success : thresholds of the ``upright`` criterion (metric.md §2).
    world : terrain and pushes of every episode (model.md §11; pushes at whole control steps),
        and the noise and delay of the observations (the delay a whole number of control
        steps; see the module docstring).
    randomize : a new plant, terrain and push for every episode (domain randomisation), drawn
        from the episode's generator around the base plant and ``world``'s terrain; ``None``:
        off.
    hard_starts : share of the drawn starts (not pinned by reset options) whose body angle is
        drawn uniformly from ``hard_start_angle <= |phi| <= pi`` instead of the paper's whole
        range: a curriculum towards the drops near upside down (0: the paper's distribution).
    hard_start_angle : the least ``|phi|`` [rad] of those starts.
    """

    control_dt: float = field(default=1e-3, metadata={"unit": "s"})
    sim_dt: float = field(default=1e-4, metadata={"unit": "s", "source": "model.md §9"})
    integrator: str = field(default=DEFAULT_INTEGRATOR, metadata={"doc": "rk4 or adaptive"})
    adaptive: AdaptiveSettings | None = None
    horizon: float = field(default=5.0, metadata={"unit": "s", "source": "paper §3"})
    preset: str = "tedrake"
    model: ModelParams | None = None
    reward: RewardParams = field(default_factory=RewardParams)
    u0_range: tuple[float, float] = field(
        default=_DEFAULT_SPEC.u0_range, metadata={"unit": "N m", "source": "model.md §6"}
    )
    u1_range: tuple[float, float] = field(
        default=_DEFAULT_SPEC.u1_range, metadata={"unit": "m/s", "source": "model.md §6"}
    )
    terminate_on: str = field(default="com", metadata={"doc": "what ends an episode early"})
    upright_bonus: float = field(
        default=0.0, metadata={"unit": "1/s of upright time", "doc": "reward for being upright"}
    )
    success: SuccessParams = field(default_factory=SuccessParams)
    world: World = FLAT
    randomize: Randomization | None = None
    hard_starts: float = field(default=0.0, metadata={"unit": "1", "doc": "curriculum share"})
    hard_start_angle: float = field(default=1.5, metadata={"unit": "rad"})

    @classmethod
    def from_options(cls, *, reward: RewardParams | None = None, **options: Any) -> HopperEnvConfig:
        """The configuration from the environments' keyword options (``reward=None``: paper §3)."""
        return cls(reward=reward if reward is not None else RewardParams(), **options)

    def __post_init__(self) -> None:
        if self.model is None:
            preset_params(self.preset)  # raises naming the allowed presets
        elif not isinstance(self.model, ModelParams):
            raise TypeError(f"model={self.model!r} must be a hopper.params.ModelParams")
        if not isinstance(self.reward, RewardParams):
            raise TypeError(f"reward={self.reward!r} must be a hopper.integrate.RewardParams")
        if not isinstance(self.success, SuccessParams):
            raise TypeError(f"success={self.success!r} must be a hopper.integrate.SuccessParams")
        if not isinstance(self.world, World):
            raise TypeError(f"world={self.world!r} must be a hopper.world.World")
        if self.randomize is not None and not isinstance(self.randomize, Randomization):
            raise TypeError(f"randomize={self.randomize!r} must be a Randomization or None")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator={self.integrator!r}; allowed: {', '.join(INTEGRATORS)}")
        if self.adaptive is not None:
            if not isinstance(self.adaptive, AdaptiveSettings):
                raise TypeError(f"adaptive={self.adaptive!r} must be an AdaptiveSettings or None")
            if self.integrator != "adaptive":
                raise ValueError("adaptive settings apply to integrator='adaptive' only")
        if self.terminate_on not in STOP_ON:
            raise ValueError(f"terminate_on={self.terminate_on!r}; allowed: {', '.join(STOP_ON)}")
        h = self.hard_starts
        if not (isinstance(h, int | float) and 0.0 <= h <= 1.0):
            raise ValueError(f"hard_starts={h!r} must be a share in [0, 1]")
        a = self.hard_start_angle
        if not (isinstance(a, int | float) and 0.0 <= a < math.pi):
            raise ValueError(f"hard_start_angle={a!r} must lie in [0, pi) rad")
        b = self.upright_bonus
        if not (isinstance(b, int | float) and math.isfinite(b) and b >= 0):
            raise ValueError(f"upright_bonus={b!r} must be a finite number >= 0")
        for name in ("control_dt", "sim_dt"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} must be a positive number of seconds")
        try:
            horizon_steps(self.control_dt, self.sim_dt)
        except ValueError:
            raise ValueError(
                f"control_dt={self.control_dt!r} must be a whole number of sim_dt={self.sim_dt!r}"
                " steps"
            ) from None
        if not (isinstance(self.horizon, int | float) and self.horizon > 0):
            raise ValueError(f"horizon={self.horizon!r} must be a positive number of seconds")
        try:
            horizon_steps(self.horizon, self.control_dt)
        except ValueError:
            raise ValueError(
                f"horizon={self.horizon!r} must be a whole number of control_dt="
                f"{self.control_dt!r} steps"
            ) from None
        for name in ("u0_range", "u1_range"):
            v = tuple(float(e) for e in getattr(self, name))
            if len(v) != 2 or not (math.isfinite(v[0]) and math.isfinite(v[1]) and v[0] < v[1]):
                raise ValueError(
                    f"{name}={getattr(self, name)!r} must be (low, high), finite, low < high"
                )
            object.__setattr__(self, name, v)
        if self.world.delay > 0:
            try:
                horizon_steps(self.world.delay, self.control_dt)
            except ValueError:
                raise ValueError(
                    f"delay={self.world.delay!r} s must be a whole number of control_dt="
                    f"{self.control_dt!r} steps"
                ) from None
        for q in self.world.pushes:
            try:
                horizon_steps(q.time, self.control_dt)
            except ValueError:
                raise ValueError(
                    f"push at {q.time!r} s must be at a whole number of control_dt="
                    f"{self.control_dt!r} steps"
                ) from None

    @property
    def resolved_model(self) -> ModelParams:
        """The plant: ``model`` if given, else the named preset."""
        return self.model if self.model is not None else preset_params(self.preset)

    @property
    def adaptive_settings(self) -> AdaptiveSettings | None:
        """The adaptive integrator's settings (None under ``rk4``)."""
        if self.integrator != "adaptive":
            return None
        return self.adaptive if self.adaptive is not None else AdaptiveSettings()

    @property
    def substeps(self) -> int:
        """RK4 steps per control step."""
        return horizon_steps(self.control_dt, self.sim_dt)

    @property
    def max_steps(self) -> int:
        """Control steps per episode (the horizon)."""
        return horizon_steps(self.horizon, self.control_dt)

    def _centre_half(self) -> tuple[np.ndarray, np.ndarray]:
        return centre_half(self.u0_range, self.u1_range)

    def controls_from_action(self, action: np.ndarray) -> np.ndarray:
        """Controls ``(..., 2)`` [N m, m/s] of actions ``(..., 2)`` in ``[-1, 1]`` (clipped)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape[-1:] != (2,):
            raise ValueError(f"action has shape {a.shape}; expected (..., 2)")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action={action!r} must be finite")
        c, h = self._centre_half()
        return c + h * np.clip(a, -1.0, 1.0)

    def action_from_controls(self, controls: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`controls_from_action` (no clipping): ``(..., 2)`` float64."""
        c, h = self._centre_half()
        return (np.asarray(controls, dtype=np.float64) - c) / h

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description, with the resolved plant."""
        return {
            "control_dt": self.control_dt,
            "sim_dt": self.sim_dt,
            "integrator": self.integrator,
            "adaptive": self.adaptive_settings.to_dict() if self.adaptive_settings else None,
            "horizon": self.horizon,
            "substeps": self.substeps,
            "preset": None if self.model is not None else self.preset,
            "model": self.resolved_model.to_dict(),
            "reward": self.reward.to_dict(),
            "u0_range": list(self.u0_range),
            "u1_range": list(self.u1_range),
            "terminate_on": self.terminate_on,
            "upright_bonus": self.upright_bonus,
            "success": self.success.to_dict(),
            "world": self.world.to_dict(),
            "randomize": None if self.randomize is None else self.randomize.to_dict(),
            "hard_starts": self.hard_starts,
            "hard_start_angle": self.hard_start_angle,
            "observation": list(OBSERVATION_NAMES),
        }

    def replace(self, **changes: Any) -> HopperEnvConfig:
        return dataclasses.replace(self, **changes)


def start_from_options(
    options: Mapping[str, Any] | None, rng: np.random.Generator, model: ModelParams
) -> tuple[np.ndarray, float, float]:
    """The initial state ``(12,)`` and its ``(body_angle, hip_angle)`` [rad] for a reset.

    ``options`` may pin ``body_angle`` and ``hip_angle`` (both) or give a full ``state``;
    otherwise a start is drawn from the paper's distribution (§5.3) with ``rng``.  For a
    ``state`` start the angles reported are ``phi`` and ``phi - theta`` of that state.
    """
    opts = dict(options or {})
    unknown = sorted(set(opts) - set(_START_OPTIONS))
    if unknown:
        raise ValueError(f"reset options {unknown} are not known; allowed {list(_START_OPTIONS)}")
    has_angles = ("body_angle" in opts, "hip_angle" in opts)
    if "state" in opts:
        if any(has_angles):
            raise ValueError("reset options: give either 'state' or 'body_angle'/'hip_angle'")
        x = np.array(opts["state"], dtype=np.float64)
        if x.shape != (N_STATE,) or not np.all(np.isfinite(x)):
            raise ValueError(
                f"reset option state={opts['state']!r} must be {N_STATE} finite numbers"
            )
        return x, float(x[3]), float(x[3] - x[2])
    if any(has_angles):
        if not all(has_angles):
            raise ValueError("reset options: 'body_angle' and 'hip_angle' must be given together")
        phi = float(opts["body_angle"])
        alpha = float(opts["hip_angle"])
    else:
        ph, al = sample_angles(1, rng)
        phi, alpha = float(ph[0]), float(al[0])
    return drop_states(phi, alpha, model), phi, alpha


def draw_episode(
    config: HopperEnvConfig,
    options: Mapping[str, Any] | None,
    rng: np.random.Generator,
    model: ModelParams,
) -> tuple[np.ndarray, float, float, EpisodeWorld | None]:
    """An episode's start ``(x0, body_angle, hip_angle)`` and, under ``config.randomize``, its
    world (drawn first, so that the drop start is computed for the episode's own plant)."""
    episode = None
    if config.randomize is not None and config.randomize.active:
        episode = config.randomize.draw(rng, model, config.control_dt)
        if episode.terrain is None and config.world.terrain is not None:
            episode = dataclasses.replace(episode, terrain=config.world.terrain)
        model = episode.model
    if config.hard_starts > 0.0 and not options and rng.random() < config.hard_starts:
        # The curriculum's start: |phi| uniform on [hard_start_angle, pi], either sign, and the
        # hip angle from the paper's range (§5.3).  Drawn only when the share is positive, so
        # the paper's distribution consumes the generator exactly as before.
        lo = config.hard_start_angle
        magnitude = rng.uniform(lo, math.pi)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        alpha = float(rng.uniform(HIP_ANGLE_RANGE[0], HIP_ANGLE_RANGE[1]))
        phi = sign * float(magnitude)
        return drop_states(phi, alpha, model), phi, alpha, episode
    x0, phi, alpha = start_from_options(options, rng, model)
    return x0, phi, alpha, episode


class HopperBatch:
    """``n`` independent hoppers advanced together, one ``simulate`` call per control step.

    The engine under :class:`RaibertHopperEnv` and the batched environments; it knows nothing of
    Gymnasium.  Each row has its own state, step counter and outcome; a row that has fallen or
    reached the horizon is *done* until :meth:`set_starts` gives it a new start.  Rows are
    simulated independently by the kernel, so a row's numbers do not depend on which other rows
    are stepped with it.

    Attributes
    ----------
    states : (n, 12) current states.
    steps : (n,) control steps taken in the current episode.
    done : (n,) bool, episode over (also true before the first start).
    t_fall : (n,) fall time [s] of the episode, ``inf`` while it has not fallen.
    cause : (n,) int8 cause of the fall (:data:`hopper.integrate.CAUSE_NAMES`).
    min_body_height : (n,) lowest hip or body-COM height of the episode so far [m].
    t_clear : (n,) first ``clear`` violation of the episode [s], ``inf`` while none.
    t_not_upright : (n,) end of the last control step [s] that left the ``upright`` bounds,
        ``-inf`` while none.
    simulated_time : total simulated time [s] of all steps taken (up to the falls).
    """

    def __init__(self, config: HopperEnvConfig, n: int, *, threads: int = 1) -> None:
        if not (isinstance(n, int | np.integer) and n >= 1):
            raise ValueError(f"n={n!r} must be a positive integer")
        if not isinstance(threads, int | np.integer) or threads < 0:
            raise ValueError(f"threads={threads!r} must be 0 (all cores) or a positive integer")
        self.config = config
        self.model = config.resolved_model
        self.n = int(n)
        self.threads = int(threads)
        self._max_steps = config.max_steps
        self._widx = np.arange(self.n, dtype=np.int64)
        self._centre, self._half = config._centre_half()
        self.states = np.zeros((self.n, N_STATE))
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.done = np.ones(self.n, dtype=np.bool_)
        # Under the adaptive integrator each control step continues from the step size the
        # last one ended with (0: a fresh start at 1e-4 s) instead of growing it again.
        self._next_step = np.zeros(self.n)
        self.t_fall = np.full(self.n, np.inf)
        self.cause = np.zeros(self.n, dtype=np.int8)
        self.min_body_height = np.full(self.n, np.inf)
        self.t_clear = np.full(self.n, np.inf)
        self.t_not_upright = np.full(self.n, -np.inf)
        self.simulated_time = 0.0
        # Each row's packed plant and terrain (model.md §11), and its pushes as control-step
        # indices; rows change them at set_starts under domain randomisation.
        rnd = config.randomize
        terrain_rows = config.world.terrain is not None or (rnd is not None and rnd.uses_terrain)
        base = pack(self.model, World(terrain=config.world.terrain))
        self._packed = np.zeros((self.n, N_PARAMS + (N_CELLS if terrain_rows else 0)))
        self._packed[:, : base.size] = base
        self._base_row = self._packed[0].copy()
        n_push = max(len(config.world.pushes), 1 if rnd is not None and rnd.push_probability else 0)
        self._fixed_pushes = [
            (horizon_steps(q.time, config.control_dt), q.dv) for q in config.world.pushes
        ]
        self._push_step = np.full((self.n, n_push), -1, dtype=np.int64)
        self._push_dv = np.zeros((self.n, n_push))
        for j, (k, dv) in enumerate(self._fixed_pushes):
            self._push_step[:, j] = k
            self._push_dv[:, j] = dv
        # Sensing (hopper.sensing): each row's start keys its noise; the observations of the
        # last d + 1 samples are kept for the delay.
        world = config.world
        self._sensing = world.sensing
        self._noise = world.sensor_noise
        self._delay_steps = horizon_steps(world.delay, config.control_dt) if world.delay else 0
        if self._sensing:
            self._starts = np.zeros((self.n, N_STATE))
            self._seen = np.zeros((self.n, self._delay_steps + 1, len(OBSERVATION_NAMES)))

    def _record_observations(self, r: np.ndarray) -> None:
        """Keep the sensed observations of rows ``r`` at their current sample."""
        x = self.states[r]
        k = self.steps[r]
        if self._noise is not None:
            x = noisy_states(x, self._starts[r], k, self._noise.seed, self._noise.deviations())
        self._seen[r, k % (self._delay_steps + 1)] = observe(x)

    def _rows(self, rows: np.ndarray | None) -> np.ndarray:
        if rows is None:
            return np.arange(self.n)
        r = np.asarray(rows)
        if r.dtype == np.bool_:
            if r.shape != (self.n,):
                raise ValueError(f"row mask has shape {r.shape}; expected ({self.n},)")
            return np.flatnonzero(r)
        r = r.astype(np.intp, copy=False).reshape(-1)
        if r.size and (r.min() < 0 or r.max() >= self.n):
            raise ValueError(f"rows must lie in [0, {self.n})")
        return r

    def set_starts(
        self,
        rows: np.ndarray | None,
        states: np.ndarray,
        worlds: list[EpisodeWorld | None] | None = None,
    ) -> None:
        """Begin new episodes in ``rows`` (default all) from ``states`` (k, 12), each in its
        world (``worlds``, from :func:`draw_episode`; ``None``: the configured plant and world).
        """
        r = self._rows(rows)
        x = np.asarray(states, dtype=np.float64).reshape(r.size, N_STATE)
        if not np.all(np.isfinite(x)):
            raise ValueError("start states must be finite")
        if worlds is not None:
            if len(worlds) != r.size:
                raise ValueError(f"worlds has {len(worlds)} entries; expected {r.size}")
            for i, ew in zip(r, worlds, strict=True):
                self._set_world(int(i), ew)
        self.states[r] = x
        self.steps[r] = 0
        self._next_step[r] = 0.0
        self.done[r] = False
        self.t_fall[r] = np.inf
        self.cause[r] = CAUSE_NONE
        self.min_body_height[r] = np.inf
        self.t_clear[r] = np.inf
        self.t_not_upright[r] = -np.inf
        if self._sensing:
            self._starts[r] = x
            self._record_observations(r)

    def _set_world(self, i: int, episode: EpisodeWorld | None) -> None:
        if episode is None:
            self._packed[i] = self._base_row
            pushes = self._fixed_pushes
        else:
            row = pack(episode.model, World(terrain=episode.terrain))
            if row.size > self._packed.shape[1]:
                raise ValueError("an episode on terrain needs a batch configured for terrain")
            self._packed[i, : row.size] = row
            self._packed[i, row.size :] = 0.0
            pushes = [(horizon_steps(q.time, self.config.control_dt), q.dv) for q in episode.pushes]
        if len(pushes) > self._push_step.shape[1]:
            raise ValueError(f"{len(pushes)} pushes in one episode; the batch holds "
                             f"{self._push_step.shape[1]}")  # fmt: skip
        self._push_step[i] = -1
        self._push_dv[i] = 0.0
        for j, (k, dv) in enumerate(pushes):
            self._push_step[i, j] = k
            self._push_dv[i, j] = dv

    def plant(self, row: int) -> np.ndarray:
        """The packed plant and terrain row ``row`` steps in (a copy)."""
        return self._packed[int(row)].copy()

    def upright(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Whether the episodes of ``rows`` (default all) meet ``upright`` at their current time.

        Clear throughout, and no control step of the last ``success.window`` seconds outside
        the bounds (metric.md §2; the kernel checks every RK4 step of every control step).
        """
        r = slice(None) if rows is None else self._rows(rows)
        t = self.steps[r] * self.config.control_dt
        window = self.config.success.window
        ok = ~np.isfinite(self.t_clear[r]) & (self.t_not_upright[r] <= t - window + 1e-12)
        return ok & (t >= window - 1e-12)

    def observe(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Observations (k, 9) of ``rows`` (default all); with noise or a delay, as sensed."""
        if self._sensing:
            r = self._rows(rows)
            k = np.maximum(self.steps[r] - self._delay_steps, 0)
            return self._seen[r, k % (self._delay_steps + 1)].copy()
        return observe(self.states if rows is None else self.states[self._rows(rows)])

    def step(
        self, actions: np.ndarray, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance ``rows`` (default all) by one control step under ``actions`` (k, 2).

        Returns ``(reward (k,), terminated (k,), truncated (k,))``: the shaped reward of the
        step [s], whether the row fell in it, whether it reached the horizon without falling.

        Raises
        ------
        ValueError
            If a row's episode is already over (give it a new start first).
        """
        cfg = self.config
        # Basic (slice) indexing when every row steps: views instead of copies, which matters
        # at one hopper per call, where Python overhead is most of the cost.
        sel: slice | np.ndarray
        if rows is None:
            sel, k = slice(None), self.n
        else:
            sel = self._rows(rows)
            k = int(sel.size)
        a = np.asarray(actions, dtype=np.float64).reshape(k, 2)
        if not np.isfinite(a).all():
            raise ValueError(f"actions={actions!r} must be finite")
        U = self._centre + self._half * np.minimum(np.maximum(a, -1.0), 1.0)
        if self.done[sel].any():
            bad = np.arange(self.n)[sel][self.done[sel]]
            raise ValueError(f"rows {bad.tolist()} have finished their episode; reset them first")
        if self._push_step.shape[1]:
            # Pushes (model.md §11) act at the start of their control step.
            hit = self._push_step[sel] == self.steps[sel][:, None]
            if hit.any():
                self.states[sel, 5] += np.where(hit, self._push_dv[sel], 0.0).sum(axis=1)
        res = hold_step(
            self.states[sel],
            U,
            period=cfg.control_dt,
            dt=cfg.sim_dt,
            threads=self.threads,
            packed=self._packed,
            plant_index=self._widx[:k] if isinstance(sel, slice) else sel,
            reward=cfg.reward,
            upright_horizons=(cfg.control_dt,),
            success=cfg.success,
            stop_on=cfg.terminate_on,
            integrator=cfg.integrator,
            adaptive=cfg.adaptive,
            **({"initial_step": self._next_step[sel]} if cfg.integrator == "adaptive" else {}),
        )
        if res.next_step is not None:
            self._next_step[sel] = res.next_step
        fell = res.fell
        steps = self.steps[sel] + 1
        t0 = (steps - 1) * cfg.control_dt
        self.t_clear[sel] = np.minimum(self.t_clear[sel], t0 + res.t_clear)
        left = np.isfinite(res.t_upright[:, 0])
        self.t_not_upright[sel] = np.where(left, steps * cfg.control_dt, self.t_not_upright[sel])
        reward = res.reward_shaped
        if cfg.upright_bonus > 0.0:
            reward = reward + cfg.upright_bonus * np.where(left | fell, 0.0, cfg.control_dt)
        truncated = ~fell & (steps >= self._max_steps)
        if fell.any():
            self.t_fall[sel] = np.where(fell, t0 + res.t_fall, np.inf)
            self.cause[sel] = res.cause
        self.states[sel] = res.final_state
        self.steps[sel] = steps
        np.minimum(self.min_body_height[sel], res.min_body_height, out=res.min_body_height)
        self.min_body_height[sel] = res.min_body_height
        self.done[sel] = fell | truncated
        self.simulated_time += float(res.reward_plain.sum())
        if self._sensing:
            self._record_observations(np.arange(self.n)[sel])
        return reward, fell, truncated


class RaibertHopperEnv(gym.Env[np.ndarray, np.ndarray]):
    """Raibert's planar one-legged hopper (Tedrake & Seung 2002) as a ``gymnasium.Env``.

    Registered as ``hopper/RaibertHopper-v0`` by ``import hopper.gym``.  See the module
    docstring for the spaces, the reward and the episode rules.

    Parameters
    ----------
    control_dt, sim_dt, horizon, preset, model, reward, u0_range, u1_range, terminate_on,
    upright_bonus, integrator : see :class:`HopperEnvConfig`.
    config : a complete :class:`HopperEnvConfig` instead of the separate options.
    render_mode : only ``None`` (the project draws robots from saved trajectories).

    Notes
    -----
    ``info`` of :meth:`reset` and :meth:`step` holds ``t`` (time of the state [s]),
    ``t_fall`` (fall time [s], ``inf`` until a fall), ``cause`` (``"none"``,
    ``"com_below_ground"``, ``"nonfinite"`` or ``"body_below_ground"``), ``upright``
    (whether the episode meets the ``upright`` criterion at time ``t``); :meth:`reset` adds
    ``body_angle`` and ``hip_angle`` [rad] of the start.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012  (gymnasium's convention)

    def __init__(
        self,
        *,
        control_dt: float = 1e-3,
        sim_dt: float = 1e-4,
        horizon: float = 5.0,
        preset: str = "tedrake",
        model: ModelParams | None = None,
        reward: RewardParams | None = None,
        u0_range: tuple[float, float] = _DEFAULT_SPEC.u0_range,
        u1_range: tuple[float, float] = _DEFAULT_SPEC.u1_range,
        terminate_on: str = "com",
        upright_bonus: float = 0.0,
        integrator: str = DEFAULT_INTEGRATOR,
        config: HopperEnvConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r} is not supported; allowed: None")
        self.render_mode = render_mode
        if config is None:
            config = HopperEnvConfig.from_options(
                control_dt=control_dt, sim_dt=sim_dt, horizon=horizon, preset=preset,
                model=model, reward=reward, u0_range=u0_range, u1_range=u1_range,
                terminate_on=terminate_on, upright_bonus=upright_bonus, integrator=integrator,
            )  # fmt: skip
        self.config = config
        self._batch = HopperBatch(config, 1)
        self.observation_space = spaces.Box(OBSERVATION_LOW, OBSERVATION_HIGH, dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    @property
    def state(self) -> np.ndarray:
        """The full (12,) simulator state (a copy)."""
        return self._batch.states[0].copy()

    def _info(self) -> dict[str, Any]:
        b = self._batch
        return {
            "t": float(b.steps[0] * self.config.control_dt),
            "t_fall": float(b.t_fall[0]),
            "cause": CAUSE_NAMES[int(b.cause[0])],
            "upright": bool(b.upright()[0]),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: a drop from the paper's distribution, or a pinned start.

        ``options``: ``{"body_angle": phi, "hip_angle": phi - theta}`` [rad] or
        ``{"state": x0 (12,)}``; see :func:`start_from_options`.
        """
        super().reset(seed=seed)
        x0, phi, alpha, episode = draw_episode(
            self.config, options, self.np_random, self._batch.model
        )
        self._batch.set_starts(None, x0[None, :], None if episode is None else [episode])
        info = self._info()
        info.update(body_angle=phi, hip_angle=alpha)
        return self._batch.observe()[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control step under ``action`` (2,) in ``[-1, 1]``."""
        if self._batch.done[0]:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        reward, fell, truncated = self._batch.step(np.asarray(action).reshape(1, 2))
        return (
            self._batch.observe()[0],
            float(reward[0]),
            bool(fell[0]),
            bool(truncated[0]),
            self._info(),
        )
