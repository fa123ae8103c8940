"""Observation noise and actuation delay of a sampled controller, inside the compiled kernels.

A world's sensing (:class:`hopper.world.SensorNoise`, ``World.delay``; packed as the block
``S_*`` of :mod:`hopper.params`) acts at the sample instants of a sampled controller only:
:func:`sampled_controls` is what the fixed-step kernel (:mod:`hopper.integrate`) and the
adaptive one (:mod:`hopper.adaptive`) call there instead of the controller itself, so both see
the same noise for the same start and sample.

The noise is counter-based, a pure function of ``(S, x0, k, j)`` (seed, the trajectory's start,
the sample, the state index) with no generator state, so that a start draws the same sequence
however its batch is split across threads, processes or Dask workers:

* the trajectory's key: ``h = mix(S + G)``, then ``h = mix((h XOR b_i) + G)`` for the 64 bits
  ``b_i`` of each of the twelve float64 values of ``x0`` in order, where ``G =
  0x9E3779B97F4A7C15`` and ``mix`` is SplitMix64's finaliser (Steele, Lea & Flood 2014), all
  modulo 2**64;
* the counter ``c = 12 k + j`` picks the elements ``2 c`` and ``2 c + 1`` of the SplitMix64
  stream of that key, ``z_i = mix(h + (i + 1) G)``; their top 53 bits make ``u1 = (z >> 11 + 1)
  2**-53`` in ``(0, 1]`` and ``u2 = (z >> 11) 2**-53`` in ``[0, 1)``;
* Box-Muller: ``n = sqrt(-2 ln u1) cos(2 pi u2)``.

Delay: the controls computed at each sample are kept in a ring of ``d + 1`` slots (``d = D /
period``); those applied from sample ``k`` are the ones computed at sample ``max(k - d, 0)``.
"""

from __future__ import annotations

import math

import numpy as np

from hopper._jit import njit, njit_noalloc
from hopper.controllers.kernel import control
from hopper.params import (
    N_PARAMS,
    P_N_PUSHES,
    P_TERRAIN,
    P_TERRAIN_OFFSET,
    S_DELAY,
    S_MARK,
    S_NOISE,
    S_SEED,
    S_STD,
    SENSING_MARK,
    TERRAIN_STEPS,
)
from hopper.world import NEEDS_SAMPLED, check_delay

__all__ = [
    "check_packed_sensing",
    "noise_key",
    "noisy_states",
    "observation_normal",
    "sampled_controls",
    "sensing_history",
    "sensing_offset",
    "standard_normal",
]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ONE = np.uint64(1)
_TWELVE = np.uint64(12)
_TWO_POW_M53 = 2.0**-53


@njit(cache=True, inline="always")
def _mix(z: np.uint64) -> np.uint64:
    """SplitMix64's finaliser (modulo 2**64)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True)
def noise_key(seed: float, x0: np.ndarray) -> np.uint64:
    """The trajectory's key from the seed ``S`` and the bits of its start ``x0`` (12 values)."""
    bits = np.empty(12)
    for j in range(12):
        bits[j] = x0[j]
    words = bits.view(np.uint64)
    h = _mix(np.uint64(seed) + _GOLDEN)
    for j in range(12):
        h = _mix((h ^ words[j]) + _GOLDEN)
    return h


@njit_noalloc
def standard_normal(key: np.uint64, k: int, j: int) -> float:
    """The standard normal of sample ``k``, state ``j`` of the trajectory with ``key``
    (:func:`noise_key`; inside compiled code, where it stays a uint64)."""
    c = np.uint64(k) * _TWELVE + np.uint64(j)
    i = c + c  # elements 2c and 2c + 1 of the key's SplitMix64 stream
    z1 = _mix(key + (i + _ONE) * _GOLDEN)
    z2 = _mix(key + (i + _ONE + _ONE) * _GOLDEN)
    u1 = (float(z1 >> _S11) + 1.0) * _TWO_POW_M53
    u2 = float(z2 >> _S11) * _TWO_POW_M53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def observation_normal(seed: float, x0: np.ndarray, k: int, j: int) -> float:
    """The generator: the standard normal ``n_kj`` of sample ``k``, state ``j`` of the
    trajectory started at ``x0`` (12 values) under seed ``S`` -- what both kernels add, scaled,
    to the sampled state (they compute the key once per sample)."""
    return standard_normal(noise_key(seed, x0), k, j)


@njit_noalloc
def sensing_offset(p: np.ndarray) -> int:
    """Index of the sensing block in the packed vector ``p``, or -1 if it has none.

    The block, when there, starts right after the pushes; there a world with terrain but no
    sensing has its first cell height, and a shorter or zero-padded row has nothing or zeros.
    """
    s = N_PARAMS + 2 * int(p[P_N_PUSHES])
    if s >= p.shape[0]:
        return -1
    if p[P_TERRAIN] == TERRAIN_STEPS and int(p[P_TERRAIN_OFFSET]) == s:
        return -1
    if p[s + S_MARK] != SENSING_MARK:
        return -1
    return s


@njit(cache=True)
def sensing_history(p: np.ndarray, period: float) -> np.ndarray:
    """The ring of held controls for a delay of ``D / period`` samples: ``(d + 1, 2)`` zeros."""
    s = sensing_offset(p)
    d = 0
    if s >= 0 and period > 0.0:
        d = int(round(p[s + S_DELAY] / period))
    return np.zeros((d + 1, 2))


@njit(cache=True)
def sampled_controls(kind, x, mode, gains, w, netspec, n_hidden, p, x0, k, hist, scratch):  # type: ignore[no-untyped-def]
    """Controls ``(u0, u1)`` to hold from sample ``k`` of the trajectory started at ``x0``
    (``scratch``: :func:`hopper.controllers.kernel.control`'s).

    Without a sensing block this is ``control(kind, x, mode, ...)`` itself.  With one, the
    controller reads ``x`` plus the noise of sample ``k`` and the result is delayed by
    ``hist.shape[0] - 1`` samples (``hist``: :func:`sensing_history`, kept between samples).
    """
    s = sensing_offset(p)
    if s < 0:
        return control(kind, x, mode, gains, w, netspec, n_hidden, p, scratch)
    if p[s + S_NOISE] != 0.0:
        xs = np.empty(12)
        key = noise_key(p[s + S_SEED], x0)
        for j in range(12):
            xs[j] = x[j] + p[s + S_STD + j] * standard_normal(key, k, j)
        u0, u1 = control(kind, xs, mode, gains, w, netspec, n_hidden, p, scratch)
    else:
        u0, u1 = control(kind, x, mode, gains, w, netspec, n_hidden, p, scratch)
    n = hist.shape[0]
    if n == 1:
        return u0, u1
    hist[k % n, 0] = u0
    hist[k % n, 1] = u1
    j = max(k - (n - 1), 0) % n
    return hist[j, 0], hist[j, 1]


@njit(cache=True)
def _noisy_rows(seed, std, X0, ks, X, out):  # type: ignore[no-untyped-def]
    for b in range(X.shape[0]):
        key = noise_key(seed, X0[b])
        for j in range(12):
            out[b, j] = X[b, j] + std[j] * standard_normal(key, ks[b], j)


def noisy_states(
    states: np.ndarray, starts: np.ndarray, samples: np.ndarray, seed: int, std: np.ndarray
) -> np.ndarray:
    """``(B, 12)`` states as sensed at sample ``samples[b]`` of the trajectories started at
    ``starts[b]``: the noise of :func:`sampled_controls`, for callers outside the kernels (the
    Gymnasium environment)."""
    X = np.ascontiguousarray(np.atleast_2d(np.asarray(states, dtype=np.float64)))
    X0 = np.ascontiguousarray(np.atleast_2d(np.asarray(starts, dtype=np.float64)))
    ks = np.ascontiguousarray(np.broadcast_to(np.asarray(samples, dtype=np.int64), X.shape[:1]))
    out = np.empty_like(X)
    _noisy_rows(float(seed), np.asarray(std, dtype=np.float64), X0, ks, X, out)
    return out


@njit_noalloc
def _rows_sensing(P, delays):  # type: ignore[no-untyped-def]
    """``delays[i]``: the delay [s] of row ``i``'s sensing block; -1 without one."""
    for i in range(P.shape[0]):
        s = sensing_offset(P[i])
        delays[i] = -1.0 if s < 0 else P[i, s + S_DELAY]


def check_packed_sensing(P: np.ndarray, control_period: float) -> None:
    """``ValueError`` if a packed row has sensing that a controller sampled every
    ``control_period`` [s] (0: at every stage) cannot have (see
    :func:`hopper.world.check_sensing`)."""
    delays = np.empty(P.shape[0])
    _rows_sensing(P, delays)
    if not (delays >= 0.0).any():
        return
    if not control_period > 0:
        raise ValueError(f"sensor noise and delay: {NEEDS_SAMPLED}")
    for d in np.unique(delays[delays > 0.0]):
        check_delay(float(d), control_period)
