"""Pretraining (paper §5.1): fit the network to imitate the autonomous Raibert controller.

The paper initialises the search by back-propagation: the network is trained to resemble the
autonomous form of Raibert's equations on the states the robot visits.  Here:

1. Raibert rollouts (autonomous form, ``spec/model.md`` §5) from the training starts, recording
   every ``record_every``-th integrator step; only states recorded before the fall are kept
   (:func:`hopper.integrate.simulate` leaves NaN after the end).  Optionally the mirror images
   of those states are added (the plant is symmetric under ``x -> -x`` with the torque negated,
   :func:`hopper.state.mirror`), so the fit does not inherit the left-right imbalance of a
   small sample of starts.
2. Targets: the Raibert controls of each state, from the same compiled dispatch the simulator
   uses (:func:`hopper.controllers.controls`), normalised to ``[0, 1]`` by the network's output
   ranges, ``(u - lo) / (hi - lo)``, and clipped to ``[0, 1]`` (a sigmoid output cannot leave it;
   Raibert's foot-placement torque can exceed the network's ±300 N m).
3. Fit: the mean squared error over states and both outputs, in those normalised units,
   minimised by L-BFGS-B (``scipy.optimize.minimize``) with the analytic back-propagated
   gradient of :func:`mse_and_gradient`, from small random weights drawn from ``rng``.

Everything is deterministic given the starts, the settings and the state of ``rng``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize

from hopper.controllers import NetworkSpec, RaibertController, RaibertGains, controls
from hopper.controllers.network import forward_numpy
from hopper.controllers.ranges import controls_to_unit, unit_to_controls
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.state import N_STATE, mirror

__all__ = [
    "PretrainReport",
    "PretrainSettings",
    "imitation_data",
    "initial_weights",
    "mse_and_gradient",
    "pretrain",
]


@dataclass(frozen=True)
class PretrainSettings:
    """Settings of the §5.1 pretraining.

    Attributes
    ----------
    horizon : length of each Raibert rollout [s].
    dt : RK4 step of the rollouts [s].
    record_every : keep every k-th integrator step's state.
    mirror : add the mirror image of every state.
    max_iter : L-BFGS-B iterations.
    init_scale : initial weights ~ N(0, (init_scale / sqrt(fan_in))^2), biases 0.
    gtol : L-BFGS-B projected-gradient tolerance.
    """

    horizon: float = field(default=5.0, metadata={"unit": "s"})
    dt: float = field(default=5e-4, metadata={"unit": "s"})
    record_every: int = field(default=40, metadata={"unit": "steps"})
    mirror: bool = True
    max_iter: int = 2000
    init_scale: float = 1.0
    gtol: float = 1e-9

    def __post_init__(self) -> None:
        for name in ("horizon", "dt", "init_scale", "gtol"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} must be a positive finite number")
        for name in ("record_every", "max_iter"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name}={v!r} must be a positive integer")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class PretrainReport:
    """What pretraining did: data size, errors before and after, optimiser outcome.

    ``mse_*`` are in normalised output units (both outputs in ``[0, 1]``); ``rmse_u0`` [N m] and
    ``rmse_u1`` [m/s] are the fitted network's root-mean-square errors in physical units (against
    the clipped targets).
    """

    n_rollouts: int
    n_states: int
    raibert_survivors: int
    clipped_fraction: float
    mse_before: float
    mse_after: float
    rmse_u0: float
    rmse_u1: float
    iterations: int
    evaluations: int
    converged: bool
    message: str

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def imitation_data(
    starts: np.ndarray,
    *,
    spec: NetworkSpec,
    model: ModelParams,
    settings: PretrainSettings,
    gains: RaibertGains | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """States visited by Raibert rollouts and normalised Raibert targets.

    Parameters
    ----------
    starts : (N, 12) training starts.

    Returns
    -------
    states : (B, 12) visited states (and their mirror images when ``settings.mirror``).
    targets : (B, 2) Raibert controls mapped to ``[0, 1]`` by the output ranges, clipped.
    info : ``n_rollouts``, ``raibert_survivors``, ``clipped_fraction``.
    """
    X0 = np.asarray(starts, dtype=np.float64)
    if X0.ndim != 2 or X0.shape[1] != N_STATE or X0.shape[0] < 1:
        raise ValueError(f"starts has shape {X0.shape}; expected (N>=1, {N_STATE})")
    raibert = RaibertController(gains=gains if gains is not None else RaibertGains())
    res = simulate(
        X0,
        raibert,
        model=model,
        dt=settings.dt,
        horizon=settings.horizon,
        record_every=settings.record_every,
    )
    assert res.trajectory is not None
    traj = res.trajectory.reshape(-1, N_STATE)
    # NaN rows are samples after the end of a trajectory: drop them (visited states only).
    states = traj[np.all(np.isfinite(traj), axis=1)]
    if settings.mirror:
        states = np.concatenate([states, mirror(states)])
    u = controls(raibert, states, model.to_array())
    t = controls_to_unit(u, spec.u0_range, spec.u1_range)
    clipped = float(np.mean((t < 0.0) | (t > 1.0)))
    targets = np.clip(t, 0.0, 1.0)
    info = {
        "n_rollouts": int(X0.shape[0]),
        "raibert_survivors": int(np.sum(~res.fell)),
        "clipped_fraction": clipped,
    }
    return states, targets, info


def initial_weights(spec: NetworkSpec, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """Small random weights ``(n_params,)``: ``N(0, (scale/sqrt(fan_in))^2)``, zero biases."""
    h = spec.n_hidden
    W1 = rng.normal(0.0, scale / math.sqrt(9.0), size=(h, 9))
    W2 = rng.normal(0.0, scale / math.sqrt(h), size=(2, h))
    return spec.flatten(W1, np.zeros(h), W2, np.zeros(2))


def mse_and_gradient(
    w: np.ndarray, inputs: np.ndarray, targets: np.ndarray, spec: NetworkSpec
) -> tuple[float, np.ndarray]:
    """Mean squared error of the sigmoid outputs and its gradient (back-propagation).

    Parameters
    ----------
    w : (n_params,) flat weights.
    inputs : (B, 9) scaled network inputs (:meth:`NetworkSpec.scale_inputs`).
    targets : (B, 2) targets in ``[0, 1]``.

    Returns
    -------
    ``(E, dE/dw)`` with ``E = 1/(2B) sum_b sum_k (o_bk - t_bk)^2`` (the mean over the ``2B``
    squared errors) and ``dE/dw`` of shape ``(n_params,)`` in the flat layout.
    """
    v = spec.unflatten(np.asarray(w, dtype=np.float64))
    B = inputs.shape[0]
    # einsum without ``optimize`` runs NumPy's own single-threaded loops instead of a BLAS that
    # may use (and, on a shared machine, fight over) every core, and whose summation order can
    # depend on its thread count; here the result depends on nothing but the inputs.
    hidden = 1.0 / (1.0 + np.exp(-(np.einsum("bi,hi->bh", inputs, v["W1"]) + v["b1"])))
    out = 1.0 / (1.0 + np.exp(-(np.einsum("bh,kh->bk", hidden, v["W2"]) + v["b2"])))
    err = out - targets
    E = float(np.sum(err * err)) / (2.0 * B)
    # Chain rule through the output sigmoid, the second layer, the hidden sigmoid, the first.
    d_z = (err / B) * out * (1.0 - out)  # dE/dz, (B, 2)
    d_W2 = np.einsum("bk,bh->kh", d_z, hidden)
    d_b2 = d_z.sum(axis=0)
    d_a = np.einsum("bk,kh->bh", d_z, v["W2"]) * hidden * (1.0 - hidden)  # dE/da, (B, H)
    d_W1 = np.einsum("bh,bi->hi", d_a, inputs)
    d_b1 = d_a.sum(axis=0)
    return E, spec.flatten(d_W1, d_b1, d_W2, d_b2)


def pretrain(
    starts: np.ndarray,
    *,
    rng: np.random.Generator,
    spec: NetworkSpec | None = None,
    model: ModelParams | None = None,
    settings: PretrainSettings | None = None,
    gains: RaibertGains | None = None,
    w0: np.ndarray | None = None,
) -> tuple[np.ndarray, PretrainReport]:
    """Fit the network to the autonomous Raibert controller (paper §5.1).

    Parameters
    ----------
    starts : (N, 12) training starts (the rollouts begin there).
    rng : source of the initial weights (unused when ``w0`` is given).
    spec, model, settings, gains : network, plant, pretraining settings, Raibert gains.
    w0 : (n_params,) initial weights instead of random ones.

    Returns
    -------
    weights : (n_params,) fitted flat weights.
    report : :class:`PretrainReport`.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator")
    spec = spec if spec is not None else NetworkSpec()
    model = model if model is not None else ModelParams()
    settings = settings if settings is not None else PretrainSettings()
    states, targets, info = imitation_data(
        starts, spec=spec, model=model, settings=settings, gains=gains
    )
    inputs = spec.scale_inputs(states)
    x0 = initial_weights(spec, rng, settings.init_scale) if w0 is None else np.array(w0, float)
    mse_before, _ = mse_and_gradient(x0, inputs, targets, spec)
    res = scipy.optimize.minimize(
        mse_and_gradient,
        x0,
        args=(inputs, targets, spec),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": settings.max_iter, "gtol": settings.gtol, "ftol": 1e-15},
    )
    w = np.asarray(res.x, dtype=np.float64)
    mse_after, _ = mse_and_gradient(w, inputs, targets, spec)
    # Physical-unit errors of the compiled-equivalent forward pass against the clipped targets.
    err = forward_numpy(states, w, spec) - unit_to_controls(targets, spec.u0_range, spec.u1_range)
    rmse = np.sqrt(np.mean(err * err, axis=0))
    report = PretrainReport(
        n_rollouts=info["n_rollouts"],
        n_states=int(states.shape[0]),
        raibert_survivors=info["raibert_survivors"],
        clipped_fraction=info["clipped_fraction"],
        mse_before=float(mse_before),
        mse_after=float(mse_after),
        rmse_u0=float(rmse[0]),
        rmse_u1=float(rmse[1]),
        iterations=int(res.nit),
        evaluations=int(res.nfev),
        converged=bool(res.success),
        message=str(res.message),
    )
    return w, report
