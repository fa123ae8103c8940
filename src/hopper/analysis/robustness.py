"""A frozen robustness suite: controllers measured off the paper's exact plant and flat ground.

The paper measures one plant dropped on flat ground and hopes a learned controller may cope
with "small changes in the model" and rough terrain.  This module states a fixed, versioned set
of disturbances (model.md §11) on the ``tedrake`` plant, and measures a controller on each of
them from the same starts (:func:`run_suite`).  Version :data:`SUITE_VERSION` = 1 holds, in
this order (41 conditions):

* ``nominal``: the ``tedrake`` plant on flat ground, no push;
* ``P-20%`` and ``P+20%`` for each ``P`` of :data:`PARAMETERS` (M, m, J, J1, K_L, K_G, B_G,
  B_L2): that one parameter at ``value * 80 / 100`` or ``value * 120 / 100`` (16 conditions);
* ``random-0`` ... ``random-9``: all eight parameters changed at once, parameter ``P`` of plant
  ``k`` at ``value * U[0.8, 1.2]``, drawn as
  ``numpy.random.default_rng(20021).uniform(0.8, 1.2, size=(10, 8))``, row ``k``, columns in
  the order of :data:`PARAMETERS`;
* ``steps-Hcm-sS``: random step terrain (:class:`hopper.world.StepTerrain`) of height
  ``H`` = 2, 5, 8 cm, cell width 0.5 m, seed ``S`` = 1, 2 (6 conditions);
* ``push+DV-a``, ``push+DV-b``: one push of ``DV`` = -1.0, -0.5, +0.5, +1.0 m/s on flat ground
  (8 conditions).  A world's pushes are shared by every start of one simulation call, so each
  condition has one push time for all its starts: two times per magnitude, drawn as
  ``numpy.random.default_rng(20022).uniform(1.0, 4.0, size=(4, 2))`` (row: the magnitude in
  the order above; column: ``a``, ``b``) and rounded to a multiple of 0.01 s.

Beyond the frozen suite, :func:`sensing_conditions` (run by ``hopper robustness --sensing``,
not part of version 1 and not in :func:`suite`) states what a sampled controller senses:
``obs-noise-x1`` and ``obs-noise-x2``, Gaussian noise on the sampled state at 1 and 2 times
:data:`hopper.world.SENSOR_NOISE_STD` (seed :data:`SENSING_NOISE_SEED`, each start its own
draws), and ``delay-10ms``, ``delay-20ms``, the controls acting 10 or 20 ms after the sample
they are computed from.  They apply to sampled controllers only (``control_period > 0``;
:meth:`Condition.not_applicable`).

Every condition starts from the first ``n`` frozen starts of the evaluation set (metric.md
§1): the same body and hip angles, with the drop start recomputed for the condition's plant
(model.md §11: COM at rest at (0, 2)), so the rows are paired.  Nothing here prints or writes.
"""

from __future__ import annotations

import dataclasses
import fnmatch
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hopper.analysis.ros import Evaluation, Simulator, evaluate_controller
from hopper.controllers import Controller
from hopper.evalset import frozen_starts
from hopper.params import PRESETS, ModelParams
from hopper.world import (
    FLAT,
    VARIED_PARAMETERS,
    Push,
    SensorNoise,
    StepTerrain,
    World,
    changed_plant,
    check_sensing,
)

__all__ = [
    "BASE_PLANT",
    "PARAMETERS",
    "SUITE_VERSION",
    "Condition",
    "run_suite",
    "select_conditions",
    "sensing_conditions",
    "suite",
    "suite_description",
    "suite_starts",
]

#: Version of the suite: a change to any condition below gets a new version.
SUITE_VERSION = 1
#: The plant every change is relative to.
BASE_PLANT = PRESETS["tedrake"]
#: The plant parameters the suite changes (model.md §4).
PARAMETERS = VARIED_PARAMETERS
#: Relative change of one parameter alone [percent].
CHANGE_PERCENT = 20
#: Plants with all eight parameters drawn at once, and the seed that draws them.
RANDOM_PLANTS = 10
RANDOM_PLANT_SEED = 20021
#: Step terrains: heights [m], cell width [m], seeds.
STEP_HEIGHTS = (0.02, 0.05, 0.08)
STEP_WIDTH = 0.5
STEP_SEEDS = (1, 2)
#: Pushes: velocity changes [m/s], times per change, the range [s], seed and rounding of times.
PUSH_DVS = (-1.0, -0.5, 0.5, 1.0)
PUSH_TIMES = 2
PUSH_TIME_RANGE = (1.0, 4.0)
PUSH_TIME_SEED = 20022
PUSH_TIME_QUANTUM = 0.01
#: The extra sensing conditions (``--sensing``): noise scales, their seed, delays [s].
SENSING_NOISE_SCALES = (1, 2)
SENSING_NOISE_SEED = 20023
SENSING_DELAYS_MS = (10, 20)


_UNITS = {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(ModelParams)}


@dataclass(frozen=True)
class Condition:
    """One condition of the suite: plant changes (absolute values) and the world around it."""

    name: str
    changes: tuple[tuple[str, float], ...] = ()
    world: World = FLAT

    @property
    def kind(self) -> str:
        """``nominal``, ``parameter`` (one change), ``random plant``, ``terrain``, ``push`` or
        ``sensing``."""
        if self.world.sensing:
            return "sensing"
        if self.world.terrain is not None:
            return "terrain"
        if self.world.pushes:
            return "push"
        if len(self.changes) == 1:
            return "parameter"
        return "random plant" if self.changes else "nominal"

    def plant(self, base: ModelParams | None = None) -> ModelParams:
        """The plant of this condition: ``base`` (default :data:`BASE_PLANT`) changed."""
        return changed_plant(
            BASE_PLANT if base is None else base, self.changes, option=f"condition {self.name}"
        )

    def describe(self) -> str:
        """A short human-readable statement of the condition."""
        if self.kind == "random plant":
            ratios = (f"{k} ×{v / getattr(BASE_PLANT, k):.3f}" for k, v in self.changes)
            parts = ["all changed: " + ", ".join(ratios)]
        else:
            parts = [
                f"{k} = {v:.5g} {_UNITS[k]} ({100 * (v / getattr(BASE_PLANT, k) - 1):+.0f}%)"
                for k, v in self.changes
            ]
        t = self.world.terrain
        if t is not None:
            parts.append(f"steps ±{100 * t.height:g} cm, {t.width:g} m cells, seed {t.seed}")
        parts.extend(f"push {q.dv:+g} m/s at {q.time:.2f} s" for q in self.world.pushes)
        if self.world.sensing:
            parts.append(self.world.sensing_text())
        return "; ".join(parts) or "tedrake plant, flat ground"

    def not_applicable(self, controller: Controller) -> str | None:
        """Why this condition does not apply to ``controller`` (None: it does): noise and delay
        need a sampled controller, and a delay a whole number of its periods."""
        if not self.world.sensing:
            return None
        period = float(getattr(controller, "control_period", 0.0))
        if not period > 0:
            return "needs a sampled controller (control_period > 0)"
        try:
            check_sensing(self.world, period)
        except ValueError as exc:
            return str(exc)
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "description": self.describe(),
            "changes": dict(self.changes),
            "world": self.world.to_dict(),
        }


def _scaled(name: str, percent: int) -> float:
    # Integer percent arithmetic keeps round values round (10 kg * 120 / 100 = 12.0 exactly).
    return float(getattr(BASE_PLANT, name)) * (100 + percent) / 100


def _random_plants() -> list[Condition]:
    u = np.random.default_rng(RANDOM_PLANT_SEED).uniform(
        1 - CHANGE_PERCENT / 100, 1 + CHANGE_PERCENT / 100, size=(RANDOM_PLANTS, len(PARAMETERS))
    )
    return [
        Condition(
            f"random-{k}",
            tuple(
                (p, float(getattr(BASE_PLANT, p)) * float(f))
                for p, f in zip(PARAMETERS, row, strict=True)
            ),
        )
        for k, row in enumerate(u)
    ]


def _pushes() -> list[Condition]:
    lo, hi = PUSH_TIME_RANGE
    times = np.random.default_rng(PUSH_TIME_SEED).uniform(lo, hi, size=(len(PUSH_DVS), PUSH_TIMES))
    out = []
    for dv, row in zip(PUSH_DVS, times, strict=True):
        for j, t in enumerate(row):
            # The nearest multiple of the quantum, written as its shortest decimal.
            time = round(round(float(t) / PUSH_TIME_QUANTUM) * PUSH_TIME_QUANTUM, 10)
            world = World(pushes=(Push(time=time, dv=dv),))
            out.append(Condition(f"push{dv:+.1f}-{chr(ord('a') + j)}", (), world))
    return out


def suite() -> tuple[Condition, ...]:
    """The conditions of suite version :data:`SUITE_VERSION`, in their stated order."""
    out = [Condition("nominal")]
    for p in PARAMETERS:
        for pct in (-CHANGE_PERCENT, CHANGE_PERCENT):
            out.append(Condition(f"{p}{pct:+d}%", ((p, _scaled(p, pct)),)))
    out.extend(_random_plants())
    for h in STEP_HEIGHTS:
        for s in STEP_SEEDS:
            terrain = StepTerrain(height=h, width=STEP_WIDTH, seed=s)
            out.append(Condition(f"steps-{round(100 * h)}cm-s{s}", (), World(terrain=terrain)))
    out.extend(_pushes())
    return tuple(out)


def sensing_conditions() -> tuple[Condition, ...]:
    """The extra sensing conditions of ``hopper robustness --sensing`` (not in :func:`suite`)."""
    noise = [SensorNoise(scale=float(k), seed=SENSING_NOISE_SEED) for k in SENSING_NOISE_SCALES]
    out = [
        Condition(f"obs-noise-x{k}", (), World(sensor_noise=q))
        for k, q in zip(SENSING_NOISE_SCALES, noise, strict=True)
    ]
    out += [Condition(f"delay-{ms}ms", (), World(delay=ms / 1000)) for ms in SENSING_DELAYS_MS]
    return tuple(out)


def sensing_description() -> dict[str, Any]:
    """How the sensing conditions are stated, for the JSON of a measurement that has them."""
    return {
        "noise_scales": list(SENSING_NOISE_SCALES),
        "noise_std_at_scale_1": list(SensorNoise().std),
        "noise_seed": SENSING_NOISE_SEED,
        "noise_rule": "at each sample the controller reads x_j + scale * std_j * n, n the "
        "standard normal of hopper.sensing.standard_normal(seed, bits of the start, sample, j)",
        "delays_ms": list(SENSING_DELAYS_MS),
        "delay_rule": "the controls held from sample k are those computed at sample k - d "
        "(d = delay / control period), those of t = 0 before",
        "applies_to": "sampled controllers (control_period > 0); others: not applicable",
        "in_suite_version": False,
    }


def suite_description() -> dict[str, Any]:
    """How the suite is drawn, for the JSON of a measurement."""
    return {
        "version": SUITE_VERSION,
        "base_plant": "tedrake",
        "parameters": list(PARAMETERS),
        "single_changes": f"each parameter alone at value * (100 -/+ {CHANGE_PERCENT}) / 100",
        "random_plants": {
            "count": RANDOM_PLANTS,
            "rule": "parameter P of plant random-k = value * u[k, j], j its index in 'parameters'",
            "generator": f"u = numpy.random.default_rng({RANDOM_PLANT_SEED}).uniform("
            f"{1 - CHANGE_PERCENT / 100:g}, {1 + CHANGE_PERCENT / 100:g}, "
            f"size=({RANDOM_PLANTS}, {len(PARAMETERS)}))",
        },
        "terrain": {
            "heights_m": list(STEP_HEIGHTS),
            "cell_width_m": STEP_WIDTH,
            "seeds": list(STEP_SEEDS),
        },
        "pushes": {
            "dv_m_per_s": list(PUSH_DVS),
            "times_per_dv": PUSH_TIMES,
            "rule": "one push time per condition, shared by all its starts (a world's pushes "
            "apply to every start of one simulation); suffix a, b: column of the draw",
            "generator": f"t = numpy.random.default_rng({PUSH_TIME_SEED}).uniform("
            f"{PUSH_TIME_RANGE[0]:g}, {PUSH_TIME_RANGE[1]:g}, size=({len(PUSH_DVS)}, "
            f"{PUSH_TIMES})), row: dv, rounded to a multiple of {PUSH_TIME_QUANTUM:g} s",
        },
        "starts": "the first n starts of the frozen evaluation set (metric.md §1), the same "
        "angles for every condition, the drop start recomputed for its plant",
    }


def select_conditions(
    text: str | None, conditions: Sequence[Condition] | None = None
) -> tuple[Condition, ...]:
    """The conditions named in ``text`` (comma-separated names or shell patterns such as
    ``steps-*``), in suite order; ``None`` or empty: all.  An unknown name raises
    ``ValueError`` listing the names."""
    pool = tuple(suite() if conditions is None else conditions)
    if text is None or not text.strip():
        return pool
    names = [c.name for c in pool]
    chosen: set[str] = set()
    for part in (s.strip() for s in text.split(",")):
        hit = fnmatch.filter(names, part) if part else []
        if not hit:
            raise ValueError(f"{part!r} is not a condition of the suite; allowed: "
                             f"{', '.join(names)} (or a pattern such as steps-*)")  # fmt: skip
        chosen.update(hit)
    return tuple(c for c in pool if c.name in chosen)


def suite_starts(plant: ModelParams, n: int) -> np.ndarray:
    """The first ``n`` frozen starts, their drop states (n, 12) computed for ``plant``
    (read-only); see :func:`hopper.evalset.frozen_starts`."""
    return frozen_starts(n, plant).states


def run_suite(
    controller: Controller,
    conditions: Sequence[Condition],
    n: int,
    horizon: float,
    dt: float,
    threads: int = 0,
    progress: Callable[[Condition, Evaluation], object] | None = None,
    *,
    simulator: Simulator | None = None,
    integrator: Mapping[str, Any] | None = None,
) -> list[tuple[Condition, Evaluation]]:
    """Evaluate ``controller`` on each condition from the first ``n`` frozen starts.

    Each evaluation is :func:`hopper.analysis.ros.evaluate_controller` at the one horizon
    ``horizon`` [s] with RK4 step ``dt`` [s] under the ``com`` criterion (``clear`` and
    ``upright`` are measured too); ``progress`` is called with each condition and its
    evaluation as it finishes.  ``integrator``: the integrator keywords of
    :func:`evaluate_controller` (``integrator="adaptive"``, ``rtol``, ``atol``, ``max_step``;
    default RK4 at ``dt``).
    """
    out = []
    for cond in conditions:
        plant = cond.plant()
        ev = evaluate_controller(
            controller, suite_starts(plant, n), model=plant, world=cond.world, dt=dt,
            horizons=(horizon,), threads=threads, simulator=simulator, **(integrator or {}),
        )  # fmt: skip
        out.append((cond, ev))
        if progress is not None:
            progress(cond, ev)
    return out
