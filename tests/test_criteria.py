"""The success criteria ``com``, ``clear`` and ``upright`` (metric.md §2).

The kernel watches the criteria at every RK4 step.  Here they are recomputed from a trajectory
recorded at every step with the definitions of metric.md §2 written again in NumPy from
``tests/reference_model.py``'s kinematics (the hip, the body's far end ``hip + 2 r2 e(phi)``,
the whole-robot COM and its velocity), and the kernel's first violations are compared with
the first recorded violations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import reference_model as ref
from hopper.analysis.ros import evaluate_controller, revolution_counts
from hopper.controllers import controls, make_controller
from hopper.initial_conditions import drop_states, sample_starts
from hopper.integrate import CAUSE_BODY_BELOW_GROUND, CRITERIA, SuccessParams, simulate
from hopper.params import ModelParams

DT = 5e-4
PARAMS = ModelParams()


def _heights_and_upright(x: np.ndarray, s: SuccessParams) -> tuple[float, bool]:
    """(lowest of COM, hip and body far end [m], inside the upright bounds) for one state."""
    k = ref.body_kinematics(x, PARAMS)
    hip_y = x[ref.Y_FT] + x[ref.R] * math.cos(x[ref.THETA])
    far_y = hip_y + 2 * PARAMS.r2 * math.cos(x[ref.PHI])
    com_y = (PARAMS.m * k["p_leg"][1] + PARAMS.M * k["p_body"][1]) / (PARAMS.m + PARAMS.M)
    vx = ref.com_velocity(x, PARAMS)[0]
    upright = abs(ref.wrap(x[ref.PHI])) <= s.max_body_angle and abs(vx) <= s.max_com_speed
    return min(com_y, hip_y, far_y), upright


def _reference_times(traj: np.ndarray, T: float, s: SuccessParams) -> tuple[float, float]:
    """(first recorded step with a clear violation, first upright violation in [T - w, T])."""
    t_clear = t_up = math.inf
    for i, x in enumerate(traj):
        if not np.all(np.isfinite(x)):
            break
        h, up = _heights_and_upright(x, s)
        t = i * DT
        if h <= 0 and t_clear == math.inf:
            t_clear = t
        if t >= T - s.window - 1e-9 and not up and t_up == math.inf:
            t_up = t
    return t_clear, t_up


@pytest.mark.parametrize(
    ("name", "phi", "alpha"),
    [("raibert", 0.3, -0.6), ("raibert", 0.0, 0.0), ("none", 2.5, 0.4), ("raibert", 1.2, 0.9)],
)
def test_first_violations_match_a_recomputation_from_the_trajectory(
    name: str, phi: float, alpha: float
) -> None:
    T = 3.0
    s = SuccessParams()
    res = simulate(drop_states(phi, alpha), make_controller(name), dt=DT, horizon=T, record_every=1)
    assert res.trajectory is not None
    t_clear_ref, t_up_ref = _reference_times(res.trajectory, T, s)
    if math.isinf(t_clear_ref):
        assert math.isinf(res.t_clear)
    else:
        # The kernel interpolates within the step that crosses zero.
        assert t_clear_ref - DT - 1e-12 <= res.t_clear <= t_clear_ref + 1e-12
    if math.isinf(t_clear_ref) or t_clear_ref > T - s.window:
        assert res.t_upright[0] == pytest.approx(t_up_ref, abs=1e-12)


def test_the_criteria_are_nested_and_clear_can_fail_while_the_com_survives() -> None:
    _, _, X = sample_starts(300, np.random.default_rng(7), PARAMS)
    res = simulate(X, make_controller("raibert"), dt=DT, horizon=6.0, upright_horizons=(3.0, 6.0))
    for T in (3.0, 6.0):
        com, clear, up = (res.success(c, T) for c in CRITERIA)
        assert np.all(clear <= com) and np.all(up <= clear)
    # The unactuated robot dropped upside down lands on its body before its COM reaches the
    # ground: clear fails first.
    r = simulate(drop_states(3.0, 0.2), make_controller("none"), dt=DT, horizon=3.0)
    assert r.t_clear < r.t_fall
    assert not r.success("clear") and not r.success("upright")


def test_stop_on_clear_ends_the_run_at_the_first_clear_violation() -> None:
    x0 = np.stack([drop_states(3.0, 0.2), drop_states(0.0, 0.0), drop_states(1.0, 0.5)])
    c = make_controller("raibert")
    full = simulate(x0, c, dt=DT, horizon=3.0)
    stopped = simulate(x0, c, dt=DT, horizon=3.0, stop_on="clear")
    np.testing.assert_array_equal(stopped.t_clear, full.t_clear)
    hit = np.isfinite(full.t_clear)
    assert hit.any() and (~hit).any()
    np.testing.assert_array_equal(stopped.t_fall[hit], full.t_clear[hit])
    assert np.all(stopped.cause[hit] == CAUSE_BODY_BELOW_GROUND)
    # Up to the stop the run is the same run: its reward is a part of the full one.
    assert np.all(stopped.reward_shaped[hit] <= full.reward_shaped[hit])
    np.testing.assert_array_equal(stopped.reward_shaped[~hit], full.reward_shaped[~hit])
    with pytest.raises(ValueError, match="com"):
        stopped.failure_time("com")


def test_criteria_outputs_are_the_same_bits_in_a_batch_a_loop_and_on_threads() -> None:
    _, _, X = sample_starts(24, np.random.default_rng(3), PARAMS)
    c = make_controller("raibert")
    kw = {"dt": DT, "horizon": 4.0, "upright_horizons": (2.0, 4.0)}
    batch = simulate(X, c, **kw)
    threaded = simulate(X, c, threads=2, **kw)
    for f in ("t_clear", "t_upright", "t_fall", "reward_shaped"):
        np.testing.assert_array_equal(getattr(batch, f), getattr(threaded, f))
    for i in (0, 5, 23):
        one = simulate(X[i], c, **kw)
        assert one.t_clear == batch.t_clear[i]
        np.testing.assert_array_equal(one.t_upright, batch.t_upright[i])


def test_upright_bounds_and_windows_are_checked() -> None:
    with pytest.raises(ValueError, match="window"):
        SuccessParams(window=0.0)
    with pytest.raises(ValueError, match="upright_horizons"):
        simulate(drop_states(0.0, 0.0), make_controller("raibert"), horizon=1.0,
                 upright_horizons=(2.0,))  # fmt: skip
    # A tighter speed bound can only fail more starts.
    _, _, X = sample_starts(60, np.random.default_rng(11), PARAMS)
    c = make_controller("raibert")
    loose = simulate(X, c, dt=DT, horizon=4.0)
    tight = simulate(X, c, dt=DT, horizon=4.0, success=SuccessParams(max_com_speed=0.2))
    assert np.all(tight.success("upright") <= loose.success("upright"))
    assert tight.success("upright").sum() < loose.success("upright").sum()


def test_evaluation_reports_every_criterion_and_the_chosen_one_leads() -> None:
    _, _, X = sample_starts(200, np.random.default_rng(5), PARAMS)
    c = make_controller("raibert")
    evs = {
        crit: evaluate_controller(c, X, dt=DT, horizons=(2.0, 4.0), threads=1, criterion=crit)
        for crit in CRITERIA
    }
    for crit, ev in evs.items():
        d = ev.to_dict()
        assert d["criterion"] == crit
        assert d["successes"] == d["criteria"][crit]["successes"]
        for other in CRITERIA:
            assert d["criteria"][other] == evs[other].to_dict()["criteria"][other]
            np.testing.assert_array_equal(ev.success_for(other, 4.0), evs[other].success[1])
        assert set(d["revolutions"]["counts"]) <= {str(k) for k in range(-50, 51)}
    com = evs["com"].to_dict()
    up = evs["upright"].to_dict()
    assert up["successes"] <= evs["clear"].to_dict()["successes"] <= com["successes"]
    # The com figures are those of the paper's criterion as before: the RMST of the fall times.
    assert com["rmst"] == pytest.approx(np.mean(np.minimum(evs["com"].t_fall, 2.0)), abs=1e-15)


def test_revolution_counts() -> None:
    d = revolution_counts(np.array([0.1, -0.4, 1.2, -2.7, -2.1, 3.0]))
    assert d["counts"] == {"-2": 2, "0": 2, "1": 1, "3": 1}
    assert d["fraction_at_least_one_turn"] == pytest.approx(4 / 6)
    assert d["median_abs"] == pytest.approx(np.median([0.1, 0.4, 1.2, 2.7, 2.1, 3.0]))


def test_the_environment_ends_on_clear_and_reports_upright() -> None:
    pytest.importorskip("gymnasium")
    from hopper.gym import RaibertHopperEnv

    # Unactuated and dropped upside down: the body reaches the ground before the COM does.
    runs = {}
    for end in ("com", "clear"):
        env = RaibertHopperEnv(control_dt=0.01, sim_dt=DT, horizon=3.0, terminate_on=end)
        env.reset(options={"body_angle": 3.0, "hip_angle": 0.2})
        steps, info, done = 0, {}, False
        while not done:
            _, _, term, trunc, info = env.step(np.zeros(2))
            steps, done = steps + 1, term or trunc
        runs[end] = (steps, info, term)
    assert runs["clear"][0] < runs["com"][0]
    assert runs["clear"][1]["cause"] == "body_below_ground" and runs["clear"][2]
    assert not runs["clear"][1]["upright"] and not runs["com"][1]["upright"]
    # Raibert's controller from a vertical drop, held every 10 ms, ends upright; with the bonus
    # each upright control step pays its length more.
    from hopper.gym.env import HopperBatch, HopperEnvConfig

    raibert = make_controller("raibert")
    for bonus in (0.0, 1.0):
        cfg = HopperEnvConfig(control_dt=0.01, sim_dt=DT, horizon=3.0, upright_bonus=bonus)
        b = HopperBatch(cfg, 1)
        b.set_starts(None, drop_states(0.0, 0.0)[None, :])
        total = 0.0
        while not b.done[0]:
            u = controls(raibert, b.states, PARAMS.to_array())
            r, _, _ = b.step(cfg.action_from_controls(u))
            total += float(r[0])
        assert b.upright()[0]
        runs[bonus] = total
    assert runs[1.0] - runs[0.0] >= 1.0  # at least the last second was upright, paid 1/s
