"""Compiled controller dispatch: one entry point for every controller inside the kernel.

Numba has no virtual calls, so a controller is described to the kernel by an integer kind and
three arrays (gains, a population of weight vectors, the network specification).  Adding a
controller means adding a kind here; the integrator never changes.
"""

from __future__ import annotations

import numpy as np

from hopper._jit import njit, njit_noalloc
from hopper.controllers.mlp import mlp_control, mlp_scratch_size
from hopper.controllers.network import network_control
from hopper.controllers.raibert import autonomous_phase, next_mode, raibert_control

KIND_NONE = 0
KIND_RAIBERT = 1
KIND_RAIBERT_SM = 2
KIND_NETWORK = 3
#: Controls held constant over the simulation: ``w = (u0, u1)`` (zero-order hold, e.g. a
#: Gymnasium environment's action over one control step).
KIND_HELD = 4
#: A multilayer perceptron (:mod:`hopper.controllers.mlp`); ``netspec`` carries its layer sizes.
KIND_MLP = 5


@njit_noalloc
def control(
    kind: int,
    x: np.ndarray,
    mode: int,
    gains: np.ndarray,
    w: np.ndarray,
    netspec: np.ndarray,
    n_hidden: int,
    p: np.ndarray,
    scratch: np.ndarray,
) -> tuple[float, float]:
    """Controls ``(u0 [N m], u1 [m/s])`` for one state ``x`` (12,).

    ``mode`` is the state-machine mode (used by ``KIND_RAIBERT_SM`` only); ``w`` is the weight
    row of this trajectory (``KIND_NETWORK``, ``KIND_MLP``) or its held controls (``KIND_HELD``);
    ``scratch`` has at least :func:`control_scratch_size` entries (overwritten).
    """
    if kind == KIND_RAIBERT:
        return raibert_control(autonomous_phase(x, p), x, gains, p)
    if kind == KIND_RAIBERT_SM:
        return raibert_control(mode, x, gains, p)
    if kind == KIND_NETWORK:
        return network_control(x, w, netspec, n_hidden)
    if kind == KIND_HELD:
        return w[0], w[1]
    if kind == KIND_MLP:
        return mlp_control(x, w, netspec, scratch)
    return 0.0, 0.0


@njit_noalloc
def control_scratch_size(kind: int, netspec: np.ndarray) -> int:
    """Length of the scratch vector :func:`control` needs (at least 1)."""
    if kind == KIND_MLP:
        return mlp_scratch_size(netspec)
    return 1


@njit_noalloc
def initial_mode(kind: int, x: np.ndarray, p: np.ndarray) -> int:
    """Mode at the start of a simulation: the phase the state shows."""
    return autonomous_phase(x, p)


@njit_noalloc
def update_mode(kind: int, mode: int, x: np.ndarray, p: np.ndarray) -> int:
    """Mode after an accepted step: state-machine events for ``KIND_RAIBERT_SM``, else the phase."""
    if kind == KIND_RAIBERT_SM:
        return next_mode(mode, x, p)
    return autonomous_phase(x, p)


@njit(cache=True)
def controls_batch(kind, X, modes, gains, W, widx, netspec, n_hidden, p, out):  # type: ignore[no-untyped-def]
    scratch = np.empty(control_scratch_size(kind, netspec))
    for b in range(X.shape[0]):
        u0, u1 = control(kind, X[b], modes[b], gains, W[widx[b]], netspec, n_hidden, p, scratch)
        out[b, 0] = u0
        out[b, 1] = u1
