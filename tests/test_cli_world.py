"""Disturbances on every command that simulates (issue 15): ``--param NAME=VALUE``,
``--terrain SPEC``, ``--push T:DV`` (``spec/model.md`` §11).

Bad values end in one line naming the option and exit status 2 before anything is simulated;
``--terrain flat`` keeps every figure; terrain, pushes and plant changes change outcomes and are
recorded with the full resolved plant; the drop starts are those of the changed plant.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hopper.analysis.ceiling import CeilingSettings, rollout
from hopper.cli import main
from hopper.controllers import HeldControls, RaibertController
from hopper.initial_conditions import DROP_COM_HEIGHT, drop_states
from hopper.integrate import RewardParams, simulate
from hopper.io import read_json, read_npz
from hopper.params import ModelParams
from hopper.state import com_position
from hopper.world import Push, StepTerrain, World
from test_bad_input import _fails

DROP = ["--controller", "raibert", "--body-angle", "0.3", "--hip-angle", "-0.6"]
#: Short runs: 1 s at dt = 5e-4 is 2,000 steps.
QUICK = ["--horizon", "1", "--dt", "5e-4", "--workers", "1"]
TERRAIN = "steps:height=0.05,width=0.5,seed=1"
PUSH = "0.5:1.0"


# --------------------------------------------------------------------------- bad input

#: (option and value, the option named, text of the message)
BAD = [
    (["--param", "M=0"], "--param", "must be > 0"),
    (["--param", "K_G=-1"], "--param", "must be >= 0"),
    (["--param", "Q=1"], "--param", "not a plant parameter"),
    (["--param", "dt=1"], "--param", "allowed: M, m, J"),
    (["--param", "M=abc"], "--param", "not a number"),
    (["--param", "M=nan"], "--param", "must be finite"),
    (["--param", "M=inf"], "--param", "must be finite"),
    (["--param", "M"], "--param", "NAME=VALUE"),
    (["--param", "M=12", "--param", "r_s0=0"], "--param", "r_s0=0: r_s0=0.0 must be > 0"),
    (["--param", "a_min=0.05", "--param", "a_max=0.01"], "--param", "must not exceed"),
    (["--terrain", "hills"], "--terrain", "allowed 'flat' or 'steps:"),
    (["--terrain", "steps:height=0.05,width=0.5"], "--terrain", "missing seed"),
    (["--terrain", "steps:height=0.05,width=0.5,seed=1,edge=0.6"], "--terrain", "at most the"),
    (["--terrain", "steps:height=-0.05,width=0.5,seed=1"], "--terrain", "must be >= 0"),
    (["--terrain", "steps:height=nan,width=0.5,seed=1"], "--terrain", "must be finite"),
    (["--terrain", "steps:height=0.05,width=0,seed=1"], "--terrain", "must be > 0"),
    (["--terrain", "steps:height=0.05,width=0.5,seed=1.5"], "--terrain", "not an integer"),
    (["--push", "0.5"], "--push", "expected T:DV"),
    (["--push", "x:1"], "--push", "not a number"),
    (["--push=-1:1"], "--push", "must be a finite number of seconds >= 0"),
    (["--push", "1:nan"], "--push", "must be finite"),
    (["--push", PUSH, "--push", "1:inf"], "--push", "1:inf: DV='inf' must be finite"),
]


@pytest.mark.usefixtures("no_simulation")
@pytest.mark.parametrize(("extra", "option", "text"), BAD)
@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_bad_values_fail_in_one_line(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    command: str,
    extra: list[str],
    option: str,
    text: str,
) -> None:
    base = {
        "simulate": ["simulate", *DROP, "--out", str(tmp_path / "o")],
        "evaluate": ["evaluate", "--controller", "raibert", "--n", "4", "--out", str(tmp_path)],
    }[command]
    _fails(capsys, [*base, *extra], option, text)
    assert not (tmp_path / "o").exists()


@pytest.mark.usefixtures("no_simulation")
@pytest.mark.parametrize(
    ("extra", "option", "text"), [BAD[0], BAD[1], BAD[4], BAD[12], BAD[13], BAD[17], BAD[19]]
)
@pytest.mark.parametrize("command", ["strobe", "map", "report", "ceiling"])
def test_every_simulating_command_checks_them(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    command: str,
    extra: list[str],
    option: str,
    text: str,
) -> None:
    out = str(tmp_path / "o")
    base = {
        "strobe": ["strobe", *DROP, "--out", str(tmp_path / "s.png")],
        "map": ["map", "--controller", "raibert", "--grid", "2x2", "--out", out],
        "report": ["report", "--controllers", "raibert", "--n", "4", "--out", out],
        "ceiling": ["ceiling", "--controller", "raibert", "--pool", "4", "--out", out],
    }[command]
    _fails(capsys, [*base, *extra], option, text)
    assert not (tmp_path / "o").exists() and not (tmp_path / "s.png").exists()


@pytest.mark.usefixtures("no_simulation")
@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--param", "M=12"], "--param"),
        (["--terrain", TERRAIN], "--terrain"),
        (["--push", PUSH], "--push"),
    ],
)
@pytest.mark.parametrize("command", ["train", "reproduce"])
def test_training_refuses_them_for_now(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    command: str,
    extra: list[str],
    option: str,
) -> None:
    out = tmp_path / "run"
    line = _fails(capsys, [command, "--out", str(out), *extra], option, "not supported")
    assert f"hopper {command}" in line
    assert not out.exists()


# --------------------------------------------------------------------------- simulate


def test_simulate_records_the_changed_plant_and_drops_it_at_its_com(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "m12"
    argv = ["simulate", *DROP, "--horizon", "0.5", "--dt", "5e-4", "--param", "M=12"]
    assert main([*argv, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    cfg = read_json(out / "config.json")
    changed = ModelParams(M=12.0)
    assert cfg["model"]["M"] == 12 and summary["plant_changes"] == {"M": 12.0}
    assert cfg["model"] == changed.to_dict()  # the full resolved plant, not just the change
    assert cfg["world"]["terrain_spec"] == "flat" and cfg["world"]["pushes"] == []
    x0 = np.asarray(cfg["start"]["state"], dtype=np.float64)
    np.testing.assert_array_equal(x0, read_npz(out / "trajectory.npz")["x0"])
    np.testing.assert_array_equal(x0, drop_states(0.3, -0.6, changed))
    # The whole-robot COM of the changed plant is at (0, 2 m); not so with the preset's.
    np.testing.assert_allclose(com_position(x0, changed.to_array()), (0.0, DROP_COM_HEIGHT),
                               atol=1e-12)  # fmt: skip
    assert abs(com_position(x0, ModelParams().to_array())[0]) > 1e-3
    assert not np.array_equal(x0, drop_states(0.3, -0.6, ModelParams()))
    ref = simulate(x0, RaibertController(), model=changed, dt=5e-4,
                   horizon=0.5)  # fmt: skip
    assert summary["t_fall"] == float(ref.t_fall)


def test_simulate_records_the_world(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "w"
    argv = ["simulate", *DROP, "--horizon", "1", "--dt", "5e-4", "--terrain", TERRAIN]
    assert main([*argv, "--push", PUSH, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    cfg = read_json(out / "config.json")
    world = World(StepTerrain(0.05, 0.5, 1), (Push(0.5, 1.0),))
    assert cfg["world"] == json.loads(json.dumps(world.to_dict()))
    assert summary["world"] == cfg["world"]
    ref = simulate(drop_states(0.3, -0.6), RaibertController(), world=world,
                   dt=5e-4, horizon=1.0, reward=RewardParams())  # fmt: skip
    assert summary["reward_shaped"] == float(ref.reward_shaped)
    flat = simulate(drop_states(0.3, -0.6), RaibertController(), dt=5e-4,
                    horizon=1.0)  # fmt: skip
    assert summary["reward_shaped"] != float(flat.reward_shaped)


# --------------------------------------------------------------------------- evaluate


def _evaluate(
    capsys: pytest.CaptureFixture[str], out: Path, *extra: str
) -> tuple[dict[str, Any], dict[str, Any], dict[str, np.ndarray]]:
    """``(stdout JSON, config.json, results.npz)`` of a 20-start, 1-s evaluation."""
    argv = ["evaluate", "--controller", "raibert", "--n", "20", *QUICK, "--json"]
    assert main([*argv, "--out", str(out), *extra]) == 0
    summary = json.loads(capsys.readouterr().out)
    return summary, read_json(out / "config.json"), read_npz(out / "results.npz")


def _figures(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in ("wall_time_s", "outputs")}


@pytest.fixture(scope="module")
def nominal(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The nominal evaluation, once for the module (stdout is read from the file)."""
    out = tmp_path_factory.mktemp("nominal")
    argv = ["evaluate", "--controller", "raibert", "--n", "20", *QUICK, "--out", str(out)]
    assert main(argv) == 0
    return (
        read_json(out / "summary.json"),
        read_json(out / "config.json"),
        read_npz(out / "results.npz"),
    )


def test_flat_terrain_changes_nothing(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, nominal: Any
) -> None:
    s0, c0, r0 = nominal
    s1, c1, r1 = _evaluate(capsys, tmp_path / "flat", "--terrain", "flat")
    assert s1["successes"] == s0["successes"] and s1["rmst"] == s0["rmst"]
    assert _figures(s1) == _figures(s0)
    for key in ("t_fall", "success", "fell", "cause", "min_body_height"):
        np.testing.assert_array_equal(r1[key], r0[key])
    assert c1["world"] == c0["world"] and c1["world"]["terrain_spec"] == "flat"


@pytest.mark.parametrize(
    ("extra", "key"),
    [
        (["--terrain", TERRAIN], "terrain"),
        (["--push", PUSH], "push"),
        (["--param", "K_G=5000"], "param"),
    ],
)
def test_disturbances_change_outcomes_and_are_recorded(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, nominal: Any, extra: list[str], key: str
) -> None:
    s0, _, r0 = nominal
    s1, c1, r1 = _evaluate(capsys, tmp_path / key, *extra)
    # The same starts (the plant's mass distribution is unchanged), other outcomes.
    np.testing.assert_array_equal(r1["body_angle"], r0["body_angle"])
    assert s1["states_sha256"] == s0["states_sha256"]
    assert np.any(r1["t_fall"] != r0["t_fall"])
    assert s1["rmst"] != s0["rmst"]
    if key == "push":
        # Verified: a 1 m/s push at 0.5 s topples one of the five starts Raibert keeps for 1 s.
        assert s1["successes"] < s0["successes"]
    if key == "param":
        assert s1["model"]["K_G"] == 5000 and c1["model"]["K_G"] == 5000
        assert s1["world"]["terrain_spec"] == "flat"
    else:
        assert c1["model"] == ModelParams().to_dict()
        want = TERRAIN + ",edge=0.02" if key == "terrain" else "flat"
        for doc in (s1, c1, read_json(tmp_path / key / "summary.json")):
            assert doc["world"]["terrain_spec"] == want
            assert doc["world"]["pushes"] == ([{"time": 0.5, "dv": 1.0}] if key == "push" else [])


def test_a_changed_plant_drops_from_its_own_starts(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, nominal: Any
) -> None:
    s0, _, _ = nominal
    s1, c1, _ = _evaluate(capsys, tmp_path / "m12", "--param", "M=12")
    assert c1["model"] == ModelParams(M=12.0).to_dict()
    assert s1["states_sha256"] != s0["states_sha256"]
    assert c1["starts"]["seed"] == 0


# --------------------------------------------------------------------------- map, report, ceiling


def test_map_and_report_record_the_world(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    argv = ["map", "--controller", "raibert", "--grid", "3x2", *QUICK, "--json"]
    assert main([*argv, "--push", PUSH, "--param", "M=12", "--out", str(tmp_path / "m")]) == 0
    summary = json.loads(capsys.readouterr().out)
    cfg = read_json(tmp_path / "m" / "map.json")
    assert cfg["model"]["M"] == 12 and cfg["world"]["pushes"] == [{"time": 0.5, "dv": 1.0}]
    assert summary["world"] == cfg["world"]

    out = tmp_path / "r"
    argv = ["report", "--controllers", "raibert", "--n", "4", "--horizons", "1", "--grid", "2x2"]
    argv += ["--dt", "5e-4", "--workers", "1", "--strobe-duration", "0.5", "--no-dt-check"]
    assert main([*argv, "--terrain", TERRAIN, "--out", str(out)]) == 0
    capsys.readouterr()
    for path in (out / "report.json", out / "data" / "evaluation" / "config.json",
                 out / "data" / "map" / "map.json"):  # fmt: skip
        assert read_json(path)["world"]["terrain_spec"] == TERRAIN + ",edge=0.02", path
    assert "steps:height=0.05" in (out / "report.md").read_text()


def _ceiling(out: Path, push: str) -> list[str]:
    return [
        "ceiling", "--controller", "raibert", "--pool", "12", "--n", "1", "--seed", "3",
        "--knots", "5", "--horizon", "1", "--popsize", "8", "--evals-per-start", "20",
        "--workers", "1", "--push", push, "--param", "M=12", "--json", "--out", str(out),
    ]  # fmt: skip


def test_ceiling_records_the_world(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(_ceiling(tmp_path, PUSH)) == 0
    capsys.readouterr()
    cfg = read_json(tmp_path / "ceiling.json")["config"]
    assert cfg["model"]["M"] == 12 and cfg["plant_changes"] == {"M": 12.0}
    assert cfg["world"]["pushes"] == [{"time": 0.5, "dv": 1.0}]
    # Another world in the same --out is another run: refused, not mixed in.
    assert main(_ceiling(tmp_path, "0.5:2.0")) == 2
    assert "--out" in capsys.readouterr().err


def test_segmented_rollouts_see_each_push_at_its_own_step() -> None:
    """The ceiling's one-segment-per-call rollouts equal one run in the same world."""
    s = CeilingSettings(knots=25)
    world = World(StepTerrain(0.05, 0.5, 1), (Push(1.3, 0.8), Push(2.0, -1.2), Push(2.00001, 0.3)))
    x0 = drop_states(np.array([0.2, 1.0, 0.0]), np.array([0.1, 0.5, 0.0]))
    u = np.array([[40.0, 0.1], [0.0, 0.0], [-20.0, -0.3]])
    out = rollout(x0, np.repeat(u[:, None, :], 25, axis=1), settings=s, dt=5e-4, world=world)
    ref = simulate(x0, HeldControls(u), world=world, dt=5e-4, horizon=5.0,
                   weight_index=np.arange(3))  # fmt: skip
    flat = simulate(x0, HeldControls(u), dt=5e-4, horizon=5.0, weight_index=np.arange(3))
    np.testing.assert_array_equal(out.fell, ref.fell)
    np.testing.assert_allclose(out.t_fall, ref.t_fall, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(out.final_state, ref.final_state)
    assert not np.array_equal(ref.final_state, flat.final_state)


def test_view_refuses_a_map_made_off_flat_ground(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """The page draws flat ground and replays drops without pushes: it must not pass off
    another experiment as the map's."""
    m = tmp_path / "map"
    argv = ["map", "--controller", "raibert", "--grid", "4x2", *QUICK, "--push", PUSH]
    assert main([*argv, "--out", str(m)]) == 0
    capsys.readouterr()
    _fails(capsys, ["view", str(m), "--out", str(tmp_path / "page")], "DIR", "flat ground only")
    assert not (tmp_path / "page").exists()
