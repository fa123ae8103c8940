"""``hopper reproduce``: the smoke budget end to end, resuming, and bad options.

The figures the pipeline reports are checked against independent computations: the simulator
called directly on the same starts, the per-start arrays recounted, the stated rule of the hard
recovery re-applied, the exported controller against the torch policy it came from.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from hopper.analysis.ros import Evaluation
from hopper.cli import main
from hopper.controllers import MlpController, RaibertController
from hopper.evalset import load_eval_set
from hopper.integrate import simulate
from hopper.io import read_json, read_npz
from hopper.reproduce import (
    BUDGETS,
    RECOVERY_RULES,
    ReproduceSettings,
    hard_recovery_start,
    load_evaluation,
    ppo_run_config,
    save_evaluation,
)

PICTURES = (
    "map.png",
    "map_tf.png",
    "strobe_trained.png",
    "strobe_raibert.png",
    "recovery.gif",
    "learning_curve.png",
    "survival.png",
)


#: The integrator of ``smoke_run`` (RK4, the pipeline as before the default became adaptive),
#: for the runs that continue it.
RK4 = ("--integrator", "rk4")


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["reproduce", *args])
    out, err = capsys.readouterr()
    return code, out, err


def _stamps(d: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in sorted((d / "steps").glob("*.json"))}


# --------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("stable_baselines3")
    d = tmp_path_factory.mktemp("reproduce") / "run"
    # RK4: the pipeline as it was before the default became adaptive (``adaptive_run`` below
    # takes the default).
    code = main(
        ["reproduce", "--budget", "smoke", "--out", str(d), "--json", "--workers", "1", *RK4]
    )
    assert code == 0
    return d


def test_smoke_writes_every_piece(smoke_run: Path) -> None:
    d = smoke_run
    for name in (*PICTURES, "report.md", "report.json", "trained.npz", "trained.json"):
        assert (d / name).is_file() and (d / name).stat().st_size > 0, name
    md = (d / "report.md").read_text()
    for name in PICTURES:
        assert f"]({name})" in md, name  # every picture is embedded
    for label in ("trained", "raibert", "learned"):
        assert f"| {label} |" in md
    assert "hopper reproduce --out" in md and "hopper map" in md  # the commands
    # Paths relative to the output directory: the report reads the same on every machine.
    commands = read_json(d / "report.json")["commands"]
    assert commands["everything"].startswith("hopper reproduce --out . ")
    assert "--weights trained.npz" in commands["map"]
    for text in (md, *commands.values()):
        assert str(d) not in text and str(d.resolve()) not in text
    # So do the files the report names: the trained weights by their name, the shipped ones
    # by their place in the package.
    text = (d / "report.json").read_text()
    assert '"weights_file": "trained.npz"' in text
    assert '"weights_file": "hopper/data/learned.npz"' in text
    source_tree = Path(__file__).resolve().parents[1]
    assert str(d.resolve()) not in text and str(source_tree) not in text


def test_smoke_figures_match_direct_simulation(smoke_run: Path) -> None:
    d = smoke_run
    report = read_json(d / "report.json")
    n = BUDGETS["smoke"].n_eval
    X = load_eval_set().states[:n]
    dt = BUDGETS["smoke"].eval_dt
    res = simulate(X, RaibertController(), dt=dt, horizon=20.0)
    direct = ~res.fell | (res.t_fall > 5.0)
    ev = load_evaluation(d / "evaluation" / "raibert.npz")
    np.testing.assert_array_equal(ev.t_fall, res.t_fall)
    # The paper's criterion from the fall times; the headline is the default criterion's.
    np.testing.assert_array_equal(ev.success_for("com", 5.0), direct)
    assert report["settings"]["success"] == "upright"
    head = report["headline"]["raibert"]
    assert head["n"] == n and head["successes"] == int(ev.success[0].sum())
    assert head["successes"] == int(ev.success_for("upright", 5.0).sum()) <= int(direct.sum())
    assert head["ros_ci_low"] <= head["ros"] <= head["ros_ci_high"]
    # The paired tables recount from the per-start arrays.
    tr = load_evaluation(d / "evaluation" / "trained.npz")
    for row in report["paired"]["trained vs raibert"]:
        i = tr.index(row["horizon"])
        a, b = tr.success[i], ev.success[i]
        assert (row["both"], row["only_a"], row["only_b"], row["neither"]) == (
            int(np.sum(a & b)),
            int(np.sum(a & ~b)),
            int(np.sum(~a & b)),
            int(np.sum(~a & ~b)),
        )
    # The combined files that `hopper evaluate` would write hold the same outcomes.
    z = read_npz(d / "evaluation" / "results.npz")
    np.testing.assert_array_equal(z["success_b"], ev.success)
    # The map's fractions are the means of its cells.
    m = read_npz(d / "maps" / "map.npz")
    assert report["maps"]["fraction"]["raibert"] == pytest.approx(float(np.mean(m["success_b"])))
    assert m["success"].shape == tuple(BUDGETS["smoke"].map_grid)


def test_smoke_hard_recovery_follows_its_rule(smoke_run: Path) -> None:
    d = smoke_run
    st = read_json(d / "report.json")["hard_recovery"]
    tr = load_evaluation(d / "evaluation" / "trained.npz")
    rb = load_evaluation(d / "evaluation" / "raibert.npz")
    phi = load_eval_set().body_angle[: tr.n]
    assert st["rule"] in RECOVERY_RULES
    assert st["body_angle"] == phi[st["index"]]
    if st["rule"] == "longest":
        assert not tr.success[0].any() and tr.t_fall[st["index"]] == tr.t_fall.max()
    z = read_npz(d / "strobe" / "trained.npz")
    assert z["times"][0] == 0.0 and np.all(np.diff(z["times"]) > 0)
    assert float(z["body_angle"]) == st["body_angle"]
    assert rb.n == tr.n


def test_smoke_trained_controller_is_the_policy(smoke_run: Path) -> None:
    from hopper.gym.vector import scale_observations
    from hopper.rl.ppo import load_run
    from hopper.weights import load_controller

    d = smoke_run
    c = load_controller(d / "trained.npz")
    assert isinstance(c, MlpController) and c.spec.control_period == 0.01
    model, record = load_run(d / "train")
    X = load_eval_set().states[:64]
    from hopper.gym.env import observe

    obs = scale_observations(observe(X), c.spec.network_spec())
    action, _ = model.predict(obs, deterministic=True)
    u = c.forward(X)
    lo = np.array([c.spec.u0_range[0], c.spec.u1_range[0]])
    hi = np.array([c.spec.u0_range[1], c.spec.u1_range[1]])
    expected = 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.clip(action, -1, 1)
    # torch computes in float32, the kernel in float64.
    np.testing.assert_allclose((u - expected) / (hi - lo), 0.0, rtol=0, atol=1e-5)
    meta = json.loads((d / "trained.json").read_text())
    assert meta["training"]["simulated_seconds"] == record["simulated_seconds"]
    budget = ppo_run_config(ReproduceSettings(budget="smoke")).ppo.sim_seconds
    assert 0 < record["simulated_seconds"] <= budget + 1e-9


def test_rerun_skips_finished_steps_and_a_changed_option_redoes_only_its_steps(
    smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(smoke_run, d)
    before = _stamps(d)
    report_before = (d / "report.md").read_bytes()
    code, out, err = _run(capsys, "--budget", "smoke", "--out", str(d), "--json", *RK4)
    assert code == 0
    assert _stamps(d) == before  # nothing recomputed, not even the report
    assert (d / "report.md").read_bytes() == report_before
    assert err.count("up to date, skipped") == len(before)
    assert json.loads(out.strip().splitlines()[-1])["headline"]["trained"]["n"] == 50

    # Fewer evaluation starts: training and the maps stay, the evaluations are redone.
    code, out, err = _run(capsys, "--budget", "smoke", "--out", str(d), "--n-eval", "30", *RK4)
    assert code == 0
    after = _stamps(d)
    for step in ("train.json", "map-trained.json", "map-raibert.json"):
        assert after[step] == before[step], step
    for step in ("evaluate-trained.json", "evaluate-raibert.json", "report.json"):
        assert after[step] != before[step], step
    assert "train: up to date, skipped" in err
    assert read_json(d / "report.json")["headline"]["raibert"]["n"] == 30


# --------------------------------------------------------------------------- references


def _fresh_measuring_copy(smoke_run: Path, d: Path) -> None:
    """``smoke_run`` copied to ``d`` with its measurements and report removed (training kept)."""
    import shutil

    shutil.copytree(smoke_run, d)
    shutil.rmtree(d / "evaluation")
    for stamp in (d / "steps").glob("*.json"):
        if stamp.name.split("-")[0] in ("evaluate", "dtcheck", "strobe", "pictures", "report"):
            stamp.unlink()


def test_reference_evaluations_are_used_only_when_a_sample_gives_the_same_bits(
    smoke_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    """A run with references gives the same files as one without; a reference whose sampled
    starts do not re-simulate to its bits is not used (the step measures in full, and says so);
    ``--fresh-references`` never uses one; the trained controller never has one."""
    from hopper.reproduce import references

    refs = tmp_path / "refs"
    written = references.write_references(smoke_run, refs)
    assert sorted(p.name.split("-")[0] + "-" + p.name.split("-")[1] for p in written) == [
        "dtcheck-learned", "dtcheck-raibert", "evaluate-learned", "evaluate-raibert",
    ]  # fmt: skip
    index = read_json(refs / "index.json")
    assert set(index["files"]) == {p.name for p in written}
    monkeypatch.setattr(references, "REFERENCE_DIR", refs)

    d = tmp_path / "with_refs"
    _fresh_measuring_copy(smoke_run, d)
    code, _, _ = _run(capsys, "--budget", "smoke", "--out", str(d), "--workers", "1", *RK4)
    assert code == 0
    for name in ("raibert", "learned", "trained", "raibert_dt_half", "learned_dt_half"):
        a = read_npz(smoke_run / "evaluation" / f"{name}.npz")
        b = read_npz(d / "evaluation" / f"{name}.npz")
        for key in a:
            if key != "meta":
                assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), key
    steps = ("evaluate-raibert", "evaluate-learned", "dtcheck-learned", "evaluate-trained")
    info = {n: read_json(d / "steps" / f"{n}.json")["info"] for n in steps}
    for n in ("evaluate-raibert", "evaluate-learned", "dtcheck-learned"):
        assert info[n]["reference"]["verified"], n
        assert info[n]["reference"]["starts_resimulated"] >= 1
    assert "reference" not in info["evaluate-trained"]
    assert "starts verified" in (d / "report.md").read_text()
    assert (
        read_json(d / "report.json")["headline"] == read_json(smoke_run / "report.json")["headline"]
    )

    # A reference whose first start's fall time is off by one ulp is refused, and measured.
    ref = next(p for p in written if p.name.startswith("evaluate-raibert"))
    z = dict(read_npz(ref))
    z["t_fall"] = z["t_fall"].copy()
    z["t_fall"][0] = np.nextafter(z["t_fall"][0], np.inf)
    np.savez(ref, **z)
    d2 = tmp_path / "bad_ref"
    _fresh_measuring_copy(smoke_run, d2)
    assert _run(capsys, "--budget", "smoke", "--out", str(d2), "--workers", "1", *RK4)[0] == 0
    rec = read_json(d2 / "steps" / "evaluate-raibert.json")["info"]["reference"]
    assert not rec["verified"] and rec["mismatched"] == ["t_fall"]
    good = read_npz(smoke_run / "evaluation" / "raibert.npz")["t_fall"]
    assert np.array_equal(read_npz(d2 / "evaluation" / "raibert.npz")["t_fall"], good)
    assert "reference did not verify: t_fall" in (d2 / "report.md").read_text()

    d3 = tmp_path / "fresh"
    _fresh_measuring_copy(smoke_run, d3)
    args = ("--budget", "smoke", "--out", str(d3), "--workers", "1", "--fresh-references", *RK4)
    assert _run(capsys, *args)[0] == 0
    assert "reference" not in read_json(d3 / "steps" / "evaluate-learned.json")["info"]


# --------------------------------------------------------------------------- the integrator

#: What each step's configuration held before the integrator was a setting: a default (RK4)
#: run adds nothing to it, so the runs made then still resume (PPO's training, since it runs
#: from a configuration file as the network methods do, holds that file's resolved contents).
RK4_STEP_CONFIG = {
    "train": {"method", "train_config"},
    "evaluate": {"controller", "starts", "horizons", "dt", "model", "success"},
    "dtcheck": {"controller", "starts", "first", "horizon", "dt", "model", "success"},
    "map": {"controller", "grid", "dt", "horizon", "model", "success"},
    "strobe": {"controllers", "start", "dt", "duration", "model"},
    "pictures": {"after", "strobe", "animation"},
    "report": {"after", "settings", "plan"},
}


def test_rk4_steps_keep_the_configurations_of_earlier_versions(smoke_run: Path) -> None:
    from hopper.runner import config_key

    stamps = sorted((smoke_run / "steps").glob("*.json"))
    assert len(stamps) == 12
    for path in stamps:
        stamp = read_json(path)
        assert set(stamp["config"]) == RK4_STEP_CONFIG[path.stem.split("-")[0]], path.name
        assert stamp["key"] == config_key(stamp["config"])
    settings = read_json(smoke_run / "steps" / "report.json")["config"]["settings"]
    assert set(settings) == {"method", "budget", "seed", "n_eval", "success"}
    assert "integrator" not in read_json(smoke_run / "report.json")["settings"]
    # The evaluation files are as before: no integrator settings in their description.
    meta = json.loads(str(read_npz(smoke_run / "evaluation" / "raibert.npz")["meta"][()]))
    assert "numerics" not in meta
    assert "--integrator" not in (smoke_run / "report.md").read_text()


@pytest.fixture(scope="module")
def adaptive_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("stable_baselines3")
    d = tmp_path_factory.mktemp("reproduce") / "adaptive"
    # No --integrator: adaptive is the default.
    argv = ["reproduce", "--budget", "smoke", "--out", str(d), "--json", "--workers", "1",
            "--n-eval", "10", "--rtol", "1e-6"]  # fmt: skip
    assert main(argv) == 0
    return d


def test_adaptive_reaches_every_step_and_is_recorded(adaptive_run: Path) -> None:
    d = adaptive_run
    steps = {p.stem: read_json(p)["config"] for p in (d / "steps").glob("*.json")}
    record = {"integrator": "adaptive", "adaptive": {"rtol": 1e-6}}
    for name in ("evaluate-trained", "evaluate-raibert", "map-trained", "map-raibert", "strobe"):
        assert {k: steps[name][k] for k in record} == record, name
    # The dt/2 check: the same grid, the tolerances (rtol given, atol the default) 32 times
    # tighter.
    dt = BUDGETS["smoke"].eval_dt
    check = steps["dtcheck-raibert"]
    assert check["dt"] == dt and check["integrator"] == "adaptive"
    assert check["adaptive"] == pytest.approx({"rtol": 1e-6 / 32, "atol": 1e-9 / 32})
    assert steps["train"]["train_config"]["ppo"]["integrator"] == "adaptive"
    assert steps["train"]["train_config"]["ppo"]["rtol"] == 1e-6
    assert steps["report"]["settings"]["adaptive"] == {"rtol": 1e-6}
    report = read_json(d / "report.json")
    assert report["settings"]["integrator"] == "adaptive"
    assert "--integrator adaptive --rtol 1e-06" in report["commands"]["evaluate"]
    assert read_json(d / "evaluation" / "config.json")["numerics"]["rtol"] == 1e-6

    # The measurements are the adaptive simulator's.
    X = load_eval_set().states[:10]
    res = simulate(X, RaibertController(), dt=dt, horizon=20.0, integrator="adaptive", rtol=1e-6)
    ev = load_evaluation(d / "evaluation" / "raibert.npz")
    np.testing.assert_array_equal(ev.t_fall, res.t_fall)
    assert ev.numerics is not None and ev.numerics["integrator"] == "adaptive"
    half = load_evaluation(d / "evaluation" / "raibert_dt_half.npz")
    assert half.numerics is not None and half.numerics["rtol"] == pytest.approx(1e-6 / 32)
    st = report["hard_recovery"]
    from hopper.initial_conditions import drop_states

    x0 = drop_states(st["body_angle"], st["hip_angle"])
    strobe = read_npz(d / "strobe" / "raibert.npz")
    ref = simulate(x0, RaibertController(), dt=dt, horizon=steps["strobe"]["duration"],
                   integrator="adaptive", rtol=1e-6)  # fmt: skip
    assert float(strobe["t_fall"]) == float(ref.t_fall)


def test_network_training_takes_the_integrator() -> None:
    from hopper.reproduce import network_train_config

    assert ReproduceSettings().integrator == "adaptive"
    for method in ("paper", "cma-es"):
        rk4 = network_train_config(
            ReproduceSettings(method=method, budget="smoke", integrator="rk4")
        )
        cfg = network_train_config(ReproduceSettings(method=method, budget="smoke", atol=1e-8))
        assert rk4.objective.integrator == "rk4"
        assert (cfg.objective.integrator, cfg.objective.atol) == ("adaptive", 1e-8)
        assert cfg.objective.rtol == rk4.objective.rtol  # not given: the default
        # Nothing else changes.
        assert cfg.to_dict()["run"] == rk4.to_dict()["run"]
        assert cfg.to_dict()["eval"] == rk4.to_dict()["eval"]


def test_ppo_training_takes_the_integrator_for_its_episodes() -> None:
    """The default budget's PPO recipe file says RK4 (its shipped bits); the reproduction's
    integrator overrides it for the episodes, while the checkpoint selection keeps the
    recipe's own measures."""
    from hopper.reproduce import ppo_run_config

    rk4 = ppo_run_config(ReproduceSettings(integrator="rk4"))
    cfg = ppo_run_config(ReproduceSettings(rtol=1e-6))
    assert (rk4.ppo.integrator, rk4.select.integrator) == ("rk4", "rk4")
    assert (cfg.ppo.integrator, cfg.select.integrator) == ("adaptive", "rk4")
    assert cfg.ppo.rtol == 1e-6
    assert cfg.stage_settings()[-1].integrator == "adaptive"
    # Under RK4 the record is the recipe's own, as before the integrator was a setting.
    assert "integrator" not in rk4.to_dict()["select"]
    assert rk4.to_dict()["ppo"]["integrator"] == "rk4"


# --------------------------------------------------------------------------- options


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--budget", "huge"], "--budget huge"),
        (["--method", "sgd"], "--method sgd"),
        (["--n-eval", "0"], "--n-eval 0"),
        (["--n-eval", "10001"], "--n-eval 10001"),
        (["--seed", "-1"], "--seed -1"),
        (["--workers", "-2"], "--workers -2"),
        (["--integrator", "rk4", "--rtol", "1e-6"], "--rtol 1e-06"),
        (["--integrator", "adaptive", "--atol", "0"], "--atol 0"),
    ],
)
def test_bad_options_exit_2_naming_the_option(
    args: list[str], option: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _run(capsys, "--out", str(tmp_path / "r"), *args)
    assert code == 2
    assert option in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()  # nothing was started


def test_out_that_is_a_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = _run(capsys, "--out", str(f), "--budget", "smoke")
    assert code == 2 and f"--out {f}" in err


def test_settings_errors_name_the_field() -> None:
    for kw, name in (
        ({"method": "x"}, "method"),
        ({"budget": "x"}, "budget"),
        ({"seed": -1}, "seed"),
        ({"n_eval": 0}, "n_eval"),
        ({"workers": -1}, "workers"),
        ({"integrator": "euler"}, "integrator"),
        ({"integrator": "rk4", "rtol": 1e-6}, "rtol"),
        ({"max_step": 0.0}, "max_step"),
    ):
        with pytest.raises(ValueError, match=f"^{name}="):
            ReproduceSettings(**kw)  # type: ignore[arg-type]
    assert ReproduceSettings(n_eval=7).plan.n_eval == 7
    assert ReproduceSettings().plan == BUDGETS["default"]


# --------------------------------------------------------------------------- pieces


def _evaluation(success: np.ndarray, t_fall: np.ndarray, horizons: tuple[float, ...]) -> Evaluation:
    n = success.shape[1]
    return Evaluation(
        controller={"name": "x"},
        model={},
        dt=5e-4,
        horizons=horizons,
        t_fall=t_fall,
        fell=~success[-1],
        cause=np.where(success[-1], 0, 1).astype(np.int8),
        min_body_height=np.full(n, 0.5),
        success=success,
        body_clear=success.copy(),
        states_sha256="0" * 64,
    )


def test_hard_recovery_rules_in_order() -> None:
    phi = np.array([0.1, -2.0, 1.5, -1.0, 3.0])
    hs = (5.0, 20.0)
    # trained: succeeds at 20 s on 0, 1, 2; at 5 s also on 3; Raibert succeeds on 1 only.
    t_ok = np.array([[1, 1, 1, 1, 0], [1, 1, 1, 0, 0]], dtype=bool)
    r_ok = np.array([[0, 1, 0, 0, 0], [0, 1, 0, 0, 0]], dtype=bool)
    tf = np.array([20.0, 20.0, 20.0, 7.0, 1.0])
    trained, raibert = _evaluation(t_ok, tf, hs), _evaluation(r_ok, tf, hs)
    # Saved by trained alone at 20 s: 0 and 2; the larger |phi| is start 2 (start 1 is larger
    # but Raibert saves it too).
    assert hard_recovery_start(trained, raibert, phi) == (2, "saved")
    t_ok2 = np.array([[1, 1, 0, 1, 0], [0, 1, 0, 0, 0]], dtype=bool)
    assert hard_recovery_start(_evaluation(t_ok2, tf, hs), raibert, phi) == (
        3,
        "saved-at-headline",
    )
    t_ok3 = np.array([[0, 1, 0, 0, 0], [0, 1, 0, 0, 0]], dtype=bool)
    assert hard_recovery_start(_evaluation(t_ok3, tf, hs), raibert, phi) == (1, "trained-success")
    none = np.zeros((2, 5), dtype=bool)
    tf4 = np.array([0.5, 0.7, 2.5, 0.1, 2.5])
    assert hard_recovery_start(_evaluation(none, tf4, hs), raibert, phi) == (2, "longest")


def test_evaluation_file_round_trip(tmp_path: Path) -> None:
    success = np.array([[1, 0, 1], [1, 0, 0]], dtype=bool)
    ev = _evaluation(success, np.array([20.0, 0.4, 7.5]), (5.0, 20.0))
    p = save_evaluation(tmp_path / "e.npz", ev)
    back = load_evaluation(p)
    assert back.horizons == ev.horizons and back.dt == ev.dt
    for name in ("t_fall", "fell", "cause", "success", "body_clear", "min_body_height"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ev, name))
    assert back.summary(20.0) == ev.summary(20.0)


def test_budgets_are_the_toml_files_under_configs() -> None:
    """configs/reproduce/<name>.toml is the budget <name>; a file with a stray key is refused."""
    from hopper.reproduce.budgets import Budget, config_path, load_budget

    assert list(BUDGETS) == ["smoke", "default", "paper"]
    for name, b in BUDGETS.items():
        assert load_budget(config_path(f"configs/reproduce/{name}.toml")) == b
        assert b.name == name and isinstance(b.horizons, tuple) and isinstance(b.eval_dt, float)
        for file, _ in b.configs.values():
            assert config_path(file).is_file()
    assert BUDGETS["smoke"].n_eval == 50 and BUDGETS["default"].n_eval is None
    assert BUDGETS["default"].configs["cma-es"] == (
        "configs/cmaes.toml",
        ("cmaes.max_simulations=4200", "eval.n=500", "eval.dt=5e-4"),
    )
    doc = BUDGETS["smoke"].to_dict()
    with pytest.raises(ValueError, match="unknown keys"):
        Budget.from_toml("x", {**doc, "configs": {}, "ppo_steps": 1})
    doc.pop("name")
    configs = {m: c for m, c in doc["configs"].items() if m != "ppo"}
    with pytest.raises(ValueError, match=r"no \[configs.ppo\] table"):
        Budget.from_toml("x", {**doc, "configs": configs})
    # PPO trains from its configuration file as `hopper train` does: the default budget's is the
    # two-stage upright recipe, at the run's seed and with `workers` as the simulator's threads.
    cfg = ppo_run_config(ReproduceSettings(seed=3, workers=1))
    assert BUDGETS["default"].configs["ppo"][0] == "configs/ppo_fast.toml"
    assert [s.horizon for s in cfg.stage_settings()] == [10.0, 20.0]
    assert cfg.ppo.seed == 3 and cfg.ppo.threads == 1 and cfg.ppo.warm_start == "raibert"
    assert cfg.ppo.reflex  # the network trains and is exported behind the righting reflex


def test_default_budget_fits_whole_steps() -> None:
    """Every budget's horizons, strobes and control period are whole numbers of its steps."""
    from hopper.integrate import horizon_steps

    for b in BUDGETS.values():
        for T in (*b.horizons, b.strobe_duration, b.animation_duration, 0.01):
            horizon_steps(T, b.eval_dt)
            horizon_steps(T, b.eval_dt / 2)
        horizon_steps(b.horizons[0], b.map_dt)
        assert b.dt_check_n >= 1


# In the default suite (about 25 s each): the network methods' whole pipeline, reduced.
@pytest.mark.parametrize("method", ["paper", "cma-es"])
def test_network_methods_smoke(
    method: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hopper.controllers import NetworkController
    from hopper.weights import load_controller

    d = tmp_path / method
    args = ("--budget", "smoke", "--method", method, "--out", str(d), "--n-eval", "10")
    code, _, _ = _run(capsys, *args)
    assert code == 0
    assert isinstance(load_controller(d / "trained.npz"), NetworkController)
    tr = read_json(d / "train" / "report.json")["training"]
    assert read_json(d / "report.json")["training"]["trained"]["simulations"] == tr["simulations"]
    before = _stamps(d)
    code, _, _ = _run(capsys, *args)
    assert code == 0 and _stamps(d) == before
    assert os.path.exists(d / "learning_curve.png")
