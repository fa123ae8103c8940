"""What the physical-ceiling search looks for (:class:`CeilingSettings`) and its units.

The study itself is :mod:`hopper.analysis.ceiling`; the rollouts are
:mod:`hopper.analysis.ceiling_rollout`.

The schedule
    ``K`` knots of a zero-order hold: the controls are constant over each of ``K`` equal
    segments of the horizon.  Each segment is one call of :func:`hopper.integrate.simulate` with
    :class:`hopper.controllers.HeldControls`, restarted from the final state of the rows still
    alive, so the physics, the fall test and the shaped reward (paper §3) are those of every
    other part of the project; there is no second copy of the dynamics.  A zero-order hold is
    exact in this kernel, whereas a linear spline would have to be approximated by finer holds.
    The default ``K = 25`` (0.2 s segments, 50 parameters) is enough: a stance phase lasts
    about 0.4 s and a flight 0.6 s (model.md §5), so each phase gets two or three values of each
    control, and fewer parameters let CMA-ES find a schedule in fewer simulations.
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
The units
    The search works on normalised schedules, ``x`` in ``[-1, 1]`` per control, mapped onto
    the ranges by the action map of :mod:`hopper.controllers.ranges`
    (:func:`actions_to_controls`, :func:`controls_to_actions`, both clipped to the box).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np

from hopper.analysis.ros import ADAPTIVE_OPTIONS, integrator_key
from hopper.controllers import NetworkSpec, ranges
from hopper.integrate import CRITERIA, RewardParams, SuccessParams, horizon_steps

__all__ = ["INTEGRATORS", "CeilingSettings", "actions_to_controls", "controls_to_actions"]

#: The integrators a study may simulate with.
INTEGRATORS = ("rk4", "adaptive")

_DEFAULT_SPEC = NetworkSpec()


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
    integrator : of every simulation of the study (the rollouts, the warm start, the
        controller's evaluation on the pool): ``"rk4"`` (default, fixed steps ``dt_search``
        and ``dt_confirm``) or ``"adaptive"`` (the event-locating Dormand-Prince 5(4) of
        :mod:`hopper.adaptive`; the two steps are then only the grids of the segments and of
        the recorded samples).
    rtol, atol, max_step : the adaptive integrator's relative and absolute tolerances and its
        largest step [s] (None: :class:`hopper.adaptive.AdaptiveSettings`' defaults); unused
        under ``rk4``, where they must be None.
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
    integrator: str = "rk4"
    rtol: float | None = field(default=None, metadata={"unit": "1"})
    atol: float | None = field(default=None, metadata={"unit": "state units"})
    max_step: float | None = field(default=None, metadata={"unit": "s"})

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
        if self.integrator not in INTEGRATORS:
            _fail("integrator", self.integrator, f"one of {', '.join(INTEGRATORS)}")
        for name in ADAPTIVE_OPTIONS:
            v = getattr(self, name)
            if v is None:
                continue
            if self.integrator != "adaptive":
                _fail(name, v, "None under integrator 'rk4' (an adaptive setting)")
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not (math.isfinite(v) and v > 0)
            ):
                _fail(name, v, "a positive finite number or None")
            object.__setattr__(self, name, float(v))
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

    @property
    def simulate_options(self) -> dict[str, Any]:
        """The integrator keywords of every :func:`hopper.integrate.simulate` call of the
        study (none under ``rk4``, so its runs keep their bits)."""
        if self.integrator == "rk4":
            return {}
        given = {k: getattr(self, k) for k in ADAPTIVE_OPTIONS if getattr(self, k) is not None}
        return {"integrator": self.integrator, **given}

    def knot_times(self) -> np.ndarray:
        """``(n_knots + 1,)`` segment boundaries [s]."""
        return np.arange(self.n_knots + 1) * self.segment

    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON-ready values.  The integrator appears only when it is not
        ``rk4`` (as ``integrator`` and ``adaptive``, the settings given), so the studies
        recorded before it was a setting keep their fingerprints."""
        d = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("integrator", *ADAPTIVE_OPTIONS)
        }
        d["u0_range"] = list(self.u0_range)
        d["u1_range"] = list(self.u1_range)
        d["reward"] = self.reward.to_dict()
        d.update(integrator_key(self.simulate_options))
        return d

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> CeilingSettings:
        allowed = [f.name for f in dataclasses.fields(cls)]
        allowed.append("adaptive")
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise ValueError(f"CeilingSettings: unknown field(s) {unknown}; allowed: {allowed}")
        v = dict(values)
        adaptive = v.pop("adaptive", None)
        if isinstance(adaptive, Mapping):
            v.update(adaptive)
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
