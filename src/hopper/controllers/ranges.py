"""The one linear map between normalised outputs and the two controls (model.md §6).

The controls are the hip torque ``u0`` in ``u0_range`` [N m] and the leg-actuator velocity
``u1`` in ``u1_range`` [m/s]; a controller or a search works in normalised units and maps onto
them linearly.  There are two normalisations, and each keeps its own arithmetic (the order of
the operations fixes the bits of every simulated run):

* *unit* (a sigmoid output ``s`` in ``[0, 1]``, the paper's network, §4):
  ``u = lo + (hi - lo) s``, inverse ``s = (u - lo) / (hi - lo)``;
* *action* (a ``tanh``-range output ``a`` in ``[-1, 1]``: the MLPs, the Gymnasium action, the
  open-loop schedules of :mod:`hopper.analysis.ceiling`): ``u = c + h a`` with the centre
  ``c = (lo + hi) / 2`` and the half-width ``h = (hi - lo) / 2``, inverse ``a = (u - c) / h``.

The NumPy maps take ``(..., 2)`` arrays (``u0`` then ``u1`` in the last axis) and the two ranges;
the compiled scalar maps (:func:`unit_to_control`, :func:`action_to_control`) take one
actuator's ``lo, hi`` and give the same bits as the NumPy maps.  Nothing here clips: callers
clip where their outputs may leave the interval.
"""

from __future__ import annotations

import numpy as np

from hopper._jit import njit_noalloc

__all__ = [
    "action_to_control",
    "actions_to_controls",
    "bounds",
    "centre_half",
    "controls_to_actions",
    "controls_to_unit",
    "unit_to_control",
    "unit_to_controls",
]

Range = tuple[float, float]


def bounds(u0_range: Range, u1_range: Range) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each ``(2,)`` [N m, m/s]: the low and high ends of the two ranges."""
    lo = np.array([u0_range[0], u1_range[0]])
    hi = np.array([u0_range[1], u1_range[1]])
    return lo, hi


def centre_half(u0_range: Range, u1_range: Range) -> tuple[np.ndarray, np.ndarray]:
    """``(c, h)``, each ``(2,)`` [N m, m/s]: centre ``(lo + hi) / 2``, half ``(hi - lo) / 2``."""
    lo, hi = bounds(u0_range, u1_range)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def unit_to_controls(s: np.ndarray, u0_range: Range, u1_range: Range) -> np.ndarray:
    """Controls ``(..., 2)`` of unit outputs ``s`` ``(..., 2)``: ``lo + (hi - lo) s``."""
    lo, hi = bounds(u0_range, u1_range)
    return lo + (hi - lo) * s


def controls_to_unit(u: np.ndarray, u0_range: Range, u1_range: Range) -> np.ndarray:
    """Unit outputs ``(..., 2)`` of controls ``u`` ``(..., 2)``: ``(u - lo) / (hi - lo)``."""
    lo, hi = bounds(u0_range, u1_range)
    return (u - lo) / (hi - lo)


def actions_to_controls(a: np.ndarray, u0_range: Range, u1_range: Range) -> np.ndarray:
    """Controls ``(..., 2)`` of actions ``a`` ``(..., 2)``: ``c + h a``."""
    c, h = centre_half(u0_range, u1_range)
    return c + h * a


def controls_to_actions(u: np.ndarray, u0_range: Range, u1_range: Range) -> np.ndarray:
    """Actions ``(..., 2)`` of controls ``u`` ``(..., 2)``: ``(u - c) / h``."""
    c, h = centre_half(u0_range, u1_range)
    return (u - c) / h


@njit_noalloc
def unit_to_control(lo: float, hi: float, s: float) -> float:
    """One actuator's control of a unit output ``s``: ``lo + (hi - lo) s`` (compiled)."""
    return lo + (hi - lo) * s


@njit_noalloc
def action_to_control(lo: float, hi: float, a: float) -> float:
    """One actuator's control of an action ``a``: ``c + h a`` as :func:`actions_to_controls`
    computes it, ``c = 0.5 (lo + hi)``, ``h = 0.5 (hi - lo)`` (compiled)."""
    return 0.5 * (lo + hi) + 0.5 * (hi - lo) * a
