"""Model parameters of Raibert's planar one-legged hopper, with units and sources.

The numbers follow ``spec/model.md`` §4 (Raibert 1984, IEEE Trans. SMC 14(3):451-463, and
Tedrake's re-implementation of the same plant, Drake's ``HopperPlant.m``).  Every field of
:class:`ModelParams` carries its unit and source in the dataclass field metadata, so that the
parameters can be printed, recorded with every result, and checked.

The compiled kernel does not see the dataclass: :meth:`ModelParams.to_array` packs it into a flat
``float64`` vector whose layout is given by the ``P_*`` index constants below (numba treats
module-level integers as compile-time constants).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# --- layout of the packed parameter vector used by the compiled kernel -------------------
P_M = 0  # body mass [kg]
P_m = 1  # leg mass [kg]
P_J = 2  # body inertia about body COM [kg m^2]
P_J1 = 3  # leg inertia about leg COM [kg m^2]
P_r1 = 4  # foot -> leg COM [m]
P_r2 = 5  # hip -> body COM [m]
P_rs0 = 6  # leg spring rest length [m]
P_KL = 7  # leg spring [N/m]
P_KL2 = 8  # mechanical stop spring [N/m]
P_BL2 = 9  # mechanical stop damper [N s/m]
P_KG = 10  # ground spring [N/m]
P_BG = 11  # ground damper [N s/m]
P_g = 12  # gravity [m/s^2]
P_GROUND_LAW = 13  # GROUND_TEDRAKE or GROUND_ANCHORED
P_LEG_ARRANGEMENT = 14  # LEG_SERIES or LEG_FIXED_STOP
P_A_MIN = 15  # actuator lower limit [m]
P_A_MAX = 16  # actuator upper limit [m]
# The world around the plant (:mod:`hopper.world`, model.md §11); all zero for the nominal
# flat ground without pushes, which is what :meth:`ModelParams.to_array` packs.
P_TERRAIN = 17  # TERRAIN_FLAT or TERRAIN_STEPS
P_TERRAIN_WIDTH = 18  # cell width W [m]
P_TERRAIN_EDGE = 19  # width E of the ramp between cells [m]
P_TERRAIN_OFFSET = 20  # index of the first cell height in the packed vector
P_N_PUSHES = 21  # number of pushes; (time [s], dv [m/s]) pairs follow at N_PARAMS
N_PARAMS = 22

# A sensing block (:class:`hopper.world.SensorNoise` and the actuation delay of
# :class:`hopper.world.World`) follows the pushes when the world has one, before any cell
# heights; the nominal vector and every world without sensing pack exactly as without it.
S_MARK = 0  # SENSING_MARK: says that the block is there
S_SEED = 1  # seed S of the observation noise (an integer below 2**53)
S_DELAY = 2  # actuation delay D [s]
S_NOISE = 3  # 1.0: noise is added to the sampled state; 0.0: delay only
S_STD = 4  # 12 standard deviations of the noise, in hopper.state order
N_SENSING = S_STD + 12
SENSING_MARK = 1.0

TERRAIN_FLAT = 0.0
TERRAIN_STEPS = 1.0

GROUND_TEDRAKE = 0.0
GROUND_ANCHORED = 1.0
LEG_SERIES = 0.0
LEG_FIXED_STOP = 1.0

GROUND_LAWS = {"tedrake": GROUND_TEDRAKE, "anchored": GROUND_ANCHORED}
LEG_ARRANGEMENTS = {"series": LEG_SERIES, "fixed-stop": LEG_FIXED_STOP}

_RAIBERT = "Raibert 1984, IEEE Trans. SMC 14(3), Table I"
_TEDRAKE = "Tedrake, Drake HopperPlant.m (MATLAB era)"
_DECIDED = "spec/model.md, decided"


def _p(default: Any, unit: str, source: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc})


@dataclass(frozen=True)
class ModelParams:
    """Physical parameters of the hopper (``spec/model.md`` §4), the ``tedrake`` preset by default.

    All values are SI.  ``ground_law`` is ``"tedrake"`` (horizontal damper only, one-sided
    vertical spring-damper) or ``"anchored"`` (Raibert's 2-D spring-damper anchored at the
    touchdown point); ``leg_arrangement`` is ``"series"`` (actuator in series with the spring,
    shifting both the rest length and the stop) or ``"fixed-stop"`` (stop fixed at ``r = r_s0``,
    actuator acting as a spring preload).
    """

    M: float = _p(10.0, "kg", _RAIBERT, "body mass")
    m: float = _p(1.0, "kg", _RAIBERT, "leg mass")
    J: float = _p(10.0, "kg m^2", _RAIBERT, "body inertia about the body COM")
    J1: float = _p(1.0, "kg m^2", _RAIBERT, "leg inertia about the leg COM")
    r1: float = _p(0.5, "m", _RAIBERT, "distance foot -> leg COM")
    r2: float = _p(0.4, "m", _RAIBERT, "distance hip -> body COM")
    r_s0: float = _p(1.0, "m", _RAIBERT, "leg spring rest length (stop position at a = 0)")
    K_L: float = _p(1e3, "N/m", _RAIBERT, "leg spring stiffness")
    K_L2: float = _p(1e5, "N/m", _RAIBERT, "mechanical stop stiffness")
    B_L2: float = _p(1e3, "N s/m", _TEDRAKE, "mechanical stop damping")
    K_G: float = _p(1e4, "N/m", _RAIBERT, "ground stiffness")
    B_G: float = _p(300.0, "N s/m", _TEDRAKE, "ground damping")
    g: float = _p(9.8, "m/s^2", _RAIBERT, "gravitational acceleration")
    ground_law: str = _p("tedrake", "-", _TEDRAKE, "ground contact law: tedrake | anchored")
    leg_arrangement: str = _p("series", "-", _RAIBERT, "leg stop: series | fixed-stop")
    a_min: float = _p(0.0, "m", _DECIDED, "leg actuator lower limit")
    a_max: float = _p(0.1, "m", _DECIDED, "leg actuator upper limit")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "ground_law":
                if value not in GROUND_LAWS:
                    raise ValueError(
                        f"ground_law={value!r} is not allowed; choose one of {sorted(GROUND_LAWS)}"
                    )
            elif f.name == "leg_arrangement":
                if value not in LEG_ARRANGEMENTS:
                    raise ValueError(
                        f"leg_arrangement={value!r} is not allowed; "
                        f"choose one of {sorted(LEG_ARRANGEMENTS)}"
                    )
            elif not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{f.name}={value!r} must be a finite number")
            elif f.name in ("M", "m", "J", "J1", "r_s0", "g") and value <= 0:
                raise ValueError(f"{f.name}={value!r} must be > 0")
            elif f.name not in ("a_min", "a_max") and value < 0:
                raise ValueError(f"{f.name}={value!r} must be >= 0")
        if self.a_min > self.a_max:
            raise ValueError(f"a_min={self.a_min!r} must not exceed a_max={self.a_max!r}")

    def to_array(self) -> np.ndarray:
        """Pack into the flat ``(N_PARAMS,)`` float64 vector read by the compiled kernel."""
        arr = np.zeros(N_PARAMS, dtype=np.float64)
        arr[P_M] = self.M
        arr[P_m] = self.m
        arr[P_J] = self.J
        arr[P_J1] = self.J1
        arr[P_r1] = self.r1
        arr[P_r2] = self.r2
        arr[P_rs0] = self.r_s0
        arr[P_KL] = self.K_L
        arr[P_KL2] = self.K_L2
        arr[P_BL2] = self.B_L2
        arr[P_KG] = self.K_G
        arr[P_BG] = self.B_G
        arr[P_g] = self.g
        arr[P_GROUND_LAW] = GROUND_LAWS[self.ground_law]
        arr[P_LEG_ARRANGEMENT] = LEG_ARRANGEMENTS[self.leg_arrangement]
        arr[P_A_MIN] = self.a_min
        arr[P_A_MAX] = self.a_max
        return arr

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> ModelParams:
        return dataclasses.replace(self, **changes)

    @property
    def total_mass(self) -> float:
        """m + M [kg]."""
        return self.M + self.m


#: Named presets (``--preset``).  ``tedrake`` is the default plant of the paper's code;
#: ``raibert1984`` is Raibert's anchored 2-D ground with his damping values.
PRESETS: dict[str, ModelParams] = {
    "tedrake": ModelParams(),
    "raibert1984": ModelParams(B_L2=125.0, B_G=75.0, ground_law="anchored"),
}


def preset(name: str) -> ModelParams:
    """Return the named preset, or raise ``ValueError`` naming the allowed presets."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"preset={name!r} is not known; choose one of {sorted(PRESETS)}") from None


def describe(params: ModelParams) -> list[tuple[str, Any, str, str]]:
    """Rows ``(name, value, unit, source)`` for tables and reports."""
    return [
        (f.name, getattr(params, f.name), f.metadata["unit"], f.metadata["source"])
        for f in dataclasses.fields(params)
    ]
