"""A righting reflex for the first flight of a drop: turn the body with the leg, land on the foot.

A drop starts at rest, so the robot falls with zero angular momentum about its COM, and no hip
torque can change that (model.md §2: the hip torque is internal).  With two rigid links joined
at the hip and the leg's length fixed (it rests on its stop in flight), zero angular momentum is
one equation between the rates,

    I_phi(alpha) phi_dot + I_theta(alpha) theta_dot - mu r2 r_dot sin(alpha) = 0,
    I_phi   = J  + mu (r2^2 + l r2 cos alpha),
    I_theta = J1 + mu (l^2  + l r2 cos alpha),

with ``alpha = phi - theta`` the hip angle, ``l = r - r1`` the distance from the hip to the
leg's COM and ``mu = M m / (M + m)``.  So while ``r`` is constant the body angle is a function of
the hip angle alone, ``phi = c + F(alpha)``, ``c`` constant over the flight, with

    F(alpha) = integral_0^alpha I_theta / (I_phi + I_theta) d alpha
             = alpha / 2 + (C - A / 2) * 2 / sqrt(A^2 - 4 D^2)
               * atan( sqrt((A - 2 D) / (A + 2 D)) tan(alpha / 2) )     (continued past +-pi),

``A = J + J1 + mu (r2^2 + l^2)``, ``C = J1 + mu l^2``, ``D = mu l r2``.  ``F`` grows by about
0.11 rad of body per rad of hip: a turn of the leg about the hip turns the body by about
0.68 rad the other way, a cat's righting without a tail.  The leg is light and the hip torque
large (300 N m accelerates the hip angle at about 280 rad/s^2), so in the 0.45-0.55 s of a drop
the leg can turn more than one and a half times around the hip.

The reflex uses that relation to choose, at every sample of the first flight, where the flight
should end: the hip angle ``alpha_end`` at which the leg points ``foot_angle`` from vertical
with the foot under the body's lean (``theta_end = -sign(phi_end) foot_angle``, modulo a turn)
and the body is at most ``body_goal`` from upright, the nearest such hip angle to the present
one.  It drives the hip there with a time-optimal ("square-root") law, ``u0 = gain
(sign(e) sqrt(2 accel |e|) - alpha_dot)``, ``e = alpha_end - alpha``, clipped to the torque's
range, and holds the leg actuator still.  Each sample recomputes the target from the measured
state, so errors of the model (``r`` moving, the held torque) are corrected as the flight goes
on: the choice is a feedback law, not a schedule.

It acts only where its relation holds: foot above the ground (``y_ft > 0``), angular momentum
about the COM near zero (``|H| <= momentum_abs + momentum_rel (|I_phi phi_dot| + |I_theta
theta_dot|)``, so a perturbed plant, whose momentum the reflex's nominal model misjudges by a
fraction of those terms, still counts), and the body more than ``engage_angle`` from upright.
Everywhere else the networks of the controller act (:mod:`hopper.controllers.mlp`).  The
reflex's model is its own (``M`` ... ``r2``, the nominal plant by default), not the simulated
plant's: a controller does not know the plant it is run on.

Packed layout (:meth:`RightingReflex.to_array`, ``N_REFLEX`` values): see the ``RX_*``
indices.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit_noalloc
from hopper.params import ModelParams
from hopper.state import PHI, PHI_DOT, R_DOT, THETA, THETA_DOT, Y_FT, R, wrap_angle

RX_MARK = 0  # REFLEX_MARK: says that the block is there
RX_FOOT = 1  # foot_angle [rad]
RX_GOAL = 2  # body_goal [rad]
RX_ENGAGE = 3  # engage_angle [rad]
RX_ACCEL = 4  # accel [rad/s^2]
RX_GAIN = 5  # gain [N m s/rad]
RX_H_ABS = 6  # momentum_abs [kg m^2/s]
RX_H_REL = 7  # momentum_rel [-]
RX_M = 8  # the reflex's model: M, m, J, J1, r1, r2
RX_m = 9
RX_J = 10
RX_J1 = 11
RX_r1 = 12
RX_r2 = 13
N_REFLEX = 14
REFLEX_MARK = 7.0

# Turns of the leg considered on either side of the present one (each moves the body ~0.68 rad).
_MAX_TURNS = 4
_NEWTON_ITERATIONS = 8

_NOMINAL = ModelParams()
_SRC_TUNED = (
    "chosen on 1,000 random drops with |phi| > 1 rad (seed 777, not the frozen set): "
    "docs/results/righting_reflex/README.md"
)


def _m(unit: str, source: str, doc: str) -> dict[str, str]:
    return {"unit": unit, "source": source, "doc": doc}


@dataclass(frozen=True)
class RightingReflex:
    """The righting reflex of a drop's first flight (module docstring): its law and its model."""

    foot_angle: float = field(
        default=0.45,
        metadata=_m("rad", _SRC_TUNED, "leg angle from vertical at touchdown, foot under the lean"),
    )
    body_goal: float = field(
        default=1.9,
        metadata=_m("rad", _SRC_TUNED, "largest body angle from upright to land with"),
    )
    engage_angle: float = field(
        default=1.0,
        metadata=_m("rad", _SRC_TUNED, "the reflex acts only with the body beyond this angle"),
    )
    accel: float = field(
        default=150.0,
        metadata=_m("rad/s^2", "about half the hip's acceleration at full torque (module doc)",
                    "deceleration the square-root law plans with"),
    )  # fmt: skip
    gain: float = field(
        default=40.0,
        metadata=_m("N m s/rad", _SRC_TUNED, "torque per rad/s of hip-rate error"),
    )
    momentum_abs: float = field(
        default=0.5,
        metadata=_m("kg m^2/s", "judgement: a fiftieth of the terms at a hip rate of 40 rad/s",
                    "absolute tolerance of the zero-momentum test"),
    )  # fmt: skip
    momentum_rel: float = field(
        default=0.25,
        metadata=_m("-", "judgement: covers the +-20% plants of the robustness suite",
                    "relative tolerance of the zero-momentum test"),
    )  # fmt: skip
    M: float = field(default=_NOMINAL.M, metadata=_m("kg", "the tedrake preset", "body mass"))
    m: float = field(default=_NOMINAL.m, metadata=_m("kg", "the tedrake preset", "leg mass"))
    J: float = field(
        default=_NOMINAL.J, metadata=_m("kg m^2", "the tedrake preset", "body inertia")
    )
    J1: float = field(
        default=_NOMINAL.J1, metadata=_m("kg m^2", "the tedrake preset", "leg inertia")
    )
    r1: float = field(
        default=_NOMINAL.r1, metadata=_m("m", "the tedrake preset", "foot -> leg COM")
    )
    r2: float = field(
        default=_NOMINAL.r2, metadata=_m("m", "the tedrake preset", "hip -> body COM")
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"reflex {f.name}={v!r} must be a finite number")
            object.__setattr__(self, f.name, float(v))
        if not 0.0 <= self.foot_angle < math.pi / 2:
            raise ValueError(f"reflex foot_angle={self.foot_angle!r} must lie in [0, pi/2) rad")
        if not 0.0 < self.body_goal < math.pi:
            raise ValueError(f"reflex body_goal={self.body_goal!r} must lie in (0, pi) rad")
        if not 0.0 <= self.engage_angle < math.pi:
            raise ValueError(f"reflex engage_angle={self.engage_angle!r} must lie in [0, pi) rad")
        for name in ("accel", "gain", "M", "m", "J", "J1", "r2"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"reflex {name}={getattr(self, name)!r} must be positive")
        for name in ("momentum_abs", "momentum_rel", "r1"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"reflex {name}={getattr(self, name)!r} must not be negative")

    def to_array(self) -> np.ndarray:
        """The packed ``(N_REFLEX,)`` block read by the kernel (``RX_*`` layout)."""
        out = np.empty(N_REFLEX)
        out[RX_MARK] = REFLEX_MARK
        out[RX_FOOT] = self.foot_angle
        out[RX_GOAL] = self.body_goal
        out[RX_ENGAGE] = self.engage_angle
        out[RX_ACCEL] = self.accel
        out[RX_GAIN] = self.gain
        out[RX_H_ABS] = self.momentum_abs
        out[RX_H_REL] = self.momentum_rel
        out[RX_M] = self.M
        out[RX_m] = self.m
        out[RX_J] = self.J
        out[RX_J1] = self.J1
        out[RX_r1] = self.r1
        out[RX_r2] = self.r2
        return out

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RightingReflex:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown reflex key(s) {unknown}; allowed {sorted(known)}")
        return cls(**d)


@njit_noalloc
def _inertias(x: np.ndarray, rx: np.ndarray, o: int) -> tuple[float, float, float, float]:
    """``(I_phi, I_theta, mu, l)`` at ``x`` for the reflex block at ``rx[o:]``."""
    mu = rx[o + RX_M] * rx[o + RX_m] / (rx[o + RX_M] + rx[o + RX_m])
    r2 = rx[o + RX_r2]
    ell = x[R] - rx[o + RX_r1]
    c = math.cos(x[PHI] - x[THETA])
    i_phi = rx[o + RX_J] + mu * (r2 * r2 + ell * r2 * c)
    i_theta = rx[o + RX_J1] + mu * (ell * ell + ell * r2 * c)
    return i_phi, i_theta, mu, ell


@njit_noalloc
def angular_momentum(x: np.ndarray, rx: np.ndarray, o: int) -> tuple[float, float]:
    """Angular momentum about the COM [kg m^2/s] under the reflex's model (positive with the
    angles, i.e. clockwise), and the scale ``|I_phi phi_dot| + |I_theta theta_dot|`` of its
    terms."""
    i_phi, i_theta, mu, _ = _inertias(x, rx, o)
    a = x[PHI] - x[THETA]
    t_phi = i_phi * x[PHI_DOT]
    t_theta = i_theta * x[THETA_DOT]
    h = t_phi + t_theta - mu * rx[o + RX_r2] * x[R_DOT] * math.sin(a)
    return h, abs(t_phi) + abs(t_theta)


@njit_noalloc
def _shape_terms(ell: float, rx: np.ndarray, o: int) -> tuple[float, float, float]:
    """``(A, C, D)`` of the module docstring at ``l = ell``."""
    mu = rx[o + RX_M] * rx[o + RX_m] / (rx[o + RX_M] + rx[o + RX_m])
    r2 = rx[o + RX_r2]
    big_a = rx[o + RX_J] + rx[o + RX_J1] + mu * (r2 * r2 + ell * ell)
    return big_a, rx[o + RX_J1] + mu * ell * ell, mu * ell * r2


@njit_noalloc
def shape_angle(alpha: float, ell: float, rx: np.ndarray, o: int) -> float:
    """``F(alpha)`` [rad] of the module docstring: the body's turn as the hip angle goes from 0
    to ``alpha`` [rad] (any real value: continued past +-pi) at zero angular momentum."""
    big_a, big_c, big_d = _shape_terms(ell, rx, o)
    root = math.sqrt(big_a * big_a - 4.0 * big_d * big_d)
    k = math.sqrt((big_a - 2.0 * big_d) / (big_a + 2.0 * big_d))
    turns = math.floor(alpha / (2.0 * math.pi) + 0.5)
    g = (2.0 / root) * (math.atan(k * math.tan(0.5 * alpha)) + math.pi * turns)
    return 0.5 * alpha + (big_c - 0.5 * big_a) * g


@njit_noalloc
def _shape_slope(alpha: float, ell: float, rx: np.ndarray, o: int) -> float:
    big_a, big_c, big_d = _shape_terms(ell, rx, o)
    return 0.5 + (big_c - 0.5 * big_a) / (big_a + 2.0 * big_d * math.cos(alpha))


@njit_noalloc
def target_hip_angle(x: np.ndarray, rx: np.ndarray, o: int) -> tuple[float, bool]:
    """The hip angle ``alpha_end`` [rad] the flight should end at (module docstring), on the
    same branch as ``phi - theta`` of ``x``, and whether one exists within ``_MAX_TURNS``."""
    ell = x[R] - rx[o + RX_r1]
    alpha = x[PHI] - x[THETA]
    c = x[PHI] - shape_angle(alpha, ell, rx, o)
    best = math.inf
    found = False
    a_best = alpha
    for side in (-1.0, 1.0):
        theta_end = -side * rx[o + RX_FOOT]
        for k in range(-_MAX_TURNS, _MAX_TURNS + 1):
            # theta_end + 2 pi k = phi_end - a = c + F(a) - a, solved for a by Newton's method
            # (F(a) - a falls with slope -(1 - F') ~ -0.89, so it converges in a few steps).
            want = theta_end + 2.0 * math.pi * k - c
            a = alpha - (want - (shape_angle(alpha, ell, rx, o) - alpha)) / 0.89
            for _ in range(_NEWTON_ITERATIONS):
                a -= (shape_angle(a, ell, rx, o) - a - want) / (_shape_slope(a, ell, rx, o) - 1.0)
            phi_end = wrap_angle(c + shape_angle(a, ell, rx, o))
            if phi_end * side <= 0.0 or abs(phi_end) > rx[o + RX_GOAL]:
                continue
            if abs(a - alpha) < best:
                best = abs(a - alpha)
                a_best = a
                found = True
    return a_best, found


@njit_noalloc
def reflex_engaged(x: np.ndarray, rx: np.ndarray, o: int) -> bool:
    """Whether the reflex acts at ``x``: in flight, at zero momentum, the body far from upright."""
    if not x[Y_FT] > 0.0:
        return False
    if not abs(wrap_angle(x[PHI])) > rx[o + RX_ENGAGE]:
        return False
    h, scale = angular_momentum(x, rx, o)
    return abs(h) <= rx[o + RX_H_ABS] + rx[o + RX_H_REL] * scale


@njit_noalloc
def reflex_torque(x: np.ndarray, rx: np.ndarray, o: int) -> tuple[float, bool]:
    """Hip torque [N m] of the square-root law toward :func:`target_hip_angle` (unclipped), and
    whether a target exists (else the networks act)."""
    a_end, found = target_hip_angle(x, rx, o)
    e = a_end - (x[PHI] - x[THETA])
    v_des = math.copysign(math.sqrt(2.0 * rx[o + RX_ACCEL] * abs(e)), e)
    return rx[o + RX_GAIN] * (v_des - (x[PHI_DOT] - x[THETA_DOT])), found
