"""The hopper's vector field: forces, mass matrix, accelerations (``spec/model.md`` §2-§3).

This module is the only place the physics is written.  Everything else (the integrator, the
objective, the Gymnasium environment, the tests' comparisons) calls :func:`state_derivative`
(one state, compiled) or :func:`vector_field` (a batch).

Symbols (SI units; paper's Figure 1; angles from vertical, positive towards +x)

==========  =================================================================
x_ft, y_ft  foot position [m]; ground at y = h(x) (0: flat, model.md §11), y up
theta       absolute leg angle [rad]; e(theta) = (sin, cos) points foot -> hip
phi         absolute body angle [rad]; body COM at hip + r2 e(phi)
r           leg length foot -> hip [m]
a           leg actuator position [m]; a_dot = u1 (control)
x_td        anchor of the horizontal ground spring [m] (anchored ground law)
tau         hip torque u0 [N m]: +tau acts on the body, -tau on the leg
F_K         leg force [N], positive pushes hip away from foot
F_x, F_y    ground force on the foot [N]
==========  =================================================================

Equations of motion (Lagrangian, model.md §2), with ``mu = M r + m r1``, ``delta = phi - theta``:
``D(q) q_ddot = f(q, q_dot, tau, F_K, F_x, F_y)``.  ``D`` is symmetric positive definite for every
``r`` (it is the kinetic-energy metric), so the 5x5 system is solved by an unrolled Cholesky
factorisation; ``D[0,1] = D[2,4] = 0`` are used.
"""

from __future__ import annotations

import math

import numpy as np

from hopper._jit import njit, njit_noalloc
from hopper.params import (
    GROUND_ANCHORED,
    LEG_FIXED_STOP,
    P_A_MAX,
    P_A_MIN,
    P_BG,
    P_BL2,
    P_GROUND_LAW,
    P_J,
    P_J1,
    P_KG,
    P_KL,
    P_KL2,
    P_LEG_ARRANGEMENT,
    P_M,
    P_g,
    P_m,
    P_r1,
    P_r2,
    P_rs0,
)
from hopper.state import N_STATE
from hopper.world import ground_height


@njit_noalloc
def leg_force(r: float, r_dot: float, a: float, p: np.ndarray) -> float:
    """Leg force F_K [N] (model.md §3), positive pushes the hip away from the foot.

    Series arrangement (default): spring deflection ``d = r_s0 - r + a``; the spring acts while
    compressed (``d > 0``), the damped stop while the leg is extended past ``r_s0 + a``.
    Fixed stop: the stop sits at ``r = r_s0`` and the actuator preloads the spring; the force
    ``K_L a`` is continuous across the stop.
    """
    return leg_force_in(r, r_dot, a, leg_compressed(r, a, p), p)


@njit_noalloc
def leg_compressed(r: float, a: float, p: np.ndarray) -> bool:
    """Whether the leg spring acts (model.md §3): ``d = r_s0 - r + a > 0`` (series arrangement),
    ``r < r_s0`` (fixed stop); otherwise the mechanical stop acts."""
    if p[P_LEG_ARRANGEMENT] == LEG_FIXED_STOP:
        return r < p[P_rs0]
    return p[P_rs0] - r + a > 0.0


@njit_noalloc
def leg_force_in(r: float, r_dot: float, a: float, compressed: bool, p: np.ndarray) -> float:
    """Leg force F_K [N] on the branch ``compressed`` (spring) or not (stop), model.md §3.

    :func:`leg_force` picks the branch from the state; an event-locating integrator keeps it
    fixed between events, so that each step integrates one smooth vector field.
    """
    r_s0 = p[P_rs0]
    if p[P_LEG_ARRANGEMENT] == LEG_FIXED_STOP:
        if compressed:
            return p[P_KL] * (r_s0 - r + a)
        return p[P_KL] * a + p[P_KL2] * (r_s0 - r) - p[P_BL2] * r_dot
    d = r_s0 - r + a
    if compressed:
        return p[P_KL] * d
    return p[P_KL2] * d - p[P_BL2] * r_dot


@njit_noalloc
def ground_force(
    x_ft: float, y_ft: float, x_ft_dot: float, y_ft_dot: float, x_td: float, p: np.ndarray
) -> tuple[float, float]:
    """Ground force on the foot ``(F_x, F_y)`` [N] (model.md §3); zero while the foot is at or
    above the ground, ``y_ft >= h(x_ft)`` (``h = 0`` on flat ground, model.md §11).

    Tedrake's law: a horizontal damper only (translation-invariant, the foot may slide) and a
    one-sided vertical spring-damper (the ground never pulls).  Anchored law (Raibert 1984): a 2-D
    spring-damper anchored at the touchdown point ``x_td``.  Both act on the penetration
    ``y_ft - h(x_ft)``; the damper reads the foot's vertical velocity, as on flat ground.
    """
    gap = y_ft - ground_height(x_ft, p)
    contact = not gap >= 0.0
    pushing = ground_push(gap, y_ft_dot, p) > 0.0
    return ground_force_in(x_ft, gap, x_ft_dot, y_ft_dot, x_td, contact, pushing, p)


@njit_noalloc
def ground_push(gap: float, y_ft_dot: float, p: np.ndarray) -> float:
    """The vertical spring-damper force ``-K_G gap - B_G y_ft_dot`` [N] (model.md §3), with
    ``gap = y_ft - h(x_ft)`` the foot's height above the ground (model.md §11).

    Tedrake's one-sided ground pushes only while it is positive.
    """
    return -p[P_KG] * gap - p[P_BG] * y_ft_dot


@njit_noalloc
def ground_force_in(
    x_ft: float,
    gap: float,
    x_ft_dot: float,
    y_ft_dot: float,
    x_td: float,
    contact: bool,
    pushing: bool,
    p: np.ndarray,
) -> tuple[float, float]:
    """Ground force ``(F_x, F_y)`` [N] on given branches: ``contact`` (else zero) and, for
    Tedrake's one-sided law, ``pushing`` (else ``F_y = 0``); ``gap`` is the foot's height above
    the ground ``y_ft - h(x_ft)`` [m]; see :func:`ground_force`."""
    if not contact:
        return 0.0, 0.0
    K_G = p[P_KG]
    B_G = p[P_BG]
    if p[P_GROUND_LAW] == GROUND_ANCHORED:
        return -K_G * (x_ft - x_td) - B_G * x_ft_dot, -K_G * gap - B_G * y_ft_dot
    f_y = ground_push(gap, y_ft_dot, p)
    return -B_G * x_ft_dot, f_y if pushing else 0.0


@njit_noalloc
def state_derivative(x: np.ndarray, u0: float, u1: float, p: np.ndarray, out: np.ndarray) -> None:
    """Time derivative of one state.

    Parameters
    ----------
    x : (12,) state (see :mod:`hopper.state`).
    u0 : hip torque [N m]; ``u1`` : leg actuator velocity [m/s].
    p : (N_PARAMS,) packed :class:`hopper.params.ModelParams`.
    out : (12,) written with ``dx/dt``.
    """
    a = x[10]
    # Actuator a_dot = u1, held inside [a_min, a_max] (model.md §1).
    if (a >= p[P_A_MAX] and u1 > 0.0) or (a <= p[P_A_MIN] and u1 < 0.0):
        a_dot = 0.0
    else:
        a_dot = u1
    gap = x[1] - ground_height(x[0], p)
    contact = not gap >= 0.0
    pushing = ground_push(gap, x[6], p) > 0.0
    compressed = leg_compressed(x[4], a, p)
    state_derivative_in(x, u0, a_dot, gap, contact, pushing, compressed, p, out)


@njit(cache=True, inline="always")
def _substitute(  # type: ignore[no-untyped-def]
    f1, f2, f3, f4, f5, i11, i22, i33, i44, i55, L31, L32, L41, L42, L43, L51, L52, L53, L54
):
    """``D q_ddot = f`` by the unrolled Cholesky factor of :func:`_derivative_core` (``L21 = 0``,
    diagonal kept as reciprocals ``i``): forward substitution ``L y = f``, then back
    substitution ``L^T q_ddot = y``; returns ``q_ddot`` (5)."""
    y1 = f1 * i11
    y2 = f2 * i22
    y3 = (f3 - L31 * y1 - L32 * y2) * i33
    y4 = (f4 - L41 * y1 - L42 * y2 - L43 * y3) * i44
    y5 = (f5 - L51 * y1 - L52 * y2 - L53 * y3 - L54 * y4) * i55
    q5 = y5 * i55
    q4 = (y4 - L54 * q5) * i44
    q3 = (y3 - L43 * q4 - L53 * q5) * i33
    q2 = (y2 - L32 * q3 - L42 * q4 - L52 * q5) * i22
    q1 = (y1 - L31 * q3 - L41 * q4 - L51 * q5) * i11
    return q1, q2, q3, q4, q5


@njit(cache=True, inline="always")
def _derivative_core(
    x: np.ndarray,
    u0: float,
    a_dot: float,
    gap: float,
    contact: bool,
    pushing: bool,
    compressed: bool,
    p: np.ndarray,
    out: np.ndarray,
    u0_b: float,
    a_dot_b: float,
    out_b: np.ndarray,
    two: bool,
) -> None:
    """:func:`state_derivative_in`; with ``two``, also the field under the hip torque ``u0_b``
    and actuator velocity ``a_dot_b`` into ``out_b``.  The controls enter the right-hand side
    only through ``tau`` (f3, f4) and ``a_dot``, so the second field shares the forces, the mass
    matrix and its factorisation; each is computed by the same expressions as alone, so both
    are bit-identical to two calls of :func:`state_derivative_in`."""
    M = p[P_M]
    m = p[P_m]
    J = p[P_J]
    J1 = p[P_J1]
    r1 = p[P_r1]
    r2 = p[P_r2]
    g = p[P_g]

    x_ft = x[0]
    theta = x[2]
    phi = x[3]
    r = x[4]
    x_ft_dot = x[5]
    y_ft_dot = x[6]
    theta_dot = x[7]
    phi_dot = x[8]
    r_dot = x[9]
    a = x[10]
    x_td = x[11]

    st = math.sin(theta)
    ct = math.cos(theta)
    sp = math.sin(phi)
    cp = math.cos(phi)
    # sin/cos of delta = phi - theta from the angle-difference identities (two fewer libm calls).
    sd = sp * ct - cp * st
    cd = cp * ct + sp * st

    F_K = leg_force_in(r, r_dot, a, compressed, p)
    F_x, F_y = ground_force_in(x_ft, gap, x_ft_dot, y_ft_dot, x_td, contact, pushing, p)
    tau = u0

    mu = M * r + m * r1
    td2 = theta_dot * theta_dot
    pd2 = phi_dot * phi_dot
    rt = r_dot * theta_dot

    # Mass matrix D (symmetric; D12 = D35 = 0), model.md §2.
    D11 = M + m
    D13 = mu * ct
    D14 = M * r2 * cp
    D15 = M * st
    D22 = M + m
    D23 = -mu * st
    D24 = -M * r2 * sp
    D25 = M * ct
    D33 = J1 + M * r * r + m * r1 * r1
    D34 = M * r * r2 * cd
    D44 = J + M * r2 * r2
    D45 = -M * r2 * sd
    D55 = M

    # Right-hand side f, model.md §2.
    f1 = F_x + M * r2 * pd2 * sp + mu * td2 * st - 2.0 * M * rt * ct
    f2 = F_y - (M + m) * g + M * r2 * pd2 * cp + mu * td2 * ct + 2.0 * M * rt * st
    f3 = -tau + mu * g * st + M * r * r2 * pd2 * sd - 2.0 * M * r * rt
    f4 = tau + M * g * r2 * sp - M * r * r2 * td2 * sd - 2.0 * M * r2 * rt * cd
    f5 = F_K - M * g * ct + M * r2 * pd2 * cd + M * r * td2

    # Unrolled Cholesky D = L L^T (L21 = 0 because D12 = 0).  The diagonal is kept as
    # reciprocals, so the factorisation and both substitutions need five divisions, not twenty;
    # L11 = L22 = sqrt(M + m) do not depend on the state.
    i11 = 1.0 / math.sqrt(D11)
    i22 = 1.0 / math.sqrt(D22)
    L31 = D13 * i11
    L41 = D14 * i11
    L51 = D15 * i11
    L32 = D23 * i22
    L42 = D24 * i22
    L52 = D25 * i22
    i33 = 1.0 / math.sqrt(D33 - L31 * L31 - L32 * L32)
    L43 = (D34 - L41 * L31 - L42 * L32) * i33
    L53 = (0.0 - L51 * L31 - L52 * L32) * i33
    i44 = 1.0 / math.sqrt(D44 - L41 * L41 - L42 * L42 - L43 * L43)
    L54 = (D45 - L51 * L41 - L52 * L42 - L53 * L43) * i44
    i55 = 1.0 / math.sqrt(D55 - L51 * L51 - L52 * L52 - L53 * L53 - L54 * L54)
    q1, q2, q3, q4, q5 = _substitute(
        f1, f2, f3, f4, f5, i11, i22, i33, i44, i55, L31, L32, L41, L42, L43, L51, L52, L53, L54
    )

    out[0] = x_ft_dot
    out[1] = y_ft_dot
    out[2] = theta_dot
    out[3] = phi_dot
    out[4] = r_dot
    out[5] = q1
    out[6] = q2
    out[7] = q3
    out[8] = q4
    out[9] = q5
    out[10] = a_dot
    # The ground-spring anchor follows the foot in flight and stays put in contact.
    out[11] = 0.0 if contact else x_ft_dot
    if two:
        tau = u0_b
        f3 = -tau + mu * g * st + M * r * r2 * pd2 * sd - 2.0 * M * r * rt
        f4 = tau + M * g * r2 * sp - M * r * r2 * td2 * sd - 2.0 * M * r2 * rt * cd
        q1, q2, q3, q4, q5 = _substitute(
            f1, f2, f3, f4, f5, i11, i22, i33, i44, i55, L31, L32, L41, L42, L43, L51, L52, L53,
            L54,
        )  # fmt: skip
        for j in range(5):
            out_b[j] = out[j]
        out_b[5] = q1
        out_b[6] = q2
        out_b[7] = q3
        out_b[8] = q4
        out_b[9] = q5
        out_b[10] = a_dot_b
        out_b[11] = out[11]


@njit_noalloc
def state_derivative_in(
    x: np.ndarray,
    u0: float,
    a_dot: float,
    gap: float,
    contact: bool,
    pushing: bool,
    compressed: bool,
    p: np.ndarray,
    out: np.ndarray,
) -> None:
    """Time derivative of one state on given branches of the piecewise-smooth vector field.

    :func:`state_derivative` reads the branches off the state; an event-locating integrator
    (:mod:`hopper.adaptive`) holds them fixed between events, so each step sees one smooth
    field.  ``a_dot`` [m/s] is the actuator velocity (0 while held at a limit); ``gap`` [m] the
    foot's height above the ground under it, ``y_ft - h(x_ft)`` (model.md §11); ``contact``:
    the ground acts (``y_ft < h(x_ft)``); ``pushing``: Tedrake's one-sided vertical force is on;
    ``compressed``: the leg spring acts rather than the stop (model.md §1, §3).
    """
    _derivative_core(x, u0, a_dot, gap, contact, pushing, compressed, p, out, 0.0, 0.0, out, False)


@njit_noalloc
def state_derivative_pair_in(
    x: np.ndarray,
    u0: float,
    a_dot: float,
    u0_b: float,
    a_dot_b: float,
    gap: float,
    contact: bool,
    pushing: bool,
    compressed: bool,
    p: np.ndarray,
    out: np.ndarray,
    out_b: np.ndarray,
) -> None:
    """The fields of one state under two controls on the same branches, ``(u0, a_dot)`` into
    ``out`` and ``(u0_b, a_dot_b)`` into ``out_b`` (the two sides of a sliding mode,
    :mod:`hopper.adaptive`): bit-identical to two calls of :func:`state_derivative_in`, at
    little more than the cost of one (the controls do not enter the mass matrix)."""
    _derivative_core(
        x, u0, a_dot, gap, contact, pushing, compressed, p, out, u0_b, a_dot_b, out_b, True
    )


@njit_noalloc
def _vector_field_batch(X: np.ndarray, U: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    for i in range(X.shape[0]):
        state_derivative(X[i], U[i, 0], U[i, 1], p, out[i])


def vector_field(states: np.ndarray, controls: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Batched vector field ``dx/dt = F(x, u)``.

    Parameters
    ----------
    states : (..., 12) states.
    controls : (..., 2) controls ``(u0 [N m], u1 [m/s])``; broadcast against ``states``.
    params : (N_PARAMS,) packed parameters (:meth:`hopper.params.ModelParams.to_array`).

    Returns
    -------
    (..., 12) time derivatives.
    """
    states = np.asarray(states, dtype=np.float64)
    controls = np.asarray(controls, dtype=np.float64)
    if states.shape[-1] != N_STATE:
        raise ValueError(f"states has shape {states.shape}; the last axis must be {N_STATE}")
    if controls.shape[-1] != 2:
        raise ValueError(f"controls has shape {controls.shape}; the last axis must be 2")
    batch = np.broadcast_shapes(states.shape[:-1], controls.shape[:-1])
    X = np.ascontiguousarray(np.broadcast_to(states, batch + (N_STATE,)).reshape(-1, N_STATE))
    U = np.ascontiguousarray(np.broadcast_to(controls, batch + (2,)).reshape(-1, 2))
    out = np.empty_like(X)
    _vector_field_batch(X, U, np.asarray(params, dtype=np.float64), out)
    return out.reshape(batch + (N_STATE,))
