"""Controllers over batched states, as seen from Python.

A :class:`Controller` is a frozen description that the simulation kernel can run: it supplies an
integer kind and the arrays of :mod:`hopper.controllers.kernel`.  Parametric controllers (the
network) hold a population of weight vectors, ``(P, n_params)``; each simulated trajectory names
the row it uses, so a whole population over many starts is one batch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper.controllers.kernel import (
    KIND_HELD,
    KIND_MLP,
    KIND_NETWORK,
    KIND_NONE,
    KIND_RAIBERT,
    KIND_RAIBERT_SM,
)
from hopper.controllers.mlp import MlpSpec, mlp_forward_numpy
from hopper.controllers.network import NetworkSpec, forward_numpy
from hopper.controllers.raibert import RaibertGains

__all__ = [
    "CONTROLLER_NAMES",
    "Controller",
    "HeldControls",
    "MlpController",
    "MlpSpec",
    "NetworkController",
    "NetworkSpec",
    "RaibertController",
    "RaibertGains",
    "ZeroController",
    "controls",
    "make_controller",
]

_NO_WEIGHTS = np.zeros((1, 1))
_NO_NETSPEC = NetworkSpec().to_array()


class Controller:
    """Interface: what the kernel needs to evaluate a controller."""

    name: str = "controller"
    kind: int = KIND_NONE
    #: Sample-and-hold period [s] of a sampled-data controller; 0: evaluated at every stage.
    control_period: float = 0.0

    def gains_array(self) -> np.ndarray:
        return np.zeros(1)

    def weights_array(self) -> np.ndarray:
        """Population of flat weight vectors ``(P, n_params)`` (a dummy ``(1, 1)`` if none)."""
        return _NO_WEIGHTS

    def netspec_array(self) -> np.ndarray:
        return _NO_NETSPEC

    @property
    def n_hidden(self) -> int:
        return 0

    @property
    def population_size(self) -> int:
        return 1

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name}


@dataclass(frozen=True)
class ZeroController(Controller):
    """``none``: zero hip torque and zero actuator velocity."""

    name: str = "none"
    kind: int = KIND_NONE


@dataclass(frozen=True)
class RaibertController(Controller):
    """``raibert`` (the paper's autonomous form, §5.1) or ``raibert-sm`` (the state machine)."""

    gains: RaibertGains = field(default_factory=RaibertGains)
    state_machine: bool = False
    #: Sample-and-hold period [s] (0: evaluated at every integrator stage, the paper's form;
    #: > 0: held like a digital controller, e.g. to demonstrate to a policy held as long).
    control_period: float = field(default=0.0, metadata={"unit": "s"})

    @property
    def name(self) -> str:  # type: ignore[override]
        return "raibert-sm" if self.state_machine else "raibert"

    @property
    def kind(self) -> int:  # type: ignore[override]
        return KIND_RAIBERT_SM if self.state_machine else KIND_RAIBERT

    def gains_array(self) -> np.ndarray:
        return self.gains.to_array()

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "gains": self.gains.to_dict()}
        if self.control_period:
            d["control_period"] = self.control_period
        return d


def _population(weights: np.ndarray, n_params: int, architecture: str) -> np.ndarray:
    """Validated ``(P, n_params)`` C-contiguous float64 copy of one vector or a population."""
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim == 1:
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != n_params:
        raise ValueError(
            f"weights has shape {np.shape(weights)}; expected ({n_params},) "
            f"or (P, {n_params}) for {architecture}"
        )
    if not np.all(np.isfinite(w)):
        raise ValueError("weights contain non-finite values")
    return np.ascontiguousarray(w)


@dataclass(frozen=True, eq=False)
class NetworkController(Controller):
    """The paper's sigmoid network (§4) with one weight vector or a population of them.

    ``weights`` is ``(n_params,)`` or ``(P, n_params)``.
    """

    weights: np.ndarray
    spec: NetworkSpec = field(default_factory=NetworkSpec)
    name: str = "network"
    kind: int = KIND_NETWORK

    def __post_init__(self) -> None:
        arch = f"a 9-{self.spec.n_hidden}-2 network"
        object.__setattr__(self, "weights", _population(self.weights, self.spec.n_params, arch))

    def weights_array(self) -> np.ndarray:
        return self.weights

    def netspec_array(self) -> np.ndarray:
        return self.spec.to_array()

    @property
    def n_hidden(self) -> int:
        return self.spec.n_hidden

    @property
    def population_size(self) -> int:
        return int(self.weights.shape[0])

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "spec": self.spec.to_dict(), "population": self.population_size}

    def forward(self, states: np.ndarray, row: int = 0) -> np.ndarray:
        """NumPy forward pass of weight row ``row``: (..., 12) -> (..., 2)."""
        return forward_numpy(states, self.weights[row], self.spec)


@dataclass(frozen=True, eq=False)
class MlpController(Controller):
    """A ``tanh`` multilayer perceptron (:mod:`hopper.controllers.mlp`), sampled and held.

    ``weights`` is ``(n_params,)`` or ``(P, n_params)``; the spec's ``control_period`` is the
    sample-and-hold period used by :func:`hopper.integrate.simulate`.
    """

    weights: np.ndarray
    spec: MlpSpec = field(default_factory=MlpSpec)
    name: str = "mlp"
    kind: int = KIND_MLP

    def __post_init__(self) -> None:
        arch = f"a {self.spec.architecture}"
        object.__setattr__(self, "weights", _population(self.weights, self.spec.n_params, arch))

    @property
    def control_period(self) -> float:  # type: ignore[override]
        return self.spec.control_period

    def weights_array(self) -> np.ndarray:
        return self.weights

    def netspec_array(self) -> np.ndarray:
        return self.spec.to_array()

    @property
    def population_size(self) -> int:
        return int(self.weights.shape[0])

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "spec": self.spec.to_dict(), "population": self.population_size}

    def forward(self, states: np.ndarray, row: int = 0) -> np.ndarray:
        """NumPy controls of weight row ``row`` at a sample: (..., 12) -> (..., 2)."""
        return mlp_forward_numpy(states, self.weights[row], self.spec)

    def behind_reflex(self) -> MlpController:
        """The same networks with the righting reflex (:mod:`hopper.controllers.reflex`, its
        default settings) acting first in a drop's first flight."""
        from hopper.controllers.reflex import RightingReflex

        spec = dataclasses.replace(self.spec, reflex=RightingReflex())
        return MlpController(self.weights, spec=spec)


@dataclass(frozen=True, eq=False)
class HeldControls(Controller):
    """Controls held constant through a simulation, one row per trajectory.

    ``values`` is ``(B, 2)``: ``(u0 [N m], u1 [m/s])``; simulate with
    ``weight_index=np.arange(B)``.  This is how an environment steps the same compiled
    simulator with externally chosen actions (zero-order hold over a control step).
    """

    values: np.ndarray
    name: str = "held"
    kind: int = KIND_HELD

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(np.atleast_2d(np.asarray(self.values, dtype=np.float64)))
        if v.ndim != 2 or v.shape[1] != 2:
            raise ValueError(f"values has shape {np.shape(self.values)}; expected (B, 2)")
        if not np.all(np.isfinite(v)):
            raise ValueError("values contain non-finite controls")
        object.__setattr__(self, "values", v)

    def weights_array(self) -> np.ndarray:
        return self.values

    @property
    def population_size(self) -> int:
        return int(self.values.shape[0])


#: Controllers that need no weights, by command-line name.
CONTROLLER_NAMES = ("none", "raibert", "raibert-sm")


def make_controller(name: str, **kwargs: Any) -> Controller:
    """Build a named controller (``none``, ``raibert``, ``raibert-sm``, or ``network``)."""
    if name == "none":
        return ZeroController()
    if name == "raibert":
        return RaibertController(gains=kwargs.get("gains", RaibertGains()))
    if name == "raibert-sm":
        return RaibertController(gains=kwargs.get("gains", RaibertGains()), state_machine=True)
    if name == "network":
        return NetworkController(kwargs["weights"], spec=kwargs.get("spec", NetworkSpec()))
    raise ValueError(
        f"controller={name!r} is not known; choose one of {list(CONTROLLER_NAMES) + ['network']}"
    )


def controls(
    controller: Controller,
    states: np.ndarray,
    params: np.ndarray,
    *,
    modes: np.ndarray | None = None,
    weight_index: np.ndarray | None = None,
) -> np.ndarray:
    """Evaluate a controller on a batch of states with the compiled dispatch.

    ``states`` (B, 12) -> ``(B, 2)`` controls.  ``modes`` (B,) default to the phase read off each
    state; ``weight_index`` (B,) picks the population row of each state (default 0).
    """
    from hopper.controllers.kernel import controls_batch, initial_mode

    X = np.ascontiguousarray(np.asarray(states, dtype=np.float64).reshape(-1, 12))
    p = np.asarray(params, dtype=np.float64)
    if modes is None:
        modes = np.array([initial_mode(controller.kind, x, p) for x in X], dtype=np.int64)
    if weight_index is None:
        weight_index = np.zeros(X.shape[0], dtype=np.int64)
    out = np.empty((X.shape[0], 2))
    controls_batch(
        controller.kind,
        X,
        np.asarray(modes, dtype=np.int64),
        controller.gains_array(),
        controller.weights_array(),
        np.asarray(weight_index, dtype=np.int64),
        controller.netspec_array(),
        controller.n_hidden,
        p,
        out,
    )
    return out
