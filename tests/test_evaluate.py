"""The frozen evaluation set, start files, ROS@T evaluation and ``hopper evaluate``."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from hopper.analysis.ros import compare_evaluations, evaluate_controller
from hopper.analysis.stats import paired_table, wilson_interval
from hopper.cli import main
from hopper.controllers import NetworkController, NetworkSpec, make_controller
from hopper.evalset import (
    EVAL_SET_PATH,
    EVAL_SET_SEED,
    EVAL_SET_SHA256,
    FALLBACK_EVAL_SEED,
    first_frozen_starts,
    frozen_starts,
    generate_eval_set,
    load_eval_set,
    write_eval_set,
)
from hopper.initial_conditions import (
    BODY_ANGLE_RANGE,
    HIP_ANGLE_RANGE,
    START_AREA,
    drop_states,
    sample_starts,
)
from hopper.integrate import simulate
from hopper.params import ModelParams, preset
from hopper.starts import StartSet, random_starts, read_start_angles, read_starts, states_sha256

ROOT = Path(__file__).resolve().parents[1]
DT = 5e-4  # plumbing tests: dt = 5e-4 gives the reference outcomes for Raibert (model.md §9)
MODEL = ModelParams()


# --------------------------------------------------------------------------- frozen set


def test_eval_set_loads_with_its_hash() -> None:
    es = load_eval_set()
    assert es.n == 10_000
    assert es.seed == EVAL_SET_SEED
    assert es.sha256 == hashlib.sha256(EVAL_SET_PATH.read_bytes()).hexdigest() == EVAL_SET_SHA256
    assert es.describe()["sha256"] == EVAL_SET_SHA256
    np.testing.assert_array_equal(es.states, drop_states(es.body_angle, es.hip_angle, MODEL))
    np.testing.assert_array_equal(es.states_tedrake, es.states)
    assert not es.states.flags.writeable


def test_eval_set_follows_the_paper_distribution() -> None:
    es = load_eval_set()
    lo, hi = BODY_ANGLE_RANGE
    assert np.all((es.body_angle >= lo) & (es.body_angle <= hi))
    lo2, hi2 = HIP_ANGLE_RANGE
    assert np.all((es.hip_angle >= lo2) & (es.hip_angle <= hi2))
    # Kolmogorov-Smirnov against the uniform laws of §5.3; and the two angles independent.
    assert sps.kstest(es.body_angle, sps.uniform(lo, hi - lo).cdf).pvalue > 1e-3
    assert sps.kstest(es.hip_angle, sps.uniform(lo2, hi2 - lo2).cdf).pvalue > 1e-3
    assert abs(np.corrcoef(es.body_angle, es.hip_angle)[0, 1]) < 4 / np.sqrt(es.n)
    # Every start is airborne with the COM at 2 m (model.md §7).
    assert np.all(es.states[:, 1] > 0.6)


def test_eval_set_for_another_preset_is_rebuilt_from_the_angles() -> None:
    model = preset("raibert1984").replace(r_s0=0.9)
    es = load_eval_set(model)
    np.testing.assert_array_equal(es.states, drop_states(es.body_angle, es.hip_angle, model))
    assert not np.array_equal(es.states, es.states_tedrake)


def test_eval_set_regenerates_to_the_same_bytes(tmp_path: Path) -> None:
    a = write_eval_set(tmp_path / "a.npz", generate_eval_set())
    b = write_eval_set(tmp_path / "b.npz", generate_eval_set())
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert a == b == EVAL_SET_SHA256
    assert (tmp_path / "a.npz").read_bytes() == EVAL_SET_PATH.read_bytes()


def test_make_eval_set_script_reports_the_pinned_hash(tmp_path: Path) -> None:
    out = tmp_path / "set.npz"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_eval_set.py"), "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert EVAL_SET_SHA256 in proc.stdout and "same" in proc.stdout
    assert out.read_bytes() == EVAL_SET_PATH.read_bytes()


def test_altered_eval_set_is_refused(tmp_path: Path) -> None:
    copy = tmp_path / "eval_set_v1.npz"
    shutil.copy(EVAL_SET_PATH, copy)
    data = bytearray(copy.read_bytes())
    data[len(data) // 2] ^= 0x01  # one bit inside the stored arrays
    copy.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="SHA-256"):
        load_eval_set(path=copy)
    with pytest.raises(ValueError, match="cannot read"):
        load_eval_set(path=tmp_path / "missing.npz")


def test_eval_set_with_inconsistent_states_is_refused(tmp_path: Path) -> None:
    arrays = generate_eval_set(n=50)
    arrays["states_tedrake"] = arrays["states_tedrake"].copy()
    arrays["states_tedrake"][3, 1] += 1e-6
    write_eval_set(tmp_path / "bad.npz", arrays)
    with pytest.raises(ValueError, match="geometry"):
        load_eval_set(path=tmp_path / "bad.npz", expected_sha256=None)


def test_the_frozen_set_is_a_start_set() -> None:
    es = load_eval_set()
    assert isinstance(es, StartSet)
    assert es.describe() == {
        "source": "frozen evaluation set",
        "version": 1,
        "file": "eval_set_v1.npz",
        "n": 10_000,
        "seed": EVAL_SET_SEED,
        "sha256": EVAL_SET_SHA256,
    }
    es.describe()["n"] = 3  # a copy: the set's own description stays
    assert es.source["n"] == 10_000


def test_first_n_frozen_starts() -> None:
    es = load_eval_set()
    st = frozen_starts(100)
    np.testing.assert_array_equal(st.states, es.states[:100])
    np.testing.assert_array_equal(st.hip_angle, es.hip_angle[:100])
    assert st.source == {**es.describe(), "subset": "first 100 of 10000", "n": 100}
    assert frozen_starts().describe() == es.describe()
    assert frozen_starts(10_000).describe() == es.describe()
    for bad in (0, 10_001):
        with pytest.raises(ValueError, match="the frozen evaluation set has 10000 starts"):
            frozen_starts(bad)
    # Training reports: the set's description with the count used.
    tr = first_frozen_starts(100)
    np.testing.assert_array_equal(tr.states, es.states[:100])
    assert tr.source == {**es.describe(), "used": 100}


def test_first_frozen_starts_falls_back_to_random_starts() -> None:
    st = first_frozen_starts(10_001)
    _, _, states = sample_starts(10_001, np.random.default_rng(FALLBACK_EVAL_SEED))
    np.testing.assert_array_equal(st.states, states)
    assert st.source["source"].startswith("fallback") and "only 10000" in st.source["reason"]
    assert (st.source["seed"], st.source["n"], st.source["used"]) == (
        FALLBACK_EVAL_SEED,
        10_001,
        10_001,
    )


def test_random_starts_are_the_seeded_draw() -> None:
    st = random_starts(50, 3, MODEL)
    phi, alpha, states = sample_starts(50, np.random.default_rng(3), MODEL)
    np.testing.assert_array_equal(st.hip_angle, alpha)
    np.testing.assert_array_equal(st.body_angle, phi)
    np.testing.assert_array_equal(st.states, states)
    assert st.source["seed"] == 3 and st.source["sha256"] == states_sha256(states)
    assert st.title == "50 random starts (seed 3)"
    assert st.first(50).source == st.source and st.first(5).n == 5
    with pytest.raises(ValueError, match="has 50 starts"):
        st.first(51)


# --------------------------------------------------------------------------- start files


@pytest.fixture
def angles() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    return rng.uniform(-3, 3, 7), rng.uniform(-1.2, 1.2, 7)


def test_read_npz_starts(tmp_path: Path, angles: tuple[np.ndarray, np.ndarray]) -> None:
    phi, alpha = angles
    np.savez(tmp_path / "s.npz", body_angle=phi, hip_angle=alpha, other=np.zeros((2, 2)))
    st = read_starts(tmp_path / "s.npz")
    np.testing.assert_array_equal(st.body_angle, phi)
    np.testing.assert_array_equal(st.states, drop_states(phi, alpha))
    digest = hashlib.sha256((tmp_path / "s.npz").read_bytes()).hexdigest()
    assert isinstance(st, StartSet) and st.n == 7
    assert st.describe() == {"source": "file", "file": st.source["file"], "n": 7, "sha256": digest}


def test_read_csv_starts(tmp_path: Path, angles: tuple[np.ndarray, np.ndarray]) -> None:
    phi, alpha = angles
    lines = ["# my starts", "label,hip_angle,body_angle"]
    lines += [
        f"s{i},{float(a)!r},{float(p)!r}" for i, (p, a) in enumerate(zip(phi, alpha, strict=True))
    ]
    (tmp_path / "s.csv").write_text("\n".join(lines) + "\n\n")
    p2, a2 = read_start_angles(tmp_path / "s.csv")
    np.testing.assert_array_equal(p2, phi)
    np.testing.assert_array_equal(a2, alpha)


@pytest.mark.parametrize(
    ("name", "writer", "message"),
    [
        ("m.npz", lambda p: np.savez(p, body_angle=np.zeros(3)), "missing array"),
        ("m.csv", lambda p: p.write_text("body_angle,alpha\n0,0\n"), "missing column"),
        (
            "w.npz",
            lambda p: np.savez(p, body_angle=np.zeros((3, 2)), hip_angle=np.zeros((3, 2))),
            "1-D",
        ),
        (
            "l.npz",
            lambda p: np.savez(p, body_angle=np.zeros(3), hip_angle=np.zeros(4)),
            "3 values but hip_angle has 4",
        ),
        (
            "n.npz",
            lambda p: np.savez(p, body_angle=np.array([0.0, np.nan]), hip_angle=np.zeros(2)),
            "non-finite",
        ),
        ("n.csv", lambda p: p.write_text("body_angle,hip_angle\n0.1,inf\n"), "non-finite"),
        ("x.csv", lambda p: p.write_text("body_angle,hip_angle\n0.1,abc\n"), "not a number"),
        ("r.csv", lambda p: p.write_text("body_angle,hip_angle\n0.1\n"), "fields"),
        ("e.csv", lambda p: p.write_text(""), "empty"),
        ("z.csv", lambda p: p.write_text("body_angle,hip_angle\n"), "no starts"),
        ("g.npz", lambda p: p.write_bytes(b"not a zip file at all"), "not a readable"),
        ("b.csv", lambda p: p.write_bytes(b"\xff\xfe\x00bad"), "not a readable"),
        ("t.txt", lambda p: p.write_text("body_angle,hip_angle\n0,0\n"), "unknown format"),
        (
            "s.npz",
            lambda p: np.savez(p, body_angle=np.array(["a"]), hip_angle=np.array(["b"])),
            "dtype",
        ),
    ],
)
def test_bad_start_files(tmp_path: Path, name: str, writer, message: str) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / name
    writer(path)
    with pytest.raises(ValueError, match=message) as err:
        read_starts(path)
    assert str(path) in str(err.value)


def test_missing_start_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such file"):
        read_starts(tmp_path / "nope.csv")
    with pytest.raises(ValueError, match="directory"):
        read_starts(tmp_path)


# --------------------------------------------------------------------------- evaluation


@pytest.fixture(scope="module")
def starts() -> np.ndarray:
    return sample_starts(200, np.random.default_rng(11), MODEL)[2]


@pytest.fixture(scope="module")
def evaluation(starts: np.ndarray):  # type: ignore[no-untyped-def]
    calls: list[int] = []
    ev = evaluate_controller(
        make_controller("raibert"), starts, model=MODEL, dt=DT, horizons=(5.0, 10.0), threads=1,
        progress=calls.append, chunk_size=64, dt_check=True,
    )  # fmt: skip
    return ev, calls


def test_success_at_each_horizon_matches_a_run_to_that_horizon(evaluation, starts) -> None:  # type: ignore[no-untyped-def]
    ev, _ = evaluation
    c = make_controller("raibert")
    for T in (5.0, 10.0):
        direct = simulate(starts, c, model=MODEL, dt=DT, horizon=T)
        np.testing.assert_array_equal(ev.success[ev.index(T)], ~direct.fell)
        np.testing.assert_array_equal(
            ev.body_clear[ev.index(T)], ~direct.fell & (direct.min_body_height > 0)
        )
        np.testing.assert_array_equal(
            np.minimum(ev.t_fall, T), np.minimum(direct.t_fall, T)
        )  # same fall times, bit for bit
    assert 0 < ev.successes(10.0) <= ev.successes(5.0) < ev.n


def test_body_clear_before_a_short_horizon(starts: np.ndarray) -> None:
    # Unactuated drops stay up past 0.5 s but most hit the ground with the body later on: the
    # lowest body height of the 5 s run does not decide body clearance over [0, 0.5 s].
    c = make_controller("none")
    ev = evaluate_controller(c, starts[:80], model=MODEL, dt=DT, horizons=(0.5, 5.0), threads=1)
    direct = simulate(starts[:80], c, model=MODEL, dt=DT, horizon=0.5)
    undecided = ev.success[0] & ~(ev.min_body_height > 0)
    assert undecided.sum() > 10  # the case this test is about
    np.testing.assert_array_equal(ev.body_clear[0], ~direct.fell & (direct.min_body_height > 0))
    assert ev.body_clear[0].sum() > (ev.success[0] & (ev.min_body_height > 0)).sum()


def test_dt_check_counts_flips_against_a_run_at_half_step(evaluation, starts) -> None:  # type: ignore[no-untyped-def]
    ev, _ = evaluation
    half = simulate(starts, make_controller("raibert"), model=MODEL, dt=DT / 2, horizon=5.0)
    expected = int(np.count_nonzero(ev.success[0] != ~half.fell))
    assert ev.flips(5.0) == expected
    assert ev.summary()["dt_flip_fraction"] == expected / ev.n


def test_progress_counts_every_simulation(evaluation) -> None:  # type: ignore[no-untyped-def]
    ev, calls = evaluation
    assert sum(calls) == 2 * ev.n  # the run at dt and the one at dt/2
    assert max(calls) <= 64


def test_summary_figures(evaluation) -> None:  # type: ignore[no-untyped-def]
    ev, _ = evaluation
    for T in ev.horizons:
        s = ev.summary(T)
        k = int(np.count_nonzero(~ev.fell | (ev.t_fall > T)))
        assert s["successes"] == k and s["n"] == 200
        assert s["ros"] == k / 200
        assert (s["ros_ci_low"], s["ros_ci_high"]) == wilson_interval(k, 200)
        assert s["area"] == pytest.approx(k / 200 * 2 * np.pi * (np.pi - 0.5))
        assert s["area_ci_high"] == pytest.approx(s["ros_ci_high"] * START_AREA)
        assert s["rmst"] == pytest.approx(np.mean(np.minimum(ev.t_fall, T)))
        assert sum(s["failures_by_cause"].values()) == s["failures"] == 200 - k
        assert set(s["failures_by_cause"]) == {"com_below_ground", "nonfinite"}
        assert s["body_clear_successes"] <= k
    d = json.loads(json.dumps(ev.to_dict()))
    for key in ("n", "successes", "ros", "ros_ci_low", "ros_ci_high", "rmst"):
        assert key in d
    assert d["horizon"] == 5.0 and [b["horizon"] for b in d["by_horizon"]] == [5.0, 10.0]
    s = ev.survival(np.array([0.0, 5.0, 10.0]))
    assert s[0] == 1.0 and s[1] == ev.summary(5.0)["ros"] and s[2] == ev.summary(10.0)["ros"]


def test_chunks_and_threads_do_not_change_results(evaluation, starts) -> None:  # type: ignore[no-untyped-def]
    ev, _ = evaluation
    c = make_controller("raibert")
    other = evaluate_controller(
        c, starts[:90], model=MODEL, dt=DT, horizons=(10.0, 5.0), threads=2, chunk_size=500
    )
    np.testing.assert_array_equal(other.t_fall, ev.t_fall[:90])
    np.testing.assert_array_equal(other.success[other.index(5.0)], ev.success[0][:90])
    assert other.horizon == 10.0  # the first horizon given is the headline


def test_paired_comparison_needs_the_same_starts(evaluation, starts) -> None:  # type: ignore[no-untyped-def]
    ev, _ = evaluation
    none = evaluate_controller(
        make_controller("none"), starts, model=MODEL, dt=DT, horizons=(5.0, 10.0), threads=1
    )
    t = compare_evaluations(ev, none, 5.0)
    assert t == paired_table(ev.success[0], none.success[0])
    assert t.only_b == 0  # the zero controller never balances for 5 s
    shifted = evaluate_controller(
        make_controller("none"), starts[::-1], model=MODEL, dt=DT, horizons=(5.0,), threads=1
    )
    with pytest.raises(ValueError, match="different starts"):
        compare_evaluations(ev, shifted)


def test_evaluate_rejects_bad_arguments(starts: np.ndarray) -> None:
    c = make_controller("raibert")
    with pytest.raises(ValueError, match="whole number of steps"):
        evaluate_controller(c, starts[:2], dt=3e-4, horizons=(5.0,))
    with pytest.raises(ValueError, match="shape"):
        evaluate_controller(c, starts[:, :5], dt=DT)
    with pytest.raises(ValueError, match="horizon"):
        evaluate_controller(c, starts[:2], dt=DT, horizons=(-1.0,))
    spec = NetworkSpec()
    population = NetworkController(np.zeros((2, spec.n_params)), spec=spec)
    with pytest.raises(ValueError, match="population"):
        evaluate_controller(population, starts[:2], dt=DT)


# --------------------------------------------------------------------------- command line


def _run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:  # type: ignore[type-arg]
    assert main(argv) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out)


def test_cli_json_matches_the_library(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], angles: tuple[np.ndarray, np.ndarray]
) -> None:
    phi = np.array([0.0, 0.3, 0.5, 2.0, -0.1, 1.0])
    alpha = np.array([0.0, -0.6, 0.3, 0.1, 0.2, 0.5])
    lines = ["body_angle,hip_angle"] + [f"{p},{a}" for p, a in zip(phi, alpha, strict=True)]
    (tmp_path / "s.csv").write_text("\n".join(lines) + "\n")
    d = _run_json(
        capsys,
        ["evaluate", "--controller", "raibert", "--starts", str(tmp_path / "s.csv"),
         "--dt", str(DT), "--workers", "1", "--json"],
    )  # fmt: skip
    ref = simulate(drop_states(phi, alpha), make_controller("raibert"), dt=DT, horizon=5.0)
    assert d["n"] == 6
    assert d["successes"] == int(np.count_nonzero(~ref.fell))
    assert d["rmst"] == pytest.approx(float(np.mean(ref.reward_plain)))
    # Reference outcomes (model.md §10): (0, 0) and (0.3, -0.6) balance, (0.5, 0.3) falls.
    assert ~ref.fell[0] and ~ref.fell[1] and ref.fell[2]
    lo, hi = wilson_interval(d["successes"], 6)
    assert (d["ros_ci_low"], d["ros_ci_high"]) == pytest.approx((lo, hi))
    assert d["starts"]["sha256"] == hashlib.sha256((tmp_path / "s.csv").read_bytes()).hexdigest()
    assert capsys.readouterr().err == ""


def test_cli_out_and_compare(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ev"
    d = _run_json(
        capsys,
        ["evaluate", "--controller", "raibert", "--n", "40", "--seed", "4", "--dt", str(DT),
         "--horizons", "5,10", "--compare", "none", "--workers", "1", "--json",
         "--out", str(out)],
    )  # fmt: skip
    assert d["compare"]["label"] == "none"
    paired = {p["horizon"]: p for p in d["paired"]}
    assert paired[5.0]["only_a"] == d["successes"] and paired[5.0]["only_b"] == 0
    with np.load(out / "results.npz", allow_pickle=False) as z:
        assert z["t_fall"].shape == (40,) and z["success"].shape == (2, 40)
        assert z["cause"].dtype == np.int8 and z["t_fall_b"].shape == (40,)
        phi, alpha, _ = sample_starts(40, np.random.default_rng(4))
        np.testing.assert_array_equal(z["body_angle"], phi)
        np.testing.assert_array_equal(z["hip_angle"], alpha)
        assert int(z["success"][0].sum()) == d["successes"]
    config = json.loads((out / "config.json").read_text())
    assert config["dt"] == DT and config["horizons"] == [5.0, 10.0]
    assert config["starts"]["seed"] == 4 and len(config["starts"]["sha256"]) == 64
    assert config["controllers"][0]["name"] == "raibert"
    assert "hopper_version" in config["provenance"]
    assert json.loads((out / "summary.json").read_text())["successes"] == d["successes"]
    surv = d["survival"]
    assert surv["times"][0] == 0.0 and surv["times"][-1] == 10.0
    assert surv["raibert"][0] == 1.0 and surv["raibert"][20] == d["ros"]  # t = 5 s
    assert surv["none"][-1] == 0.0
    assert (out / "survival.png").stat().st_size > 10_000
    # The saved data redraws the survival curves without simulating.
    assert main(["plot", "survival", str(out)]) == 0
    assert (out / "survival.png").stat().st_size > 10_000


def test_cli_text_output_and_progress_bar(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["evaluate", "--controller", "raibert", "--n", "20", "--dt", str(DT), "--workers", "1"]

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert main(argv) == 0
    assert "ROS@T" in capsys.readouterr().out
    assert "evaluate" in term.getvalue() and "20/20" in term.getvalue()
    quiet = Terminal()
    monkeypatch.setattr(sys, "stderr", quiet)
    assert main([*argv, "--json"]) == 0
    assert quiet.getvalue() == ""


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--controller", "bogus"], "--controller bogus"),
        (["--controller", "raibert", "--starts", "/no/such.csv"], "--starts"),
        (["--controller", "raibert", "--starts", "a.csv", "--n", "3"], "not both"),
        (["--controller", "raibert", "--n", "3", "--dt", "3e-4"], "--dt"),
        (["--controller", "raibert", "--n", "3", "--compare", "bogus"], "--compare bogus"),
        (["--controller", "raibert", "--n", "0"], "--n 0"),
        (["--controller", "raibert", "--seed", "3"], "--seed"),
        (["--controller", "raibert", "--n", "3", "--horizons", "5,x"], "--horizons"),
    ],
)
def test_cli_errors(capsys: pytest.CaptureFixture[str], extra: list[str], message: str) -> None:
    assert main(["evaluate", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_default_starts_are_the_frozen_set() -> None:
    import argparse

    from hopper.commands.options import starts_from_args

    args = argparse.Namespace(starts=None, n=None, seed=None)
    st = starts_from_args(args, MODEL)
    assert st.n == 10_000 and st.source["sha256"] == EVAL_SET_SHA256
    assert "frozen evaluation set" in st.title


def test_controller_option_takes_a_weights_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--controller FILE.npz`` is ``--controller network --weights FILE.npz`` (as
    ``--compare`` and ``hopper robustness --controller`` take a file); an unreadable file is
    refused naming ``--controller``."""
    from hopper.io import read_json, read_npz
    from hopper.weights import shipped_weights_path

    file = tmp_path / "policy.npz"
    shutil.copyfile(shipped_weights_path("learned-pair"), file)
    common = ["--n", "3", "--horizons", "0.3", "--dt", "5e-4", "--workers", "1"]
    out_a, out_b = tmp_path / "a", tmp_path / "b"
    assert main(["evaluate", "--controller", str(file), *common, "--out", str(out_a)]) == 0
    assert main(["evaluate", "--controller", "network", "--weights", str(file), *common,
                 "--out", str(out_b)]) == 0  # fmt: skip
    capsys.readouterr()
    a, b = read_npz(out_a / "results.npz"), read_npz(out_b / "results.npz")
    np.testing.assert_array_equal(a["t_fall"], b["t_fall"])
    desc = read_json(out_a / "summary.json")["controller"]
    assert desc["weights_sha256"] == hashlib.sha256(file.read_bytes()).hexdigest()
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not an npz")
    assert main(["evaluate", "--controller", str(bad), *common, "--out", str(tmp_path / "c")]) == 2
    assert "--controller" in capsys.readouterr().err


def test_cli_integrator_defaults_to_adaptive_and_a_step_selects_rk4(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``hopper evaluate`` integrates by events unless ``--dt`` (alone) or ``--integrator rk4``
    asks for the fixed step; each run records its numerics and matches the library's run."""
    from hopper.io import read_json, read_npz

    X = random_starts(4, 0, MODEL).states  # --n 4: seed 0's draw
    c = make_controller("raibert")
    common = ["evaluate", "--controller", "raibert", "--n", "4", "--horizons", "1",
              "--workers", "1"]  # fmt: skip
    cases = [
        ([], {"integrator": "adaptive"}),
        (["--dt", "5e-4"], {"integrator": "rk4", "dt": 5e-4}),
        (["--integrator", "rk4"], {"integrator": "rk4", "dt": 1e-4}),
        (["--dt", "5e-4", "--integrator", "adaptive"], {"integrator": "adaptive", "dt": 5e-4}),
    ]
    for i, (extra, kw) in enumerate(cases):
        out = tmp_path / f"run{i}"
        assert main([*common, *extra, "--out", str(out)]) == 0, extra
        capsys.readouterr()
        numerics = read_json(out / "summary.json")["numerics"]
        assert numerics["integrator"] == kw["integrator"], extra
        ref = evaluate_controller(c, X, horizons=(1.0,), threads=1, **kw)
        got = read_npz(out / "results.npz")["t_fall"]
        np.testing.assert_array_equal(np.minimum(got, 1.0), np.minimum(ref.t_fall, 1.0))
    assert main([*common, "--dt", "5e-4", "--rtol", "1e-8"]) == 2
    assert "--rtol 1e-08: applies to --integrator adaptive only" in capsys.readouterr().err
