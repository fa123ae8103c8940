"""Named indices into the 12-value simulation state, angle wrapping, COM kinematics, mirroring.

State layout (``spec/model.md`` §1)::

    0 x_ft     foot x [m]            5 x_ft_dot   [m/s]
    1 y_ft     foot y [m]            6 y_ft_dot   [m/s]
    2 theta    leg angle [rad]       7 theta_dot  [rad/s]
    3 phi      body angle [rad]      8 phi_dot    [rad/s]
    4 r        leg length [m]        9 r_dot      [m/s]
    10 a       leg actuator position [m]  (a_dot = u1)
    11 x_td    horizontal ground-spring anchor [m] (``anchored`` ground law only)

The first ten values are the paper's ``x = [q, q_dot]``; the network never sees ``a`` or
``x_td``.  Angles are absolute, measured from vertical, positive when the distal point lies to
+x (``e(theta) = (sin theta, cos theta)`` points from foot to hip).
"""

from __future__ import annotations

import math

import numpy as np

from hopper._jit import njit_noalloc
from hopper.params import P_M, P_m, P_r1, P_r2

X_FT = 0
Y_FT = 1
THETA = 2
PHI = 3
R = 4
X_FT_DOT = 5
Y_FT_DOT = 6
THETA_DOT = 7
PHI_DOT = 8
R_DOT = 9
A = 10
X_TD = 11
N_STATE = 12

STATE_NAMES = (
    "x_ft",
    "y_ft",
    "theta",
    "phi",
    "r",
    "x_ft_dot",
    "y_ft_dot",
    "theta_dot",
    "phi_dot",
    "r_dot",
    "a",
    "x_td",
)
STATE_UNITS = ("m", "m", "rad", "rad", "m", "m/s", "m/s", "rad/s", "rad/s", "m/s", "m", "m")
#: Signs of the state's entries under the reflection x -> -x (model.md §2): horizontal
#: positions and velocities, angles and angular rates change sign; heights, the leg and the
#: actuator do not.  The plant, the drop distribution and the success criteria are invariant.
MIRROR_SIGNS = np.array([-1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0])

TWO_PI = 2.0 * math.pi


@njit_noalloc
def wrap_angle(angle: float) -> float:
    """Wrap an angle [rad] to ``[-pi, pi)``."""
    return angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """:func:`wrap_angle` elementwise, the same operations (a new array)."""
    return angles - TWO_PI * np.floor((angles + math.pi) / TWO_PI)


@njit_noalloc
def com_position(x: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """Whole-robot COM ``(x_com, y_com)`` [m] of one state ``x`` (12,), ``p`` packed params."""
    M = p[P_M]
    m = p[P_m]
    r1 = p[P_r1]
    r2 = p[P_r2]
    st = math.sin(x[THETA])
    ct = math.cos(x[THETA])
    sp = math.sin(x[PHI])
    cp = math.cos(x[PHI])
    r = x[R]
    x_com = x[X_FT] + ((m * r1 + M * r) * st + M * r2 * sp) / (m + M)
    y_com = x[Y_FT] + ((m * r1 + M * r) * ct + M * r2 * cp) / (m + M)
    return x_com, y_com


@njit_noalloc
def com_velocity(x: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """Whole-robot COM velocity ``(x_com_dot, y_com_dot)`` [m/s] of one state ``x`` (12,)."""
    M = p[P_M]
    m = p[P_m]
    r1 = p[P_r1]
    r2 = p[P_r2]
    st = math.sin(x[THETA])
    ct = math.cos(x[THETA])
    sp = math.sin(x[PHI])
    cp = math.cos(x[PHI])
    r = x[R]
    td = x[THETA_DOT]
    pd = x[PHI_DOT]
    rd = x[R_DOT]
    mu = m * r1 + M * r
    vx = x[X_FT_DOT] + (M * rd * st + mu * td * ct + M * r2 * pd * cp) / (m + M)
    vy = x[Y_FT_DOT] + (M * rd * ct - mu * td * st - M * r2 * pd * sp) / (m + M)
    return vx, vy


@njit_noalloc
def body_com_x_velocity(x: np.ndarray, p: np.ndarray) -> float:
    """Horizontal velocity of the body COM [m/s] (the x-dot of Tedrake's Raibert controller)."""
    return (
        x[X_FT_DOT]
        + x[R_DOT] * math.sin(x[THETA])
        + x[R] * x[THETA_DOT] * math.cos(x[THETA])
        + p[P_r2] * x[PHI_DOT] * math.cos(x[PHI])
    )


@njit_noalloc
def body_clearance(x: np.ndarray, p: np.ndarray) -> float:
    """Lowest of the hip height and the body-COM height [m] (metric.md §2 "body clear")."""
    hip_y = x[Y_FT] + x[R] * math.cos(x[THETA])
    body_y = hip_y + p[P_r2] * math.cos(x[PHI])
    return min(hip_y, body_y)


def com_positions(states: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Whole-robot COM of a batch: ``states`` (..., 12) -> (..., 2) [m]."""
    states = np.asarray(states, dtype=np.float64)
    flat = states.reshape(-1, N_STATE)
    out = np.empty((flat.shape[0], 2))
    for i in range(flat.shape[0]):
        out[i] = com_position(flat[i], params)
    return out.reshape(states.shape[:-1] + (2,))


def mirror(states: np.ndarray) -> np.ndarray:
    """Mirror states in the vertical plane x -> -x: (x, theta, phi) and their rates change sign.

    ``states`` (..., 12) -> (..., 12).  The dynamics are symmetric under this map when the hip
    torque is negated (u1 is unchanged).
    """
    out = np.array(states, dtype=np.float64, copy=True)
    for i in (X_FT, THETA, PHI, X_FT_DOT, THETA_DOT, PHI_DOT, X_TD):
        out[..., i] = -out[..., i]
    return out
