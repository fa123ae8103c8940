"""The righting reflex of a drop's first flight (hopper.controllers.reflex).

Its physics is checked against the slow reference model (the angular momentum it computes, the
shape relation phi = c + F(alpha) along a simulated flight), its effect by where it lands, and
its place in the controller by the kernel against the NumPy path.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import reference_model as ref
from hopper.controllers import MlpController, MlpSpec, controls
from hopper.controllers.reflex import (
    N_REFLEX,
    RightingReflex,
    angular_momentum,
    reflex_engaged,
    shape_angle,
)
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.state import PHI, PHI_DOT, THETA, THETA_DOT, Y_FT, R, wrap_angles

P = ModelParams()
HIDDEN = (12, 6)


def _block(reflex: RightingReflex | None = None) -> np.ndarray:
    return (reflex or RightingReflex()).to_array()


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _reference_momentum(x: np.ndarray) -> float:
    """Angular momentum about the whole robot's COM, counter-clockwise positive, from the
    reference model's kinematics: the two COMs' motion plus each link's own spin (its angle
    is measured clockwise, from vertical toward +x)."""
    k = ref.body_kinematics(x, P)
    M, m = P.M, P.m
    pc = (M * k["p_body"] + m * k["p_leg"]) / (M + m)
    vc = (M * k["v_body"] + m * k["v_leg"]) / (M + m)
    h_body = M * _cross(k["p_body"] - pc, k["v_body"] - vc)
    h = h_body + m * _cross(k["p_leg"] - pc, k["v_leg"] - vc)
    return h - P.J * x[PHI_DOT] - P.J1 * x[THETA_DOT]


def _random_states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = sample_starts(n, rng, P)[2] + rng.normal(size=(n, 12)) * 0.3
    X[:, 5:10] = rng.normal(size=(n, 5)) * 3.0
    X[:, R] = rng.uniform(0.6, 1.1, n)
    return X


def test_angular_momentum_is_the_reference_models() -> None:
    """H of the reflex (clockwise positive) is minus the reference's counter-clockwise one."""
    rx = _block()
    for x in _random_states(50, 1):
        h, scale = angular_momentum(x, rx, 0)
        want = -_reference_momentum(x)
        assert h == pytest.approx(want, rel=1e-12, abs=1e-12 * scale)


def _hard_drops(n: int, seed: int, low: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = sample_starts(8 * n, rng, P)[2]
    return X[np.abs(wrap_angles(X[:, PHI])) > low][:n]


def _reflex_only(reflex: RightingReflex | None = None) -> MlpController:
    """A reflex in front of a network that does nothing (zero weights: zero torque, u1 = 0)."""
    spec = MlpSpec(hidden=HIDDEN, reflex=reflex or RightingReflex())
    return MlpController(np.zeros(spec.n_params), spec=spec)


def _first_flight(controller: MlpController, X: np.ndarray, dt: float = 1e-4) -> np.ndarray:
    """(B, K, 12) states every step until the first touchdown (NaN after it)."""
    res = simulate(X, controller, dt=dt, horizon=0.8, record_every=1)
    traj = res.trajectory.copy()
    for b in range(traj.shape[0]):
        down = np.nonzero(traj[b, :, Y_FT] <= 0.0)[0]
        traj[b, down[0] :] = np.nan
    return traj


def test_momentum_stays_zero_and_the_body_follows_the_shape_relation() -> None:
    """In the first flight of a drop the hip torque is internal: H stays 0 (the kernel's
    dynamics), and phi - F(alpha) stays nearly constant while the leg turns about the hip (the
    reflex's closed form for F against the kernel's integration).  A linear F, the relation's
    first-order form, drifts by far more."""
    rx = _block()
    X = _hard_drops(6, 3)
    traj = _first_flight(_reflex_only(), X)
    for b in range(X.shape[0]):
        s = traj[b][np.isfinite(traj[b, :, 0])]
        alpha = s[:, PHI] - s[:, THETA]
        assert np.ptp(alpha) > 3.0, "the leg should turn far about the hip"
        h = np.array([_reference_momentum(x) for x in s])
        assert np.abs(h).max() < 1e-6
        ell = s[:, R] - P.r1
        c = np.array(
            [x[PHI] - shape_angle(a, e, rx, 0) for x, a, e in zip(s, alpha, ell, strict=True)]
        )
        # The relation holds at fixed r; spinning, the leg stretches past its stop by up to
        # 1 cm, which is what is left (the linear form drifts 30 times more).
        assert np.ptp(c) < 0.01
        slope = shape_angle(1e-3, ell[0], rx, 0) / 1e-3
        linear = s[:, PHI] - slope * alpha
        assert np.ptp(linear) > 10 * np.ptp(c)


def test_the_reflex_lands_with_the_foot_under_the_lean() -> None:
    reflex = RightingReflex()
    X = _hard_drops(40, 4)
    traj = _first_flight(_reflex_only(reflex), X, dt=5e-4)
    miss = []
    for b in range(X.shape[0]):
        s = traj[b][np.isfinite(traj[b, :, 0])]
        last = s[-1]
        phi_td = float(wrap_angles(np.array(last[PHI])))
        theta_td = float(wrap_angles(np.array(last[THETA])))
        assert abs(phi_td) <= reflex.body_goal + 0.1
        assert abs(phi_td) < abs(float(wrap_angles(np.array(X[b, PHI])))) - 0.2
        miss.append(theta_td + math.copysign(reflex.foot_angle, phi_td))
    # The held torque (10 ms samples) does not always settle the leg by touchdown.
    assert np.median(np.abs(miss)) < 0.08
    assert np.max(np.abs(miss)) < 0.25


def test_engagement() -> None:
    rx = _block()
    x = _hard_drops(1, 5)[0].copy()
    assert reflex_engaged(x, rx, 0)
    on_ground = x.copy()
    on_ground[Y_FT] = -1e-6
    assert not reflex_engaged(on_ground, rx, 0)
    near_upright = x.copy()
    near_upright[PHI] = 0.9
    assert not reflex_engaged(near_upright, rx, 0)
    spinning = x.copy()
    spinning[PHI_DOT] = 2.0  # the body turning with the leg still: momentum is not zero
    assert not reflex_engaged(spinning, rx, 0)
    # A counter-rotation of zero momentum is engaged.
    turning = x.copy()
    turning[THETA_DOT] = -30.0
    # H is linear in phi_dot: H(phi_dot) = H(0) + I_phi phi_dot.
    h0 = angular_momentum(_only(turning, PHI_DOT, 0.0), rx, 0)[0]
    i_phi = angular_momentum(_only(turning, PHI_DOT, 1.0), rx, 0)[0] - h0
    turning[PHI_DOT] = -h0 / i_phi
    assert abs(angular_momentum(turning, rx, 0)[0]) < 1e-9
    assert reflex_engaged(turning, rx, 0)


def _only(x: np.ndarray, i: int, v: float) -> np.ndarray:
    y = x.copy()
    y[i] = v
    return y


def test_the_kernel_takes_the_reflex_where_engaged_and_the_networks_elsewhere() -> None:
    rng = np.random.default_rng(6)
    one = MlpSpec(hidden=HIDDEN, gate=1.5)
    w = rng.normal(size=one.n_params) * 0.4
    plain = MlpController(w, spec=one)
    with_reflex = MlpController(w, spec=dataclasses.replace(one, reflex=RightingReflex()))
    X = np.concatenate([_hard_drops(100, 7, low=1.0), _random_states(100, 8)])
    rx = _block()
    engaged = np.array([reflex_engaged(x, rx, 0) for x in X])
    assert engaged.sum() > 50 and (~engaged).sum() > 50
    u = controls(with_reflex, X, P.to_array())
    u_plain = controls(plain, X, P.to_array())
    np.testing.assert_array_equal(u[~engaged], u_plain[~engaged])
    assert np.all(u[engaged, 1] == 0.0)
    assert np.abs(u[engaged, 0] - u_plain[engaged, 0]).max() > 10.0
    np.testing.assert_allclose(with_reflex.forward(X), u, rtol=0, atol=1e-10)


def test_spec_round_trip_layout_and_validation() -> None:
    spec = MlpSpec(hidden=HIDDEN, gate=2.0, mirror=True, reflex=RightingReflex(foot_angle=0.4))
    assert MlpSpec.from_dict(spec.to_dict()) == spec
    plain = dataclasses.replace(spec, reflex=None)
    assert "reflex" not in plain.to_dict()
    assert spec.to_array().size == plain.to_array().size + N_REFLEX
    assert spec.architecture.endswith(", after a righting reflex")
    assert spec.single().reflex is None
    with pytest.raises(ValueError, match="foot_angle"):
        RightingReflex(foot_angle=2.0)
    with pytest.raises(ValueError, match="accel"):
        RightingReflex(accel=0.0)
    with pytest.raises(ValueError, match="gain"):
        RightingReflex(gain=float("nan"))
    with pytest.raises(ValueError, match="unknown reflex key"):
        RightingReflex.from_dict({"foot": 1.0})
    with pytest.raises(ValueError, match="sampled"):
        MlpSpec(hidden=HIDDEN, control_period=0.0, reflex=RightingReflex())
