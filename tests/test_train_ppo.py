"""PPO through ``hopper train``: the run directory, resume, bad configuration (hopper.rl.run)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from hopper.cli import main
from hopper.config import ConfigError
from hopper.rl.run import ppo_config_from_dict
from hopper.weights import load_controller

SMOKE = str(Path(__file__).resolve().parents[1] / "configs" / "ppo_smoke.toml")


def test_a_ppo_run_writes_its_directory_and_resumes(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "run"
    assert main(["train", "--config", SMOKE, "--out", str(out)]) == 0
    files = ("config.json", "log.jsonl", "best.npz", "report.md", "report.json")
    for name in (*files, "learning_curve.png", "checkpoint/model.zip", "checkpoint/record.json"):
        assert (out / name).is_file(), name
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and rows[1]["env_steps"] == 2 * 4 * 32
    report = json.loads((out / "report.json").read_text())
    assert report["eval"]["success"] == "upright"
    assert set(report["results"]["learned"]["criteria"]) == {"com", "clear", "upright"}
    controller = load_controller(out / "best.npz")
    assert controller.name == "mlp" and controller.control_period == pytest.approx(0.01)
    # A finished run resumes to the same weights (nothing left to learn) and reports again.
    assert main(["train", "--out", str(out), "--resume"]) == 0
    assert load_controller(out / "best.npz").weights.tobytes() == controller.weights.tobytes()
    # A second fresh run in the same directory is refused; so is a changed setting on resume.
    assert main(["train", "--config", SMOKE, "--out", str(out)]) == 2
    assert main(["train", "--out", str(out), "--resume", "--set", "ppo.n_envs=8"]) == 2
    assert "ppo.n_envs" in capsys.readouterr().err


def test_the_final_evaluation_takes_the_adaptive_integrator(tmp_path: Path) -> None:
    """``eval.integrator = "adaptive"`` evaluates the trained policy with the event-located
    integrator (the report says so, and its figures are those of a direct evaluation); under
    ``rk4`` the configuration has no integrator keys, as before."""
    from hopper.analysis.ros import evaluate_controller
    from hopper.evalset import first_frozen_starts

    out = tmp_path / "run"
    assert main(["train", "--config", SMOKE, "--out", str(out), "--set", "eval.n=3",
                 "--set", "eval.integrator=adaptive", "--set", "eval.rtol=1e-6"]) == 0  # fmt: skip
    config = json.loads((out / "config.json").read_text())["config"]
    assert config["eval"]["integrator"] == "adaptive" and config["eval"]["rtol"] == 1e-6
    report = json.loads((out / "report.json").read_text())
    assert report["eval"]["integrator"] == "adaptive" and report["eval"]["rtol"] == 1e-6
    ev = evaluate_controller(
        load_controller(out / "best.npz"), first_frozen_starts(3).states,
        horizons=tuple(report["eval"]["horizons"]), criterion="upright", integrator="adaptive",
        rtol=1e-6, atol=1e-9,
    )  # fmt: skip
    assert report["results"]["learned"]["rmst"] == pytest.approx(ev.summary()["rmst"], abs=0)
    plain = ppo_config_from_dict(
        {
            "schedule": {"method": "ppo"},
            "eval": {"integrator": "rk4"},
            "select": {"integrator": "rk4"},
        }
    ).to_dict()
    assert not {"integrator", "rtol", "atol"} & (set(plain["eval"]) | set(plain["select"]))


def test_a_record_without_integrator_keys_resumes_at_rk4(tmp_path: Path) -> None:
    """The default integrator of the episodes, the checkpoint selection and the evaluation is
    ``adaptive``; a run directory written before (no integrator keys: RK4) resumes at RK4 and
    reports its evaluation as RK4's, not at today's default."""
    from hopper.rl.run import ppo_config_from_record

    default = ppo_config_from_dict({"schedule": {"method": "ppo"}})
    assert default.ppo.integrator == default.eval.integrator == "adaptive"
    assert default.select.integrator == "adaptive"
    out = tmp_path / "run"
    assert main(["train", "--config", SMOKE, "--out", str(out), "--set", "eval.n=2",
                 "--set", "ppo.integrator=rk4", "--set", "eval.integrator=rk4"]) == 0  # fmt: skip
    path = out / "config.json"
    doc = json.loads(path.read_text())
    assert "integrator" not in doc["config"]["eval"]
    del doc["config"]["ppo"]["integrator"]  # as the records before the integrator was a setting
    path.write_text(json.dumps(doc))
    assert ppo_config_from_record(doc["config"]).ppo.integrator == "rk4"
    assert ppo_config_from_dict(doc["config"]).ppo.integrator == "adaptive"
    (out / "report.json").unlink()
    assert main(["train", "--out", str(out), "--resume"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["eval"].get("integrator", "rk4") == "rk4"


def test_the_same_seed_trains_the_same_policy(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert main(["train", "--config", SMOKE, "--out", str(out), "--set", "eval.n=2"]) == 0
    wa = load_controller(a / "best.npz").weights
    wb = load_controller(b / "best.npz").weights
    assert wa.tobytes() == wb.tobytes()
    assert main(["train", "--config", SMOKE, "--out", str(tmp_path / "c"), "--seed", "1",
                 "--set", "eval.n=2"]) == 0  # fmt: skip
    assert load_controller(tmp_path / "c" / "best.npz").weights.tobytes() != wa.tobytes()


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"schedule": {"method": "ppo"}, "ppo": {"n_envz": 3}}, "ppo.n_envz"),
        ({"schedule": {"method": "ppo"}, "ppo": {"seed": 3}}, "ppo.seed"),
        ({"schedule": {"method": "ppo"}, "eval": {"success": "spinning"}}, "eval.success"),
        ({"schedule": {"method": "ppo"}, "eval": {"n": 0}}, "eval.n"),
        ({"schedule": {"method": "ppo"}, "eval": {"integrator": "euler"}}, "eval.integrator"),
        ({"schedule": {"method": "ppo"}, "eval": {"rtol": 0.0}}, "eval.rtol"),
        ({"schedule": {"method": "ppo"}, "line_search": {}}, "line_search"),
        ({"schedule": {"method": "ppo"}, "run": {"workers": 2}}, "run.workers"),
        ({"schedule": {"method": "ppo"}, "export": {"reflex": "yes"}}, "export.reflex"),
        ({"schedule": {"method": "ppo"}, "export": {"reflexes": True}}, "export.reflexes"),
    ],
)
def test_bad_ppo_configuration_names_the_key(data: dict, key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        ppo_config_from_dict(data)
    assert exc.value.key == key


def test_bad_ppo_setting_on_the_command_line_exits_2(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    args = ["train", "--config", SMOKE, "--out", str(tmp_path / "x")]
    assert main([*args, "--set", "ppo.terminate_on=body"]) == 2
    assert "terminate_on" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_export_reflex_puts_the_reflex_in_front_of_the_same_networks(tmp_path: Path) -> None:
    """``[export] reflex = true``: the same training (the same networks, bit for bit), exported
    with the righting reflex in front; the report measures that controller, so its figures are
    those of a direct evaluation of ``best.npz`` and differ from the plain run's."""
    from hopper.analysis.ros import evaluate_controller
    from hopper.evalset import first_frozen_starts

    plain, reflexed = tmp_path / "plain", tmp_path / "reflexed"
    base = ["train", "--config", SMOKE, "--set", "eval.n=40", "--set", "eval.horizons=[2.0]"]
    assert main([*base, "--out", str(plain)]) == 0
    assert main([*base, "--out", str(reflexed), "--set", "export.reflex=true"]) == 0
    a, b = load_controller(plain / "best.npz"), load_controller(reflexed / "best.npz")
    assert a.weights.tobytes() == b.weights.tobytes()
    assert a.spec.reflex is None and b.spec.reflex is not None
    config = json.loads((reflexed / "config.json").read_text())["config"]
    assert config["export"] == {"reflex": True}
    assert "export" not in json.loads((plain / "config.json").read_text())["config"]
    report = json.loads((reflexed / "report.json").read_text())
    numerics = {k: report["eval"][k] for k in ("integrator", "rtol", "atol") if k in report["eval"]}
    ev = evaluate_controller(b, first_frozen_starts(40).states, horizons=(2.0,),
                             criterion="upright", dt=report["eval"]["dt"], **numerics)  # fmt: skip
    assert report["results"]["learned"]["rmst"] == pytest.approx(ev.summary()["rmst"], abs=0)
    plain_report = json.loads((plain / "report.json").read_text())
    assert plain_report["results"]["learned"]["rmst"] != report["results"]["learned"]["rmst"]
    assert "righting reflex" in (reflexed / "report.md").read_text()


def test_ppo_reflex_trains_behind_the_reflex_and_exports_it(tmp_path: Path) -> None:
    """``ppo.reflex``: in training the reflex drives the drops beyond its engage angle in their
    first flight (``ReflexActs``: the kernel's reflex actions), those steps are masked, and the
    exported controller has the reflex in front of the actor."""
    import numpy as np

    from hopper.controllers.mlp import mlp_actions_numpy
    from hopper.initial_conditions import drop_states
    from hopper.rl.ppo import PPOSettings

    acts = PPOSettings.smoke(reflex=True).inner_controller()
    states = drop_states(np.array([0.3, 2.5, -2.8]), np.array([0.2, -0.4, 0.5]))
    inside, fixed = acts.act(states)
    assert inside.tolist() == [False, True, True]
    full = mlp_actions_numpy(states, np.zeros(acts.spec.n_params), acts.spec)
    assert np.array_equal(fixed, full[inside])
    out = tmp_path / "run"
    assert main(["train", "--config", SMOKE, "--out", str(out), "--set", "ppo.reflex=true",
                 "--set", "eval.n=4"]) == 0  # fmt: skip
    controller = load_controller(out / "best.npz")
    assert controller.spec.reflex is not None and not controller.spec.gated
    training = json.loads((out / "training.json").read_text())
    assert "reflex" in training and "gated" not in training
    gated = {"reflex": True, "gate": 2.0, "inner": "learned-pair"}
    with pytest.raises(ConfigError):
        ppo_config_from_dict({"schedule": {"method": "ppo"}, "ppo": gated})


def test_the_shipped_ppo_configuration_is_valid() -> None:
    from hopper.config import read_toml

    cfg = ppo_config_from_dict(read_toml(Path(SMOKE).with_name("ppo.toml")))
    assert cfg.ppo.terminate_on == "clear" and cfg.ppo.warm_start == "raibert"
    assert cfg.eval.success == "upright" and cfg.eval.n == 10000


def test_checkpoint_selection_keeps_the_best_validated_policy(tmp_path: Path) -> None:
    """With [select], every `every` simulated seconds the policy is measured on validation drops
    (not the frozen set) and best.npz is the better of the best such checkpoint and the end."""
    from hopper.weights import load_any_weights

    out = tmp_path / "sel"
    sets = ["select.every=1.0", "select.n=6", "select.horizon=1.0", "select.success=com",
            "eval.n=2"]  # fmt: skip
    argv = ["train", "--config", SMOKE, "--out", str(out)]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 0
    _, _, meta = load_any_weights(out / "best.npz")
    sel = meta["selection"]
    assert [round(p["simulated_s"], 2) for p in sel["points"]] == [1.28, 2.56]
    assert sel["best"] == max(p["ros"] for p in sel["points"])
    # One horizon: its own ROS is the score.
    assert all(p["ros_by_horizon"] == {"1": p["ros"]} for p in sel["points"])
    assert sel["chosen"] in ("final", "best") and sel["final"] is not None
    chosen = load_controller(out / "best.npz").weights.tobytes()
    selected = load_controller(out / "selected.npz").weights.tobytes()
    assert sel["chosen"] == ("final" if sel["final"] >= sel["best"] else "best")
    if sel["chosen"] == "best":
        assert chosen == selected
    with pytest.raises(ConfigError) as exc:
        ppo_config_from_dict({"schedule": {"method": "ppo"}, "select": {"n": 0}})
    assert exc.value.key == "select.n"


def test_selection_over_randomised_worlds_and_horizons(tmp_path: Path) -> None:
    """select.worlds draws that many worlds of the training's domain randomisation (seeded,
    each with its own plant and the drops computed for it) and select.horizons averages the
    ROS over horizons: the score is the pooled fraction of successes, as measured by hand."""
    import numpy as np

    from hopper.analysis.ros import evaluate_controller
    from hopper.controllers import make_controller
    from hopper.params import ModelParams
    from hopper.rl.run import _Picker

    doc = {
        "schedule": {"method": "ppo"},
        "ppo": {"dr_plant": 0.2, "dr_push": 1.0, "dr_push_dv": 1.0},
        "select": {"every": 1.0, "n": 8, "worlds": 2, "horizons": [0.5, 1.0], "success": "com"},
    }
    cfg = ppo_config_from_dict(doc)
    picker = _Picker(cfg, tmp_path)
    assert len(picker.worlds) == 2
    nominal = ModelParams()
    for model, world, starts in picker.worlds:
        assert model != nominal and starts.shape == (4, 12) and len(world.pushes) == 1
    again = _Picker(cfg, tmp_path)
    for (m1, w1, x1), (m2, w2, x2) in zip(picker.worlds, again.worlds, strict=True):
        assert m1 == m2 and w1 == w2 and np.array_equal(x1, x2)
    c = make_controller("raibert")
    hits = np.zeros(2)
    for model, world, starts in picker.worlds:
        ev = evaluate_controller(c, starts, model=model, world=world, dt=5e-4,
                                 horizons=(0.5, 1.0), criterion="com")  # fmt: skip
        hits += [np.count_nonzero(ev.success_for("com", T)) for T in (0.5, 1.0)]
    assert picker.score(c) == pytest.approx(float(np.mean(hits / 8)), abs=0)
    assert picker.by_horizon(c) == {"0.5": hits[0] / 8, "1": hits[1] / 8}
    for bad in ({"worlds": -1}, {"worlds": 9, "n": 8}, {"horizons": [0.0]}, {"horizons": "5"}):
        with pytest.raises(ConfigError) as exc:
            ppo_config_from_dict({"schedule": {"method": "ppo"}, "select": bad})
        assert exc.value.key.startswith("select.")
    with pytest.raises(ConfigError) as exc:
        _Picker(ppo_config_from_dict({"schedule": {"method": "ppo"},
                                      "select": {"worlds": 2, "n": 4}}), tmp_path)  # fmt: skip
    assert exc.value.key == "select.worlds"


def test_selection_measures_with_its_integrator(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``select.integrator`` (default adaptive) and its tolerances reach the measures; under
    ``rk4`` they simulate at the step ``select.dt``, and the record has no integrator keys."""
    import hopper.analysis.ros as ros
    from hopper.controllers import make_controller
    from hopper.rl.run import _Picker

    seen: list[dict[str, object]] = []
    real = ros.evaluate_controller

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(ros, "evaluate_controller", spy)
    base = {"schedule": {"method": "ppo"}}
    select = {"every": 1.0, "n": 4, "horizon": 0.5, "success": "com"}
    for given, expected in (
        ({}, {"integrator": "adaptive", "rtol": 1e-7, "atol": 1e-9}),
        ({"rtol": 1e-6}, {"integrator": "adaptive", "rtol": 1e-6, "atol": 1e-9}),
        ({"integrator": "rk4"}, {}),
    ):
        cfg = ppo_config_from_dict({**base, "select": {**select, **given}})
        seen.clear()
        _Picker(cfg, tmp_path).score(make_controller("raibert"))
        (kw,) = seen
        assert {k: kw[k] for k in ("integrator", "rtol", "atol") if k in kw} == expected
        assert kw["dt"] == 5e-4
        recorded = cfg.to_dict()["select"]
        assert ("integrator" in recorded) == bool(expected)


def test_a_staged_run_gives_the_bits_of_two_runs_and_resumes_by_stage(tmp_path: Path) -> None:
    """``[[stages]]``: stage 2 starts from stage 1's whole model, as a second ``hopper train``
    warm-started from the first run's ``policy.zip`` does, with the same weights; ``--resume``
    of a finished staged run trains nothing and gives them again."""
    from hopper.config import read_toml

    staged = tmp_path / "staged.toml"
    staged.write_text(
        Path(SMOKE).read_text()
        + "\n[[stages]]\n\n[[stages]]\nhorizon = 1.0\nlearning_rate = 1e-4\n"
    )
    out = tmp_path / "staged"
    assert main(["train", "--config", str(staged), "--out", str(out), "--set", "eval.n=2"]) == 0
    for name in ("stage1/policy.zip", "stage1/training.json", "stage2/policy.zip",
                 "stage2/log.jsonl", "policy.zip", "best.npz", "learning_curve.png"):  # fmt: skip
        assert (out / name).is_file(), name
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["stage"] for r in rows] == [1, 1, 2, 2]
    report = json.loads((out / "report.json").read_text())
    assert [st["env"]["horizon"] for st in report["training"]["stages"]] == [2.0, 1.0]
    assert report["config"]["stages"] == [{}, {"horizon": 1.0, "learning_rate": 1e-4}]
    episodes = sum(st["episodes"] for st in report["training"]["stages"])
    assert f"{episodes} episodes" in (out / "report.md").read_text()

    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["train", "--config", SMOKE, "--out", str(first), "--set", "eval.n=2"]) == 0
    assert main(["train", "--config", SMOKE, "--out", str(second), "--set", "eval.n=2",
                 "--set", "ppo.horizon=1.0", "--set", "ppo.learning_rate=1e-4",
                 "--set", f"ppo.warm_start={first / 'policy.zip'}"]) == 0  # fmt: skip
    weights = load_controller(out / "best.npz").weights.tobytes()
    assert weights == load_controller(second / "best.npz").weights.tobytes()
    assert weights != load_controller(first / "best.npz").weights.tobytes()

    assert main(["train", "--out", str(out), "--resume"]) == 0
    assert load_controller(out / "best.npz").weights.tobytes() == weights
    # --set names a stage by its number; a stage may not choose its own start or seed.
    data = read_toml(staged)
    from hopper.config import apply_overrides

    changed = ppo_config_from_dict(apply_overrides(data, ["stages.2.horizon=0.5"]))
    assert [s.horizon for s in changed.stage_settings()] == [2.0, 0.5]
    for bad, key in (
        ("stages.2.warm_start=raibert", "stages.2.warm_start"),
        ("stages.1.n_envz=3", "stages.1.n_envz"),
        ("stages.2.horizon=0.333", "stages.2"),
    ):
        with pytest.raises(ConfigError) as exc:
            ppo_config_from_dict(apply_overrides(data, [bad]))
        assert exc.value.key == key
    with pytest.raises(ConfigError) as exc:
        apply_overrides(data, ["stages.3.horizon=1.0"])
    assert exc.value.key == "stages.3.horizon"


def test_a_gated_run_through_hopper_train_ships_the_pair(tmp_path: Path) -> None:
    """ppo.gate/ppo.inner: best.npz is the pair (the inner file's weights, then the actor), the
    report names the inner network, and selection measured the pair."""
    from hopper.controllers import MlpController
    from hopper.weights import shipped_weights_path

    inner = str(shipped_weights_path("learned-com"))
    out = tmp_path / "pair"
    argv = ["train", "--config", SMOKE, "--out", str(out), "--set", "ppo.gate=2.0",
            "--set", f"ppo.inner={inner}", "--set", "ppo.hard_starts=1.0",
            "--set", "select.every=1.0", "--set", "select.n=4", "--set", "select.horizon=1.0",
            "--set", "eval.n=2"]  # fmt: skip
    assert main(argv) == 0
    pair = load_controller(out / "best.npz")
    assert isinstance(pair, MlpController) and pair.spec.gate == 2.0
    first, _ = pair.spec.networks(pair.weights[0])
    assert first.tobytes() == load_controller(inner).weights[0].tobytes()
    assert f"`{inner}`" in (out / "report.md").read_text()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["config"]["ppo"]["gate"] == 2.0 and cfg["config"]["ppo"]["inner"] == inner
    bad = ["train", "--config", SMOKE, "--out", str(tmp_path / "bad"), "--set", "ppo.gate=2.0"]
    assert main(bad) == 2


def test_the_recovery_configuration_is_valid() -> None:
    from hopper.config import read_toml

    cfg = ppo_config_from_dict(read_toml(Path(SMOKE).with_name("ppo_recovery.toml")))
    inner = cfg.ppo.inner_controller()
    assert inner is not None and inner.gate == 2.0 and cfg.ppo.reset_noise


def test_final_evaluation_says_how_far_along() -> None:
    """The final evaluation reports its progress through ``log`` (a log file, not only a
    terminal, shows it moving), at most every ``progress_seconds``; none at a long period."""
    from hopper.controllers import make_controller
    from hopper.evalset import first_frozen_starts
    from hopper.params import ModelParams
    from hopper.rl.run import _final_evaluations

    cfg = ppo_config_from_dict(
        {"schedule": {"method": "ppo"}, "eval": {"n": 6, "horizons": [0.2], "dt": 5e-4}}
    )
    states = first_frozen_starts(6, ModelParams()).states
    both = {"a": make_controller("raibert"), "b": make_controller("none")}
    lines: list[str] = []
    evals = _final_evaluations(cfg, both, states, ModelParams(), None, say=lines.append,
                               progress_seconds=0.0)  # fmt: skip
    assert set(evals) == {"a", "b"} and all(e.t_fall.shape == (6,) for e in evals.values())
    assert lines and all(line.startswith("evaluate: ") for line in lines)
    assert any(line.startswith("evaluate: a: 6 of 6 starts (100%)") for line in lines)
    assert lines[-1].startswith("evaluate: b: 6 of 6 starts (100%)")
    quiet: list[str] = []
    _final_evaluations(cfg, both, states, ModelParams(), None, say=quiet.append,
                       progress_seconds=1e9)  # fmt: skip
    assert quiet == []


def test_training_writes_nothing_outside_its_run_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """stable-baselines3's default logger makes an empty ``SB3-<date>`` directory under the
    temporary directory at every ``learn()``; the run sets its own, which writes nowhere."""
    import tempfile

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    assert main(["train", "--config", SMOKE, "--out", str(tmp_path / "run"),
                 "--set", "eval.n=1"]) == 0  # fmt: skip
    assert not [p.name for p in scratch.iterdir() if p.name.startswith("SB3-")]
