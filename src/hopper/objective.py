"""The paper's objective ``R(w, X0, T)`` (§3) over a population of network weight vectors.

For one weight vector ``w`` and a set of starts ``X0`` (the paper's 50-100 draws from the §5.3
distribution), the reward is the sum over the starts of the time the robot stays up, capped at
the horizon ``T``, either plain or shaped (``spec/model.md`` §8)::

    plain :  R = sum_{x0 in X0} min(t_f(w, x0), T)
    shaped:  R = sum_{x0 in X0} int_0^{min(t_f, T)} [1 - gamma (phi^2 + (y_com - d_height)^2
                                                    + (x_com_dot - d_hvel)^2)]^+ dt

so ``0 <= R <= |X0| T``.  Rewards are *maximised*.  Optimisers of :mod:`hopper.optim` minimise;
the one place that turns a reward into a loss is :func:`rewards_to_losses` (``loss = -R``),
which the training loop (:mod:`hopper.train`) calls.

Evaluation is split in two so that every backend returns the same bits:

* :func:`reward_matrix` simulates ``(candidate, start)`` pairs; each trajectory's numbers depend
  only on its own start and weight vector (:mod:`hopper.integrate`), never on how the batch was
  cut up;
* :func:`sum_rewards` reduces a complete ``(P, N)`` matrix over the starts with ``math.fsum``,
  the correctly rounded sum, which does not depend on the order or grouping of the additions.

A backend (:mod:`hopper.evaluate.backends`) decides where the pieces of the matrix are computed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper.controllers import NetworkController, NetworkSpec
from hopper.integrate import RewardParams, horizon_steps, integrator_keywords, simulate
from hopper.params import ModelParams
from hopper.state import N_STATE

__all__ = [
    "ObjectiveConfig",
    "Task",
    "reward_matrix",
    "rewards_to_losses",
    "sum_rewards",
]


@dataclass(frozen=True)
class ObjectiveConfig:
    """Everything about ``R`` except the starts and the horizon.

    Attributes
    ----------
    dt : RK4 step [s] (under ``adaptive``, only the grid of the horizon).
    integrator : ``"rk4"`` (fixed step ``dt``, the default) or ``"adaptive"`` (the
        event-locating Dormand-Prince 5(4) of :mod:`hopper.adaptive`, to ``rtol``/``atol``).
    rtol, atol : the adaptive integrator's tolerances (unused under ``rk4``).
    shaped : the shaped reward of paper §3 (True) or the plain ``min(t_f, T)`` (False).
    reward : shaping parameters (gamma, d_height [m], d_hvel [m/s]); unused when plain.
    model : plant parameters.
    spec : network architecture, input scalings and output ranges (paper §4, model.md §6).
    """

    dt: float = 5e-4
    integrator: str = "rk4"
    rtol: float = 1e-7
    atol: float = 1e-9
    shaped: bool = True
    reward: RewardParams = field(default_factory=RewardParams)
    model: ModelParams = field(default_factory=ModelParams)
    spec: NetworkSpec = field(default_factory=NetworkSpec)

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, int | float) and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt={self.dt!r} must be a positive finite number of seconds")
        if not isinstance(self.shaped, bool):
            raise ValueError(f"shaped={self.shaped!r} must be a bool")
        if self.integrator not in ("rk4", "adaptive"):
            raise ValueError(f"integrator={self.integrator!r}; allowed: rk4, adaptive")
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} must be a positive finite number")

    def simulator_options(self) -> dict[str, Any]:
        """The integrator's keywords of :func:`hopper.integrate.simulate` (none under rk4)."""
        return integrator_keywords(self.integrator, self.rtol, self.atol)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"dt": self.dt}
        # Recorded only when it is not the default, so that keys (Task.base_key) and records of
        # rk4 objectives stay as they were.
        if self.integrator != "rk4":
            d.update(integrator=self.integrator, rtol=self.rtol, atol=self.atol)
        return {
            **d,
            "shaped": self.shaped,
            "reward": self.reward.to_dict(),
            "model": self.model.to_dict(),
            "network": self.spec.to_dict(),
        }


@dataclass(frozen=True, eq=False)
class Task:
    """One objective ``R(., X0, T)``: the starts, the horizon and the :class:`ObjectiveConfig`.

    Attributes
    ----------
    starts : (N, 12) initial states ``X0`` (read-only copy).
    horizon : T [s], a whole number of ``dt`` steps.
    config : the rest of the objective.
    """

    starts: np.ndarray
    horizon: float
    config: ObjectiveConfig = field(default_factory=ObjectiveConfig)

    def __post_init__(self) -> None:
        X0 = np.array(self.starts, dtype=np.float64, order="C")
        if X0.ndim != 2 or X0.shape[1] != N_STATE or X0.shape[0] < 1:
            raise ValueError(
                f"starts has shape {np.shape(self.starts)}; expected (N>=1, {N_STATE})"
            )
        if not np.all(np.isfinite(X0)):
            raise ValueError("starts contain non-finite values")
        X0.flags.writeable = False
        object.__setattr__(self, "starts", X0)
        horizon_steps(float(self.horizon), self.config.dt)  # raises unless a whole number of steps
        object.__setattr__(self, "horizon", float(self.horizon))

    @property
    def n_starts(self) -> int:
        return int(self.starts.shape[0])

    @property
    def max_reward(self) -> float:
        """Upper bound ``|X0| T`` of ``R`` [s]."""
        return self.n_starts * self.horizon

    def with_horizon(self, horizon: float) -> Task:
        """The same starts and configuration at another horizon."""
        return dataclasses.replace(self, horizon=horizon)

    def base_key(self) -> str:
        """Digest of the starts and configuration (not the horizon).

        Backends that ship the task to workers once use it to see when they must ship again.
        """
        h = hashlib.sha256()
        h.update(self.starts.tobytes())
        h.update(repr(sorted(_flat(self.config.to_dict()))).encode())
        return h.hexdigest()

    def to_dict(self) -> dict[str, Any]:
        return {"n_starts": self.n_starts, "horizon": self.horizon, **self.config.to_dict()}


def _flat(d: dict[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.extend(_flat(v, f"{prefix}{k}."))
        else:
            out.append((f"{prefix}{k}", repr(v)))
    return out


def _check_population(W: np.ndarray, spec: NetworkSpec) -> np.ndarray:
    Wa = np.ascontiguousarray(np.asarray(W, dtype=np.float64))
    if Wa.ndim != 2 or Wa.shape[1] != spec.n_params or Wa.shape[0] < 1:
        raise ValueError(f"W has shape {np.shape(W)}; expected (P>=1, {spec.n_params})")
    if not np.all(np.isfinite(Wa)):
        raise ValueError("W contains non-finite weights")
    return Wa


def reward_matrix(
    task: Task,
    W: np.ndarray,
    *,
    starts: slice | None = None,
    threads: int = 1,
) -> np.ndarray:
    """Per-start rewards of every candidate: ``W (P, n_params) -> (P, n)`` [s].

    Parameters
    ----------
    task : the objective.
    W : (P, n_params) population of flat weight vectors.
    starts : which starts (a slice of ``task.starts``; default all ``N``), ``n`` of them.
    threads : passed to :func:`hopper.integrate.simulate` (bit-identical for any value).

    Returns
    -------
    (P, n) array: ``min(t_f, T)`` or the shaped integral for each ``(candidate, start)``.
    One batch of ``P n`` trajectories, row ``p`` of ``W`` driving trajectories ``p n .. p n + n-1``.
    """
    cfg = task.config
    Wa = _check_population(W, cfg.spec)
    X0 = task.starts if starts is None else task.starts[starts]
    P, n = Wa.shape[0], X0.shape[0]
    if n == 0:
        return np.zeros((P, 0))
    batch = np.tile(X0, (P, 1))
    widx = np.repeat(np.arange(P, dtype=np.int64), n)
    res = simulate(
        batch,
        NetworkController(Wa, spec=cfg.spec),
        model=cfg.model,
        dt=cfg.dt,
        horizon=task.horizon,
        reward=cfg.reward,
        weight_index=widx,
        threads=threads,
        **cfg.simulator_options(),
    )
    per_start = res.reward_shaped if cfg.shaped else res.reward_plain
    return np.asarray(per_start, dtype=np.float64).reshape(P, n)


def sum_rewards(matrix: np.ndarray) -> np.ndarray:
    """``R`` of each candidate from a complete ``(P, N)`` per-start matrix: ``(P,)`` [s].

    ``math.fsum`` returns the correctly rounded sum, so the result does not depend on the order
    in which a backend assembled the matrix or on NumPy's (pairwise, layout-dependent) summation.
    """
    M = np.asarray(matrix, dtype=np.float64)
    if M.ndim != 2:
        raise ValueError(f"matrix has shape {M.shape}; expected (P, N)")
    return np.array([math.fsum(row) for row in M.tolist()], dtype=np.float64)


def rewards_to_losses(rewards: np.ndarray) -> np.ndarray:
    """The one conversion from rewards (maximised, paper §3) to losses (minimised by optimisers).

    ``loss = -R``; kept in one function so that no other module negates rewards.
    """
    return -np.asarray(rewards, dtype=np.float64)
