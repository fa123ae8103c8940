"""The event-locating Dormand-Prince 5(4) integrator (:mod:`hopper.adaptive`).

* the touchdown of a vertical drop lands on its ballistic time;
* energy drift without damping over 5 s is below fixed-step RK4's at dt = 1e-4 (model.md §9);
* order of the step (5) and of the dense output (4) on a smooth stretch;
* a foot grazing the ground (in and out between two samples of one step) is found;
* the autonomous Raibert phase sliding on r_dot = 0 is integrated as Filippov's sliding motion
  (few switches, and the fall time of fixed-step RK4 as its step goes to zero);
* batch = loop of singles bit for bit, on any thread count;
* the cap on steps and the minimum step end only their own rows, with their causes;
* the reference values of model.md §10 under the adaptive integrator.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopper.adaptive import (
    EV_GROUND,
    EV_RDOT,
    MD_COMP,
    N_AUG,
    N_MD,
    AdaptiveSettings,
    _dense_coefficients,
    _field,
    _init_branches,
    _interpolate,
    dp_step,
    run_adaptive,
)
from hopper.controllers import RaibertController, ZeroController
from hopper.evalset import frozen_starts
from hopper.initial_conditions import drop_states
from hopper.integrate import (
    CAUSE_COM_BELOW_GROUND,
    CAUSE_MAX_STEPS,
    CAUSE_MIN_STEP,
    CAUSE_NAMES,
    CAUSE_NONE,
    simulate,
)
from hopper.params import ModelParams


def _events(x0: np.ndarray, controller, model: ModelParams, horizon: float, **kw):  # type: ignore[no-untyped-def]
    """Switch log (times, ids) and outputs of one adaptive run."""
    out = run_adaptive(
        np.atleast_2d(x0), controller, controller.weights_array(), np.zeros(1, np.int64),
        model.to_array()[None, :], np.zeros(1, np.int64), period=0.0, horizon=horizon,
        reward=np.array([0.05, 2.0, 0.0]),
        watch=np.array([0.5, 1.0]), windows=[horizon], window=1.0, stop_clear=False,
        record_dt=1e-3, n_rec=kw.pop("n_rec", 0), threads=1,
        settings=AdaptiveSettings(**kw), n_events=200,
    )  # fmt: skip
    ids = out["event_id"][0]
    n = int(np.count_nonzero(ids >= 0))
    return out["event_time"][0][:n], ids[:n], out


def test_touchdown_at_the_ballistic_time() -> None:
    """A vertical drop falls rigidly (the leg rests on its stop): y_ft = y0 - g t^2 / 2."""
    model = ModelParams()
    x0 = drop_states(0.0, 0.0, model)
    times, ids, _ = _events(x0, ZeroController(), model, 1.0)
    t_td = times[np.flatnonzero(ids == EV_GROUND)[0]]
    assert t_td == pytest.approx(math.sqrt(2.0 * x0[1] / model.g), abs=1e-9)


def test_energy_drift_below_rk4() -> None:
    """No damping, no actuation, vertical drop from COM 2.0 m, 5 s (model.md §9)."""
    from test_physics import total_energy

    model = ModelParams(B_L2=0.0, B_G=0.0)
    x0 = drop_states(0.0, 0.0, model)
    drift = {}
    for integrator in ("rk4", "adaptive"):
        res = simulate(
            x0, ZeroController(), model=model, horizon=5.0, record_every=10, integrator=integrator
        )
        assert not res.fell
        assert res.trajectory is not None
        e = np.array([total_energy(x, model) for x in res.trajectory])
        drift[integrator] = float(np.max(np.abs(e - e[0])))
    assert drift["adaptive"] < drift["rk4"]
    assert drift["adaptive"] < 1e-3


def _smooth_setup():  # type: ignore[no-untyped-def]
    """A flight state on the soft spring branch, tilted and spinning (no switch for 20 ms)."""
    model = ModelParams()
    p = model.to_array()
    x0 = drop_states(0.3, 0.2, model)
    x = np.zeros(N_AUG)
    x[:12] = x0
    x[10] = 0.05  # the actuator extended: the spring, not the stiff stop, holds the leg
    x[7] = 2.0
    x[8] = -1.5
    x[5] = 0.7
    c = ZeroController()
    md = np.zeros(N_MD, dtype=np.int64)
    args = (c.kind, False, np.zeros(2), c.gains_array(), c.weights_array()[0], c.netspec_array(),
            c.n_hidden, p, np.array([0.05, 2.0, 0.0]))  # fmt: skip
    _init_branches(x, md, c.kind, False, np.zeros(2), args[3], args[4], args[5], args[6], p,
                   np.empty(12))  # fmt: skip
    assert md[MD_COMP] == 1
    return x, md, args


def _step(x, md, args, h):  # type: ignore[no-untyped-def]
    k1 = np.empty(N_AUG)
    _field(x, md, *args, np.empty(12), k1)
    K = np.empty((7, N_AUG))
    xn = np.empty(N_AUG)
    err = np.empty(N_AUG)
    dp_step(x, k1, h, md, *args, K, np.empty(N_AUG), xn, err, np.empty(12))
    return xn, K, err


def test_order_of_the_step_and_the_dense_output() -> None:
    x, md, args = _smooth_setup()
    errs, dense = [], []
    for h in (8e-3, 4e-3):
        xn, K, _ = _step(x, md, args, h)
        fine = x.copy()
        for _ in range(64):
            fine = _step(fine, md, args, h / 64)[0]
        errs.append(np.max(np.abs(xn[:12] - fine[:12])))
        Q = np.empty((N_AUG, 4))
        _dense_coefficients(K, Q)
        mid = np.empty(N_AUG)
        _interpolate(x, h, Q, 0.5, mid)
        half = x.copy()
        for _ in range(32):
            half = _step(half, md, args, h / 64)[0]
        dense.append(np.max(np.abs(mid[:12] - half[:12])))
    # Local error O(h^6) for the 5th-order step, O(h^5) for the 4th-order dense output.
    assert math.log2(errs[0] / errs[1]) > 5.3
    assert math.log2(dense[0] / dense[1]) > 4.3


def test_grazing_foot_is_found() -> None:
    """The foot, moving down while the leg swings, is pulled back up by the swing: it dips 2 um
    below the ground and comes back within a millisecond, between two samples of one step.
    A dip shallower than the ground band (1 um, 0.01 N of ground force) is no contact, unless
    the band is narrowed."""
    model = ModelParams()
    x0 = drop_states(0.0, 0.2, model)
    x0[6] = -0.1
    x0[7] = 6.0
    high = x0.copy()
    high[1] += 1.0
    res = simulate(high, ZeroController(), model=model, horizon=0.02, record_every=1,
                   dt=1e-5, integrator="adaptive", rtol=1e-10, atol=1e-12)  # fmt: skip
    assert res.trajectory is not None
    lowest = float(np.min(res.trajectory[:, 1])) - high[1]
    assert lowest < -1e-4
    x0[1] = -lowest - 2e-6
    times, ids, out = _events(x0, ZeroController(), model, 0.05)
    ground = times[ids == EV_GROUND]
    assert ground.size >= 2
    assert 0.0 < ground[1] - ground[0] < 1e-3
    # Without the contact the foot would have stayed in flight: the first step that saw it
    # would have sampled it above ground at both its ends.
    assert out["steps"][0] < 200
    x0[1] = -lowest - 5e-7
    times, ids, _ = _events(x0, ZeroController(), model, 0.05)
    assert np.count_nonzero(ids == EV_GROUND) == 0
    times, ids, _ = _events(x0, ZeroController(), model, 0.05, ground_band=1e-8)
    ground = times[ids == EV_GROUND]
    assert ground.size >= 2
    assert 0.0 < ground[1] - ground[0] < 1e-3


def test_raibert_phase_slides_on_r_dot_zero() -> None:
    """Falling starts of the frozen set whose leg, on its stop in stance, rests at r_dot = 0
    while the hip torque jumps between COMPRESSION and OTHER: both phases push r_dot back onto
    zero, a sliding mode.  Integrated as Filippov's convex combination it takes a few dozen
    switches (chattering at the 1e-4 s dwell took thousands), and its fall time is the limit of
    fixed-step RK4, which chatters at its own step: within 1e-5 s of RK4 at dt = 1e-6 with the
    rates held to atol (rate_scale 1), within 3e-5 s at the defaults (start 129's leg comes to
    rest on r_dot = 0 differently with the rates' tolerance at 1e-6 m/s), and at both closer
    than RK4 at dt = 1e-4 comes."""
    X = frozen_starts().first(130).states[[35, 129]]
    c = RaibertController()
    for x in X:
        fine = simulate(x, c, horizon=1.0, dt=1e-6)
        coarse = simulate(x, c, horizon=1.0, dt=1e-4)
        assert fine.fell
        for settings, bound in ((AdaptiveSettings(rate_scale=1.0), 1e-5),
                                (AdaptiveSettings(), 3e-5)):  # fmt: skip
            _, ids, out = _events_log(x, c, 1.0, settings)
            assert 0 < np.count_nonzero(ids == EV_RDOT) < 100
            err = abs(float(out["t_fall"][0]) - fine.t_fall)
            assert err < bound
            assert err < abs(coarse.t_fall - fine.t_fall)


def test_pair_field_equals_two_fields() -> None:
    """The sliding mode's two sides in one pass of the dynamics
    (:func:`hopper.dynamics.state_derivative_pair_in`) are bit for bit the two separate
    evaluations, on random states and branches: the controls enter only tau and a_dot."""
    from hopper.dynamics import state_derivative_in, state_derivative_pair_in

    rng = np.random.default_rng(5)
    p = ModelParams().to_array()
    for _ in range(200):
        x = rng.normal(size=12)
        x[4] = 1.0 + 0.1 * x[4]
        u = rng.normal(scale=50.0, size=4)
        gap = float(rng.normal(scale=0.01))
        br = rng.random(3) < 0.5
        a, b = np.empty(12), np.empty(12)
        a2, b2 = np.empty(12), np.empty(12)
        state_derivative_pair_in(x, u[0], u[1], u[2], u[3], gap, br[0], br[1], br[2], p, a, b)
        state_derivative_in(x, u[0], u[1], gap, br[0], br[1], br[2], p, a2)
        state_derivative_in(x, u[2], u[3], gap, br[0], br[1], br[2], p, b2)
        assert np.array_equal(a, a2) and np.array_equal(b, b2)


def _events_log(  # type: ignore[no-untyped-def]
    x0: np.ndarray, controller, horizon: float, settings: AdaptiveSettings | None = None
):
    """As :func:`_events` (default settings unless given), with room for thousands of
    switches."""
    out = run_adaptive(
        np.atleast_2d(x0), controller, controller.weights_array(), np.zeros(1, np.int64),
        ModelParams().to_array()[None, :], np.zeros(1, np.int64), period=0.0, horizon=horizon,
        reward=np.array([0.05, 2.0, 0.0]), watch=np.array([0.5, 1.0]), windows=[horizon],
        window=1.0, stop_clear=False, record_dt=1e-3, n_rec=0, threads=1,
        settings=settings or AdaptiveSettings(), n_events=20000,
    )  # fmt: skip
    ids = out["event_id"][0]
    return out["event_time"][0], ids[ids >= 0], out


def test_a_run_continues_from_its_next_step() -> None:
    """``initial_step`` only changes where the step size starts: None is 0 (a fresh start at
    1e-4 s) bit for bit, and a run cut in two halves that hands ``next_step`` on takes fewer
    steps for its second half than a fresh restart and ends where the whole run ends."""
    X = _starts()[:3]
    c = RaibertController()
    kw = dict(integrator="adaptive", horizon=0.5)
    plain = simulate(X, c, **kw)  # type: ignore[arg-type]
    zero = simulate(X, c, initial_step=np.zeros(3), **kw)  # type: ignore[arg-type]
    np.testing.assert_array_equal(plain.final_state, zero.final_state)
    np.testing.assert_array_equal(plain.steps, zero.steps)
    assert plain.next_step is not None and (plain.next_step > 1e-4).all()
    whole = simulate(X, c, integrator="adaptive", horizon=1.0)
    carried = simulate(plain.final_state, c, initial_step=plain.next_step, **kw)  # type: ignore[arg-type]
    fresh = simulate(plain.final_state, c, **kw)  # type: ignore[arg-type]
    assert carried.steps is not None and fresh.steps is not None
    assert (carried.steps < fresh.steps).all()
    np.testing.assert_allclose(carried.final_state, whole.final_state, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="initial_step"):
        simulate(X, c, horizon=0.5, initial_step=np.zeros(3))
    with pytest.raises(ValueError, match="initial_step"):
        simulate(X, c, initial_step=np.full(3, -1.0), **kw)  # type: ignore[arg-type]


def _starts() -> np.ndarray:
    rng = np.random.default_rng(3)
    phi = rng.uniform(-0.6, 0.6, 6)
    alpha = rng.uniform(-0.6, 0.6, 6)
    return drop_states(phi, alpha)


def test_batch_equals_loop_and_threads() -> None:
    X = _starts()
    c = RaibertController()
    kw = dict(horizon=2.0, integrator="adaptive", record_every=1000)
    batch = simulate(X, c, **kw)  # type: ignore[arg-type]
    threaded = simulate(X, c, threads=2, **kw)  # type: ignore[arg-type]
    for name in ("t_fall", "cause", "reward_shaped", "final_state", "min_body_height",
                 "t_clear", "t_upright", "trajectory", "steps", "evaluations"):  # fmt: skip
        np.testing.assert_array_equal(getattr(batch, name), getattr(threaded, name))
    for i, x in enumerate(X):
        one = simulate(x, c, **kw)  # type: ignore[arg-type]
        assert one.t_fall == batch.t_fall[i]
        assert one.reward_shaped == batch.reward_shaped[i]
        np.testing.assert_array_equal(one.final_state, batch.final_state[i])
        np.testing.assert_array_equal(one.trajectory, batch.trajectory[i])  # type: ignore[index]


def test_step_cap_and_min_step_end_only_their_rows() -> None:
    c = RaibertController()
    # A start that hops to the horizon in few steps, and one that tumbles (its foot chatters
    # on the ground) and needs many.
    X = drop_states(np.array([0.0, 1.2]), np.array([0.0, 0.5]))
    free = simulate(X, c, horizon=3.0, integrator="adaptive")
    assert free.cause.tolist() == [CAUSE_NONE, CAUSE_COM_BELOW_GROUND]
    cap = 2 * int(free.steps[0]) + 100  # attempted steps, rejected ones included
    assert free.steps[1] > cap
    capped = simulate(
        X, c, horizon=3.0, integrator="adaptive", adaptive=AdaptiveSettings(max_steps=cap)
    )
    assert capped.cause[1] == CAUSE_MAX_STEPS
    assert CAUSE_NAMES[CAUSE_MAX_STEPS] == "max_steps"
    assert capped.fell[1] and 0.0 < capped.t_fall[1] < free.t_fall[1]
    assert capped.t_fall[0] == free.t_fall[0]
    assert capped.reward_shaped[0] == free.reward_shaped[0]
    np.testing.assert_array_equal(capped.final_state[0], free.final_state[0])
    # A minimum step no stance can live with.
    stiff = simulate(X, c, horizon=3.0, integrator="adaptive",
                     adaptive=AdaptiveSettings(min_step=2e-2, max_step=5e-2))  # fmt: skip
    assert stiff.cause[0] == CAUSE_MIN_STEP
    assert np.all(np.isfinite(stiff.final_state))


@pytest.mark.parametrize(
    ("controller", "phi", "alpha", "t_f", "shaped"),
    [
        (RaibertController(), 0.0, 0.0, 5.0, 4.8953),
        (RaibertController(), 0.3, -0.6, 5.0, 4.0983),
        # RK4 at dt = 1e-4 is 7e-4 s late here (RK4 at 1e-6: 1.38989).
        (RaibertController(), 0.5, 0.3, 1.3899, 1.0862),
        (ZeroController(), 0.2, 0.1, 1.4977, 1.1596),
        (ZeroController(), 1.0, 0.5, 0.7306, 0.5908),
    ],
)
def test_reference_values(controller, phi, alpha, t_f, shaped) -> None:  # type: ignore[no-untyped-def]
    res = simulate(drop_states(phi, alpha), controller, horizon=5.0, integrator="adaptive")
    assert res.t_fall == pytest.approx(t_f, abs=3e-3)
    assert res.reward_shaped == pytest.approx(shaped, abs=3e-3)


def test_rk4_rejects_adaptive_settings() -> None:
    with pytest.raises(ValueError, match="adaptive"):
        simulate(drop_states(0.0, 0.0), ZeroController(), horizon=0.1, rtol=1e-6)
    with pytest.raises(ValueError, match="integrator"):
        simulate(drop_states(0.0, 0.0), ZeroController(), horizon=0.1, integrator="euler")
    with pytest.raises(ValueError, match="rtol"):
        AdaptiveSettings(rtol=0.0)


def test_rate_scale_loosens_only_the_rates() -> None:
    """The rates' tolerance ``atol * rate_scale`` cuts the steps that the leg's stiff stop took
    (benchmarks/README.md), for Raibert's controller and the held MLP alike, and Raibert's
    fall times stay within 1e-5 s of a tight reference (rate_scale 1: Hairer's norm with one
    atol, the norm of before)."""
    from hopper.weights import load_controller, shipped_weights_path

    X = frozen_starts(6).states
    tight_ref = AdaptiveSettings(rtol=1e-10, atol=1e-12, rate_scale=1.0, ground_band=1e-11)
    for c in (RaibertController(), load_controller(shipped_weights_path("learned"))):
        runs = {}
        for rs in (1.0, 1000.0):
            tol = AdaptiveSettings(rate_scale=rs)
            runs[rs] = simulate(X, c, horizon=1.5, integrator="adaptive", adaptive=tol)
        assert runs[1000.0].steps.sum() < 0.8 * runs[1.0].steps.sum()  # type: ignore[union-attr]
        if isinstance(c, RaibertController):
            ref = simulate(X, c, horizon=1.5, integrator="adaptive", adaptive=tight_ref)
            assert ref.fell.sum() >= 4
            for r in runs.values():
                assert np.median(np.abs(r.t_fall - ref.t_fall)) < 1e-5
    assert AdaptiveSettings().rate_scale == 1000.0
    assert AdaptiveSettings(rate_scale=50.0).to_array()[8] == pytest.approx(50.0 * 1e-9)
    with pytest.raises(ValueError, match="rate_scale"):
        AdaptiveSettings(rate_scale=0.0)
