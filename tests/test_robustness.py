"""The frozen robustness suite (issue 15): its conditions, their plants and worlds, the paired
starts, ``run_suite`` against ``evaluate_controller``, and the ``hopper robustness`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hopper.analysis.robustness import (
    BASE_PLANT,
    PARAMETERS,
    SUITE_VERSION,
    run_suite,
    select_conditions,
    suite,
)
from hopper.analysis.ros import evaluate_controller, states_sha256
from hopper.cli import main
from hopper.commands.common import resolve_controller
from hopper.evalset import load_eval_set
from hopper.initial_conditions import drop_states
from hopper.world import FLAT
from test_bad_input import _fails

N, HORIZON, DT = 8, 1.0, 5e-4


def _names() -> list[str]:
    names = ["nominal"]
    names += [f"{p}{s}20%" for p in ("M", "m", "J", "J1", "K_L", "K_G", "B_G", "B_L2")
              for s in "-+"]  # fmt: skip
    names += [f"random-{k}" for k in range(10)]
    names += [f"steps-{h}cm-s{s}" for h in (2, 5, 8) for s in (1, 2)]
    names += [f"push{dv}-{j}" for dv in ("-1.0", "-0.5", "+0.5", "+1.0") for j in "ab"]
    return names


def test_suite_has_the_stated_conditions_and_is_frozen() -> None:
    conditions = suite()
    assert SUITE_VERSION == 1
    assert [c.name for c in conditions] == _names()
    assert suite() == conditions  # the same draws every time
    kinds = [c.kind for c in conditions]
    assert kinds.count("parameter") == 16 and kinds.count("random plant") == 10
    assert kinds.count("terrain") == 6 and kinds.count("push") == 8


def test_conditions_apply_their_plant_and_world() -> None:
    by = {c.name: c for c in suite()}
    assert by["nominal"].plant() == BASE_PLANT and by["nominal"].world == FLAT
    assert by["M+20%"].plant().M == 12.0
    assert by["M+20%"].plant().replace(M=BASE_PLANT.M) == BASE_PLANT
    assert by["K_L-20%"].plant().K_L == 800.0
    assert by["B_L2+20%"].plant().B_L2 == 1200.0
    for k in range(10):
        c = by[f"random-{k}"]
        assert [name for name, _ in c.changes] == list(PARAMETERS)
        ratios = np.array([v / getattr(BASE_PLANT, name) for name, v in c.changes])
        assert np.all((ratios >= 0.8) & (ratios <= 1.2)) and np.all(ratios != 1.0)
        assert c.world == FLAT
    t = by["steps-5cm-s2"].world.terrain
    assert t is not None and (t.height, t.width, t.seed) == (0.05, 0.5, 2)
    assert by["steps-5cm-s2"].plant() == BASE_PLANT
    for name in _names()[-8:]:
        (push,) = by[name].world.pushes
        assert push.dv == float(name[4:8])
        assert 1.0 <= push.time <= 4.0 and push.time == round(push.time, 2)
        assert round(push.time * 100) == pytest.approx(push.time * 100, abs=1e-9)
    # Two draws per magnitude, not the same time.
    assert by["push+0.5-a"].world.pushes != by["push+0.5-b"].world.pushes


def test_selection_by_name_and_pattern() -> None:
    picked = select_conditions("push+1.0-b,steps-*,nominal")
    assert [c.name for c in picked] == ["nominal", *_names()[27:33], "push+1.0-b"]
    assert select_conditions(None) == suite()
    with pytest.raises(ValueError, match="'nosuch' is not a condition"):
        select_conditions("nominal,nosuch")


def test_nominal_is_evaluate_controller_bit_for_bit_and_starts_are_paired() -> None:
    controller = resolve_controller("learned", None)
    by = {c.name: c for c in suite()}
    runs = run_suite(controller, [by["nominal"], by["M+20%"]], N, HORIZON, DT, threads=1)
    (_, ev), (heavy, ev_heavy) = runs
    ref = evaluate_controller(
        controller, load_eval_set().states[:N], dt=DT, horizons=(HORIZON,), threads=1
    )
    for name, value in ref.arrays().items():
        assert np.array_equal(ev.arrays()[name], value, equal_nan=True), name
    assert ev.states_sha256 == ref.states_sha256 and ev.world is None
    # The same angles, the drop start recomputed for the heavier body.
    es = load_eval_set()
    plant = heavy.plant()
    expected = drop_states(es.body_angle[:N], es.hip_angle[:N], plant)
    assert ev_heavy.states_sha256 == states_sha256(expected)
    assert ev_heavy.model["M"] == 12.0


def test_command_writes_the_four_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rob"
    argv = ["robustness", "--controller", "raibert", "--controller", "learned", "--n", str(N),
            "--horizon", "1", "--dt", "5e-4", "--workers", "1",
            "--conditions", "nominal,M+20%,steps-8cm-s1", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 6 and err[0].startswith("hopper robustness: [1/6] raibert nominal: com")
    names = sorted(p.name for p in out.iterdir())
    assert names == ["robustness.html", "robustness.json", "robustness.md", "robustness.png"]
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["suite"]["version"] == SUITE_VERSION
    assert [c["name"] for c in doc["suite"]["conditions"]] == ["nominal", "M+20%", "steps-8cm-s1"]
    cfg = doc["config"]
    assert (cfg["n"], cfg["horizon"], cfg["dt"]) == (N, 1.0, 5e-4)
    assert cfg["starts"]["sha256"] == load_eval_set().sha256 and cfg["hopper_version"]
    assert list(doc["results"]) == ["raibert", "learned"]
    row = doc["results"]["learned"]["M+20%"]
    assert row["plant"]["M"] == 12.0 and row["world"]["terrain"] is None
    assert doc["results"]["raibert"]["steps-8cm-s1"]["world"]["terrain"]["height"] == 0.08
    for crit in ("com", "clear", "upright"):
        s = row["criteria"][crit]
        assert set(s) >= {"successes", "ros", "ros_ci_low", "ros_ci_high"}
        assert s["ros_ci_low"] <= s["ros"] <= s["ros_ci_high"]
    md = (out / "robustness.md").read_text()
    assert "## upright@1s" in md and "## com@1s" in md and "| M+20% |" in md
    # The summary: nominal, then the worst condition of each kind (one of each here).
    worst = doc["results"]["learned"]["M+20%"]["criteria"]["upright"]["ros"]
    assert "| upright | worst parameter | " in md and f"{100 * worst:.1f}% (M+20%)" in md
    assert "| com | worst terrain |" in md
    assert "<table>" in (out / "robustness.html").read_text()


def test_the_suite_runs_under_the_adaptive_integrator(tmp_path: Path) -> None:
    # The same evaluation as evaluate_controller with the same integrator keywords, bit for bit,
    # and the integrator and its settings recorded in the configuration.
    out = tmp_path / "rob"
    argv = ["robustness", "--controller", "learned", "--n", "8", "--horizon", "1",
            "--integrator", "adaptive", "--rtol", "1e-6", "--workers", "1",
            "--conditions", "nominal", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["config"]["integrator"] == "adaptive"
    assert doc["config"]["adaptive"] == {"rtol": 1e-6}
    ref = evaluate_controller(
        resolve_controller("learned", None), load_eval_set().states[:8], dt=5e-4,
        horizons=(1.0,), threads=1, integrator="adaptive", rtol=1e-6,
    )  # fmt: skip
    got = doc["results"]["learned"]["nominal"]["criteria"]
    for crit in ("com", "clear", "upright"):
        # The mean survival time tells the integrators apart (RK4 at 5e-4 s differs by 3e-4 s).
        for key in ("successes", "rmst"):
            assert got[crit][key] == ref.criterion_summary(crit)[key], (crit, key)
    assert ref.numerics is not None and ref.numerics["integrator"] == "adaptive"


@pytest.mark.parametrize(
    ("extra", "option", "text"),
    [
        (["--conditions", "nosuch"], "--conditions", "'nosuch' is not a condition"),
        (["--n", "0"], "--n", "from 1 to"),
        (["--n", "10001"], "--n", "has 10,000 starts"),
        (["--controller", "nosuch"], "--controller", "allowed"),
        (["--controller", "raibert"], "--controller", "given twice"),
        (["--dt", "0"], "--dt", "positive"),
        (["--rtol", "1e-6"], "--rtol", "applies to --integrator adaptive only"),
    ],
)
@pytest.mark.usefixtures("no_simulation")
def test_bad_input(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    extra: list[str],
    option: str,
    text: str,
) -> None:
    out = tmp_path / "out"
    argv = ["robustness", "--controller", "raibert", *extra, "--out", str(out)]
    _fails(capsys, argv, option, text)
    assert not out.exists()


def test_merge_puts_measurements_side_by_side(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--n", str(N), "--horizon", "1", "--dt", "5e-4", "--workers", "1",
              "--conditions", "nominal,K_G-20%"]  # fmt: skip
    a, b, both = tmp_path / "a", tmp_path / "b", tmp_path / "both"
    assert main(["robustness", "--controller", "raibert", *common, "--out", str(a)]) == 0
    assert main(["robustness", "--controller", "learned", *common, "--out", str(b)]) == 0
    argv = ["robustness", "--merge", str(a), "--merge", str(b), "--rename", "learned=new",
            "--out", str(both)]  # fmt: skip
    assert main(argv) == 0
    capsys.readouterr()
    doc = json.loads((both / "robustness.json").read_text())
    assert list(doc["results"]) == ["raibert", "new"]
    one = json.loads((b / "robustness.json").read_text())
    assert doc["results"]["new"] == one["results"]["learned"]
    assert "| K_G-20% |" in (both / "robustness.md").read_text()
    # Measurements of another n cannot be merged.
    other = tmp_path / "other"
    common[1] = str(N + 1)
    assert main(["robustness", "--controller", "raibert", *common, "--out", str(other)]) == 0
    capsys.readouterr()
    bad = ["robustness", "--merge", str(a), "--merge", str(other), "--out", str(tmp_path / "x")]
    _fails(capsys, bad, "--merge", "differ")


def test_sensing_conditions_are_extra_rows_not_in_the_suite() -> None:
    from hopper.analysis.robustness import sensing_conditions
    from hopper.controllers import RaibertController

    extra = sensing_conditions()
    assert [c.name for c in extra] == ["obs-noise-x1", "obs-noise-x2", "delay-10ms", "delay-20ms"]
    assert all(c.kind == "sensing" and c.world.sensing for c in extra)
    assert not any(c.world.sensing for c in suite())
    learned = resolve_controller("learned", None)
    assert all(c.not_applicable(learned) is None for c in extra)
    assert all("sampled" in (c.not_applicable(RaibertController()) or "") for c in extra)
    by = {c.name: c for c in extra}
    assert by["obs-noise-x2"].world.sensor_noise.scale == 2.0  # type: ignore[union-attr]
    assert by["delay-20ms"].world.delay == 0.02


def test_sensing_rows_run_with_the_flag_and_are_not_applicable_to_raibert(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rob"
    argv = ["robustness", "--controller", "raibert", "--controller", "learned", "--n", "4",
            "--horizon", "1", "--dt", "5e-4", "--workers", "1", "--sensing",
            "--conditions", "nominal,obs-noise-x1,delay-10ms", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "[2/6] raibert obs-noise-x1: not applicable (needs a sampled controller" in err
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["suite"]["version"] == SUITE_VERSION and doc["suite"]["sensing"]["noise_seed"]
    assert list(doc["results"]["raibert"]) == ["nominal", "obs-noise-x1", "delay-10ms"]
    assert "criteria" not in doc["results"]["raibert"]["delay-10ms"]
    assert "sampled" in doc["results"]["raibert"]["delay-10ms"]["not_applicable"]
    row = doc["results"]["learned"]["obs-noise-x1"]
    assert row["world"]["sensor_noise"]["scale"] == 1.0
    assert row["n"] == 4 and "ros" in row["criteria"]["com"]
    assert doc["results"]["learned"]["delay-10ms"]["world"]["delay"] == 0.01
    md = (out / "robustness.md").read_text()
    assert "| obs-noise-x1 |" in md and "| n/a |" in md
    # Without the flag the sensing rows are not conditions of the run.
    plain = [a for a in argv[:-4] if a != "--sensing"]
    _fails(capsys, [*plain, "--conditions", "delay-10ms", "--out", str(tmp_path / "x")],
           "--conditions", "is not a condition")  # fmt: skip
