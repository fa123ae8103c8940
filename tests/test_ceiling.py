"""The physical-ceiling search (``hopper.analysis.ceiling``) and ``hopper ceiling``.

References are independent of the search: the simulator itself run in one piece, hand-written
segment loops, the Raibert controller's published gains (model.md §5), the model's reference
fall (model.md §10) and the definition of a fall at t = 0 (model.md §8).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hopper.analysis.ceiling import (
    CeilingSettings,
    StartResult,
    actions_to_controls,
    controls_to_actions,
    replay,
    rollout,
    search_ceiling,
    search_start,
    select_failures,
    summarise,
    warm_start_actions,
)
from hopper.analysis.ceiling_pool import StartPool, evaluate_pool, fingerprint, study_config
from hopper.analysis.ceiling_rollout import _violation
from hopper.cli import main
from hopper.controllers import HeldControls, RaibertController, ZeroController
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.io import read_json, read_npz, to_json
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.starts import StartSet
from hopper.state import PHI, PHI_DOT, X_FT_DOT
from hopper.world import FLAT

#: A small, fast search: 10 holds of 0.5 s.
FAST = CeilingSettings(knots=10, popsize=8, max_evaluations=400)


def _held_loop(x0: np.ndarray, schedule: np.ndarray, segment: float, dt: float) -> bool:
    """Whether a hold schedule (K, 2) keeps the COM up: a plain loop of one-state runs."""
    x = np.array(x0, dtype=np.float64)
    for u in schedule:
        r = simulate(x, HeldControls(u[None, :]), dt=dt, horizon=segment)
        if r.fell:
            return False
        x = r.final_state
    return True


# --------------------------------------------------------------------------- settings


def test_settings_validate_and_round_trip() -> None:
    s = CeilingSettings()
    assert s.segment == pytest.approx(0.2) and s.dimension == 50
    assert s.confirm_cost == pytest.approx(5.0)
    assert CeilingSettings.from_dict(json.loads(to_json(s.to_dict()))) == s
    with pytest.raises(ValueError, match="dt_search"):
        CeilingSettings(knots=7)  # 5/7 s is no whole number of 5e-4 s steps
    with pytest.raises(ValueError, match="popsize"):
        CeilingSettings(popsize=1)
    with pytest.raises(ValueError, match="u0_range"):
        CeilingSettings(u0_range=(1.0, -1.0))


def test_actions_map_onto_the_network_ranges() -> None:
    s = CeilingSettings()
    a = np.array([[-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [3.0, -7.0]])
    u = actions_to_controls(a, s)
    # model.md §6: u0 in [-300, 300] N m, u1 in [-0.5, 0.5] m/s; outside the box is clipped.
    np.testing.assert_allclose(u, [[-300, -0.5], [0, 0], [300, 0.5], [300, -0.5]])
    np.testing.assert_allclose(controls_to_actions(u[:3], s), a[:3])


# --------------------------------------------------------------------------- rollouts


def test_rollout_of_a_constant_schedule_equals_one_simulation() -> None:
    """Restarting the integrator at every knot changes nothing: RK4 steps are the same."""
    s = CeilingSettings(knots=25)
    x0 = drop_states(np.array([0.2, 1.0, 0.0]), np.array([0.1, 0.5, 0.0]))
    u = np.array([[40.0, 0.1], [0.0, 0.0], [-20.0, -0.3]])
    out = rollout(x0, np.repeat(u[:, None, :], 25, axis=1), settings=s, dt=5e-4)
    ref = simulate(x0, HeldControls(u), dt=5e-4, horizon=5.0, weight_index=np.arange(3))
    np.testing.assert_array_equal(out.fell, ref.fell)
    np.testing.assert_allclose(out.t_fall, ref.t_fall, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out.shaped, ref.reward_shaped, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out.min_body_height, ref.min_body_height, rtol=0, atol=0)
    np.testing.assert_array_equal(out.final_state, ref.final_state)


def test_rollout_matches_a_segment_loop_and_replay_records() -> None:
    rng = np.random.default_rng(3)
    s = FAST
    x0 = drop_states(0.3, -0.2)
    U = actions_to_controls(rng.uniform(-1, 1, size=(1, s.knots, 2)), s)
    out = rollout(x0[None, :], U, settings=s, dt=1e-4)
    assert bool(out.survived[0]) == _held_loop(x0, U[0], s.segment, 1e-4)
    rec = replay(x0, U[0], settings=s)
    assert rec.trajectory is not None and rec.times is not None
    assert rec.trajectory.shape == (1, rec.times.size, 12)
    np.testing.assert_allclose(np.diff(rec.times), 1e-3, rtol=1e-9)
    np.testing.assert_array_equal(rec.t_fall, out.t_fall)


def test_recovered_violation_is_the_relative_excess() -> None:
    s = CeilingSettings(recovered=True, recovered_angle=0.5, recovered_rate=2.0)
    x = drop_states(0.0, 0.0)[None, :].repeat(3, axis=0)
    x[1, PHI] = 1.0  # (1.0 - 0.5) / 0.5 = 1
    x[2, PHI_DOT] = -5.0  # (5 - 2) / 2 = 1.5, and the body rate moves the COM too
    v = _violation(x, s, ModelParams().to_array())
    assert v[0] == 0.0
    assert v[1] == pytest.approx(1.0)
    # phi = 0: x_com_dot = M r2 phi_dot cos(phi) / (m + M) = 10 * 0.4 * -5 / 11 (model.md §1).
    speed = abs(10 * 0.4 * -5.0 / 11 + x[2, X_FT_DOT])
    assert v[2] == pytest.approx(1.5 + max(speed - 1.0, 0.0) / 1.0)
    assert np.all(_violation(x, CeilingSettings(), ModelParams().to_array()) == 0.0)


# --------------------------------------------------------------------------- warm start


def test_warm_start_copies_raiberts_flight_retraction() -> None:
    """A vertical drop is in flight for its first 0.2 s segment (y_ft = 1.045 m, 0.46 s of
    free fall): Raibert's flight law gives u0 = 0 (theta = xdot = 0) and u1 = v_retract =
    -0.2 m/s (model.md §5), i.e. the action (0, -0.4)."""
    s = CeilingSettings()
    a = warm_start_actions(RaibertController(), drop_states(0.0, 0.0), settings=s)
    assert a.shape == (25, 2)
    np.testing.assert_allclose(a[0], [0.0, -0.4], atol=1e-12)
    z = warm_start_actions(ZeroController(), drop_states(0.4, 0.2), settings=s)
    np.testing.assert_array_equal(z, 0.0)


# --------------------------------------------------------------------------- searches


def test_a_start_balanced_under_zero_controls_is_saved_at_once() -> None:
    x0 = drop_states(0.0, 0.0)
    # Precondition from the simulator alone: the symmetric drop never tips without control.
    assert not simulate(x0, ZeroController()).fell
    r = search_start(x0, seed=1, settings=FAST)
    assert r.saved and r.saved_search
    assert (r.evaluations, r.confirmations, r.generations) == (1, 1, 0)
    np.testing.assert_array_equal(r.controls, 0.0)
    assert r.min_body_height > 0.0
    assert r.end_com_velocity[0] == pytest.approx(0.0, abs=1e-9)


def test_a_raibert_failure_is_saved_and_the_schedule_checks_out() -> None:
    x0 = drop_states(0.5, 0.3)
    # model.md §10: Raibert's controller falls from (0.5, 0.3) at t_f = 1.3906 s.
    assert simulate(x0, RaibertController()).t_fall == pytest.approx(1.3906, abs=1e-4)
    r = search_start(x0, seed=0, settings=FAST, controller=RaibertController())
    assert r.saved and r.t_fall == FAST.horizon
    assert r.evaluations + 5 * r.confirmations <= FAST.max_evaluations + 5 * FAST.popsize
    # The schedule, replayed by a hand-written loop at both step sizes, keeps the COM up.
    assert _held_loop(x0, r.controls, FAST.segment, FAST.dt_confirm)
    assert _held_loop(x0, r.controls, FAST.segment, FAST.dt_search)
    assert np.all(np.abs(r.controls[:, 0]) <= 300) and np.all(np.abs(r.controls[:, 1]) <= 0.5)


def test_a_start_with_its_com_below_ground_is_not_saved() -> None:
    """A COM at or below the ground at t = 0 is a fall whatever the controls (model.md §8)."""
    x0 = drop_states(0.3, 0.2, com_height=-0.05)
    s = FAST.replace(max_evaluations=60)
    r = search_start(x0, seed=0, settings=s)
    assert not r.saved and not r.saved_search
    assert r.t_fall == 0.0 and r.t_fall_search == 0.0
    assert r.evaluations >= s.max_evaluations


def test_body_clear_success_keeps_the_body_up() -> None:
    s = FAST.replace(body_clear=True)
    r = search_start(drop_states(0.5, 0.3), seed=2, settings=s, controller=RaibertController())
    assert r.saved
    assert r.min_body_height > 0.0


def test_search_is_deterministic_and_independent_of_batching() -> None:
    x0 = drop_states(np.array([0.5, -0.6]), np.array([0.3, 0.4]))
    a = search_ceiling(x0, rng=np.random.default_rng(7), settings=FAST, concurrent=2)
    b = search_ceiling(x0, rng=np.random.default_rng(7), settings=FAST, concurrent=1)
    assert all(p.same_search(q) for p, q in zip(a, b, strict=True))
    one = search_start(x0[1], seed=a[1].seed, settings=FAST)
    assert one.same_search(StartResult.from_dict({**a[1].to_dict(), "position": 0}))
    c = search_ceiling(x0, rng=np.random.default_rng(8), settings=FAST)
    assert [r.seed for r in c] != [r.seed for r in a]


def test_resume_equals_uninterrupted() -> None:
    x0 = drop_states(np.array([0.5, -0.6, 0.0]), np.array([0.3, 0.4, 0.0]))
    full = search_ceiling(x0, rng=np.random.default_rng(5), settings=FAST)
    # The first start as a killed run would have recorded it: through JSON and back.
    saved = StartResult.from_dict(json.loads(to_json(full[0].to_dict())))
    seen: list[int] = []
    resumed = search_ceiling(
        x0, rng=np.random.default_rng(5), settings=FAST, done={0: saved},
        progress=lambda r: seen.append(r.position),
    )  # fmt: skip
    assert sorted(seen) == [1, 2]
    assert all(p.same_search(q) for p, q in zip(full, resumed, strict=True))
    with pytest.raises(ValueError, match="seed"):
        search_ceiling(x0, rng=np.random.default_rng(6), settings=FAST, done={0: saved})


def test_select_failures_and_summary() -> None:
    success = np.zeros(50, dtype=np.bool_)
    success[::3] = True
    idx = select_failures(success, 10, np.random.default_rng(0))
    assert idx.size == 10 and np.all(np.diff(idx) > 0) and not success[idx].any()
    np.testing.assert_array_equal(
        select_failures(success, 100, np.random.default_rng(0)), np.flatnonzero(~success)
    )
    with pytest.raises(ValueError, match="n=0"):
        select_failures(success, 0, np.random.default_rng(0))
    rs = search_ceiling(
        drop_states(np.array([0.0, 0.3]), np.array([0.0, 0.2]), com_height=np.array([2.0, -0.1])),
        rng=np.random.default_rng(0), settings=FAST.replace(max_evaluations=40),
    )  # fmt: skip
    s = summarise(rs, FAST, pool_successes=80, pool_size=100)
    assert (s["saved"], s["not_saved"]) == (1, 1)
    assert s["saved_ci_low"] < 0.5 < s["saved_ci_high"]
    # Half of the 20 failures saved: (80 + 0.5 * 20) / 100.
    assert s["pool"]["ceiling_ros_estimate"] == pytest.approx(0.9)


# --------------------------------------------------------------------------- command line


def _cli(tmp: Path, *extra: str) -> list[str]:
    return [
        "ceiling", "--controller", "raibert", "--pool", "24", "--n", "2", "--seed", "3",
        "--knots", "10", "--popsize", "8", "--evals-per-start", "300", "--threads", "1",
        "--out", str(tmp), "--json", *extra,
    ]  # fmt: skip


def test_cli_writes_results_and_resumes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "a"
    assert main(_cli(out)) == 0
    first = json.loads(capsys.readouterr().out)
    doc = read_json(out / "ceiling.json")
    data = read_npz(out / "ceiling.npz")
    assert {"ceiling.png", "ceiling.npz", "ceiling.json", "ceiling.progress.json"} <= {
        p.name for p in out.iterdir()
    }
    assert doc["config"]["seed"] == 3 and doc["config"]["controller"]["name"] == "raibert"
    assert data["controls"].shape == (2, 10, 2)
    # The studied starts are failures of the controller on the frozen set.
    for s in doc["starts"]:
        x0 = drop_states(s["body_angle"], s["hip_angle"])
        assert simulate(x0, RaibertController()).fell
        assert s["controller_t_fall"] < 5.0
        if s["saved"]:
            assert _held_loop(x0, np.array(s["controls"]), 0.5, 1e-4)
    assert first["summary"]["n"] == 2

    # A killed run: only the first start recorded.  Continuing gives the same results.
    out_b = tmp_path / "b"
    out_b.mkdir()
    progress = read_json(out / "ceiling.progress.json")
    progress["results"] = progress["results"][:1]
    (out_b / "ceiling.progress.json").write_text(json.dumps(progress))
    assert main(_cli(out_b)) == 0
    second = json.loads(capsys.readouterr().out)
    assert second["summary"]["resumed_starts"] == 1
    doc_b = read_json(out_b / "ceiling.json")
    for p, q in zip(doc["starts"], doc_b["starts"], strict=True):
        p.pop("wall_time")
        q.pop("wall_time")
        assert p == q

    # Other options with the same --out are refused, not mixed in.
    assert main(_cli(out, "--evals-per-start", "301")) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--n", "0"], "--n"),
        (["--popsize", "1"], "--popsize"),
        (["--evals-per-start", "0"], "--evals-per-start"),
        (["--knots", "7"], "--dt-search"),
        (["--seed", "-1"], "--seed"),
        (["--sigma0", "nan"], "--sigma0"),
        (["--pool", "0"], "--pool"),
        (["--pool", "5", "--evaluation", "x"], "--pool"),
        (["--controller", "nope"], "--controller"),
    ],
)
def test_cli_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], option: str
) -> None:
    argv = ["ceiling", "--controller", "raibert", "--out", str(tmp_path), *args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hopper ceiling: error: " + option)
    assert not (tmp_path / "ceiling.json").exists()


def test_cli_evaluation_must_match_the_controller(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ev = tmp_path / "ev"
    assert main(["evaluate", "--controller", "none", "--n", "4", "--out", str(ev), "--json"]) == 0
    capsys.readouterr()
    assert main(["ceiling", "--controller", "raibert", "--evaluation", str(ev)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hopper ceiling: error: --evaluation {ev}: ")
    assert "evaluates controller 'none', not --controller 'raibert'" in err
    # The controller it does evaluate is accepted, and its failures are the ones studied.
    out = tmp_path / "c"
    argv = ["ceiling", "--controller", "none", "--evaluation", str(ev), "--n", "2"]
    argv += ["--evals-per-start", "8", "--popsize", "4", "--out", str(out), "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    doc = read_json(out / "ceiling.json")
    assert doc["config"]["pool"]["evaluation"] == str(ev)
    evaluated = read_npz(ev / "results.npz")
    studied = [s["index"] for s in doc["starts"]]
    assert all(not evaluated["success"][0][i] for i in studied)
    for s in doc["starts"]:
        assert s["controller_t_fall"] == evaluated["t_fall"][s["index"]]


# ------------------------------------------------------------------ --success clear, upright


def _clear_loop(
    x0: np.ndarray, schedule: np.ndarray, segment: float, dt: float
) -> np.ndarray | None:
    """The state after a hold schedule (K, 2), or None if ``clear`` fails on the way: a plain
    loop of one-state runs stopped at the first ``clear`` violation (metric.md §2)."""
    x = np.array(x0, dtype=np.float64)
    for u in schedule:
        r = simulate(x, HeldControls(u[None, :]), dt=dt, horizon=segment, stop_on="clear")
        if r.fell:
            return None
        x = r.final_state
    return x


def test_clear_success_keeps_the_com_the_hip_and_the_far_end_up() -> None:
    s = FAST.replace(success_criterion="clear")
    r = search_start(drop_states(0.5, 0.3), seed=0, settings=s, controller=RaibertController())
    assert r.saved and r.t_fall == s.horizon and r.min_body_height > 0.0
    for dt in (s.dt_confirm, s.dt_search):
        assert _clear_loop(drop_states(0.5, 0.3), r.controls, s.segment, dt) is not None


#: Raibert's controller from this small-angle drop hops away faster than 1 m/s in the last
#: second of 5 s; 0.2 s of open loop (one hold, the first flight) before it takes over is enough.
UPRIGHT_START = (0.2, 0.1)
UPRIGHT = CeilingSettings(
    success_criterion="upright", open_loop=0.2, open_loop_knots=1, popsize=8, max_evaluations=200
)


def test_upright_search_saves_a_start_raibert_loses() -> None:
    x0 = drop_states(*UPRIGHT_START)
    raibert = RaibertController()
    own = simulate(x0, raibert, dt=1e-4, horizon=5.0, stop_on="clear")
    assert own.success("clear") and not own.success("upright")
    r = search_start(x0, seed=0, settings=UPRIGHT, controller=raibert)
    assert r.saved and r.saved_search and r.t_fall == 5.0
    assert r.controls.shape == (1, 2)
    # The schedule by hand: the hold over [0, 0.2 s], then Raibert's controller from the
    # handover state for 4.8 s, at the reference step.
    x = _clear_loop(x0, r.controls, 0.2, 1e-4)
    assert x is not None
    tail = simulate(x, raibert, dt=1e-4, horizon=4.8, upright_horizons=(4.8,), stop_on="clear")
    assert tail.success("upright")
    assert abs(r.end_body_angle) <= 0.5 and abs(r.end_com_velocity[0]) <= 1.0
    # The recorded replay covers the whole horizon and ends where the hand-made run does.
    rec = replay(x0, r.controls, settings=UPRIGHT, controller=raibert)
    assert rec.times is not None and rec.times[-1] == pytest.approx(5.0)
    assert bool(rec.success[0])
    np.testing.assert_array_equal(rec.final_state[0], tail.final_state)


def test_upright_needs_a_controller_whose_period_divides_the_prefix() -> None:
    x0 = drop_states(*UPRIGHT_START)
    with pytest.raises(ValueError, match="controller that takes over"):
        search_start(x0, seed=0, settings=UPRIGHT)
    held = RaibertController(control_period=0.03)
    with pytest.raises(ValueError, match="control periods"):
        search_start(x0, seed=0, settings=UPRIGHT, controller=held)
    with pytest.raises(ValueError, match="open_loop"):
        CeilingSettings(success_criterion="upright", open_loop=4.5)
    with pytest.raises(ValueError, match="body_clear"):
        CeilingSettings(success_criterion="clear", body_clear=True)
    with pytest.raises(ValueError, match="success_criterion"):
        CeilingSettings(success_criterion="balanced")


def test_cli_success_com_is_the_default(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(_cli(tmp_path / "a")) == 0
    assert main(_cli(tmp_path / "b", "--success", "com")) == 0
    capsys.readouterr()
    a, b = read_npz(tmp_path / "a" / "ceiling.npz"), read_npz(tmp_path / "b" / "ceiling.npz")
    for k in a:
        if k not in ("wall_time", "config"):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    doc = read_json(tmp_path / "b" / "ceiling.json")
    assert doc["config"]["success_criterion"] == "com"
    assert doc["summary"]["success_criterion"] == "com"


def test_cli_upright(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "u"
    argv = _cli(out, "--success", "upright", "--open-loop", "0.2", "--open-loop-knots", "1")
    argv[argv.index("--n") + 1] = "1"
    argv[argv.index("--evals-per-start") + 1] = "30"
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)["summary"]
    assert summary["success_criterion"] == "upright" and summary["n"] == 1
    doc = read_json(out / "ceiling.json")
    assert doc["config"]["success_criterion"] == "upright"
    assert doc["config"]["settings"]["open_loop"] == 0.2
    assert (out / "ceiling.png").exists()
    for s in doc["starts"]:
        # A failure of Raibert's controller under upright, whatever it does under com.
        x0 = drop_states(s["body_angle"], s["hip_angle"])
        own = simulate(x0, RaibertController(), dt=1e-4, horizon=5.0, stop_on="clear")
        assert not own.success("upright")
        assert np.shape(s["controls"]) == (1, 2)


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--success", "clear", "--body-clear"], "--body-clear"),
        (["--success", "upright", "--recovered"], "--recovered"),
        (["--success", "upright", "--open-loop", "4.5"], "--open-loop"),
        (["--success", "upright", "--open-loop", "0"], "--open-loop"),
        (["--success", "upright", "--open-loop-knots", "0"], "--open-loop-knots"),
        (["--success", "upright", "--open-loop", "0.2", "--open-loop-knots", "3"], "--dt-search"),
        (["--horizon", "-1"], "--horizon"),
        (
            ["--controller", "learned", "--success", "upright", "--open-loop", "0.205",
             "--open-loop-knots", "1"],
            "--open-loop",
        ),
    ],
)  # fmt: skip
def test_cli_success_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], option: str
) -> None:
    test_cli_errors(tmp_path, capsys, args, option)


def test_cli_unknown_success_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["ceiling", "--controller", "raibert", "--success", "balanced"])
    assert exc.value.code == 2
    assert "--success" in capsys.readouterr().err


# ------------------------------------------------- --fresh, the evaluation cache, speed options


def _small(tmp: Path, *extra: str) -> list[str]:
    """:func:`_cli` with a smaller search budget: the plumbing of options, not the search."""
    argv = _cli(tmp, *extra)
    if argv.count("--evals-per-start") == 1:
        argv[argv.index("--evals-per-start") + 1] = "64"
    return argv


def _same_results(a: Path | dict[str, np.ndarray], b: Path) -> None:
    """The two runs' ``ceiling.npz`` agree bit for bit, but for the clock and the options."""
    x = read_npz(a / "ceiling.npz") if isinstance(a, Path) else a
    y = read_npz(b / "ceiling.npz")
    assert set(x) == set(y)
    for k in x:
        if k not in ("wall_time", "config"):
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)


def _first_run(out: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, np.ndarray]:
    assert main(_small(out)) == 0
    capsys.readouterr()
    return read_npz(out / "ceiling.npz")


def test_cli_a_matching_evaluation_cache_is_trusted_and_fresh_restarts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    first = sorted(int(i) for i in _first_run(out, capsys)["index"])
    cache_path = out / "ceiling.evaluation.npz"
    cache = read_npz(cache_path)
    others = [int(i) for i in np.flatnonzero(~cache["success"]) if int(i) not in first][:2]
    assert len(others) == 2, "the pool needs two failures besides the studied ones"
    # A cache that matches the run (its fingerprint) is trusted: made to hold only two other
    # failures, it decides which starts are studied.  The progress recorded no longer matches
    # them, so the same command is refused, and --fresh starts over.
    success = np.ones_like(cache["success"])
    success[others] = False
    np.savez(cache_path, t_fall=cache["t_fall"], success=success, fingerprint=cache["fingerprint"])
    assert main(_small(out)) == 2
    err = capsys.readouterr().err
    assert err.startswith("hopper ceiling: error: --out") and "--fresh" in err
    assert main(_small(out, "--fresh")) == 0
    summary = json.loads(capsys.readouterr().out)["summary"]
    assert summary["resumed_starts"] == 0 and summary["n"] == 2
    assert sorted(int(i) for i in read_npz(out / "ceiling.npz")["index"]) == others
    assert [r["position"] for r in read_json(out / "ceiling.progress.json")["results"]] == [0, 1]


def test_cli_an_evaluation_cache_of_something_else_is_evaluated_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    ref = _first_run(out, capsys)
    cache_path = out / "ceiling.evaluation.npz"
    cache = read_npz(cache_path)
    # All successes, under another fingerprint: trusted, it would leave nothing to study.
    np.savez(
        cache_path,
        t_fall=cache["t_fall"],
        success=np.ones_like(cache["success"]),
        fingerprint="another evaluation",
    )
    assert main(_small(out, "--fresh")) == 0
    capsys.readouterr()
    assert str(read_npz(cache_path)["fingerprint"]) == str(cache["fingerprint"])
    _same_results(ref, out)


def test_cli_speed_options_change_no_result_and_may_change_on_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--concurrent`` and ``--threads`` are speed only: not part of what a run is, so a run
    continued with others gives the results of an uninterrupted one."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(_small(a, "--n", "3", "--concurrent", "1", "--evals-per-start", "32")) == 0
    capsys.readouterr()
    b.mkdir()
    # What a run killed after its first start leaves (the evaluation cache too).
    (b / "ceiling.evaluation.npz").write_bytes((a / "ceiling.evaluation.npz").read_bytes())
    progress = read_json(a / "ceiling.progress.json")
    progress["results"] = progress["results"][:1]
    (b / "ceiling.progress.json").write_text(json.dumps(progress))
    argv = _small(b, "--n", "3", "--concurrent", "2", "--evals-per-start", "32")
    argv[argv.index("--threads") + 1] = "2"
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["summary"]["resumed_starts"] == 1
    _same_results(a, b)
    assert read_json(b / "ceiling.json")["config"]["concurrent"] == 2


def test_cli_no_warm_start_searches_from_zero_controls(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hopper.analysis.ceiling import select_failures
    from hopper.evalset import load_eval_set

    warm, cold = tmp_path / "warm", tmp_path / "cold"
    assert main(_small(warm)) == 0
    assert main(_small(cold, "--no-warm-start")) == 0
    capsys.readouterr()
    w, c = read_npz(warm / "ceiling.npz"), read_npz(cold / "ceiling.npz")
    doc = read_json(cold / "ceiling.json")
    assert doc["config"]["warm_start"] is False and doc["config"]["settings"]["warm_start"] is False
    # The same failures, searched without the controller's controls as a start.
    np.testing.assert_array_equal(w["index"], c["index"])
    assert np.isfinite(w["warm_t_fall"]).all() and np.isnan(c["warm_t_fall"]).all()
    # What the search does from zero controls, by the library, with the command's draws.
    settings = CeilingSettings.from_dict(doc["config"]["settings"])
    assert not settings.warm_start
    rng = np.random.default_rng(3)
    index = select_failures(read_npz(cold / "ceiling.evaluation.npz")["success"], 2, rng)
    np.testing.assert_array_equal(index, c["index"])
    found = search_ceiling(
        load_eval_set().states[index], rng=rng, settings=settings,
        controller=RaibertController(), threads=1,
    )  # fmt: skip
    np.testing.assert_array_equal(np.stack([r.controls for r in found]), c["controls"])
    np.testing.assert_array_equal([r.t_fall for r in found], c["t_fall"])


# --------------------------------------------------------------------------- the integrator


def test_settings_take_the_adaptive_integrator_and_record_it_only_then() -> None:
    rk4 = CeilingSettings()
    assert rk4.simulate_options == {}
    assert not {"integrator", "adaptive", "rtol", "atol", "max_step"} & set(rk4.to_dict())
    s = CeilingSettings(integrator="adaptive", rtol=1e-6, max_step=0.01)
    assert s.simulate_options == {"integrator": "adaptive", "rtol": 1e-6, "max_step": 0.01}
    d = json.loads(to_json(s.to_dict()))
    assert d["integrator"] == "adaptive" and d["adaptive"] == {"rtol": 1e-6, "max_step": 0.01}
    assert CeilingSettings.from_dict(d) == s
    with pytest.raises(ValueError, match="rtol"):
        CeilingSettings(rtol=1e-6)  # an adaptive setting under rk4
    with pytest.raises(ValueError, match="integrator"):
        CeilingSettings(integrator="euler")
    with pytest.raises(ValueError, match="atol"):
        CeilingSettings(integrator="adaptive", atol=-1.0)


def _adaptive_held_loop(x0: np.ndarray, schedule: np.ndarray, segment: float, **kw: object):  # type: ignore[no-untyped-def]
    """The final state of a hold schedule (K, 2) from one start: a plain loop of one-state
    adaptive runs, one per segment (None once the COM has fallen)."""
    x = np.array(x0, dtype=np.float64)
    for u in schedule:
        r = simulate(x, HeldControls(u[None, :]), dt=1e-4, horizon=segment, **kw)  # type: ignore[arg-type]
        if r.fell:
            return None
        x = r.final_state
    return x


def test_an_adaptive_rollout_is_a_loop_of_adaptive_segments() -> None:
    s = CeilingSettings(knots=10, integrator="adaptive", rtol=1e-6)
    rng = np.random.default_rng(5)
    x0 = drop_states(np.array([0.3, -0.5]), np.array([-0.2, 0.4]))
    U = actions_to_controls(rng.uniform(-0.3, 0.3, size=(2, s.knots, 2)), s)
    out = rollout(x0, U, settings=s, dt=1e-4)
    ref_rk4 = rollout(x0, U, settings=s.replace(integrator="rk4", rtol=None), dt=1e-4)
    for i in range(2):
        end = _adaptive_held_loop(x0[i], U[i], s.segment, integrator="adaptive", rtol=1e-6)
        assert bool(out.survived[i]) == (end is not None)
        if end is not None:
            np.testing.assert_array_equal(out.final_state[i], end)
    # The integrator reached the rollout: RK4 ends elsewhere.
    assert not np.array_equal(out.final_state, ref_rk4.final_state)


def _pool() -> tuple[StartPool, np.ndarray]:
    phi, alpha = np.array([0.3, -1.2, 2.0]), np.array([-0.6, 0.4, 0.1])
    pool = StartPool(StartSet(phi, alpha, drop_states(phi, alpha), {"source": "sampled", "n": 3}))
    return pool, np.array([0, 2])


def test_rk4_studies_keep_the_fingerprints_of_earlier_versions(tmp_path: Path) -> None:
    """The integrator is no part of an RK4 study's identity or of its evaluation's cache key,
    so the progress and caches written before it was an option still resume."""
    pool, index = _pool()
    nc = NamedController(RaibertController(), "raibert")
    kw = dict(
        seed=3, n_requested=2, controller=nc.describe(), model=ModelParams(),
        preset="tedrake", world=FLAT, plant_changes={},
    )  # fmt: skip
    config, identity = study_config(pool, index, FAST, **kw)  # type: ignore[arg-type]
    # Written by the versions before the integrator was a setting.
    assert fingerprint(identity) == (
        "730caf434221947f82cc87ac6544d4c19dd4c15b08695486ab0f53d33c320755"
    )
    assert config["integrator"] == "rk4" and "adaptive" not in config
    adaptive = FAST.replace(integrator="adaptive", rtol=1e-6)
    config_a, identity_a = study_config(pool, index, adaptive, **kw)  # type: ignore[arg-type]
    assert fingerprint(identity_a) != fingerprint(identity)
    assert config_a["integrator"] == "adaptive" and config_a["adaptive"] == {"rtol": 1e-6}

    # An evaluation cache under the key those versions wrote is trusted as it is ...
    cache = tmp_path / "ceiling.evaluation.npz"
    old_key = "4109076d2b7e2ae3c03e6e06a86909c3b5d9fa8161ec413b92f55abab34c0e02"
    marked = np.array([1.5, 2.5, 3.5])
    np.savez(cache, t_fall=marked, success=np.zeros(3, bool), fingerprint=np.array(old_key))
    evaluate_pool(pool, nc, ModelParams(), 5.0, "com", cache)
    np.testing.assert_array_equal(pool.t_fall, marked)
    # ... and is not the adaptive evaluation's: that one simulates.
    evaluate_pool(pool, nc, ModelParams(), 5.0, "com", cache, integrator=adaptive.simulate_options)
    assert not np.array_equal(pool.t_fall, marked)
    ref = simulate(pool.states, RaibertController(), integrator="adaptive", rtol=1e-6)
    np.testing.assert_array_equal(pool.t_fall, ref.t_fall)


def test_cli_adaptive_searches_and_records_its_settings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rk4, ad = tmp_path / "rk4", tmp_path / "adaptive"
    assert main(_small(rk4)) == 0
    capsys.readouterr()
    doc_rk4 = read_json(rk4 / "ceiling.json")["config"]
    assert doc_rk4["integrator"] == "rk4" and "adaptive" not in doc_rk4
    assert "integrator" not in doc_rk4["settings"]

    argv = _small(ad, "--integrator", "adaptive", "--rtol", "1e-6")
    assert main(argv) == 0
    capsys.readouterr()
    doc = read_json(ad / "ceiling.json")["config"]
    assert doc["integrator"] == "adaptive" and doc["adaptive"] == {"rtol": 1e-6}
    settings = CeilingSettings.from_dict(doc["settings"])
    assert settings.simulate_options == {"integrator": "adaptive", "rtol": 1e-6}
    # The controller's outcomes on the pool are the adaptive simulator's.
    from hopper.evalset import load_eval_set

    states = load_eval_set().states[:24]
    ref = simulate(states, RaibertController(), integrator="adaptive", rtol=1e-6)
    cache = read_npz(ad / "ceiling.evaluation.npz")
    np.testing.assert_array_equal(cache["success"], ~ref.fell)
    # Every saved schedule keeps the COM up under the adaptive integrator.
    data = read_npz(ad / "ceiling.npz")
    for i, saved in enumerate(data["saved"]):
        end = _adaptive_held_loop(
            states[int(data["index"][i])], data["controls"][i], settings.segment,
            integrator="adaptive", rtol=1e-6,
        )  # fmt: skip
        assert bool(saved) == (end is not None)

    # The RK4 run's progress is another study's: the adaptive run refuses to mix into it.
    assert main(_small(rk4, "--integrator", "adaptive")) == 2
    assert capsys.readouterr().err.startswith("hopper ceiling: error: --out")


def test_cli_adaptive_settings_need_the_adaptive_integrator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_small(tmp_path, "--rtol", "1e-6")) == 2
    err = capsys.readouterr().err
    assert err.startswith("hopper ceiling: error: --rtol 1e-06") and "adaptive" in err
    assert not (tmp_path / "ceiling.json").exists()
