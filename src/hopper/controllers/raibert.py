"""Raibert's hopping controller: the paper's autonomous form (§5.1) and the state machine.

Both share the three servos of Raibert (1984/1986) as reconstructed by Tedrake
(``StateMachineControl.m``) and the paper's §5.1 (``spec/model.md`` §5):

* FLIGHT: foot placement, ``u0 = k_fp [theta + asin(x_dot T_s/(2r) + k_xdot (x_dot - x_dot_d)/r)]
  + b_fp theta_dot``, actuator retracts at ``v_retract``;
* COMPRESSION and THRUST: body attitude, ``u0 = k_att (theta/2 - phi) - b_att phi_dot``; the
  actuator extends at ``v_thrust`` during COMPRESSION and holds during THRUST;
* OTHER (stance with the leg fully extended): no torque, actuator holds.

The autonomous form reads the phase off the state alone (paper §5.1); the state machine keeps it
as a discrete mode that changes only at events (touchdown, bottom, full extension, lift-off),
so that it cannot chatter between phases.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit_noalloc
from hopper.params import P_rs0
from hopper.state import (
    PHI,
    PHI_DOT,
    R_DOT,
    THETA,
    THETA_DOT,
    X_FT,
    Y_FT,
    R,
    body_com_x_velocity,
    com_velocity,
    wrap_angle,
)
from hopper.world import ground_height

# Phases / modes (shared by the autonomous classification and the state machine).
FLIGHT = 0
COMPRESSION = 1
THRUST = 2
OTHER = 3
PHASE_NAMES = ("flight", "compression", "thrust", "other")

# Layout of the packed gain vector.
G_K_FP = 0
G_B_FP = 1
G_K_ATT = 2
G_B_ATT = 3
G_K_XDOT = 4
G_T_S = 5
G_XDOT_D = 6
G_V_THRUST = 7
G_V_RETRACT = 8
G_XDOT_WHOLE_COM = 9  # 0: body-COM x_dot (Tedrake), 1: whole-robot COM x_dot
G_TORQUE_LIMIT = 10  # |u0| limit [N m]; inf = none
N_GAINS = 11

_SRC_GAINS = "Tedrake, StateMachineControl.m; spec/model.md §5"
_SRC_V = "spec/model.md §5, decided (no source gives them)"


def _g(default: Any, unit: str, source: str) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source})


@dataclass(frozen=True)
class RaibertGains:
    """Gains of the Raibert controller (``spec/model.md`` §5)."""

    k_fp: float = _g(153.0, "N m/rad", _SRC_GAINS)
    b_fp: float = _g(14.0, "N m s/rad", _SRC_GAINS)
    k_att: float = _g(153.0, "N m/rad", _SRC_GAINS)
    b_att: float = _g(14.0, "N m s/rad", _SRC_GAINS)
    k_xdot: float = _g(0.01, "s", _SRC_GAINS)
    T_s: float = _g(0.425, "s", _SRC_GAINS)
    xdot_d: float = _g(0.0, "m/s", "paper §3: balance, no forward speed")
    v_thrust: float = _g(0.2, "m/s", _SRC_V)
    v_retract: float = _g(-0.2, "m/s", _SRC_V)
    xdot_source: str = _g("body", "-", "Tedrake's controller uses the body COM")
    #: |u0| limit; None (the default) for none, as model.md §5 says for this controller.
    torque_limit: float | None = _g(None, "N m", "model.md §5: no limit for this controller")

    def __post_init__(self) -> None:
        if self.xdot_source not in ("body", "com"):
            raise ValueError(
                f"xdot_source={self.xdot_source!r} is not allowed; choose 'body' or 'com'"
            )
        if self.torque_limit is not None and not self.torque_limit > 0:
            raise ValueError(f"torque_limit={self.torque_limit!r} must be > 0 (None for none)")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and math.isnan(v):
                raise ValueError(f"{f.name}={v!r} must not be NaN")

    def to_array(self) -> np.ndarray:
        """Pack into the ``(N_GAINS,)`` vector read by the compiled kernel."""
        g = np.zeros(N_GAINS)
        g[G_K_FP] = self.k_fp
        g[G_B_FP] = self.b_fp
        g[G_K_ATT] = self.k_att
        g[G_B_ATT] = self.b_att
        g[G_K_XDOT] = self.k_xdot
        g[G_T_S] = self.T_s
        g[G_XDOT_D] = self.xdot_d
        g[G_V_THRUST] = self.v_thrust
        g[G_V_RETRACT] = self.v_retract
        g[G_XDOT_WHOLE_COM] = 1.0 if self.xdot_source == "com" else 0.0
        g[G_TORQUE_LIMIT] = math.inf if self.torque_limit is None else self.torque_limit
        return g

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@njit_noalloc
def autonomous_phase(x: np.ndarray, p: np.ndarray) -> int:
    """Phase read off the state (paper §5.1): FLIGHT, COMPRESSION, THRUST or OTHER.

    Flight is ``y_ft > h(x_ft)``: the foot above the ground under it (model.md §11).
    """
    if x[Y_FT] > ground_height(x[X_FT], p):
        return FLIGHT
    if x[R_DOT] < 0.0:
        return COMPRESSION
    if x[R] < p[P_rs0]:
        return THRUST
    return OTHER


@njit_noalloc
def next_mode(mode: int, x: np.ndarray, p: np.ndarray) -> int:
    """State-machine transition, checked at the end of each integrator step.

    FLIGHT -> COMPRESSION at touchdown (``y_ft <= 0``); COMPRESSION -> THRUST at the bottom
    (``r_dot >= 0``); THRUST -> OTHER at full extension (``r >= r_s0``); any stance mode ->
    FLIGHT at lift-off (``y_ft > 0``).
    """
    h = ground_height(x[X_FT], p)
    if mode == FLIGHT:
        if x[Y_FT] <= h:
            return COMPRESSION
        return FLIGHT
    if x[Y_FT] > h:
        return FLIGHT
    if mode == COMPRESSION and x[R_DOT] >= 0.0:
        return THRUST
    if mode == THRUST and x[R] >= p[P_rs0]:
        return OTHER
    return mode


@njit_noalloc
def raibert_control(
    phase: int, x: np.ndarray, gains: np.ndarray, p: np.ndarray
) -> tuple[float, float]:
    """Controls ``(u0 [N m], u1 [m/s])`` of the Raibert servos for the given phase."""
    theta = wrap_angle(x[THETA])
    if phase == FLIGHT:
        if gains[G_XDOT_WHOLE_COM] != 0.0:
            xdot, _ = com_velocity(x, p)
        else:
            xdot = body_com_x_velocity(x, p)
        r = x[R]
        arg = xdot * gains[G_T_S] / (2.0 * r) + gains[G_K_XDOT] * (xdot - gains[G_XDOT_D]) / r
        arg = min(max(arg, -1.0), 1.0)
        u0 = gains[G_K_FP] * (theta + math.asin(arg)) + gains[G_B_FP] * x[THETA_DOT]
        u1 = gains[G_V_RETRACT]
    elif phase == COMPRESSION or phase == THRUST:
        phi = wrap_angle(x[PHI])
        u0 = gains[G_K_ATT] * (0.5 * theta - phi) - gains[G_B_ATT] * x[PHI_DOT]
        u1 = gains[G_V_THRUST] if phase == COMPRESSION else 0.0
    else:
        u0 = 0.0
        u1 = 0.0
    limit = gains[G_TORQUE_LIMIT]
    u0 = min(max(u0, -limit), limit)
    return u0, u1
