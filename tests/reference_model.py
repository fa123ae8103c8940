"""A slow, literal transcription of ``spec/model.md`` §1-§3 and §5, for the tests only.

Everything here is written from the specification text, in plain Python and NumPy, without
importing ``hopper.dynamics`` or ``hopper.controllers``: the mass matrix ``D`` and the vector ``f``
are copied entry by entry from model.md §2 and solved with :func:`numpy.linalg.solve` (LU with
pivoting, not the simulator's unrolled Cholesky), the forces from §3, the Raibert controller's
autonomous form from §5.  Parameters are read by attribute name from a
:class:`hopper.params.ModelParams` (a plain frozen record), never from the packed kernel vector.

The ``fixed-stop`` leg arrangement is transcribed only where model.md states it: with the stop not
reached (``r < r_s0``) the spring acts with the actuator as a preload, ``K_L (r_s0 - r) + K_L a``.
The force with the stop engaged is left open by model.md and is not transcribed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

# State layout, model.md §1: x = [q, q_dot] with q = [x_ft, y_ft, theta, phi, r], then a, x_td.
X_FT, Y_FT, THETA, PHI, R = 0, 1, 2, 3, 4
X_FT_DOT, Y_FT_DOT, THETA_DOT, PHI_DOT, R_DOT = 5, 6, 7, 8, 9
A, X_TD = 10, 11

# Phases of model.md §5.
FLIGHT, COMPRESSION, THRUST, OTHER = 0, 1, 2, 3


# --------------------------------------------------------------------------- forces (§3)
def leg_force(r: float, r_dot: float, a: float, params: Any) -> float:
    """F_K [N], positive pushes the hip away from the foot (model.md §3)."""
    if params.leg_arrangement == "series":
        d = params.r_s0 - r + a  # spring deflection
        if d > 0:
            return params.K_L * d
        return params.K_L2 * d - params.B_L2 * r_dot
    if params.leg_arrangement == "fixed-stop":
        if r < params.r_s0:
            # Stop (fixed at r = r_s0) not reached: the spring, preloaded by the actuator.
            return params.K_L * (params.r_s0 - r) + params.K_L * a
        raise NotImplementedError("model.md §3 does not state the fixed-stop force at r >= r_s0")
    raise ValueError(f"leg_arrangement={params.leg_arrangement!r}")


def step_terrain(height: float, width: float, seed: int, edge: float = 0.02) -> Any:
    """h(x) of model.md §11's ``steps:height=H,width=W,seed=S,edge=E``, literally: cells
    [kW, (k+1)W) for k in [-10000, 9999], h_k = H (2u - 1) with u =
    default_rng(S).random(20000) indexed k + 10000, h_-1 = h_0 = 0, flat 0 beyond, a linear
    ramp of width E centred on every boundary between neighbouring cells."""
    u = np.random.default_rng(seed).random(20000)

    def cell(k: int) -> float:
        if k in (-1, 0) or not -10000 <= k <= 9999:
            return 0.0
        return float(height * (2 * u[k + 10000] - 1))

    def h(x: float) -> float:
        k_near = round(x / width)  # the nearest boundary is at k_near W
        b = k_near * width
        if abs(x - b) < edge / 2:
            left, right = cell(k_near - 1), cell(k_near)
            return left + (right - left) * (x - (b - edge / 2)) / edge
        return cell(math.floor(x / width))

    return h


def ground_force(
    x_ft: float,
    y_ft: float,
    x_ft_dot: float,
    y_ft_dot: float,
    x_td: float,
    params: Any,
    ground: Any = None,
) -> tuple[float, float]:
    """(F_x, F_y) [N] on the foot (model.md §3); zero unless ``y_ft < h(x_ft)``.

    ``ground`` is h(x) (model.md §11; None: flat, h = 0); the law acts on the penetration.
    """
    if ground is not None:
        y_ft = y_ft - ground(x_ft)
    if not y_ft < 0:
        return 0.0, 0.0
    K_G, B_G = params.K_G, params.B_G
    if params.ground_law == "tedrake":
        return -B_G * x_ft_dot, max(-K_G * y_ft - B_G * y_ft_dot, 0.0)
    if params.ground_law == "anchored":
        return -K_G * (x_ft - x_td) - B_G * x_ft_dot, -K_G * y_ft - B_G * y_ft_dot
    raise ValueError(f"ground_law={params.ground_law!r}")


# ------------------------------------------------------------------ equations of motion (§2)
def mass_matrix(q: np.ndarray, params: Any) -> np.ndarray:
    """D(q), 5x5, exactly as printed in model.md §2."""
    M, m, J, J1, r1, r2 = params.M, params.m, params.J, params.J1, params.r1, params.r2
    _x, _y, th, ph, r = q
    mu = M * r + m * r1
    de = ph - th
    s, c = math.sin, math.cos
    return np.array(
        [
            [M + m, 0.0, mu * c(th), M * r2 * c(ph), M * s(th)],
            [0.0, M + m, -mu * s(th), -M * r2 * s(ph), M * c(th)],
            [mu * c(th), -mu * s(th), J1 + M * r**2 + m * r1**2, M * r * r2 * c(de), 0.0],
            [M * r2 * c(ph), -M * r2 * s(ph), M * r * r2 * c(de), J + M * r2**2, -M * r2 * s(de)],
            [M * s(th), M * c(th), 0.0, -M * r2 * s(de), M],
        ]
    )


def rhs_vector(
    q: np.ndarray,
    qd: np.ndarray,
    tau: float,
    F_K: float,
    F_x: float,
    F_y: float,
    params: Any,
) -> np.ndarray:
    """f(q, q_dot, tau, F_K, F_x, F_y), exactly as printed in model.md §2."""
    M, m, r1, r2, g = params.M, params.m, params.r1, params.r2, params.g
    _x, _y, th, ph, r = q
    _xd, _yd, thd, phd, rd = qd
    mu = M * r + m * r1
    de = ph - th
    s, c = math.sin, math.cos
    f1 = F_x + M * r2 * phd**2 * s(ph) + mu * thd**2 * s(th) - 2 * M * rd * thd * c(th)
    f2 = (
        F_y - (M + m) * g + M * r2 * phd**2 * c(ph) + mu * thd**2 * c(th) + 2 * M * rd * thd * s(th)
    )
    f3 = -tau + mu * g * s(th) + M * r * r2 * phd**2 * s(de) - 2 * M * r * rd * thd
    f4 = +tau + M * g * r2 * s(ph) - M * r * r2 * thd**2 * s(de) - 2 * M * r2 * rd * thd * c(de)
    f5 = F_K - M * g * c(th) + M * r2 * phd**2 * c(de) + M * r * thd**2
    return np.array([f1, f2, f3, f4, f5])


def derivative(x: np.ndarray, u0: float, u1: float, params: Any, ground: Any = None) -> np.ndarray:
    """dx/dt of one 12-value state under controls ``(u0 = tau, u1 = a_dot)`` (model.md §1-§3),
    over the ground ``h(x)`` (model.md §11; None: flat)."""
    x = np.asarray(x, dtype=np.float64)
    q, qd = x[0:5], x[5:10]
    a, x_td = x[A], x[X_TD]
    F_K = leg_force(x[R], x[R_DOT], a, params)
    F_x, F_y = ground_force(x[X_FT], x[Y_FT], x[X_FT_DOT], x[Y_FT_DOT], x_td, params, ground)
    qdd = np.linalg.solve(mass_matrix(q, params), rhs_vector(q, qd, u0, F_K, F_x, F_y, params))
    out = np.empty(12)
    out[0:5] = qd
    out[5:10] = qdd
    # a_dot = u1, but 0 when at a limit and pushing outward (§1).
    if (a >= params.a_max and u1 > 0) or (a <= params.a_min and u1 < 0):
        out[A] = 0.0
    else:
        out[A] = u1
    # x_td follows the foot while it is off the ground and stays put in contact (§1).
    h = 0.0 if ground is None else ground(x[X_FT])
    out[X_TD] = x[X_FT_DOT] if x[Y_FT] >= h else 0.0
    return out


# ------------------------------------------------------------------- kinematics (§1, §2)
def body_kinematics(x: np.ndarray, params: Any, xdot: np.ndarray | None = None) -> dict:
    """Positions, velocities (and, given ``xdot``, accelerations) of the leg and body COMs.

    Differentiates model.md §1's ``p_leg`` and ``p_body`` by hand.  Returns arrays of shape (2,)
    under keys ``p_leg, v_leg, p_body, v_body`` (and ``a_leg, a_body``) plus the angular rates
    ``w_leg = theta_dot``, ``w_body = phi_dot`` (and ``al_leg, al_body``).
    """
    r1, r2 = params.r1, params.r2
    xf, yf, th, ph, r = x[0:5]
    xfd, yfd, thd, phd, rd = x[5:10]
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
    out = {
        "p_leg": np.array([xf + r1 * st, yf + r1 * ct]),
        "v_leg": np.array([xfd + r1 * ct * thd, yfd - r1 * st * thd]),
        "p_body": np.array([xf + r * st + r2 * sp, yf + r * ct + r2 * cp]),
        "v_body": np.array(
            [
                xfd + rd * st + r * ct * thd + r2 * cp * phd,
                yfd + rd * ct - r * st * thd - r2 * sp * phd,
            ]
        ),
        "w_leg": thd,
        "w_body": phd,
    }
    if xdot is not None:
        xfdd, yfdd, thdd, phdd, rdd = xdot[5:10]
        out["a_leg"] = np.array(
            [
                xfdd + r1 * (ct * thdd - st * thd**2),
                yfdd - r1 * (st * thdd + ct * thd**2),
            ]
        )
        out["a_body"] = np.array(
            [
                xfdd
                + rdd * st
                + 2 * rd * ct * thd
                + r * (ct * thdd - st * thd**2)
                + r2 * (cp * phdd - sp * phd**2),
                yfdd
                + rdd * ct
                - 2 * rd * st * thd
                - r * (st * thdd + ct * thd**2)
                - r2 * (sp * phdd + cp * phd**2),
            ]
        )
        out["al_leg"] = thdd
        out["al_body"] = phdd
    return out


def kinetic_energy(x: np.ndarray, params: Any) -> float:
    """T of model.md §2 [J]."""
    k = body_kinematics(x, params)
    return 0.5 * (
        params.m * k["v_leg"] @ k["v_leg"]
        + params.J1 * k["w_leg"] ** 2
        + params.M * k["v_body"] @ k["v_body"]
        + params.J * k["w_body"] ** 2
    )


def gravity_energy(x: np.ndarray, params: Any) -> float:
    """Gravitational potential energy [J], zero at y = 0."""
    k = body_kinematics(x, params)
    return params.g * (params.m * k["p_leg"][1] + params.M * k["p_body"][1])


def com_velocity(x: np.ndarray, params: Any) -> np.ndarray:
    """Whole-robot COM velocity (2,) [m/s]."""
    k = body_kinematics(x, params)
    return (params.m * k["v_leg"] + params.M * k["v_body"]) / (params.m + params.M)


# ------------------------------------------------------------------ Raibert controller (§5)
@dataclass(frozen=True)
class ReferenceGains:
    """Gains of model.md §5."""

    k_fp: float = 153.0
    b_fp: float = 14.0
    k_att: float = 153.0
    b_att: float = 14.0
    k_xdot: float = 0.01
    T_s: float = 0.425
    xdot_d: float = 0.0
    v_thrust: float = 0.2
    v_retract: float = -0.2
    xdot_source: str = "body"  # "body": body COM x_dot; "com": whole-robot COM x_dot


def wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def raibert_phase(x: np.ndarray, params: Any) -> int:
    """Phase read off the state (model.md §5)."""
    if x[Y_FT] > 0:
        return FLIGHT
    if x[R_DOT] < 0:
        return COMPRESSION
    if x[R] < params.r_s0:
        return THRUST
    return OTHER


def raibert_controls(x: np.ndarray, params: Any, gains: ReferenceGains) -> tuple[float, float]:
    """(u0 [N m], u1 [m/s]) of the autonomous Raibert controller (model.md §5)."""
    phase = raibert_phase(x, params)
    theta = wrap(x[THETA])
    phi = wrap(x[PHI])
    if phase == FLIGHT:
        if gains.xdot_source == "body":
            xd = (
                x[X_FT_DOT]
                + x[R_DOT] * math.sin(x[THETA])
                + x[R] * x[THETA_DOT] * math.cos(x[THETA])
                + params.r2 * x[PHI_DOT] * math.cos(x[PHI])
            )
        else:
            xd = com_velocity(x, params)[0]
        r = x[R]
        arg = xd * gains.T_s / (2 * r) + gains.k_xdot * (xd - gains.xdot_d) / r
        arg = min(1.0, max(-1.0, arg))
        return gains.k_fp * (theta + math.asin(arg)) + gains.b_fp * x[THETA_DOT], gains.v_retract
    if phase in (COMPRESSION, THRUST):
        u0 = gains.k_att * (theta / 2 - phi) - gains.b_att * x[PHI_DOT]
        return u0, gains.v_thrust if phase == COMPRESSION else 0.0
    return 0.0, 0.0
