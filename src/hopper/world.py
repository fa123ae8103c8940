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
* :func:`changed_plant`: any field of :class:`hopper.params.ModelParams` by name;
* :class:`SensorNoise` and ``World.delay``: what a sampled controller sees and when its controls
  act (beyond model.md §11).  At the ``k``-th sample (``t = k P`` for a control period ``P``)
  the controller reads the state plus Gaussian noise, ``x_j + s sigma_j n_kj`` with ``sigma`` the
  per-state vector :data:`SENSOR_NOISE_STD` and ``s`` a scale factor; ``n_kj`` is a standard
  normal drawn by a counter-based generator from the seed, the bits of the trajectory's own
  start ``x0``, ``k`` and ``j`` (:func:`hopper.sensing.standard_normal`), so a start sees the
  same noise however a batch is split or run.  With a delay ``D = d P`` (``d`` a whole number),
  the controls applied on ``[k P, (k + 1) P)`` are those computed from the sample at
  ``(k - d) P``; before ``d`` periods have passed, those computed at ``t = 0`` are applied.
  Both need a sampled controller (``control_period > 0``).

The compiled kernel sees a world through the packed parameter vector (:func:`pack`): the plant's
``N_PARAMS`` header, then the pushes as ``(time, dv)`` pairs, then the sensing block (if the
world has noise or a delay; layout ``S_*`` of :mod:`hopper.params`), then the cell heights.  The
nominal world (flat, no pushes, no noise or delay) packs to exactly :meth:`ModelParams.to_array`,
a world without sensing packs as it did before sensing existed, and on flat ground every height
above the ground is the same floating-point number as before, so results keep their bits.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit_noalloc
from hopper.params import (
    N_SENSING,
    P_N_PUSHES,
    P_TERRAIN,
    P_TERRAIN_EDGE,
    P_TERRAIN_OFFSET,
    P_TERRAIN_WIDTH,
    S_DELAY,
    S_MARK,
    S_NOISE,
    S_SEED,
    S_STD,
    SENSING_MARK,
    TERRAIN_FLAT,
    TERRAIN_STEPS,
    ModelParams,
)

__all__ = [
    "FLAT",
    "N_CELLS",
    "SENSOR_NOISE_STD",
    "VARIED_PARAMETERS",
    "Push",
    "SensorNoise",
    "StepTerrain",
    "World",
    "changed_plant",
    "check_sensing",
    "ground_height",
    "ground_heights",
    "pack",
    "pack_rows",
    "parse_delay",
    "parse_obs_noise",
    "parse_param",
    "parse_push",
    "parse_terrain",
]

#: Cells of a step terrain: k in [-CELL_OFFSET, N_CELLS - CELL_OFFSET) (model.md §11).
N_CELLS = 20000
CELL_OFFSET = 10000


@njit_noalloc
def _cell(k: int, p: np.ndarray) -> float:
    if k < -CELL_OFFSET or k >= N_CELLS - CELL_OFFSET:
        return 0.0
    return p[int(p[P_TERRAIN_OFFSET]) + k + CELL_OFFSET]


@njit_noalloc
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


@njit_noalloc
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


#: Standard deviations of the observation noise at scale 1, per state in :mod:`hopper.state`
#: order (x_ft, y_ft, theta, phi, r [m, m, rad, rad, m]; x_ft_dot, y_ft_dot, theta_dot, phi_dot,
#: r_dot [m/s, m/s, rad/s, rad/s, m/s]; a, x_td [m]).  Chosen as plausible for a small legged
#: robot, not measured: 0.01 rad (0.6 degrees) is the attitude error of a good IMU estimate and
#: well above a joint encoder's; 1 mm the error of a leg-length sensor and of the foot height
#: from kinematics; the rates are estimated (differentiated positions, IMU fusion) and noisier,
#: 0.05 m/s and 0.1 rad/s at a 100 Hz control rate.  ``a`` (the actuator's own position) and
#: ``x_td`` (the ground model's anchor) are not sensed quantities: no noise.
SENSOR_NOISE_STD = (0.001, 0.001, 0.01, 0.01, 0.001, 0.05, 0.05, 0.1, 0.1, 0.05, 0.0, 0.0)
_STD_UNIT = "m, m, rad, rad, m, m/s, m/s, rad/s, rad/s, m/s, m, m (hopper.state order)"
#: Seeds of the noise are stored exactly in the packed float64 vector: below 2**53.
MAX_NOISE_SEED = 2**53 - 1
#: Why noise and delay need a sampled controller (the first words of their errors).
NEEDS_SAMPLED = (
    "needs a sampled controller (control_period > 0): its controls are computed from the "
    "sensed state at every multiple of the period"
)


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian noise on the state a sampled controller reads: ``scale * std[j]`` per state.

    At the ``k``-th sample of a trajectory started at ``x0`` the controller reads
    ``x_j + scale * std[j] * n`` with ``n`` the standard normal
    :func:`hopper.sensing.standard_normal` of ``(seed, x0, k, j)``: independent across samples,
    states and starts, the same wherever the start is simulated.  The plant is not affected.
    """

    scale: float = field(
        default=1.0, metadata={"unit": "1", "doc": "multiplies every standard deviation"}
    )
    seed: int = field(default=0, metadata={"doc": "S: seed of the counter-based generator"})
    std: tuple[float, ...] = field(
        default=SENSOR_NOISE_STD,
        metadata={"unit": _STD_UNIT, "source": "decided (see SENSOR_NOISE_STD)",
                  "doc": "standard deviations at scale 1"},
    )  # fmt: skip

    def __post_init__(self) -> None:
        v = self.scale
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ValueError(f"noise scale={v!r} must be a finite number >= 0")
        s = self.seed
        if not (isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= MAX_NOISE_SEED):
            raise ValueError(f"noise seed={s!r} must be an integer in [0, 2**53)")
        std = tuple(float(e) for e in self.std)
        if len(std) != 12 or not all(math.isfinite(e) and e >= 0 for e in std):
            raise ValueError(f"noise std={self.std!r} must be 12 finite numbers >= 0")
        object.__setattr__(self, "std", std)

    def deviations(self) -> np.ndarray:
        """``(12,)`` standard deviations [SI] actually applied: ``scale * std``."""
        return self.scale * np.asarray(self.std, dtype=np.float64)

    def spec(self) -> str:
        """The ``--obs-noise`` text that gives this noise (with the default ``std``)."""
        return f"{self.scale:g},seed={self.seed}"

    def to_dict(self) -> dict[str, Any]:
        return {"scale": self.scale, "seed": self.seed, "std": list(self.std)}


@dataclass(frozen=True)
class World:
    """Terrain (``None``: flat ground) and pushes (sorted by time) around the plant, and what a
    sampled controller senses (``sensor_noise``) and how late its controls act (``delay``)."""

    terrain: StepTerrain | None = None
    pushes: tuple[Push, ...] = ()
    sensor_noise: SensorNoise | None = None
    delay: float = field(
        default=0.0,
        metadata={"unit": "s", "doc": "D: controls computed at t act from t + D; a whole "
                  "number of control periods"},
    )  # fmt: skip

    def __post_init__(self) -> None:
        if self.terrain is not None and not isinstance(self.terrain, StepTerrain):
            raise TypeError("terrain must be a StepTerrain or None (flat)")
        pushes = tuple(self.pushes)
        if not all(isinstance(q, Push) for q in pushes):
            raise TypeError("pushes must be Push instances")
        object.__setattr__(self, "pushes", tuple(sorted(pushes, key=lambda q: q.time)))
        if self.sensor_noise is not None and not isinstance(self.sensor_noise, SensorNoise):
            raise TypeError("sensor_noise must be a SensorNoise or None")
        d = self.delay
        if not (isinstance(d, int | float) and math.isfinite(d) and d >= 0):
            raise ValueError(f"delay={d!r} must be a finite number of seconds >= 0")

    @property
    def nominal(self) -> bool:
        """Flat ground, no pushes, no noise and no delay: the paper's world."""
        return self.terrain is None and not self.pushes and not self.sensing

    @property
    def sensing(self) -> bool:
        """Observation noise (even at scale 0) or a positive delay: needs a sampled controller."""
        return self.sensor_noise is not None or self.delay > 0

    def terrain_spec(self) -> str:
        return "flat" if self.terrain is None else self.terrain.spec()

    def sensing_text(self) -> str:
        """``obs-noise x1 (seed 0), delay 10 ms`` style summary; empty without sensing."""
        parts = []
        if self.sensor_noise is not None:
            parts.append(f"obs-noise x{self.sensor_noise.scale:g} (seed {self.sensor_noise.seed})")
        if self.delay > 0:
            parts.append(f"delay {1000 * self.delay:g} ms")
        return ", ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "terrain": None if self.terrain is None else self.terrain.to_dict(),
            "terrain_spec": self.terrain_spec(),
            "pushes": [q.to_dict() for q in self.pushes],
        }
        # Only a world with sensing records it, so that every earlier record (and the cache
        # keys made from them) stays the same.
        if self.sensing:
            d["sensor_noise"] = None if self.sensor_noise is None else self.sensor_noise.to_dict()
            d["delay"] = self.delay
        return d

    def sensing_block(self) -> np.ndarray:
        """The ``(N_SENSING,)`` block of the packed vector (layout ``S_*`` of hopper.params)."""
        block = np.zeros(N_SENSING)
        block[S_MARK] = SENSING_MARK
        block[S_DELAY] = self.delay
        if self.sensor_noise is not None:
            block[S_SEED] = float(self.sensor_noise.seed)
            block[S_NOISE] = 1.0
            block[S_STD:] = self.sensor_noise.deviations()
        return block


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
    if world.sensing:
        parts.append(world.sensing_block())
    if world.terrain is not None:
        head[P_TERRAIN] = TERRAIN_STEPS
        head[P_TERRAIN_WIDTH] = world.terrain.width
        head[P_TERRAIN_EDGE] = world.terrain.edge
        head[P_TERRAIN_OFFSET] = sum(part.size for part in parts)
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


def check_sensing(world: World, control_period: float) -> None:
    """``ValueError`` unless ``world``'s noise and delay can act on a controller sampled every
    ``control_period`` [s] (0: evaluated at every stage): it must be sampled, and the delay a
    whole number of periods."""
    if not world.sensing:
        return
    if not control_period > 0:
        raise ValueError(f"sensor noise and delay: {NEEDS_SAMPLED}")
    check_delay(world.delay, control_period)


def check_delay(delay: float, control_period: float) -> None:
    """``ValueError`` unless ``delay`` [s] is a whole number of ``control_period`` [s]."""
    k = round(delay / control_period)
    if abs(k * control_period - delay) > 1e-9 * max(1.0, delay):
        raise ValueError(
            f"delay={delay!r} s must be a whole number of the controller's control period "
            f"{control_period!r} s"
        )


def parse_obs_noise(text: str, option: str = "--obs-noise") -> SensorNoise:
    """``SCALE[,seed=S]`` -> :class:`SensorNoise` (``SCALE`` times :data:`SENSOR_NOISE_STD`)."""
    scale_text, _, rest = text.strip().partition(",")
    seed = 0
    if rest:
        key, eq, val = rest.partition("=")
        if key.strip() != "seed" or not eq:
            raise ValueError(f"{option}={text!r}: expected SCALE[,seed=S]")
        try:
            seed = int(val.strip())
        except ValueError:
            raise ValueError(f"{option}={text!r}: seed={val.strip()!r} is not an integer") from None
    try:
        return SensorNoise(scale=_number(option, "SCALE", scale_text.strip()), seed=seed)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(option) else f"{option}={text!r}: {msg}") from None


def parse_delay(text: str, option: str = "--delay") -> float:
    """``SECONDS`` -> the actuation delay [s] (finite, >= 0)."""
    d = _number(option, "SECONDS", text.strip())
    if d < 0:
        raise ValueError(f"{option}={text!r}: must be >= 0 s")
    return d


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
