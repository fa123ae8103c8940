"""What a simulation watches in each state: the fall, the shaped reward, the success criteria.

One compiled function per question, shared by both integrators (:mod:`hopper.integrate`, fixed
RK4, and :mod:`hopper.adaptive`, event-located Dormand-Prince): the whole-robot COM height
(the paper's fall, model.md §8), the shaped reward's integrand (paper §3), the heights that the
``clear`` criterion asks to stay above the ground and the ``upright`` bounds (metric.md §2).
"""

from __future__ import annotations

import math

import numpy as np

from hopper._jit import njit_noalloc
from hopper.params import P_M, P_TERRAIN, TERRAIN_FLAT, P_m, P_r1, P_r2
from hopper.state import wrap_angle
from hopper.world import ground_height


@njit_noalloc
def observe_state(x: np.ndarray, p: np.ndarray, gamma: float, d_height: float, d_hvel: float):  # type: ignore[no-untyped-def]
    """What the run watches in one state, sharing the trig.

    Returns ``(y_com, shaped integrand, body clearance, clear height, phi_w, x_com_dot)``: the
    COM's height above the ground [m] (the fall, model.md §8); the body clearance is the lower
    of the hip and the body COM [m]; the clear height is the lowest of the COM, the hip and the
    body's far end ``hip + 2 r2 e(phi)`` [m] (metric.md §2 ``clear``).  Heights are above the
    ground at each point's own x (model.md §11); on flat ground they are plain heights.
    """
    M = p[P_M]
    m = p[P_m]
    r1 = p[P_r1]
    r2 = p[P_r2]
    st = math.sin(x[2])
    ct = math.cos(x[2])
    cp = math.cos(x[3])
    r = x[4]
    mu = m * r1 + M * r
    y_com = x[1] + (mu * ct + M * r2 * cp) / (m + M)
    vx_com = x[5] + (M * x[9] * st + mu * x[7] * ct + M * r2 * x[8] * cp) / (m + M)
    phi_w = wrap_angle(x[3])
    # The reward's height is absolute (paper §3: the desired COM height is 2 m).
    dh = y_com - d_height
    dv = vx_com - d_hvel
    integrand = max(1.0 - gamma * (phi_w * phi_w + dh * dh + dv * dv), 0.0)
    hip_y = x[1] + r * ct
    body_y = hip_y + r2 * cp
    end_y = hip_y + 2.0 * r2 * cp
    if p[P_TERRAIN] != TERRAIN_FLAT:
        # Heights above the ground at each point's own x (model.md §11).
        sp = math.sin(x[3])
        hip_x = x[0] + r * st
        y_com -= ground_height(x[0] + (mu * st + M * r2 * sp) / (m + M), p)
        body_y -= ground_height(hip_x + r2 * sp, p)
        end_y -= ground_height(hip_x + 2.0 * r2 * sp, p)
        hip_y -= ground_height(hip_x, p)
    clearance = min(hip_y, body_y)
    clear_h = min(y_com, min(hip_y, end_y))
    return y_com, integrand, clearance, clear_h, phi_w, vx_com


@njit_noalloc
def watch_upright(  # type: ignore[no-untyped-def]
    step, t, phi_w, vx_com, win_lo, win_hi, max_phi, max_vx, t_upright
):
    """Record ``t`` as the first upright violation of every window that holds step ``step``."""
    if abs(phi_w) <= max_phi and abs(vx_com) <= max_vx:
        return
    for k in range(win_lo.shape[0]):
        if win_lo[k] <= step <= win_hi[k] and t_upright[k] == math.inf:
            t_upright[k] = t
