"""Domain randomisation: a new plant, terrain and push for every training episode.

A controller learned on one exact plant over flat ground is worth little to a roboticist if it
does not survive the gap to the real machine; the paper hopes its controller could recover on
rough terrain "as a disturbance" and be adjusted "to account for small changes in the model".
Training over a distribution of plants and worlds (Tobin et al. 2017; Peng et al. 2018) is the
standard way to make a policy hold up under both.  The ranges here default to those of the
robustness suite (:mod:`hopper.analysis.robustness`): each plant parameter within +-20%, steps
up to 8 cm on 0.5 m cells, pushes up to 1 m/s between 1 s and 4 s (model.md §11).

Every draw comes from the episode's own ``numpy.random.Generator``, in a fixed order, so a
seeded environment draws the same episodes every time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper.params import ModelParams
from hopper.world import VARIED_PARAMETERS, Push, StepTerrain

__all__ = ["EpisodeWorld", "Randomization"]

#: The plant parameters the robustness suite varies (model.md §4 names).
SUITE_PARAMS = VARIED_PARAMETERS


@dataclass(frozen=True)
class EpisodeWorld:
    """What one episode sees: its plant, its terrain (None: flat) and its pushes."""

    model: ModelParams
    terrain: StepTerrain | None = None
    pushes: tuple[Push, ...] = ()


@dataclass(frozen=True)
class Randomization:
    """Distribution of episode worlds; all off (the nominal world) by default."""

    plant_fraction: float = field(
        default=0.0,
        metadata={"doc": "each of plant_names is scaled by U[1 - f, 1 + f] (0: nominal plant)"},
    )
    plant_names: tuple[str, ...] = field(
        default=SUITE_PARAMS, metadata={"doc": "plant parameters to scale (ModelParams names)"}
    )
    terrain_probability: float = field(
        default=0.0, metadata={"doc": "share of episodes on random steps"}
    )
    terrain_height: float = field(
        default=0.08, metadata={"unit": "m", "doc": "step height H ~ U[0, terrain_height]"}
    )
    terrain_width: float = field(default=0.5, metadata={"unit": "m", "doc": "cell width W"})
    push_probability: float = field(default=0.0, metadata={"doc": "share of episodes pushed"})
    push_dv: float = field(
        default=1.0, metadata={"unit": "m/s", "doc": "push size |dv| ~ U[0, push_dv], either sign"}
    )
    push_window: tuple[float, float] = field(
        default=(1.0, 4.0), metadata={"unit": "s", "doc": "push time ~ U[window]"}
    )

    def __post_init__(self) -> None:
        known = {f.name for f in dataclasses.fields(ModelParams)} - {
            "ground_law",
            "leg_arrangement",
        }
        names = tuple(self.plant_names)
        bad = [n for n in names if n not in known]
        if bad:
            raise ValueError(f"plant_names {bad} are not plant parameters; allowed {sorted(known)}")
        object.__setattr__(self, "plant_names", names)
        for name, lo, hi in (
            ("plant_fraction", 0.0, 0.9),
            ("terrain_probability", 0.0, 1.0),
            ("push_probability", 0.0, 1.0),
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name}={v!r} must lie in [{lo}, {hi}]")
        for name in ("terrain_height", "terrain_width", "push_dv"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}={v!r} must be a finite number >= 0")
        if not self.terrain_width > 0:
            raise ValueError(f"terrain_width={self.terrain_width!r} must be > 0 m")
        w = tuple(float(v) for v in self.push_window)
        if len(w) != 2 or not (math.isfinite(w[0]) and math.isfinite(w[1]) and 0 <= w[0] <= w[1]):
            raise ValueError(
                f"push_window={self.push_window!r} must be (low, high), 0 <= low <= high"
            )
        object.__setattr__(self, "push_window", w)

    @property
    def active(self) -> bool:
        """Whether episodes differ from the nominal world at all."""
        return self.plant_fraction > 0 or self.terrain_probability > 0 or self.push_probability > 0

    @property
    def uses_terrain(self) -> bool:
        return self.terrain_probability > 0

    def draw(self, rng: np.random.Generator, model: ModelParams, control_dt: float) -> EpisodeWorld:
        """One episode's world around the base plant ``model``.

        Push times are rounded to the control step ``control_dt`` [s], where an environment
        can apply them exactly.  The same count of numbers is drawn whatever the outcome, so
        one episode's draw never shifts the next one's.
        """
        scale = rng.uniform(1.0 - self.plant_fraction, 1.0 + self.plant_fraction,
                            len(self.plant_names))  # fmt: skip
        u_terrain, u_height, u_push, u_time, u_dv = rng.random(5)
        seed = int(rng.integers(0, 2**31 - 1))
        plant = model
        if self.plant_fraction > 0:
            plant = model.replace(
                **{
                    n: getattr(model, n) * float(s)
                    for n, s in zip(self.plant_names, scale, strict=True)
                }
            )
        terrain = None
        if u_terrain < self.terrain_probability and self.terrain_height > 0:
            terrain = StepTerrain(height=float(u_height * self.terrain_height),
                                  width=self.terrain_width, seed=seed)  # fmt: skip
        pushes: tuple[Push, ...] = ()
        if u_push < self.push_probability and self.push_dv > 0:
            lo, hi = self.push_window
            t = round((lo + (hi - lo) * float(u_time)) / control_dt) * control_dt
            pushes = (Push(time=t, dv=float((2.0 * u_dv - 1.0) * self.push_dv)),)
        return EpisodeWorld(model=plant, terrain=terrain, pushes=pushes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["plant_names"] = list(self.plant_names)
        d["push_window"] = list(self.push_window)
        return d
