"""Initial conditions: the paper's drop distribution (§5.3), single starts and grids.

A start is given by the body angle ``phi`` and the hip angle ``alpha = phi - theta`` (the angle
between body and leg).  All velocities are zero, ``r = r_s0``, ``a = 0``, and the foot is placed
so that the whole-robot COM is at rest at ``(0, 2.0 m)`` (``spec/model.md`` §7).
"""

from __future__ import annotations

import math

import numpy as np

from hopper.params import ModelParams
from hopper.state import N_STATE, PHI, THETA, X_FT, X_TD, Y_FT, R

#: Ranges of the paper's distribution (§5.3): phi ~ U[-pi, pi], phi - theta ~ U[-pi/2 + 0.25,
#: pi/2 - 0.25].
BODY_ANGLE_RANGE = (-math.pi, math.pi)
HIP_ANGLE_RANGE = (-math.pi / 2 + 0.25, math.pi / 2 - 0.25)
#: Height of the COM at the drop [m] (§5.3).
DROP_COM_HEIGHT = 2.0
#: Area of the (phi, phi - theta) rectangle [rad^2].
START_AREA = (BODY_ANGLE_RANGE[1] - BODY_ANGLE_RANGE[0]) * (HIP_ANGLE_RANGE[1] - HIP_ANGLE_RANGE[0])


def drop_states(
    body_angle: np.ndarray | float,
    hip_angle: np.ndarray | float,
    model: ModelParams | None = None,
    *,
    com_height: float = DROP_COM_HEIGHT,
) -> np.ndarray:
    """Initial states from body angles ``phi`` and hip angles ``phi - theta`` [rad].

    ``body_angle`` and ``hip_angle`` broadcast to a shape ``S``; returns ``S + (12,)``.
    """
    model = model if model is not None else ModelParams()
    phi, alpha = np.broadcast_arrays(
        np.asarray(body_angle, dtype=np.float64), np.asarray(hip_angle, dtype=np.float64)
    )
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(alpha))):
        raise ValueError("body_angle and hip_angle must be finite")
    theta = phi - alpha
    M, m, r1, r2, rs0 = model.M, model.m, model.r1, model.r2, model.r_s0
    x = np.zeros(phi.shape + (N_STATE,))
    x[..., THETA] = theta
    x[..., PHI] = phi
    x[..., R] = rs0
    x[..., X_FT] = -((m * r1 + M * rs0) * np.sin(theta) + M * r2 * np.sin(phi)) / (m + M)
    x[..., Y_FT] = com_height - ((m * r1 + M * rs0) * np.cos(theta) + M * r2 * np.cos(phi)) / (
        m + M
    )
    x[..., X_TD] = x[..., X_FT]
    return x


def sample_angles(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``n`` pairs ``(phi, phi - theta)`` from the paper's distribution (§5.3).

    Body angles are drawn first, then hip angles, each as one ``rng.uniform`` call, so a seed
    fixes both.
    """
    if not (isinstance(n, int | np.integer) and n >= 0):
        raise ValueError(f"n={n!r} must be a non-negative integer")
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator")
    phi = rng.uniform(BODY_ANGLE_RANGE[0], BODY_ANGLE_RANGE[1], size=n)
    alpha = rng.uniform(HIP_ANGLE_RANGE[0], HIP_ANGLE_RANGE[1], size=n)
    return phi, alpha


def sample_starts(
    n: int, rng: np.random.Generator, model: ModelParams | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(phi (n,), phi - theta (n,), states (n, 12))`` drawn from the paper's distribution."""
    phi, alpha = sample_angles(n, rng)
    return phi, alpha, drop_states(phi, alpha, model)


def grid_angles(n_body: int, n_hip: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres of a regular ``n_body x n_hip`` grid over the two ranges (metric.md §4).

    Returns ``(phi (n_body,), phi - theta (n_hip,))``.
    """
    for name, v in (("n_body", n_body), ("n_hip", n_hip)):
        if not (isinstance(v, int | np.integer) and v >= 1):
            raise ValueError(f"{name}={v!r} must be a positive integer")
    lo, hi = BODY_ANGLE_RANGE
    phi = lo + (np.arange(n_body) + 0.5) * (hi - lo) / n_body
    lo, hi = HIP_ANGLE_RANGE
    alpha = lo + (np.arange(n_hip) + 0.5) * (hi - lo) / n_hip
    return phi, alpha


def hip_angle_in_range(hip_angle: float) -> bool:
    """Whether ``phi - theta`` lies inside the paper's range."""
    return HIP_ANGLE_RANGE[0] <= hip_angle <= HIP_ANGLE_RANGE[1]
