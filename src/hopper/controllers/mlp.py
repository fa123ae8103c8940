"""A general multilayer-perceptron controller with sample-and-hold, compiled into the kernel.

This is the form of the policies learned by deep RL on :mod:`hopper.gym` (e.g. PPO's actor,
:mod:`hopper.rl.export`): the paper's nine inputs (model.md §6), shifted and scaled exactly as
the 9-25-2 network's, then ``L`` hidden layers of ``tanh`` units and a linear output layer whose
two values are clipped to ``[-1, 1]`` and mapped linearly onto the actuator ranges,
``u = c + h * clip(a, -1, 1)`` with ``c`` the centre and ``h`` the half-width of each range (the
action mapping of :class:`hopper.gym.HopperEnvConfig`, the same floating-point operations).

``control_period`` makes it a sampled-data controller: the controls are computed from the state
at ``t = 0, P, 2P, ...`` and held in between (zero-order hold), as in the environment the
policy was trained in; ``control_period = 0`` evaluates it at every integrator stage like the
paper's network.  The hold is implemented by the integrator (:mod:`hopper.integrate`) for any
controller.

Flat parameter layout, for hidden sizes ``(n_1, ..., n_L)`` and ``n_0 = 9``, ``n_{L+1} = 2``:
for each layer ``l = 1 .. L+1`` in order, ``W_l (n_l, n_{l-1})`` row-major, then ``b_l (n_l,)``.

The packed specification vector read by the kernel is the 9-25-2 network's
(:meth:`NetworkSpec.to_array`: shifts, scales, output lows, output highs) followed by ``L`` and
the hidden sizes.

**Gated pair.** With ``gate > 0`` the controller is two networks of the same shape, one weight
vector after the other: the first (the *inner* network) acts while the body is within
``gate`` of upright, ``|wrap(phi)| <= gate``, the second (the *outer* one) beyond.  It is the
explicit switch between the drop phase far from upright and the upright hopping that one
network could not hold apart (``docs/results/distill_recoveries/``): the outer network can be
trained for the drops near upside down while the inner one keeps hopping exactly as before.
The test is made on the sampled state, so it switches only at the sample instants of the hold
(a gated controller must be sampled, ``control_period > 0``); the packed specification then
ends with ``gate``, the parameter count of one network and ``mirror``.

**Mirror.** The plant, the drop distribution and the success criteria are symmetric under the
reflection ``x -> -x`` (model.md §2: x_ft, theta, phi, their rates and x_td change sign; the hip
torque does too, the leg actuator does not).  With ``mirror``, the outer network acts on the
reflected state when the body leans to negative angles, ``wrap(phi) < -gate``, and its hip
torque is reflected back: one network recovers the drops on both sides, the way it learned on
one (a trained network need not be symmetric: the first recovery network saved 30.9% of the
frozen drops with phi > 2 rad and 3.6% of those with phi < -2 rad).  The inner network is never
mirrored: it hops through phi = 0, where a switch would be a discontinuity.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit_noalloc
from hopper.controllers.network import (
    INPUT_MIRROR_SIGNS,
    N_INPUTS,
    N_NETSPEC,
    N_OUTPUTS,
    NS_HI,
    NS_LO,
    NetworkSpec,
)
from hopper.controllers.ranges import action_to_control, actions_to_controls
from hopper.controllers.reflex import N_REFLEX, RightingReflex, reflex_engaged, reflex_torque
from hopper.state import MIRROR_SIGNS, N_STATE, PHI, THETA, wrap_angle, wrap_angles

#: Index in the packed specification of the number of hidden layers (then the sizes).
NS_MLP_LAYERS = N_NETSPEC
ACTIVATIONS = ("tanh",)

_SRC = "spec/model.md §6 (the network's scalings and ranges)"


@dataclass(frozen=True)
class MlpSpec:
    """Architecture, input scalings, output ranges and control period of an MLP controller."""

    hidden: tuple[int, ...] = field(
        default=(64, 64), metadata={"unit": "-", "source": "stable-baselines3 MlpPolicy default"}
    )
    activation: str = field(default="tanh", metadata={"unit": "-", "source": "as hidden"})
    input_shift: tuple[float, ...] = field(
        default=NetworkSpec().input_shift, metadata={"unit": "SI", "source": _SRC}
    )
    input_scale: tuple[float, ...] = field(
        default=NetworkSpec().input_scale, metadata={"unit": "SI", "source": _SRC}
    )
    u0_range: tuple[float, float] = field(
        default=NetworkSpec().u0_range, metadata={"unit": "N m", "source": _SRC}
    )
    u1_range: tuple[float, float] = field(
        default=NetworkSpec().u1_range, metadata={"unit": "m/s", "source": _SRC}
    )
    control_period: float = field(
        default=0.01,
        metadata={"unit": "s", "source": "the environment's control step; 0 = every stage"},
    )
    gate: float = field(
        default=0.0,
        metadata={
            "unit": "rad",
            "doc": "0: one network; > 0: two, the first acting while |wrap(phi)| <= gate, the "
            "second beyond (module docstring)",
        },
    )
    mirror: bool = field(
        default=False,
        metadata={"doc": "gated pair: the outer network acts on the reflected state where "
                  "wrap(phi) < -gate (module docstring)"},
    )  # fmt: skip
    reflex: RightingReflex | None = field(
        default=None,
        metadata={"doc": "the righting reflex of a drop's first flight, acting before the "
                  "networks where it is engaged (hopper.controllers.reflex), or None"},
    )  # fmt: skip

    def __post_init__(self) -> None:
        hidden = tuple(self.hidden)
        if not all(isinstance(h, int | np.integer) and h >= 1 for h in hidden):
            raise ValueError(f"hidden={self.hidden!r} must be positive integer layer sizes")
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation={self.activation!r}; allowed: {list(ACTIVATIONS)}")
        if not (math.isfinite(self.control_period) and self.control_period >= 0.0):
            raise ValueError(
                f"control_period={self.control_period!r} must be a non-negative number of seconds"
            )
        if not (isinstance(self.gate, int | float) and math.isfinite(self.gate)):
            raise ValueError(f"gate={self.gate!r} must be a number of radians in [0, pi)")
        object.__setattr__(self, "gate", float(self.gate))
        if not 0.0 <= self.gate < math.pi:
            raise ValueError(f"gate={self.gate!r} must lie in [0, pi) rad (0: one network)")
        if self.gate > 0.0 and self.control_period == 0.0:
            # Evaluated at every stage, the switch would be a discontinuity of the vector
            # field inside a step, which neither integrator locates.
            raise ValueError(
                f"gate={self.gate!r} needs a sampled controller (control_period > 0); the switch "
                "is made at the sample instants"
            )
        if not isinstance(self.mirror, bool):
            raise ValueError(f"mirror={self.mirror!r} must be true or false")
        if self.mirror and not self.gated:
            raise ValueError("mirror=True needs a gated pair (gate > 0)")
        if self.mirror and self.u0_range[0] != -self.u0_range[1]:
            raise ValueError(
                f"mirror=True needs a hip-torque range symmetric about 0; u0_range="
                f"{tuple(self.u0_range)!r}"
            )
        if self.reflex is not None:
            if not isinstance(self.reflex, RightingReflex):
                raise ValueError(f"reflex={self.reflex!r} must be a RightingReflex or None")
            if self.control_period == 0.0:
                raise ValueError("a reflex needs a sampled controller (control_period > 0)")
        # The scalings and ranges are validated by the network's own specification.
        self.network_spec()

    def network_spec(self) -> NetworkSpec:
        """The 9-25-2 specification with the same scalings and ranges (validates them)."""
        return NetworkSpec(
            input_shift=tuple(self.input_shift),
            input_scale=tuple(self.input_scale),
            u0_range=tuple(self.u0_range),  # type: ignore[arg-type]
            u1_range=tuple(self.u1_range),  # type: ignore[arg-type]
        )

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """``(9, n_1, ..., n_L, 2)``."""
        return (N_INPUTS, *self.hidden, N_OUTPUTS)

    @property
    def architecture(self) -> str:
        """``"9-64-64-2 MLP"``, or ``"two 9-64-64-2 MLPs gated at |phi| = 2 rad"`` (and
        ``", after a righting reflex"``)."""
        one = "-".join(str(n) for n in self.layer_sizes)
        after = ", after a righting reflex" if self.reflex is not None else ""
        if not self.gated:
            return f"{one} MLP{after}"
        return (
            f"two {one} MLPs gated at |phi| = {self.gate:g} rad"
            + (", the outer one mirrored" if self.mirror else "")
            + after
        )

    @property
    def gated(self) -> bool:
        """Two networks switched on the body angle (``gate > 0``)."""
        return self.gate > 0.0

    @property
    def net_params(self) -> int:
        """Parameters of one network."""
        sizes = self.layer_sizes
        return sum(sizes[i + 1] * (sizes[i] + 1) for i in range(len(sizes) - 1))

    @property
    def n_params(self) -> int:
        """Parameters of the controller: one network, or both of a gated pair."""
        return self.net_params * (2 if self.gated else 1)

    def networks(self, weights: np.ndarray) -> tuple[np.ndarray, ...]:
        """The flat vector of each network: ``(w,)``, or ``(inner, outer)`` when gated."""
        w = np.asarray(weights)
        if w.shape != (self.n_params,):
            raise ValueError(f"weights has shape {w.shape}; expected ({self.n_params},)")
        n = self.net_params
        return (w[:n], w[n:]) if self.gated else (w,)

    def single(self) -> MlpSpec:
        """The specification of one network of the pair (itself when not gated), without a
        reflex."""
        return dataclasses.replace(self, gate=0.0, mirror=False, reflex=None)

    def to_array(self) -> np.ndarray:
        """The packed ``(22 + 1 + L,)`` specification read by the kernel (gated: ``+ 3``; with a
        reflex: ``+ N_REFLEX`` at the end, :meth:`RightingReflex.to_array`)."""
        head = self.network_spec().to_array()
        parts = [head, np.array([float(len(self.hidden))]), np.asarray(self.hidden, float)]
        if self.gated:
            parts.append(np.array([self.gate, float(self.net_params), float(self.mirror)]))
        if self.reflex is not None:
            parts.append(self.reflex.to_array())
        return np.concatenate(parts)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        if not self.gated:
            # One network: the dictionary (weight files, configurations, cache keys) of before
            # the gated pair existed.
            del d["gate"]
        if not self.mirror:
            del d["mirror"]
        if self.reflex is None:
            del d["reflex"]
        d["kind"] = "mlp"
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MlpSpec:
        d = {k: v for k, v in d.items() if k != "kind"}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown MLP specification key(s) {unknown}; allowed {sorted(known)}")
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k == "hidden":
                kw[k] = tuple(int(e) for e in v)
            elif k == "reflex":
                kw[k] = None if v is None else RightingReflex.from_dict(dict(v))
            elif isinstance(v, list | tuple):
                kw[k] = tuple(float(e) for e in v)
            else:
                kw[k] = v
        return cls(**kw)

    def unflatten(self, weights: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Views ``[(W_1, b_1), ..., (W_{L+1}, b_{L+1})]`` onto the flat ``(net_params,)``
        vector of one network (of a gated pair: one of :meth:`networks`)."""
        w = np.asarray(weights)
        if w.shape != (self.net_params,):
            raise ValueError(f"weights has shape {w.shape}; expected ({self.net_params},)")
        sizes = self.layer_sizes
        out = []
        k = 0
        for i in range(len(sizes) - 1):
            n_in, n_out = sizes[i], sizes[i + 1]
            W = w[k : k + n_out * n_in].reshape(n_out, n_in)
            k += n_out * n_in
            out.append((W, w[k : k + n_out]))
            k += n_out
        return out

    def flatten(self, layers: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """Inverse of :meth:`unflatten`."""
        sizes = self.layer_sizes
        if len(layers) != len(sizes) - 1:
            raise ValueError(f"{len(layers)} layers given; expected {len(sizes) - 1}")
        parts = []
        for i, (W, b) in enumerate(layers):
            shape = (sizes[i + 1], sizes[i])
            if np.shape(W) != shape or np.shape(b) != (sizes[i + 1],):
                raise ValueError(
                    f"layer {i + 1}: W {np.shape(W)}, b {np.shape(b)}; expected {shape}, "
                    f"({sizes[i + 1]},)"
                )
            parts += [np.ravel(np.asarray(W, np.float64)), np.asarray(b, np.float64)]
        return np.concatenate(parts)


def mlp_actions_numpy(states: np.ndarray, weights: np.ndarray, spec: MlpSpec) -> np.ndarray:
    """Reference (NumPy) actions in ``[-1, 1]``: states (..., 12) -> (..., 2)."""
    x = np.asarray(states, dtype=np.float64)
    nets = spec.networks(np.asarray(weights, dtype=np.float64))
    scaled = spec.network_spec().scale_inputs(x)
    out = [_forward(scaled, spec.unflatten(w)) for w in nets]
    if not spec.gated:
        return _with_reflex(x, out[0], spec)
    wrapped = wrap_angles(x[..., PHI])
    outer = out[1]
    if spec.mirror:
        reflected = _forward(spec.network_spec().scale_inputs(x * MIRROR_SIGNS),
                             spec.unflatten(nets[1])) * np.array([-1.0, 1.0])  # fmt: skip
        outer = np.where((wrapped < 0.0)[..., None], reflected, outer)
    return _with_reflex(x, np.where((np.abs(wrapped) <= spec.gate)[..., None], out[0], outer), spec)


def reflex_actions_numpy(states: np.ndarray, spec: MlpSpec) -> tuple[np.ndarray, np.ndarray]:
    """Where the righting reflex of ``spec`` acts at ``states`` (n, 12), and its actions.

    Returns ``(engaged (n,) bool, actions (n, 2))`` in ``[-1, 1]`` (NaN where not engaged),
    from the kernel's functions one state at a time (the reflex has no second, NumPy, form).
    """
    if spec.reflex is None:
        raise ValueError("the specification has no reflex")
    packed = spec.to_array()
    o = packed.shape[0] - N_REFLEX
    x = np.asarray(states, dtype=np.float64).reshape(-1, N_STATE)
    engaged = np.zeros(x.shape[0], dtype=np.bool_)
    actions = np.full((x.shape[0], 2), np.nan)
    for i in range(x.shape[0]):
        a = _reflex_action(np.ascontiguousarray(x[i]), packed, o)
        if a is not None:
            engaged[i] = True
            actions[i] = a
    return engaged, actions


def _with_reflex(x: np.ndarray, actions: np.ndarray, spec: MlpSpec) -> np.ndarray:
    """``actions`` (..., 2), with the reflex's where it is engaged."""
    if spec.reflex is None:
        return actions
    engaged, reflexed = reflex_actions_numpy(x.reshape(-1, x.shape[-1]), spec)
    flat_a = actions.reshape(-1, 2).copy()
    flat_a[engaged] = reflexed[engaged]
    return flat_a.reshape(actions.shape)


def _reflex_action(x: np.ndarray, packed: np.ndarray, o: int) -> tuple[float, float] | None:
    if not reflex_engaged(x, packed, o):
        return None
    found, a0, a1 = _reflex_actions(x, packed, o)
    return (a0, a1) if found else None


def reflected_network(weights: np.ndarray, spec: MlpSpec) -> np.ndarray:
    """The weights ``(net_params,)`` of one network that computes the reflection of the network
    ``weights``: actions ``a'(x) = R_u a(R_x x)``, with ``R_x`` the state's reflection x -> -x
    (:data:`hopper.state.MIRROR_SIGNS`) and ``R_u`` the hip torque's sign.

    The first layer's columns of the reflected inputs and the hip-torque output's row and bias
    change sign, so the result is exact (sign changes round nowhere), but where an angle sits on
    its wrap at -pi.  Used to let a mirrored pair (``MlpSpec.mirror``) copy the negative side of
    an outer network instead of its positive side.  ``ValueError`` if a reflected input is
    shifted (the scaling would not commute with the reflection) or the hip torque's range is
    not symmetric.
    """
    one = spec.single()
    signs = INPUT_MIRROR_SIGNS
    shifted = [i for i, (sg, sh) in enumerate(zip(signs, one.input_shift, strict=True))
               if sg < 0.0 and sh != 0.0]  # fmt: skip
    if shifted:
        raise ValueError(f"inputs {shifted} are reflected but shifted: no exact reflection")
    if one.u0_range[0] != -one.u0_range[1]:
        raise ValueError(f"u0_range={list(one.u0_range)} is not symmetric: no exact reflection")
    layers = [(W.copy(), b.copy()) for W, b in one.unflatten(weights)]
    layers[0][0][:, :] *= signs[None, :]
    layers[-1][0][0, :] *= -1.0
    layers[-1][1][0] *= -1.0
    return one.flatten(layers)


def _forward(a: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    for W, b in layers[:-1]:
        a = np.tanh(a @ W.T + b)
    W, b = layers[-1]
    return np.clip(a @ W.T + b, -1.0, 1.0)


def mlp_forward_numpy(states: np.ndarray, weights: np.ndarray, spec: MlpSpec) -> np.ndarray:
    """Reference (NumPy) controls ``(..., 2)`` [N m, m/s] (the held value at a sample)."""
    return actions_to_controls(
        mlp_actions_numpy(states, weights, spec), spec.u0_range, spec.u1_range
    )


@njit_noalloc
def _widest_layer(netspec: np.ndarray) -> int:
    width = N_INPUTS
    for layer in range(int(netspec[NS_MLP_LAYERS])):
        width = max(width, int(netspec[NS_MLP_LAYERS + 1 + layer]))
    return width


@njit_noalloc
def mlp_scratch_size(netspec: np.ndarray) -> int:
    """Length of the scratch vector the kernel evaluates a network of ``netspec`` in: two
    layers' activations and a mirrored state (the kernel allocates nothing itself)."""
    return 2 * _widest_layer(netspec) + N_STATE


@njit_noalloc
def mlp_action(
    x: np.ndarray, w: np.ndarray, netspec: np.ndarray, scratch: np.ndarray
) -> tuple[float, float]:
    """Actions ``(a0, a1)`` in ``[-1, 1]`` of one state ``x`` (12,); layout in the module doc.
    ``scratch``: at least :func:`mlp_scratch_size` entries, overwritten."""
    return mlp_action_summed(x, w, netspec, True, scratch)


@njit_noalloc
def mlp_action_summed(
    x: np.ndarray, w: np.ndarray, netspec: np.ndarray, four: bool, scratch: np.ndarray
) -> tuple[float, float]:
    """:func:`mlp_action`, its hidden units summed four at a time (``four``) or one at a time
    (the same bits; ``benchmarks/bench_mlp.py`` times the two)."""
    n_layers = int(netspec[NS_MLP_LAYERS])
    width = _widest_layer(netspec)
    cur = scratch[:width]
    nxt = scratch[width : 2 * width]
    cur[0] = (x[1] - netspec[0]) / netspec[9]
    cur[1] = (wrap_angle(x[THETA]) - netspec[1]) / netspec[10]
    cur[2] = (wrap_angle(x[PHI]) - netspec[2]) / netspec[11]
    for i in range(3, N_INPUTS):
        cur[i] = (x[i + 1] - netspec[i]) / netspec[9 + i]
    n_in = N_INPUTS
    k = 0
    for layer in range(n_layers):
        n_out = int(netspec[NS_MLP_LAYERS + 1 + layer])
        ib = k + n_out * n_in
        # Four units at a time: four independent sums, each still added in the order of its
        # inputs (so the bits are those of one unit at a time), which the CPU overlaps instead of
        # waiting on one chain of dependent additions (about 1.7x faster for 64-unit layers).
        j = 0
        while four and j + 4 <= n_out:
            r0 = k + j * n_in
            r1 = r0 + n_in
            r2 = r1 + n_in
            r3 = r2 + n_in
            z0 = 0.0
            z1 = 0.0
            z2 = 0.0
            z3 = 0.0
            for i in range(n_in):
                c = cur[i]
                z0 += w[r0 + i] * c
                z1 += w[r1 + i] * c
                z2 += w[r2 + i] * c
                z3 += w[r3 + i] * c
            nxt[j] = math.tanh(z0 + w[ib + j])
            nxt[j + 1] = math.tanh(z1 + w[ib + j + 1])
            nxt[j + 2] = math.tanh(z2 + w[ib + j + 2])
            nxt[j + 3] = math.tanh(z3 + w[ib + j + 3])
            j += 4
        while j < n_out:
            z = 0.0
            row = k + j * n_in
            for i in range(n_in):
                z += w[row + i] * cur[i]
            nxt[j] = math.tanh(z + w[ib + j])
            j += 1
        k = ib + n_out
        cur, nxt = nxt, cur
        n_in = n_out
    z0 = 0.0
    z1 = 0.0
    for i in range(n_in):
        z0 += w[k + i] * cur[i]
        z1 += w[k + n_in + i] * cur[i]
    z0 += w[k + 2 * n_in]
    z1 += w[k + 2 * n_in + 1]
    return min(max(z0, -1.0), 1.0), min(max(z1, -1.0), 1.0)


@njit_noalloc
def mlp_gated_action(
    x: np.ndarray, w: np.ndarray, netspec: np.ndarray, scratch: np.ndarray
) -> tuple[float, float]:
    """Actions of one state: the network's, or those of the acting network of a gated pair
    (the outer one on the reflected state, its hip torque reflected, where mirrored);
    ``scratch`` as for :func:`mlp_action`."""
    tail = NS_MLP_LAYERS + 1 + int(netspec[NS_MLP_LAYERS])
    extra = netspec.shape[0] - tail
    if extra >= N_REFLEX:
        # A reflex block ends the specification: it acts first, where it is engaged.
        o = netspec.shape[0] - N_REFLEX
        if reflex_engaged(x, netspec, o):
            found, a0, a1 = _reflex_actions(x, netspec, o)
            if found:
                return a0, a1
        extra -= N_REFLEX
    if extra == 0:
        return mlp_action(x, w, netspec, scratch)
    n = int(netspec[tail + 1])
    phi = wrap_angle(x[PHI])
    if abs(phi) <= netspec[tail]:
        return mlp_action(x, w[:n], netspec, scratch)
    if netspec[tail + 2] != 0.0 and phi < 0.0:
        # The mirrored state after the activations' two layers in the scratch (the 12 states
        # only: the adaptive kernel's x carries the reward integral as a 13th entry).
        o = 2 * _widest_layer(netspec)
        xm = scratch[o : o + N_STATE]
        for j in range(N_STATE):
            xm[j] = MIRROR_SIGNS[j] * x[j]
        a0, a1 = mlp_action(xm, w[n : 2 * n], netspec, scratch)
        return -a0, a1
    return mlp_action(x, w[n : 2 * n], netspec, scratch)


@njit_noalloc
def _reflex_actions(x: np.ndarray, netspec: np.ndarray, o: int) -> tuple[bool, float, float]:
    """The reflex's controls as actions in ``[-1, 1]`` (its torque, the leg actuator held)."""
    u0, found = reflex_torque(x, netspec, o)
    lo0, hi0 = netspec[NS_LO], netspec[NS_HI]
    lo1, hi1 = netspec[NS_LO + 1], netspec[NS_HI + 1]
    a0 = (u0 - 0.5 * (lo0 + hi0)) / (0.5 * (hi0 - lo0))
    a1 = -0.5 * (lo1 + hi1) / (0.5 * (hi1 - lo1))
    return found, min(max(a0, -1.0), 1.0), min(max(a1, -1.0), 1.0)


@njit_noalloc
def mlp_control(
    x: np.ndarray, w: np.ndarray, netspec: np.ndarray, scratch: np.ndarray
) -> tuple[float, float]:
    """Controls ``(u0 [N m], u1 [m/s])`` of one state: ``c + h * a`` per actuator;
    ``scratch`` as for :func:`mlp_action`."""
    a0, a1 = mlp_gated_action(x, w, netspec, scratch)
    # The map of hopper.controllers.ranges, which HopperEnvConfig's actions share, so a policy
    # run here and in the environment sees bit-identical controls.
    return (
        action_to_control(netspec[NS_LO], netspec[NS_HI], a0),
        action_to_control(netspec[NS_LO + 1], netspec[NS_HI + 1], a1),
    )
