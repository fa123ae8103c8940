"""Error-controlled Dormand-Prince 5(4) with event location, one trajectory at a time.

The hopper's vector field is piecewise smooth (``spec/model.md`` §1, §3, §5): touchdown and
lift-off, the leg stop engaging, Tedrake's one-sided ground force reaching zero, the actuator
reaching a limit, the autonomous Raibert controller's phases (§5.1), the angle wraps the
controllers read and the sample-and-hold instants of a held controller all switch it.  A fixed
step smears each switch into a first-order error; here every switch is an *event*:

* between events the branches of the field are held fixed (:func:`hopper.dynamics.
  state_derivative_in`, the same physics as :func:`hopper.dynamics.state_derivative`, and the
  same compiled controllers of :mod:`hopper.controllers.kernel`), so each step integrates one
  smooth field;
* every branch has a signed event function, positive while the branch holds; after each
  accepted step its sign is checked at the step end and at interior points of the method's
  dense output (and, for the foot, at the lowest point of its height), a crossing is located by
  the Illinois method on the dense output to ``event_tol`` seconds, and the step is retaken to
  end on the event; the branch then switches, so no step straddles a switch;
* time events (the sample instants of a held controller, the start and end of every ``upright``
  window, the horizon) are step boundaries;
* the fall (COM height zero, model.md §8) and, with ``stop_on="clear"``, the first ``clear``
  violation are terminal events: ``t_fall`` is the located event time; a ``clear`` violation
  and the ``upright`` bounds (metric.md §2) are located on the dense output without a restep;
* the shaped reward (paper §3) is integrated on each step's dense output by 3-point
  Gauss-Legendre quadrature (order 6, beyond the dense output's 4), at the same interior points
  where the events are checked.

A located switch cuts its step back to the switch on the step's own dense output (rescaled to
the shorter step) instead of retaking it: the branches were held over the whole step, so the
dense output up to the switch is the solution of the one smooth field in force there.

Sliding and chattering: a switch needs its function to pass a dead band of ten times the error
tolerance (so that numerical noise about a surface the motion rests on, such as the leg on its
stop in flight, is no switch).  The autonomous Raibert phase on ``r_dot = 0`` is a sliding
surface where the hip torque jumps between COMPRESSION and THRUST/OTHER and both sides push
``r_dot`` back onto zero: there the motion follows Filippov's convex combination of the two
fields that keeps ``r_dot`` constant (:func:`_sliding_field`), until either side stops pushing
onto the surface.  Any other switch that reverses within 1e-7 s (a foot chattering on the
ground) is held for ``dwell`` seconds (default 1e-4 s, the RK4 step) before it may switch back,
so such stretches cost steps at that rate instead of hanging.

Error control: Hairer's RMS norm with weights ``atol_j + rtol max(|x_j|, |x_new,j|)`` over the
12 states, ``atol_j = atol`` for positions and angles and ``atol * rate_scale`` for the five
rates (default 1e-9 and 1e-6: with the leg resting on its stiff stop in flight, r_dot sits near
zero and a rate tolerance of 1e-9 m/s made the stop's decaying transient set the step;
benchmarks/README.md has the accuracy study), step factor ``0.9 err^(-1/5)`` in ``[0.2, 5]``
(no growth right after a rejection), steps at most ``max_step``; the first step after a held
controller's sample starts from the size the first step after the previous sample ended with
(the control's jump excites the stiff leg stop, and the long steps before the sample would be
tried and rejected).  A trajectory that needs a step below ``min_step`` ends with cause
``CAUSE_MIN_STEP``, one that exceeds ``max_steps`` attempted steps with ``CAUSE_MAX_STEPS`` (a
fall at the time reached, as for non-finite states); no other row is affected, and a batch
gives the bits of a loop of single runs however it is split.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper._jit import njit, njit_noalloc, prange, run_batch
from hopper.controllers.kernel import (
    KIND_MLP,
    KIND_NETWORK,
    KIND_RAIBERT,
    KIND_RAIBERT_SM,
    control,
    control_scratch_size,
    update_mode,
)
from hopper.controllers.raibert import COMPRESSION, FLIGHT, OTHER, THRUST, autonomous_phase
from hopper.dynamics import (
    ground_push,
    leg_compressed,
    state_derivative_in,
    state_derivative_pair_in,
)
from hopper.observe import observe_state
from hopper.params import (
    GROUND_ANCHORED,
    LEG_FIXED_STOP,
    N_PARAMS,
    P_A_MAX,
    P_A_MIN,
    P_BG,
    P_GROUND_LAW,
    P_KG,
    P_LEG_ARRANGEMENT,
    P_N_PUSHES,
    P_rs0,
)
from hopper.sensing import sampled_controls, sensing_history
from hopper.state import R_DOT, X_FT_DOT
from hopper.world import ground_height

#: Integrators of :func:`hopper.integrate.simulate`.
INTEGRATORS = ("rk4", "adaptive")
#: The integrator of the environment and of the commands that simulate, evaluate and map
#: (``hopper.commands.options``) unless told otherwise: this one, at :class:`AdaptiveSettings`'
#: defaults, at least as accurate as RK4 at dt = 1e-4 s on 1,000 frozen starts of raibert,
#: paper-learned and learned and 5-6 times as fast (benchmarks/README.md, "Reference
#: counting").  The library's functions keep ``rk4`` as their default.
DEFAULT_INTEGRATOR = "adaptive"

# Causes (mirrored in hopper.integrate.CAUSE_NAMES).
_CAUSE_NONE = 0
_CAUSE_COM = 1
_CAUSE_NONFINITE = 2
_CAUSE_BODY = 3
_CAUSE_MAX_STEPS = 4
_CAUSE_MIN_STEP = 5

N_AUG = 13  # the 12 states of hopper.state and the shaped reward integral

# Dormand & Prince (1980) 5(4), FSAL; dense output of order 4 (Hairer, Norsett & Wanner, I.II.6).
A21 = 1.0 / 5.0
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0
A64, A65 = 49.0 / 176.0, -5103.0 / 18656.0
B1, B3, B4, B5, B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
E1, E3, E4 = -71.0 / 57600.0, 71.0 / 16695.0, -71.0 / 1920.0
E5, E6, E7 = 17253.0 / 339200.0, -22.0 / 525.0, 1.0 / 40.0
#: Dense output: x(t + s h) = x + h sum_i k_i (P[i] . (s, s^2, s^3, s^4)); row 1 (k2) is zero.
DENSE_P = np.array(
    [
        [1.0, -8048581381.0 / 2820520608.0, 8663915743.0 / 2820520608.0,
         -12715105075.0 / 11282082432.0],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 131558114200.0 / 32700410799.0, -68118460800.0 / 10900136933.0,
         87487479700.0 / 32700410799.0],
        [0.0, -1754552775.0 / 470086768.0, 14199869525.0 / 1410260304.0,
         -10690763975.0 / 1880347072.0],
        [0.0, 127303824393.0 / 49829197408.0, -318862633887.0 / 49829197408.0,
         701980252875.0 / 199316789632.0],
        [0.0, -282668133.0 / 205662961.0, 2019193451.0 / 616988883.0,
         -1453857185.0 / 822651844.0],
        [0.0, 40617522.0 / 29380423.0, -110615467.0 / 29380423.0, 69997945.0 / 29380423.0],
    ]
)  # fmt: skip

# Events: index, what switches.
EV_GROUND = 0  # foot touchdown / lift-off, y_ft = 0 (model.md §3)
EV_PUSH = 1  # Tedrake's one-sided ground force -K_G y_ft - B_G y_ft_dot = 0 in contact
EV_STOP = 2  # stop engagement: d = r_s0 - r + a = 0 (fixed stop: r = r_s0)
EV_ACT_HI = 3  # actuator reaches a_max pushing out (or, held there, stops pushing)
EV_ACT_LO = 4  # actuator reaches a_min pushing out (or, held there, stops pushing)
EV_RDOT = 5  # Raibert phase: r_dot = 0 in contact (model.md §5)
EV_RLEN = 6  # Raibert phase: r = r_s0 in contact
EV_THETA = 7  # wrap of theta at +-pi as the controllers read it
EV_PHI = 8  # wrap of phi at +-pi
EV_FALL = 9  # COM height 0 (model.md §8), terminal
EV_CLEAR = 10  # clear height 0 (metric.md §2); terminal with stop_on="clear"
EV_UPRIGHT = 11  # leaving the upright bounds inside a watched window (metric.md §2)
N_EV = 12
#: Events that switch the field (handled by a restep and a branch change).
N_SWITCH = 9
EVENT_NAMES = (
    "ground", "push", "stop", "act_hi", "act_lo", "rdot", "rlen", "theta_wrap", "phi_wrap",
    "fall", "clear", "upright",
)  # fmt: skip

# The held branches (an int64 vector).
MD_CONTACT = 0  # ground acts (y_ft < 0)
MD_PUSH = 1  # Tedrake's vertical ground force is on
MD_COMP = 2  # leg spring (not the stop) acts
MD_LOCK = 3  # actuator held at a_max (+1), a_min (-1), free (0)
MD_RDN = 4  # r_dot < 0 (autonomous Raibert phase)
MD_RSHORT = 5  # r < r_s0 (autonomous Raibert phase)
MD_KTH = 6  # theta's wrap count: the controller reads theta - 2 pi k
MD_KPHI = 7  # phi's wrap count
MD_PHASE = 8  # state-machine mode (KIND_RAIBERT_SM)
MD_SLIDE = 9  # sliding on r_dot = 0 between the autonomous Raibert phases (Filippov)
N_MD = 10

TWO_PI = 2.0 * math.pi
#: Largest angle handed to a controller, so that its wrap to [-pi, pi) is the identity.
_PI_BELOW = math.pi - 1e-12
# Scratch ``xc`` of the kernel: [0, 12) the controls' unwrapped state, [12, 38) the two sides of
# the sliding mode, then the last sliding field's sides and the lowest margin over a step.
_XC_SC = 38
_XC_ST = 39
_XC_SMIN = 40
#: [41, 41 + N_EV): the event values of :func:`_root`'s trial points.
_XC_ROOT = 41
_XC_SIZE = _XC_ROOT + N_EV
#: Interior points of every step where the events are checked: the Gauss-Legendre nodes, so
#: that the same points integrate the shaped reward on the dense output (order 6).
_SAMPLES = np.array([0.5 - math.sqrt(15.0) / 10.0, 0.5, 0.5 + math.sqrt(15.0) / 10.0])
_GAUSS_W = np.array([5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0])
_MAX_RESTEPS = 8
_CHATTER = 1e-7
#: Only a foot this close to the ground [m] is searched for a grazing contact within a step.
_GRAZE_HEIGHT = 0.05
DEAD_BAND = 10.0


@dataclass(frozen=True)
class AdaptiveSettings:
    """Settings of the event-locating Dormand-Prince 5(4) integrator."""

    rtol: float = field(default=1e-7, metadata={"unit": "1", "source": "accuracy study"})
    atol: float = field(
        default=1e-9, metadata={"unit": "m, rad, m/s, rad/s, s (per state)", "source": "idem"}
    )
    #: The five rates (x_ft_dot, y_ft_dot, theta_dot, phi_dot, r_dot) have the absolute
    #: tolerance ``atol * rate_scale`` [m/s, rad/s]: a rate that rests near zero (r_dot with the
    #: leg on its stiff stop in flight) would otherwise be held to ``atol`` alone, and its
    #: decaying stop transient, which the positions do not feel, would set the step.
    rate_scale: float = field(
        default=1000.0,
        metadata={"unit": "1/s", "source": "accuracy study (benchmarks/README.md)"},
    )
    max_step: float = field(default=0.05, metadata={"unit": "s", "source": "decided"})
    min_step: float = field(default=1e-10, metadata={"unit": "s", "source": "decided"})
    max_steps: int = field(
        default=1_000_000, metadata={"unit": "steps per trajectory", "source": "decided"}
    )
    event_tol: float = field(default=1e-10, metadata={"unit": "s", "source": "decided"})
    #: A switch that reverses within 1e-7 s is chattering (a sliding mode, e.g. the autonomous
    #: Raibert phase on r_dot = 0 with the torque jumping between phases): it is then held for
    #: ``dwell`` seconds before it may switch back, as a sampled controller would.
    dwell: float = field(default=1e-4, metadata={"unit": "s", "source": "the RK4 step"})
    #: The foot's contact switches need it at least this far into (or out of) the ground: a
    #: graze shallower than 1 um carries at most K_G * 1e-6 = 0.01 N (1e-4 of the robot's
    #: weight), and resolving such grazes one by one is what made a foot scraping along the
    #: ground in a fall cost more steps than fixed-step RK4 (benchmarks/README.md).
    ground_band: float = field(
        default=1e-6, metadata={"unit": "m", "source": "decided (0.01 N of ground force)"}
    )

    def __post_init__(self) -> None:
        for name in (
            "rtol", "atol", "rate_scale", "max_step", "min_step", "event_tol", "dwell",
            "ground_band",
        ):  # fmt: skip
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} must be a positive finite number")
        if self.rtol < 1e-14:
            raise ValueError(f"rtol={self.rtol!r} must be at least 1e-14")
        if self.min_step >= self.max_step:
            raise ValueError(f"min_step={self.min_step!r} must be below max_step")
        if not (isinstance(self.max_steps, int | np.integer) and self.max_steps >= 1):
            raise ValueError(f"max_steps={self.max_steps!r} must be a positive integer")

    def to_array(self) -> np.ndarray:
        return np.array(
            [self.rtol, self.atol, self.max_step, self.min_step, float(self.max_steps),
             self.event_tol, self.dwell, self.ground_band,
             self.atol * self.rate_scale]
        )  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------------------------
# The field on held branches
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _phase(kind: int, md: np.ndarray) -> int:
    """Raibert phase on the held branches (model.md §5)."""
    if kind == KIND_RAIBERT_SM:
        return md[MD_PHASE]
    if md[MD_CONTACT] == 0:
        return FLIGHT
    if md[MD_RDN] != 0:
        return COMPRESSION
    if md[MD_RSHORT] != 0:
        return THRUST
    return OTHER


@njit(cache=True, inline="always")
def _unwrapped(angle: float, k: int) -> float:
    """``angle - 2 pi k`` kept inside ``[-pi, pi)`` (the held side of the wrap)."""
    v = angle - TWO_PI * k
    return min(max(v, -math.pi), _PI_BELOW)


@njit(cache=True, inline="always")
def _controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc):  # type: ignore[no-untyped-def]
    """Controls ``(u0, u1)`` on the held branches; ``xc[:12]`` and ``xc[_XC_SIZE:]`` (the
    controller's own) are scratch."""
    if held:
        return hu[0], hu[1]
    scratch = xc[_XC_SIZE:]
    if kind == KIND_RAIBERT or kind == KIND_RAIBERT_SM or kind == KIND_NETWORK or kind == KIND_MLP:
        xu = xc[:12]
        for j in range(12):
            xu[j] = x[j]
        xu[2] = _unwrapped(x[2], md[MD_KTH])
        xu[3] = _unwrapped(x[3], md[MD_KPHI])
        if kind == KIND_RAIBERT or kind == KIND_RAIBERT_SM:
            return control(
                KIND_RAIBERT_SM, xu, _phase(kind, md), gains, w, netspec, n_hidden, p, scratch
            )
        return control(kind, xu, 0, gains, w, netspec, n_hidden, p, scratch)
    return control(kind, x, 0, gains, w, netspec, n_hidden, p, scratch)


@njit(cache=True, inline="always")
def _branch_controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, at_limits):  # type: ignore[no-untyped-def]
    """``(u0 [N m], a_dot [m/s])`` on the held branches (see :func:`_branch_field`)."""
    u0, u1 = _controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
    a_dot = 0.0 if md[MD_LOCK] != 0 else u1
    if at_limits and (
        (x[10] >= p[P_A_MAX] and a_dot > 0.0) or (x[10] <= p[P_A_MIN] and a_dot < 0.0)
    ):
        a_dot = 0.0
    return u0, a_dot


@njit(cache=True, inline="always")
def _branch_field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, out, at_limits):  # type: ignore[no-untyped-def]
    """``d/dt`` of the states on the held branches; ``at_limits``: the actuator stops at its
    limits whatever the lock says (the two sides of a sliding mode, which share one lock)."""
    u0, a_dot = _branch_controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc,
                                 at_limits)  # fmt: skip
    gap = x[1] - ground_height(x[0], p)
    state_derivative_in(
        x, u0, a_dot, gap, md[MD_CONTACT] != 0, md[MD_PUSH] != 0, md[MD_COMP] != 0, p, out
    )
    out[12] = 0.0


@njit_noalloc
def _slide_sides(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, out_c, out_t):  # type: ignore[no-untyped-def]
    """The fields on both sides of the surface ``r_dot = 0``: COMPRESSION (``r_dot < 0``) into
    ``out_c``, THRUST or OTHER (``r_dot >= 0``) into ``out_t``; returns their ``r_ddot``."""
    rdn = md[MD_RDN]
    md[MD_RDN] = 1
    u0_c, a_dot_c = _branch_controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc,
                                     True)  # fmt: skip
    md[MD_RDN] = 0
    u0_t, a_dot_t = _branch_controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc,
                                     True)  # fmt: skip
    md[MD_RDN] = rdn
    # One pass of the dynamics for both sides: they differ only in the controls.
    gap = x[1] - ground_height(x[0], p)
    state_derivative_pair_in(
        x, u0_c, a_dot_c, u0_t, a_dot_t, gap, md[MD_CONTACT] != 0, md[MD_PUSH] != 0,
        md[MD_COMP] != 0, p, out_c, out_t,
    )  # fmt: skip
    out_c[12] = 0.0
    out_t[12] = 0.0
    return out_c[9], out_t[9]


@njit_noalloc
def _slide_rates(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc):  # type: ignore[no-untyped-def]
    """``r_ddot`` on the COMPRESSION and the THRUST/OTHER side of ``r_dot = 0`` at ``x``
    (``xc`` (38,) is scratch)."""
    return _slide_sides(
        x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, xc[12:25], xc[25:38]
    )


@njit_noalloc
def _sliding_field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, out):  # type: ignore[no-untyped-def]
    """Filippov's field on the surface ``r_dot = 0`` (Filippov 1988, ch. 2; the convex
    combination of the two sides that keeps the motion on the surface)."""
    tmp = xc[12:25]
    s_c, s_t = _slide_sides(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, out, tmp)
    # Kept for the step's event test (_adaptive_one): the sides at a step's last stage are those
    # at its end, and the stages' lowest margin (reset by dp_step) tells whether the sliding
    # mode can have ended inside the step.
    xc[_XC_SC] = s_c
    xc[_XC_ST] = s_t
    xc[_XC_SMIN] = min(xc[_XC_SMIN], s_c, -s_t)
    den = s_c - s_t
    if den > 0.0:
        lam = min(max(s_c / den, 0.0), 1.0)
    else:
        lam = 0.0 if s_c <= 0.0 else 1.0
    for j in range(12):
        out[j] = (1.0 - lam) * out[j] + lam * tmp[j]
    # On the surface r_dot is invariant: its rate is zero by construction.
    out[9] = 0.0


@njit(cache=True, inline="always")
def _field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, out):  # type: ignore[no-untyped-def]
    """``d/dt`` of the states on the held branches (the reward, state 12, is integrated on the
    dense output: its rate is left 0 here); ``xc`` (38,) is scratch."""
    if md[MD_SLIDE] != 0:
        _sliding_field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, out)
    else:
        _branch_field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc, out, False)


@njit_noalloc
def dp_step(x, k1, h, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, K, xs, xn, err, xc):  # type: ignore[no-untyped-def]
    """One Dormand-Prince 5(4) step of size ``h`` [s] from ``x`` (13,) with ``k1 = f(x)``.

    Writes the stages into ``K`` (7, 13) (``K[6] = f(xn)``, first stage of the next step), the
    5th-order result into ``xn`` and the embedded error estimate into ``err``; while sliding,
    ``xc[_XC_SMIN]`` gets the lowest sliding margin ``min(s_c, -s_t)`` over stages 2-7 and
    ``xc[_XC_SC], xc[_XC_ST]`` the two sides at ``xn``.
    """
    n = x.shape[0]
    xc[_XC_SMIN] = math.inf
    for j in range(n):
        K[0, j] = k1[j]
        xs[j] = x[j] + h * (A21 * k1[j])
    _field(xs, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, K[1])
    for j in range(n):
        xs[j] = x[j] + h * (A31 * K[0, j] + A32 * K[1, j])
    _field(xs, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, K[2])
    for j in range(n):
        xs[j] = x[j] + h * (A41 * K[0, j] + A42 * K[1, j] + A43 * K[2, j])
    _field(xs, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, K[3])
    for j in range(n):
        xs[j] = x[j] + h * (A51 * K[0, j] + A52 * K[1, j] + A53 * K[2, j] + A54 * K[3, j])
    _field(xs, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, K[4])
    for j in range(n):
        xs[j] = x[j] + h * (
            A61 * K[0, j] + A62 * K[1, j] + A63 * K[2, j] + A64 * K[3, j] + A65 * K[4, j]
        )
    _field(xs, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, K[5])
    for j in range(n):
        xn[j] = x[j] + h * (
            B1 * K[0, j] + B3 * K[2, j] + B4 * K[3, j] + B5 * K[4, j] + B6 * K[5, j]
        )
    _field(xn, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, K[6])
    for j in range(n):
        err[j] = h * (
            E1 * K[0, j] + E3 * K[2, j] + E4 * K[3, j] + E5 * K[4, j] + E6 * K[5, j]
            + E7 * K[6, j]
        )  # fmt: skip


@njit_noalloc
def _dense_coefficients(K, Q):  # type: ignore[no-untyped-def]
    """``Q`` (13, 4): the dense output's polynomial coefficients per state (times h)."""
    for j in range(Q.shape[0]):
        for m in range(4):
            v = 0.0
            for i in range(7):
                v += K[i, j] * DENSE_P[i, m]
            Q[j, m] = v


@njit(cache=True, inline="always")
def _interpolate(x, h, Q, s, out):  # type: ignore[no-untyped-def]
    """Dense output at ``t + s h`` (``0 <= s <= 1``) into ``out``."""
    for j in range(x.shape[0]):
        out[j] = x[j] + h * s * (Q[j, 0] + s * (Q[j, 1] + s * (Q[j, 2] + s * Q[j, 3])))


# --------------------------------------------------------------------------------------------
# Events
# --------------------------------------------------------------------------------------------


@njit_noalloc
def _event(e, x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, wt, watch_up, xc, g):  # type: ignore[no-untyped-def]
    """Value of event function ``e`` at ``x`` (``g`` (N_EV,) is scratch)."""
    _events_all(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, wt, watch_up, xc, g)
    return g[e]


@njit_noalloc
def _lock_consistent(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc):  # type: ignore[no-untyped-def]
    """Re-read the actuator lock after the controls may have changed (model.md §1)."""
    u1 = _controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)[1]
    a = x[10]
    lock = md[MD_LOCK]
    if lock > 0 and not u1 > 0.0:
        md[MD_LOCK] = 0
    elif lock < 0 and not u1 < 0.0:
        md[MD_LOCK] = 0
    elif lock == 0:
        if a >= p[P_A_MAX] and u1 > 0.0:
            md[MD_LOCK] = 1
        elif a <= p[P_A_MIN] and u1 < 0.0:
            md[MD_LOCK] = -1


@njit_noalloc
def _init_branches(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc):  # type: ignore[no-untyped-def]
    """The branches the state shows, as :func:`hopper.dynamics.state_derivative` reads them."""
    gap = x[1] - ground_height(x[0], p)
    md[MD_CONTACT] = 0 if gap >= 0.0 else 1
    md[MD_PUSH] = 1 if ground_push(gap, x[6], p) > 0.0 else 0
    md[MD_COMP] = 1 if leg_compressed(x[4], x[10], p) else 0
    md[MD_RDN] = 1 if x[9] < 0.0 else 0
    md[MD_RSHORT] = 1 if x[4] < p[P_rs0] else 0
    md[MD_KTH] = int(math.floor((x[2] + math.pi) / TWO_PI))
    md[MD_KPHI] = int(math.floor((x[3] + math.pi) / TWO_PI))
    md[MD_PHASE] = autonomous_phase(x, p)
    md[MD_LOCK] = 0
    md[MD_SLIDE] = 0
    _lock_consistent(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)


@njit_noalloc
def _apply(e, x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc):  # type: ignore[no-untyped-def]
    """Switch the branch of event ``e`` (< N_SWITCH) at the located state ``x``."""
    if e == EV_GROUND:
        if md[MD_CONTACT] == 0:
            md[MD_CONTACT] = 1
            md[MD_PUSH] = 1 if ground_push(x[1] - ground_height(x[0], p), x[6], p) > 0.0 else 0
            md[MD_RDN] = 1 if x[9] < 0.0 else 0
            md[MD_RSHORT] = 1 if x[4] < p[P_rs0] else 0
            if md[MD_PHASE] == FLIGHT:
                md[MD_PHASE] = COMPRESSION
        else:
            md[MD_CONTACT] = 0
            md[MD_PHASE] = FLIGHT
            md[MD_SLIDE] = 0
    elif e == EV_PUSH:
        md[MD_PUSH] = 1 - md[MD_PUSH]
    elif e == EV_STOP:
        md[MD_COMP] = 1 - md[MD_COMP]
    elif e == EV_ACT_HI or e == EV_ACT_LO:
        if md[MD_LOCK] == 0:
            # Onto the limit exactly, as the fixed-step path clips (model.md §1).
            x[10] = p[P_A_MAX] if e == EV_ACT_HI else p[P_A_MIN]
        else:
            md[MD_LOCK] = 0
    elif e == EV_RDOT:
        if kind == KIND_RAIBERT_SM:
            md[MD_PHASE] = THRUST
        else:
            s_c, s_t = _slide_rates(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
            if md[MD_SLIDE] != 0:
                # Leaving the surface to the side whose field stopped pushing onto it.
                md[MD_SLIDE] = 0
                md[MD_RDN] = 1 if s_c < -s_t else 0
            elif s_c > 0.0 and s_t < 0.0:
                # Both sides push onto r_dot = 0: the motion slides on it (Filippov) instead of
                # chattering between the phases.
                md[MD_SLIDE] = 1
                md[MD_RDN] = 0
            else:
                md[MD_RDN] = 1 - md[MD_RDN]
            md[MD_RSHORT] = 1 if x[4] < p[P_rs0] else 0
    elif e == EV_RLEN:
        if kind == KIND_RAIBERT_SM:
            md[MD_PHASE] = OTHER
        else:
            md[MD_RSHORT] = 1 - md[MD_RSHORT]
    elif e == EV_THETA:
        md[MD_KTH] += 1 if x[2] - TWO_PI * md[MD_KTH] > 0.0 else -1
    elif e == EV_PHI:
        md[MD_KPHI] += 1 if x[3] - TWO_PI * md[MD_KPHI] > 0.0 else -1
    if e == EV_ACT_HI or e == EV_ACT_LO:
        if md[MD_LOCK] == 0 and (x[10] == p[P_A_MAX] or x[10] == p[P_A_MIN]):
            _lock_consistent(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
    else:
        _lock_consistent(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
    if e != EV_RDOT and md[MD_SLIDE] != 0 and md[MD_CONTACT] != 0:
        # Another branch switched under a sliding motion: it slides on only while both sides
        # still push onto the surface.
        s_c, s_t = _slide_rates(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
        if not (s_c > 0.0 and s_t < 0.0):
            md[MD_SLIDE] = 0
            md[MD_RDN] = 1 if s_c < -s_t else 0


@njit_noalloc
def _root(
    e,
    x,
    h,
    Q,
    s_a,
    g_a,
    s_b,
    g_b,
    tol_s,
    off,
    md,
    kind,
    held,
    hu,
    gains,
    w,
    netspec,
    n_hidden,
    p,
    rw,
    wt,
    wu,
    xi,
    xc,
):  # type: ignore[no-untyped-def]
    """Illinois method on the dense output for the root of ``g_e + off``: ``g_a`` > 0 at
    ``s_a``, ``g_b`` <= 0 at ``s_b`` (both including ``off``).

    Returns the bracket's right end ``s_b`` once ``s_b - s_a <= tol_s``.
    """
    gr = xc[_XC_ROOT : _XC_ROOT + N_EV]
    side = 0
    for _ in range(200):
        if s_b - s_a <= tol_s:
            break
        s = (s_a * g_b - s_b * g_a) / (g_b - g_a)
        if not (s_a < s < s_b):
            s = 0.5 * (s_a + s_b)
        _interpolate(x, h, Q, s, xi)
        g = _event(e, xi, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, wt, wu, xc, gr)
        g += off
        if g > 0.0:
            s_a = s
            g_a = g
            if side == -1:
                g_b *= 0.5
            side = -1
        else:
            s_b = s
            g_b = g
            if side == 1:
                g_a *= 0.5
            side = 1
    return s_b


@njit_noalloc
def _foot_min(x, h, Q, s_a, s_b, xi):  # type: ignore[no-untyped-def]
    """Where the foot's height is lowest on ``[s_a, s_b]`` of the dense output (bisection on
    ``y_ft_dot``, which is negative at ``s_a`` and positive at ``s_b``)."""
    for _ in range(60):
        s = 0.5 * (s_a + s_b)
        _interpolate(x, h, Q, s, xi)
        if xi[6] < 0.0:
            s_a = s
        else:
            s_b = s
    return 0.5 * (s_a + s_b)


@njit_noalloc
def _first_crossing(
    x,
    xn,
    h,
    Q,
    g0,
    g1,
    gs,
    e_lo,
    e_hi,
    tol_s,
    md,
    kind,
    held,
    hu,
    gains,
    w,
    netspec,
    n_hidden,
    p,
    rw,
    wt,
    wu,
    xi,
    xc,
    dead,
):  # type: ignore[no-untyped-def]
    """Earliest crossing of events ``e_lo <= e < e_hi`` in the step: ``(s, e)``, or ``(2, -1)``.

    ``g0`` and ``g1`` hold the event values at the step's start and end, ``gs`` (3, N_EV) at
    the interior samples.  ``dead`` (N_EV,) is a dead band: a switch needs its function to
    reach ``-dead[e]`` (excursions of numerical noise about a switching surface the motion
    slides on, such as the leg resting on its stop in flight, are no switches); its time is
    then the zero of ``g_e`` (of ``g_e + dead[e]`` if the step starts inside the band).
    """
    best_s = 2.0
    best_e = -1
    n_s = _SAMPLES.shape[0]
    for e in range(e_lo, e_hi):
        s_prev = 0.0
        g_prev = g0[e]
        for i in range(n_s + 1):
            s_i = _SAMPLES[i] if i < n_s else 1.0
            if s_i >= best_s:
                break
            g_i = gs[i, e] if i < n_s else g1[e]
            if g_prev > -dead[e] and not g_i > -dead[e]:
                off = 0.0 if g_prev > 0.0 else dead[e]
                s = _root(
                    e, x, h, Q, s_prev, g_prev + off, s_i, g_i + off, tol_s, off, md, kind, held,
                    hu, gains, w, netspec, n_hidden, p, rw, wt, wu, xi, xc,
                )  # fmt: skip
                if s < best_s:
                    best_s = s
                    best_e = e
                break
            if e == EV_GROUND and md[MD_CONTACT] == 0 and g_prev > 0.0 and g_i > 0.0:
                # The foot may dip below the ground and come back between two samples (a
                # grazing contact): look at its lowest point.
                _interpolate(x, h, Q, s_prev, xi)
                v_a = xi[6]
                if i < n_s:
                    _interpolate(x, h, Q, s_i, xi)
                    v_b = xi[6]
                else:
                    v_b = xn[6]
                if v_a < 0.0 and v_b > 0.0:
                    s_m = _foot_min(x, h, Q, s_prev, s_i, xi)
                    _interpolate(x, h, Q, s_m, xi)
                    gap_m = xi[1] - ground_height(xi[0], p)
                    if gap_m <= -dead[e] and s_m < best_s:
                        s = _root(
                            e, x, h, Q, s_prev, g_prev, s_m, gap_m, tol_s, 0.0, md, kind, held,
                            hu, gains, w, netspec, n_hidden, p, rw, wt, wu, xi, xc,
                        )  # fmt: skip
                        if s < best_s:
                            best_s = s
                            best_e = e
                        break
            s_prev = s_i
            g_prev = g_i
    return best_s, best_e


@njit_noalloc
def _events_all(
    x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, wt, wu, xc, g, slide=math.nan
):  # type: ignore[no-untyped-def]
    """Every event function at ``x`` into ``g`` (N_EV,): positive while its branch holds (1.0:
    not watched now).  Returns the body clearance [m] and the shaped reward's integrand.

    ``slide``: the sliding mode's event value at ``x`` when the caller knows it (from the
    step's stages), NaN to compute it (two evaluations of the field)."""
    contact = md[MD_CONTACT] != 0
    gap = x[1] - ground_height(x[0], p)
    g[EV_GROUND] = -gap if contact else gap
    if contact and p[P_GROUND_LAW] != GROUND_ANCHORED:
        f = ground_push(gap, x[6], p)
        g[EV_PUSH] = f if md[MD_PUSH] != 0 else -f
    else:
        g[EV_PUSH] = 1.0
    if p[P_LEG_ARRANGEMENT] == LEG_FIXED_STOP:
        d = p[P_rs0] - x[4]
    else:
        d = p[P_rs0] - x[4] + x[10]
    g[EV_STOP] = d if md[MD_COMP] != 0 else -d
    lock = md[MD_LOCK]
    smooth = not held and (
        kind == KIND_RAIBERT or kind == KIND_RAIBERT_SM or kind == KIND_NETWORK or kind == KIND_MLP
    )
    g[EV_ACT_HI] = 1.0
    g[EV_ACT_LO] = 1.0
    if lock == 0:
        g[EV_ACT_HI] = p[P_A_MAX] - x[10]
        g[EV_ACT_LO] = x[10] - p[P_A_MIN]
    elif smooth and (kind == KIND_NETWORK or kind == KIND_MLP):
        # Held at a limit: a smooth controller's u1 may stop pushing out (the others change u1
        # only at their own events, where the lock is re-read).
        u1 = _controls(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)[1]
        if lock > 0:
            g[EV_ACT_HI] = u1
        else:
            g[EV_ACT_LO] = -u1
    g[EV_RDOT] = 1.0
    g[EV_RLEN] = 1.0
    if contact and (kind == KIND_RAIBERT_SM or (kind == KIND_RAIBERT and not held)):
        if kind == KIND_RAIBERT and md[MD_SLIDE] != 0:
            # Sliding: it ends where either side stops pushing onto the surface.
            if math.isnan(slide):
                s_c, s_t = _slide_rates(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
                g[EV_RDOT] = min(s_c, -s_t)
            else:
                g[EV_RDOT] = slide
        elif kind == KIND_RAIBERT:
            g[EV_RDOT] = -x[9] if md[MD_RDN] != 0 else x[9]
        if kind == KIND_RAIBERT:
            if md[MD_RDN] == 0:
                g[EV_RLEN] = p[P_rs0] - x[4] if md[MD_RSHORT] != 0 else x[4] - p[P_rs0]
        elif md[MD_PHASE] == COMPRESSION:
            g[EV_RDOT] = -x[9]
        elif md[MD_PHASE] == THRUST:
            g[EV_RLEN] = p[P_rs0] - x[4]
    if smooth:
        v = x[2] - TWO_PI * md[MD_KTH]
        g[EV_THETA] = min(v + math.pi, math.pi - v)
        v = x[3] - TWO_PI * md[MD_KPHI]
        g[EV_PHI] = min(v + math.pi, math.pi - v)
    else:
        g[EV_THETA] = 1.0
        g[EV_PHI] = 1.0
    y_com, integrand, clearance, clear_h, phi_w, vx = observe_state(x, p, rw[0], rw[1], rw[2])
    g[EV_FALL] = y_com
    g[EV_CLEAR] = clear_h if wu[1] else 1.0
    g[EV_UPRIGHT] = min(wt[0] - abs(phi_w), wt[1] - abs(vx)) if wu[0] else 1.0
    return clearance, integrand


@njit_noalloc
def _may_cross(g0, gs, g1, band, e_lo, e_hi):  # type: ignore[no-untyped-def]
    """Whether any event ``e_lo <= e < e_hi`` leaves its side between two samples of the step
    (the test :func:`_first_crossing` makes before locating anything)."""
    n_s = gs.shape[0]
    for e in range(e_lo, e_hi):
        g_prev = g0[e]
        for i in range(n_s + 1):
            g_i = gs[i, e] if i < n_s else g1[e]
            if g_prev > -band[e] and not g_i > -band[e]:
                return True
            g_prev = g_i
    return False


@njit_noalloc
def _lowest(g0, gs, g1, e):  # type: ignore[no-untyped-def]
    v = min(g0[e], g1[e])
    for i in range(gs.shape[0]):
        v = min(v, gs[i, e])
    return v


@njit_noalloc
def _upright_at(t, x, p, rw, wt, win_lo, win_hi, t_upright):  # type: ignore[no-untyped-def]
    """Record ``t`` in every watched window holding ``t`` if ``x`` is outside the bounds."""
    _, _, _, _, phi_w, vx = observe_state(x, p, rw[0], rw[1], rw[2])
    if abs(phi_w) <= wt[0] and abs(vx) <= wt[1]:
        return
    for k in range(win_lo.shape[0]):
        if win_lo[k] <= t <= win_hi[k] and t_upright[k] == math.inf:
            t_upright[k] = t


@njit_noalloc
def _apply_pushes(x, p, i_push, t):  # type: ignore[no-untyped-def]
    """Apply the pushes from ``i_push`` on whose time is at most ``t`` (model.md §11:
    ``x_ft_dot += dv``); returns the next push's index and time (``inf``: none left)."""
    n_push = int(p[P_N_PUSHES])
    while i_push < n_push and p[N_PARAMS + 2 * i_push] <= t:
        x[5] += p[N_PARAMS + 2 * i_push + 1]
        i_push += 1
    return i_push, (p[N_PARAMS + 2 * i_push] if i_push < n_push else math.inf)


@njit_noalloc
def _log(ev_t, ev_id, n_logged, t, e):  # type: ignore[no-untyped-def]
    if n_logged < ev_t.shape[0]:
        ev_t[n_logged] = t
        ev_id[n_logged] = e
    return n_logged + 1


@njit(cache=True)
def _adaptive_one(
    x0,
    kind,
    gains,
    w,
    netspec,
    n_hidden,
    period,
    p,
    horizon,
    tol,
    rw,
    wt,
    win_lo,
    win_hi,
    stops,
    stop_clear,
    record_dt,
    traj,
    x_out,
    t_upright,
    ev_t,
    ev_id,
    h0,
):  # type: ignore[no-untyped-def]
    """Integrate one trajectory with events.

    ``tol`` is :meth:`AdaptiveSettings.to_array`; ``rw`` the reward shaping, ``wt`` the
    upright bounds; the upright windows are ``[win_lo[k], win_hi[k]]`` [s]; ``stops`` the
    sorted times [s] every step must end on (window ends, the horizon last); ``period`` the
    hold of a sampled controller (0: evaluated at every stage).  ``traj`` (K, 12) receives the
    dense output at multiples of ``record_dt``; ``ev_t``, ``ev_id`` (L,) the first L switches.

    ``h0`` [s] is the first step to try (0: 1e-4 s), e.g. the step a previous run of the
    same trajectory ended with.

    Returns ``(t_fall, cause, shaped, min_body, mode, fell, t_clear, accepted, evaluations,
    next_step)``; ``next_step`` [s] is the step the run would have tried next.
    """
    n = N_AUG
    rtol = tol[0]
    atol = tol[1]
    max_step = tol[2]
    min_step = tol[3]
    max_steps = int(tol[4])
    ev_tol = tol[5]
    dwell = tol[6]
    ground_band = max(DEAD_BAND * atol, tol[7])
    # Per-state absolute tolerances of the error norm: atol, and atol * rate_scale (tol[8]) for
    # the five rates.
    abs_tol = np.full(12, atol)
    abs_tol[X_FT_DOT : R_DOT + 1] = tol[8]
    x = np.zeros(n)
    for j in range(12):
        x[j] = x0[j]
    xn = np.empty(n)
    xs = np.empty(n)
    xi = np.empty(n)
    err = np.empty(n)
    k1 = np.empty(n)
    # The kernel's scratch, then the controller's (hopper.controllers.kernel.control).
    xc = np.empty(_XC_SIZE + control_scratch_size(kind, netspec))
    ctrl_scratch = xc[_XC_SIZE:]
    K = np.empty((7, n))
    Q = np.empty((n, 4))
    md = np.zeros(N_MD, dtype=np.int64)
    g0 = np.empty(N_EV)
    g1 = np.empty(N_EV)
    gs = np.empty((_SAMPLES.shape[0], N_EV))
    # Dead bands of the switches (see _first_crossing): ten times the error tolerance of the
    # states they read (the ground-force switch in newtons).
    # The foot's height crosses zero away from any resting point, so its band is set by atol or,
    # wider, by ``ground_band`` (grazes shallower than it carry no force worth a switch).
    dead = np.zeros(N_EV)
    for e in range(N_SWITCH):
        dead[e] = DEAD_BAND * (atol + rtol)
    dead[EV_GROUND] = ground_band
    dead[EV_PUSH] = ground_band * (p[P_KG] + p[P_BG])
    fresh = np.zeros(N_EV, dtype=np.int64)
    last_sw = np.full(N_EV, -math.inf)
    dwell_until = np.full(N_EV, -math.inf)
    band = np.zeros(N_EV)
    wu = np.zeros(2, dtype=np.int64)
    # g0 is the previous step's g1 when nothing but the state's advance changed in between
    # (same state, branches and watched windows): one evaluation of the events saved per step.
    wu_prev = np.full(2, -1, dtype=np.int64)
    g_carried = False
    hu = np.zeros(2)
    held = period > 0.0
    n_rec = traj.shape[0]
    n_logged = 0
    t_upright[:] = math.inf
    t = 0.0

    md[MD_PHASE] = autonomous_phase(x, p)
    # Observation noise and delay (hopper.sensing) act at the samples only.
    hist = sensing_history(p, period)
    if held:
        u0h, u1h = sampled_controls(
            kind, x, md[MD_PHASE], gains, w, netspec, n_hidden, p, x0, 0, hist, ctrl_scratch
        )
        hu[0] = u0h
        hu[1] = u1h
    _init_branches(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
    y_com, _, clear_min, c0, _, _ = observe_state(x, p, rw[0], rw[1], rw[2])
    _upright_at(0.0, x, p, rw, wt, win_lo, win_hi, t_upright)
    t_clear = math.inf
    if c0 <= 0.0:
        t_clear = 0.0
    if n_rec > 0:
        for j in range(12):
            traj[0, j] = x[j]
    mode_out = md[MD_PHASE] if kind == KIND_RAIBERT_SM else update_mode(kind, 0, x, p)
    if y_com <= 0.0 or (stop_clear and t_clear == 0.0):
        for j in range(12):
            x_out[j] = x[j]
        c = _CAUSE_COM if y_com <= 0.0 else _CAUSE_BODY
        return 0.0, c, 0.0, clear_min, mode_out, True, t_clear, 0, 0, 0.0
    next_rec = 1
    n_sample = 0
    next_sample = period if held else math.inf
    # Pushes (model.md §11): time events at which x_ft_dot jumps by dv.
    i_push, next_push = _apply_pushes(x, p, 0, 0.0)
    i_stop = 0
    n_stops = stops.shape[0]
    e_hard = EV_CLEAR + 1 if stop_clear else EV_CLEAR

    _field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, k1)
    nfev = 1
    n_att = 0
    n_acc = 0
    h = min(max_step, h0) if h0 > 0.0 else min(max_step, 1e-4)
    cause = _CAUSE_NONE
    fell = False
    t_fall = horizon
    sampled = False
    post_sample = False
    h_sample = 0.0
    while t < horizon:
        while i_stop < n_stops - 1 and stops[i_stop] <= t:
            i_stop += 1
        t_stop = min(stops[i_stop], min(next_sample, next_push))
        wu[0] = 0
        for k in range(win_lo.shape[0]):
            if win_lo[k] <= t < win_hi[k] and t_upright[k] == math.inf:
                wu[0] = 1
        wu[1] = 1 if t_clear == math.inf else 0
        band[:] = dead
        for e in range(N_SWITCH):
            if t < dwell_until[e]:
                band[e] = math.inf
                t_stop = min(t_stop, dwell_until[e])
        if g_carried and wu[0] == wu_prev[0] and wu[1] == wu_prev[1]:
            for e in range(N_EV):
                g0[e] = g1[e]
        else:
            _events_all(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, wt, wu, xc, g0)
        wu_prev[0] = wu[0]
        wu_prev[1] = wu[1]
        g_carried = False
        # A switch already past at the start (not the one just made here): make it now.
        changed = False
        for _ in range(N_SWITCH):
            e_now = -1
            for e in range(N_SWITCH):
                if g0[e] < -band[e] and fresh[e] == 0:
                    e_now = e
                    break
            if e_now < 0:
                break
            _apply(e_now, x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
            fresh[e_now] = 1
            if t - last_sw[e_now] < _CHATTER:
                dwell_until[e_now] = t + dwell
                band[e_now] = math.inf
            last_sw[e_now] = t
            n_logged = _log(ev_t, ev_id, n_logged, t, e_now)
            changed = True
            _events_all(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, wt, wu, xc, g0)
        if changed:
            _field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, k1)
            nfev += 1
        # Terminal and observed events already past at the start (never expected: a located
        # event ends its step): take them here rather than lose them.
        if g0[EV_CLEAR] <= 0.0 and wu[1] != 0:
            t_clear = t
            if stop_clear:
                t_fall = t
                cause = _CAUSE_BODY
                fell = True
                break
        if g0[EV_FALL] <= 0.0:
            t_fall = t
            cause = _CAUSE_COM
            fell = True
            t_clear = min(t_clear, t)
            break

        h_try = min(h, max_step)
        landing = False
        if t + h_try >= t_stop:
            h_try = t_stop - t
            landing = True
        target = -1
        hit = -1
        n_re = 0
        rejected = False
        en = 0.0
        ended = False
        forced = False
        quad = 0.0
        cl_samples = math.inf
        cl_end = math.inf
        tol_s = 0.0
        # After a switch is located, the step is cut back to it on its own dense output rather
        # than retaken: the branches were held over the whole step, so the dense output on
        # [t, t_switch] is the solution of the one smooth field in force there.
        cut = False
        while True:
            if cut:
                _interpolate(x, h_try, Q, 1.0, xn)
            else:
                if n_att >= max_steps:
                    cause = _CAUSE_MAX_STEPS
                    ended = True
                    break
                n_att += 1
                dp_step(x, k1, h_try, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, K,
                        xs, xn, err, xc)  # fmt: skip
                # A sliding field evaluates both sides of its surface.
                nfev += 12 if md[MD_SLIDE] != 0 else 6
                finite = True
                e2 = 0.0
                for j in range(12):
                    v = xn[j]
                    if not (math.isfinite(v) and math.isfinite(K[6, j])):
                        finite = False
                        break
                    q = err[j] / (abs_tol[j] + rtol * max(abs(x[j]), abs(v)))
                    e2 += q * q
                en = math.sqrt(e2 / 12.0) if finite else math.inf
                if not en <= 1.0:
                    fac = 0.2 if not finite else max(0.2, 0.9 * en**-0.2)
                    h = h_try * fac
                    h_try = h
                    landing = False
                    rejected = True
                    if h_try < min_step:
                        cause = _CAUSE_MIN_STEP if finite else _CAUSE_NONFINITE
                        ended = True
                        break
                    if t + h_try >= t_stop:
                        h_try = t_stop - t
                        landing = True
                    continue
                # Accepted by the error control: look for switches on the dense output.
                _dense_coefficients(K, Q)
            # While sliding, the step's stages evaluated both sides of the surface: at its end
            # (the last stage is f(xn)) the event value is known exactly, and where every stage
            # and both ends keep a positive margin the interior samples are not evaluated (they
            # could show no switch); otherwise they are, as for any event.
            slide_end = math.nan
            slide_in = math.nan
            if md[MD_SLIDE] != 0 and not cut:
                slide_end = min(xc[_XC_SC], -xc[_XC_ST])
                if g0[EV_RDOT] > 0.0 and slide_end > 0.0 and xc[_XC_SMIN] > 0.0:
                    slide_in = min(g0[EV_RDOT], slide_end, xc[_XC_SMIN])
            cl_samples = math.inf
            quad = 0.0
            for i in range(_SAMPLES.shape[0]):
                _interpolate(x, h_try, Q, _SAMPLES[i], xi)
                g_tmp = gs[i]
                cl, rate = _events_all(xi, md, kind, held, hu, gains, w, netspec, n_hidden, p,
                                       rw, wt, wu, xc, g_tmp, slide_in)  # fmt: skip
                cl_samples = min(cl_samples, cl)
                quad += _GAUSS_W[i] * rate
            cl_end, _ = _events_all(xn, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, wt,
                                    wu, xc, g1, slide_end)  # fmt: skip
            tol_s = ev_tol / h_try
            if forced:
                # Cut back too many times (each cut found an earlier switch): end here.
                hit = target
                break
            s_sw = 2.0
            e_sw = -1
            if _may_cross(g0, gs, g1, band, 0, e_hard) or (
                md[MD_CONTACT] == 0
                and (x[6] < 0.0 or xn[6] < 0.0)
                and _lowest(g0, gs, g1, EV_GROUND) < _GRAZE_HEIGHT
            ):
                s_sw, e_sw = _first_crossing(
                    x, xn, h_try, Q, g0, g1, gs, 0, e_hard, tol_s, md, kind, held, hu, gains, w,
                    netspec, n_hidden, p, rw, wt, wu, xi, xc, band,
                )  # fmt: skip
            if e_sw >= 0:
                if (1.0 - s_sw) * h_try <= 10.0 * ev_tol:
                    hit = e_sw
                    break
                # Cut the step back to end on the switch (never past it): the dense output on
                # [0, s_sw] of the step, rescaled to the shorter step.
                sc = s_sw
                for j in range(n):
                    Q[j, 1] *= sc
                    Q[j, 2] *= sc * sc
                    Q[j, 3] *= sc * sc * sc
                h_try = s_sw * h_try
                landing = False
                target = e_sw
                n_re += 1
                forced = n_re > _MAX_RESTEPS
                cut = True
                continue
            if cut:
                # The cut step ends on the located switch, just past its zero.
                hit = target
            break
        if ended:
            t_fall = t
            fell = True
            t_clear = min(t_clear, t)
            break
        t_old = t
        xn[12] = x[12] + h_try * quad
        t = t_stop if landing else t + h_try
        n_acc += 1
        # Observed (not switching) events inside the accepted step.
        for e in range(e_hard, N_EV):
            if (e == EV_CLEAR and wu[1] == 0) or (e == EV_UPRIGHT and wu[0] == 0):
                continue
            if not _may_cross(g0, gs, g1, band, e, e + 1):
                continue
            s_o, e_o = _first_crossing(
                x, xn, h_try, Q, g0, g1, gs, e, e + 1, tol_s, md, kind, held, hu, gains, w,
                netspec, n_hidden, p, rw, wt, wu, xi, xc, band,
            )  # fmt: skip
            if e_o < 0:
                continue
            t_o = min(t_old + s_o * h_try, t)
            if e == EV_CLEAR:
                t_clear = t_o
            else:
                for k in range(win_lo.shape[0]):
                    if win_lo[k] <= t_o <= win_hi[k] and t_upright[k] == math.inf:
                        t_upright[k] = t_o
        while next_rec < n_rec and next_rec * record_dt <= t + 1e-12 * record_dt:
            s_r = (next_rec * record_dt - t_old) / h_try
            if s_r >= 1.0:
                for j in range(12):
                    traj[next_rec, j] = xn[j]
            else:
                _interpolate(x, h_try, Q, max(s_r, 0.0), xi)
                for j in range(12):
                    traj[next_rec, j] = xi[j]
            next_rec += 1
        for j in range(n):
            x[j] = xn[j]
            k1[j] = K[6, j]
        clear_min = min(clear_min, min(cl_end, cl_samples))
        for e in range(N_EV):
            fresh[e] = 0
        if hit == EV_FALL:
            t_fall = t
            cause = _CAUSE_COM
            fell = True
            t_clear = min(t_clear, t)
            n_logged = _log(ev_t, ev_id, n_logged, t, hit)
            break
        if hit == EV_CLEAR:
            t_clear = min(t_clear, t)
            t_fall = t
            cause = _CAUSE_BODY
            fell = True
            n_logged = _log(ev_t, ev_id, n_logged, t, hit)
            break
        refresh = False
        if hit >= 0:
            _apply(hit, x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
            fresh[hit] = 1
            if t - last_sw[hit] < _CHATTER:
                dwell_until[hit] = t + dwell
            last_sw[hit] = t
            n_logged = _log(ev_t, ev_id, n_logged, t, hit)
            refresh = True
        if landing:
            if t == next_push:
                i_push, next_push = _apply_pushes(x, p, i_push, t)
                refresh = True
            if held and t == next_sample:
                n_sample += 1
                next_sample = (n_sample + 1) * period
                sampled = True
                u0h, u1h = sampled_controls(
                    kind, x, md[MD_PHASE], gains, w, netspec, n_hidden, p, x0, n_sample, hist,
                    ctrl_scratch,
                )  # fmt: skip
                hu[0] = u0h
                hu[1] = u1h
                _lock_consistent(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, xc)
                refresh = True
            _upright_at(t, x, p, rw, wt, win_lo, win_hi, t_upright)
        if refresh:
            _field(x, md, kind, held, hu, gains, w, netspec, n_hidden, p, rw, xc, k1)
            nfev += 1
        else:
            g_carried = True
        # Next step size.
        fac = 5.0 if en == 0.0 else min(5.0, max(0.2, 0.9 * en**-0.2))
        if rejected:
            fac = min(fac, 1.0)
        h_new = h_try * fac
        if h_try < h and not rejected:
            h = max(h, h_new)
        else:
            h = h_new
        # A held control jumps at every sample and the first step after it resolves the jump's
        # transient: that step starts from what the one after the previous sample found, rather
        # than from the long steps before the sample (which it used to try, and reject).
        if post_sample:
            h_sample = h_new
            post_sample = False
        if sampled:
            if h_sample > 0.0:
                h = min(h, h_sample)
            post_sample = True
            sampled = False
    for j in range(12):
        x_out[j] = x[j]
    mode_out = md[MD_PHASE] if kind == KIND_RAIBERT_SM else update_mode(kind, 0, x, p)
    return t_fall, cause, x[12], clear_min, mode_out, fell, t_clear, n_acc, nfev, h


@njit(cache=True)
def _run_row(b, inputs, outputs):  # type: ignore[no-untyped-def]
    """Simulate row ``b`` of a batch packed by :func:`run_adaptive`."""
    (X0, kind, gains, W, widx, netspec, n_hidden, period, P, pidx, horizon, tol, rw, wt,
     win_lo, win_hi, stops, stop_clear, record_dt, H0) = inputs  # fmt: skip
    (traj, t_fall, cause, shaped, clear, x_final, mode_final, fell, t_clear, t_upright, steps,
     evals, ev_t, ev_id, next_step) = outputs  # fmt: skip
    r = _adaptive_one(
        X0[b], kind, gains, W[widx[b]], netspec, n_hidden, period, P[pidx[b]], horizon, tol, rw, wt,
        win_lo, win_hi, stops, stop_clear, record_dt, traj[b], x_final[b], t_upright[b],
        ev_t[b], ev_id[b], H0[b],
    )  # fmt: skip
    t_fall[b] = r[0]
    cause[b] = r[1]
    shaped[b] = r[2]
    clear[b] = r[3]
    mode_final[b] = r[4]
    fell[b] = r[5]
    t_clear[b] = r[6]
    steps[b] = r[7]
    evals[b] = r[8]
    next_step[b] = r[9]


@njit(cache=True)
def _run_serial(inputs, outputs):  # type: ignore[no-untyped-def]
    for b in range(inputs[0].shape[0]):
        _run_row(b, inputs, outputs)


@njit(cache=True, parallel=True)
def _run_threaded(inputs, outputs):  # type: ignore[no-untyped-def]
    for b in prange(inputs[0].shape[0]):
        _run_row(b, inputs, outputs)


def run_adaptive(
    X0: np.ndarray,
    controller: Any,
    W: np.ndarray,
    widx: np.ndarray,
    params: np.ndarray,
    plant_index: np.ndarray,
    *,
    period: float,
    horizon: float,
    reward: np.ndarray,
    watch: np.ndarray,
    windows: Sequence[float],
    window: float,
    stop_clear: bool,
    record_dt: float,
    n_rec: int,
    threads: int,
    settings: AdaptiveSettings,
    n_events: int = 0,
    initial_step: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Run a packed batch (``X0`` (B, 12)) through the event-locating kernel.

    ``params`` (n, K) are packed plants and worlds (:func:`hopper.world.pack`), row
    ``plant_index[b]`` for trajectory ``b``.

    ``windows`` are the upright horizons [s] (windows ``[T - window, T]``), ``n_rec`` the
    number of recorded samples at multiples of ``record_dt`` [s], ``n_events`` how many
    switches per row to log (``ev_t``, ``ev_id``), ``initial_step`` (B,) the first step [s] to
    try per row (0 or None: 1e-4 s; e.g. ``next_step`` of the run that brought the row here).
    Returns the output arrays by name.
    """
    B = X0.shape[0]
    hs = np.asarray(windows, dtype=np.float64)
    win_hi = hs.copy()
    win_lo = np.maximum(hs - window, 0.0)
    stops = np.unique(np.concatenate([win_lo[win_lo > 0.0], win_hi[win_hi > 0.0], [horizon]]))
    stops = np.ascontiguousarray(stops[stops <= horizon])
    if initial_step is None:
        H0 = np.zeros(B)
    else:
        H0 = np.ascontiguousarray(np.asarray(initial_step, dtype=np.float64).reshape(-1))
        if H0.shape != (B,) or not (np.isfinite(H0).all() and (H0 >= 0.0).all()):
            raise ValueError(f"initial_step must be ({B},) finite steps >= 0 [s]")
    out = {
        "trajectory": np.full((B, n_rec, 12), np.nan),
        "t_fall": np.empty(B),
        "cause": np.empty(B, dtype=np.int8),
        "shaped": np.empty(B),
        "clear": np.empty(B),
        "final_state": np.empty((B, 12)),
        "final_mode": np.empty(B, dtype=np.int64),
        "fell": np.empty(B, dtype=np.bool_),
        "t_clear": np.empty(B),
        "t_upright": np.empty((B, hs.size)),
        "steps": np.empty(B, dtype=np.int64),
        "evaluations": np.empty(B, dtype=np.int64),
        "event_time": np.full((B, n_events), np.nan),
        "event_id": np.full((B, n_events), -1, dtype=np.int64),
        "next_step": np.empty(B),
    }
    inputs = (
        X0, controller.kind, controller.gains_array(), W, widx, controller.netspec_array(),
        controller.n_hidden, float(period), params, plant_index, float(horizon),
        settings.to_array(),
        reward, watch, win_lo, win_hi, stops, bool(stop_clear), float(record_dt), H0,
    )  # fmt: skip
    outputs = tuple(
        out[k] for k in ("trajectory", "t_fall", "cause", "shaped", "clear", "final_state",
                         "final_mode", "fell", "t_clear", "t_upright", "steps", "evaluations",
                         "event_time", "event_id", "next_step")
    )  # fmt: skip
    run_batch(_run_serial, _run_threaded, inputs, outputs, threads=threads)
    return out
