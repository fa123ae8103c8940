"""The paper's 9-25-2 sigmoid network controller (paper §4, ``spec/model.md`` §6).

Inputs ``(y_ft, theta, phi, r, x_ft_dot, y_ft_dot, theta_dot, phi_dot, r_dot)``, with the two
angles wrapped to ``[-pi, pi)``, are shifted and scaled, ``s_i = (x_i - shift_i) / scale_i``, so
that most lie in ``[-1, 1]``.  Hidden and output units are logistic sigmoids; outputs are mapped
linearly from ``[0, 1]`` to the actuator ranges ``[lo, hi]``.

Flat parameter layout (``n_params = 9 H + H + 2 H + 2``; 302 for ``H = 25``)::

    W1  (H, 9)  row-major   [0, 9H)
    b1  (H,)                [9H, 10H)
    W2  (2, H)  row-major   [10H, 12H)
    b2  (2,)                [12H, 12H + 2)

The forward pass below is compiled into the simulation kernel and evaluated at every integrator
stage, like the Raibert controller, so the closed loop is an ODE.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit_noalloc
from hopper.controllers.ranges import bounds, unit_to_control, unit_to_controls
from hopper.state import MIRROR_SIGNS, PHI, THETA, wrap_angle, wrap_angles

N_INPUTS = 9
N_OUTPUTS = 2
#: State indices of the network inputs, in order.
INPUT_STATE_INDEX = (1, 2, 3, 4, 5, 6, 7, 8, 9)
#: Signs of the inputs under the reflection x -> -x (:data:`hopper.state.MIRROR_SIGNS`).
INPUT_MIRROR_SIGNS = MIRROR_SIGNS[list(INPUT_STATE_INDEX)]
INPUT_NAMES = ("y_ft", "theta", "phi", "r", "x_ft_dot", "y_ft_dot", "theta_dot", "phi_dot", "r_dot")

# Layout of the packed specification vector: shifts, scales, output lows, output highs.
NS_SHIFT = 0
NS_SCALE = N_INPUTS
NS_LO = 2 * N_INPUTS
NS_HI = 2 * N_INPUTS + N_OUTPUTS
N_NETSPEC = 2 * N_INPUTS + 2 * N_OUTPUTS

_SRC = "spec/model.md §6, decided (the paper gives no scalings or ranges)"


@dataclass(frozen=True)
class NetworkSpec:
    """Architecture, input scalings and output ranges of the network controller."""

    n_hidden: int = field(default=25, metadata={"unit": "-", "source": "paper §4"})
    input_shift: tuple[float, ...] = field(
        default=(1.0, 0.0, 0.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0),
        metadata={"unit": "SI", "source": _SRC},
    )
    input_scale: tuple[float, ...] = field(
        default=(1.5, math.pi, math.pi, 0.3, 3.0, 7.0, 15.0, 15.0, 5.0),
        metadata={"unit": "SI", "source": _SRC},
    )
    u0_range: tuple[float, float] = field(
        default=(-300.0, 300.0), metadata={"unit": "N m", "source": _SRC}
    )
    u1_range: tuple[float, float] = field(
        default=(-0.5, 0.5), metadata={"unit": "m/s", "source": _SRC}
    )

    def __post_init__(self) -> None:
        if not (isinstance(self.n_hidden, int) and self.n_hidden >= 1):
            raise ValueError(f"n_hidden={self.n_hidden!r} must be a positive integer")
        for name in ("input_shift", "input_scale"):
            v = getattr(self, name)
            if len(v) != N_INPUTS or not all(math.isfinite(float(e)) for e in v):
                raise ValueError(f"{name}={v!r} must be {N_INPUTS} finite numbers")
        if any(float(s) == 0.0 for s in self.input_scale):
            raise ValueError(f"input_scale={self.input_scale!r} must not contain 0")
        for name in ("u0_range", "u1_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name}={(lo, hi)!r} must be finite with low < high")

    @property
    def n_params(self) -> int:
        """Length of the flat weight vector (302 for the paper's 9-25-2 network)."""
        h = self.n_hidden
        return N_INPUTS * h + h + N_OUTPUTS * h + N_OUTPUTS

    def to_array(self) -> np.ndarray:
        """Pack into the ``(N_NETSPEC,)`` vector read by the compiled kernel."""
        a = np.zeros(N_NETSPEC)
        a[NS_SHIFT : NS_SHIFT + N_INPUTS] = self.input_shift
        a[NS_SCALE : NS_SCALE + N_INPUTS] = self.input_scale
        a[NS_LO : NS_LO + N_OUTPUTS], a[NS_HI : NS_HI + N_OUTPUTS] = bounds(
            self.u0_range, self.u1_range
        )
        return a

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NetworkSpec:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(
                f"unknown network specification key(s) {unknown}; allowed {sorted(known)}"
            )
        kw: dict[str, Any] = {}
        for k, v in d.items():
            kw[k] = tuple(float(e) for e in v) if isinstance(v, list | tuple) else v
        return cls(**kw)

    def unflatten(self, weights: np.ndarray) -> dict[str, np.ndarray]:
        """Views ``W1 (H, 9)``, ``b1 (H,)``, ``W2 (2, H)``, ``b2 (2,)`` onto a flat vector."""
        w = np.asarray(weights)
        if w.shape != (self.n_params,):
            raise ValueError(f"weights has shape {w.shape}; expected ({self.n_params},)")
        h = self.n_hidden
        i1 = N_INPUTS * h
        i2 = i1 + h
        i3 = i2 + N_OUTPUTS * h
        return {
            "W1": w[:i1].reshape(h, N_INPUTS),
            "b1": w[i1:i2],
            "W2": w[i2:i3].reshape(N_OUTPUTS, h),
            "b2": w[i3:],
        }

    def flatten(self, W1: np.ndarray, b1: np.ndarray, W2: np.ndarray, b2: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`unflatten`: the flat ``(n_params,)`` vector."""
        h = self.n_hidden
        shapes = {"W1": (h, N_INPUTS), "b1": (h,), "W2": (N_OUTPUTS, h), "b2": (N_OUTPUTS,)}
        parts = {"W1": W1, "b1": b1, "W2": W2, "b2": b2}
        for k, shp in shapes.items():
            if np.shape(parts[k]) != shp:
                raise ValueError(f"{k} has shape {np.shape(parts[k])}; expected {shp}")
        return np.concatenate([np.ravel(parts[k]).astype(np.float64) for k in shapes])

    def scale_inputs(self, states: np.ndarray) -> np.ndarray:
        """Scaled network inputs of a batch of states: (..., 12) -> (..., 9)."""
        s = np.asarray(states, dtype=np.float64)[..., list(INPUT_STATE_INDEX)].copy()
        for k in (1, 2):  # theta, phi
            s[..., k] = wrap_angles(s[..., k])
        return (s - np.asarray(self.input_shift)) / np.asarray(self.input_scale)


@njit_noalloc
def _sigmoid(z: float) -> float:
    return 1.0 / (1.0 + math.exp(-z))


@njit_noalloc
def network_control(
    x: np.ndarray, w: np.ndarray, netspec: np.ndarray, n_hidden: int
) -> tuple[float, float]:
    """Forward pass for one state ``x`` (12,) and flat weights ``w`` (n_params,).

    Returns ``(u0 [N m], u1 [m/s])``, each inside its range by construction.
    """
    s0 = (x[1] - netspec[0]) / netspec[9]
    s1 = (wrap_angle(x[THETA]) - netspec[1]) / netspec[10]
    s2 = (wrap_angle(x[PHI]) - netspec[2]) / netspec[11]
    s3 = (x[4] - netspec[3]) / netspec[12]
    s4 = (x[5] - netspec[4]) / netspec[13]
    s5 = (x[6] - netspec[5]) / netspec[14]
    s6 = (x[7] - netspec[6]) / netspec[15]
    s7 = (x[8] - netspec[7]) / netspec[16]
    s8 = (x[9] - netspec[8]) / netspec[17]
    H = n_hidden
    ib1 = 9 * H
    iw2 = 10 * H
    ib2 = 12 * H
    z0 = w[ib2]
    z1 = w[ib2 + 1]
    for j in range(H):
        k = 9 * j
        a = (
            w[ib1 + j]
            + w[k] * s0
            + w[k + 1] * s1
            + w[k + 2] * s2
            + w[k + 3] * s3
            + w[k + 4] * s4
            + w[k + 5] * s5
            + w[k + 6] * s6
            + w[k + 7] * s7
            + w[k + 8] * s8
        )
        h = _sigmoid(a)
        z0 += w[iw2 + j] * h
        z1 += w[iw2 + H + j] * h
    u0 = unit_to_control(netspec[NS_LO], netspec[NS_HI], _sigmoid(z0))
    u1 = unit_to_control(netspec[NS_LO + 1], netspec[NS_HI + 1], _sigmoid(z1))
    return u0, u1


def forward_numpy(states: np.ndarray, weights: np.ndarray, spec: NetworkSpec) -> np.ndarray:
    """Reference (NumPy) forward pass: states (..., 12), weights (n_params,) -> (..., 2).

    Used by pretraining (which needs the hidden activations for back-propagation) and by tests
    against the compiled :func:`network_control`.
    """
    v = spec.unflatten(np.asarray(weights, dtype=np.float64))
    s = spec.scale_inputs(states)
    hidden = 1.0 / (1.0 + np.exp(-(s @ v["W1"].T + v["b1"])))
    out = 1.0 / (1.0 + np.exp(-(hidden @ v["W2"].T + v["b2"])))
    return unit_to_controls(out, spec.u0_range, spec.u1_range)
