"""The world around the plant: terrain, pushes and plant changes (``spec/model.md`` §11).

The paper measures one exact plant dropped on flat ground and ends hoping that learning to
recover from many drops "may assist our robots in locomoting on rough terrain" and that the
controller could be adjusted "to account for small changes in the model".  This module states
those disturbances:

* :class:`StepTerrain`: ground height ``h(x)`` made of cells ``[k W, (k+1) W)`` for integer
  ``k`` in ``[-10000, 9999]`` (flat 0 beyond), cell heights ``h_k = H (2 u - 1)`` with
  ``u = numpy.random.default_rng(S).random(20000)`` indexed ``k + 10000``, except
  ``h_{-1} = h_0 = 0`` under the drop; between neighbouring cells ``h`` ramps linearly over a
  width ``E`` centred on the boundary, so the vector field stays continuous;
* :class:`Push`: at time ``T`` the horizontal velocity of every point of the robot changes by
  ``dv`` (``x_ft_dot += dv``, an impulse), at the first integration step boundary at or after
  ``T`` (an exact boundary when ``T`` is a multiple of the step);
* :func:`changed_plant`: any field of :class:`hopper.params.ModelParams` by name.

The compiled kernel sees a world through the packed parameter vector (:func:`pack`): the plant's
``N_PARAMS`` header, then the pushes as ``(time, dv)`` pairs, then the cell heights.  The
nominal world (flat, no pushes) packs to exactly :meth:`ModelParams.to_array`, and on flat
ground every height above the ground is the same floating-point number as before, so results
keep their bits.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit
from hopper.params import (
    N_PARAMS,
    P_N_PUSHES,
    P_TERRAIN,
    P_TERRAIN_EDGE,
    P_TERRAIN_OFFSET,
    P_TERRAIN_WIDTH,
    TERRAIN_FLAT,
    TERRAIN_STEPS,
    ModelParams,
)

__all__ = [
    "FLAT",
    "N_CELLS",
    "VARIED_PARAMETERS",
    "Push",
    "StepTerrain",
    "World",
    "changed_plant",
    "ground_height",
    "ground_heights",
    "pack",
    "pack_rows",
    "parse_param",
    "parse_push",
    "parse_terrain",
]

#: Cells of a step terrain: k in [-CELL_OFFSET, N_CELLS - CELL_OFFSET) (model.md §11).
N_CELLS = 20000
CELL_OFFSET = 10000


@njit(cache=True)
def _cell(k: int, p: np.ndarray) -> float:
    if k < -CELL_OFFSET or k >= N_CELLS - CELL_OFFSET:
        return 0.0
    return p[int(p[P_TERRAIN_OFFSET]) + k + CELL_OFFSET]


@njit(cache=True)
def ground_height(x: float, p: np.ndarray) -> float:
    """Ground height ``h(x)`` [m] at horizontal position ``x`` [m] (model.md §11).

    ``p`` is a packed vector (:func:`pack`); flat ground returns exactly 0.0.
    """
    if p[P_TERRAIN] == TERRAIN_FLAT or not math.isfinite(x):
        return 0.0
    w = p[P_TERRAIN_WIDTH]
    half = 0.5 * p[P_TERRAIN_EDGE]
    k = int(math.floor(x / w))
    s = x - k * w
    h_k = _cell(k, p)
    if s < half:
        # Ramp from the left neighbour across the boundary at k W.
        h_l = _cell(k - 1, p)
        return h_l + (h_k - h_l) * (s + half) / (2.0 * half)
    if s > w - half:
        h_r = _cell(k + 1, p)
        return h_k + (h_r - h_k) * (s - (w - half)) / (2.0 * half)
    return h_k


@njit(cache=True)
def _heights(x: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = ground_height(x[i], p)


def ground_heights(x: np.ndarray | float, packed: np.ndarray) -> np.ndarray:
    """``h(x)`` [m] for an array of positions ``x`` [m] (any shape) under a packed world."""
    xs = np.asarray(x, dtype=np.float64)
    out = np.empty(xs.size)
    _heights(np.ascontiguousarray(xs.reshape(-1)), np.asarray(packed, dtype=np.float64), out)
    return out.reshape(xs.shape)


def _number(option: str, key: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{option}: {key}={text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{option}: {key}={text!r} must be finite")
    return v


@dataclass(frozen=True)
class StepTerrain:
    """Random steps (model.md §11): ``steps:height=H,width=W,seed=S[,edge=E]``."""

    height: float = field(metadata={"unit": "m", "doc": "H: cell heights are U[-H, H]"})
    width: float = field(metadata={"unit": "m", "doc": "W: cell width"})
    seed: int = field(metadata={"doc": "S: numpy.random.default_rng(S) draws the cells"})
    edge: float = field(
        default=0.02, metadata={"unit": "m", "source": "model.md §11", "doc": "E: ramp width"}
    )

    def __post_init__(self) -> None:
        for name in ("height", "width", "edge"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise ValueError(f"terrain {name}={v!r} must be a finite number of metres")
        if self.height < 0:
            raise ValueError(f"terrain height={self.height!r} must be >= 0 m")
        if not self.width > 0:
            raise ValueError(f"terrain width={self.width!r} must be > 0 m")
        if not 0 < self.edge <= self.width:
            raise ValueError(
                f"terrain edge={self.edge!r} must be > 0 m and at most the width {self.width!r} m"
            )
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise ValueError(f"terrain seed={self.seed!r} must be a non-negative integer")

    def cell_heights(self) -> np.ndarray:
        """``(N_CELLS,)`` heights [m] of cells ``k = -10000 .. 9999`` (index ``k + 10000``)."""
        u = np.random.default_rng(self.seed).random(N_CELLS)
        h = self.height * (2.0 * u - 1.0)
        h[CELL_OFFSET - 1] = 0.0  # h_{-1} and h_0: the drop lands on level ground
        h[CELL_OFFSET] = 0.0
        return h

    def spec(self) -> str:
        """The ``--terrain`` text that gives this terrain."""
        return (
            f"steps:height={self.height:g},width={self.width:g},seed={self.seed},edge={self.edge:g}"
        )

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "steps", **dataclasses.asdict(self)}


@dataclass(frozen=True)
class Push:
    """At ``time`` every point of the robot gains ``dv`` of horizontal velocity (model.md §11)."""

    time: float = field(metadata={"unit": "s"})
    dv: float = field(metadata={"unit": "m/s"})

    def __post_init__(self) -> None:
        if not (isinstance(self.time, int | float) and math.isfinite(self.time) and self.time >= 0):
            raise ValueError(f"push time={self.time!r} must be a finite number of seconds >= 0")
        if not (isinstance(self.dv, int | float) and math.isfinite(self.dv)):
            raise ValueError(f"push dv={self.dv!r} must be a finite number of m/s")

    def spec(self) -> str:
        return f"{self.time:g}:{self.dv:g}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class World:
    """Terrain (``None``: flat ground) and pushes (sorted by time) around the plant."""

    terrain: StepTerrain | None = None
    pushes: tuple[Push, ...] = ()

    def __post_init__(self) -> None:
        if self.terrain is not None and not isinstance(self.terrain, StepTerrain):
            raise TypeError("terrain must be a StepTerrain or None (flat)")
        pushes = tuple(self.pushes)
        if not all(isinstance(q, Push) for q in pushes):
            raise TypeError("pushes must be Push instances")
        object.__setattr__(self, "pushes", tuple(sorted(pushes, key=lambda q: q.time)))

    @property
    def nominal(self) -> bool:
        """Flat ground and no pushes: the paper's world."""
        return self.terrain is None and not self.pushes

    def terrain_spec(self) -> str:
        return "flat" if self.terrain is None else self.terrain.spec()

    def to_dict(self) -> dict[str, Any]:
        return {
            "terrain": None if self.terrain is None else self.terrain.to_dict(),
            "terrain_spec": self.terrain_spec(),
            "pushes": [q.to_dict() for q in self.pushes],
        }


#: The paper's world: flat ground, no pushes.
FLAT = World()


def pack(model: ModelParams, world: World | None = None) -> np.ndarray:
    """The packed vector the compiled kernel reads: plant, then pushes, then cell heights.

    ``world=None`` (or :data:`FLAT`) gives exactly ``model.to_array()``.
    """
    head = model.to_array()
    if world is None or world.nominal:
        return head
    pushes = np.array([(q.time, q.dv) for q in world.pushes], dtype=np.float64).reshape(-1)
    head[P_N_PUSHES] = len(world.pushes)
    parts = [head, pushes]
    if world.terrain is not None:
        head[P_TERRAIN] = TERRAIN_STEPS
        head[P_TERRAIN_WIDTH] = world.terrain.width
        head[P_TERRAIN_EDGE] = world.terrain.edge
        head[P_TERRAIN_OFFSET] = N_PARAMS + pushes.size
        parts.append(world.terrain.cell_heights())
    return np.ascontiguousarray(np.concatenate(parts))


def pack_rows(packed: Iterable[np.ndarray]) -> np.ndarray:
    """Stack packed vectors of different lengths into one ``(n, K)`` array (zero padded), for
    batches whose rows see different plants or worlds."""
    rows = [np.asarray(r, dtype=np.float64) for r in packed]
    if not rows:
        raise ValueError("at least one packed plant is needed")
    out = np.zeros((len(rows), max(r.size for r in rows)))
    for i, r in enumerate(rows):
        out[i, : r.size] = r
    return out


def parse_terrain(text: str, option: str = "--terrain") -> StepTerrain | None:
    """``flat`` -> ``None``; ``steps:height=H,width=W,seed=S[,edge=E]`` -> :class:`StepTerrain`.

    Raises ``ValueError`` naming ``option``, the bad part and what is allowed.
    """
    t = text.strip()
    if t == "flat":
        return None
    kind, sep, rest = t.partition(":")
    if kind != "steps" or not sep:
        raise ValueError(
            f"{option}={text!r}: allowed 'flat' or 'steps:height=H,width=W,seed=S[,edge=E]'"
        )
    values: dict[str, str] = {}
    for part in rest.split(","):
        key, eq, val = part.partition("=")
        key = key.strip()
        if not eq or key not in ("height", "width", "seed", "edge"):
            raise ValueError(
                f"{option}={text!r}: {part!r} is not one of height=H, width=W, seed=S, edge=E"
            )
        if key in values:
            raise ValueError(f"{option}={text!r}: {key} is given twice")
        values[key] = val.strip()
    missing = [k for k in ("height", "width", "seed") if k not in values]
    if missing:
        raise ValueError(f"{option}={text!r}: missing {', '.join(missing)}")
    try:
        seed = int(values["seed"])
    except ValueError:
        raise ValueError(f"{option}={text!r}: seed={values['seed']!r} is not an integer") from None
    try:
        return StepTerrain(
            height=_number(option, "height", values["height"]),
            width=_number(option, "width", values["width"]),
            seed=seed,
            edge=_number(option, "edge", values["edge"]) if "edge" in values else 0.02,
        )
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(option) else f"{option}={text!r}: {msg}") from None


def parse_push(text: str, option: str = "--push") -> Push:
    """``T:DV`` (seconds, m/s) -> :class:`Push`."""
    t, sep, dv = text.partition(":")
    if not sep:
        raise ValueError(f"{option}={text!r}: expected T:DV (time in s, velocity change in m/s)")
    try:
        return Push(time=_number(option, "T", t.strip()), dv=_number(option, "DV", dv.strip()))
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(option) else f"{option}={text!r}: {msg}") from None


#: The plant parameters that the robustness suite changes and domain randomisation draws
#: (model.md §4 names): the masses, inertias, stiffnesses and dampings a real machine misses.
VARIED_PARAMETERS = ("M", "m", "J", "J1", "K_L", "K_G", "B_G", "B_L2")

#: Plant fields that ``--param`` may change (the numbers of model.md §4).
PARAM_NAMES = tuple(
    f.name
    for f in dataclasses.fields(ModelParams)
    if f.name not in ("ground_law", "leg_arrangement")
)


def parse_param(text: str, option: str = "--param") -> tuple[str, float]:
    """``NAME=VALUE`` -> ``(name, value)`` for a numeric field of :class:`ModelParams`."""
    name, eq, value = text.partition("=")
    name = name.strip()
    if not eq:
        raise ValueError(f"{option}={text!r}: expected NAME=VALUE")
    if name not in PARAM_NAMES:
        raise ValueError(f"{option}={text!r}: {name!r} is not a plant parameter; allowed: "
                         f"{', '.join(PARAM_NAMES)}")  # fmt: skip
    return name, _number(option, name, value.strip())


def changed_plant(
    model: ModelParams, changes: Iterable[tuple[str, float]], option: str = "--param"
) -> ModelParams:
    """``model`` with the named fields replaced; a non-physical value raises ``ValueError``
    naming ``option`` (e.g. a mass <= 0, a negative stiffness)."""
    d = dict(changes)
    if not d:
        return model
    try:
        return model.replace(**d)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None
