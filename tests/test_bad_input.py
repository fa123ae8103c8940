"""Bad input never ends in a traceback: one line naming the option, exit status 2, before any
simulation runs and before anything is written (issue 16).

Each case is what a user could type: unreasonable horizons, steps, start counts and grids; output
paths that cannot be created or written; input files that are empty, truncated, of the wrong
shape or dtype; a damaged checkpoint; a directory another command wrote; two runs at once.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from hopper.cli import build_parser, main
from hopper.commands.common import MAX_HORIZON, MAX_STARTS, MAX_STEPS, output_lock
from hopper.config import load_config
from hopper.io import write_json

ROOT = Path(__file__).resolve().parents[1]
SMOKE = str(ROOT / "configs" / "smoke.toml")
DROP = ["--controller", "raibert", "--body-angle", "0.3", "--hip-angle", "-0.6"]
#: A path that can never be created, even by root (Linux's /proc).
UNWRITABLE = "/proc/hopper-test/out"

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc")


@pytest.fixture(autouse=True)
def _no_simulation_here(no_simulation: None) -> None:
    """Any simulation in this file is a failure: every check must come first (conftest)."""


def _fails(capsys: pytest.CaptureFixture[str], argv: list[str], option: str, text: str) -> str:
    """``argv`` exits 2 with exactly one stderr line naming ``option`` and containing ``text``."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"hopper {argv[0]}: error: {option} "), lines[0]
    assert text in lines[0], lines[0]
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------- limits


@pytest.mark.parametrize(
    ("argv", "option", "text"),
    [
        # 1e9 s recorded every millisecond would need 87 TiB.
        (["simulate", *DROP, "--horizon", "1e9"], "--horizon", f"at most {MAX_HORIZON:g} s"),
        (["simulate", *DROP, "--dt", "1e-9"], "--dt", f"at most {MAX_STEPS:.0e} steps"),
        (["simulate", *DROP, "--dt", "1e-300", "--horizon", "1e-290"], "--dt", "steps"),
        (["strobe", *DROP, "--horizon", "5000", "--out", "s.png"], "--horizon", "at most"),
        (["evaluate", "--controller", "raibert", "--n", "100000000000"], "--n", f"{MAX_STARTS:,}"),
        (["evaluate", "--controller", "raibert", "--n", "0"], "--n", "from 1 to"),
        (["evaluate", "--controller", "raibert", "--n", "4", "--horizon", "1e9"], "--horizon", ""),
        (["evaluate", "--controller", "raibert", "--n", "4", "--horizons", "5,1e5"], "--horizons",
         ""),
        (["evaluate", "--controller", "raibert", "--n", "4", "--dt", "1e-10"], "--dt", "steps"),
        (["map", "--controller", "raibert", "--grid", "100000x100000"], "--grid", "10,000,000,000"),
        (["map", "--controller", "raibert", "--grid", "4x4", "--horizon", "1e6"], "--horizon", ""),
        (["report", "--controllers", "raibert", "--n", "4", "--grid", "10000x10000", "--out", "r"],
         "--grid", "cells"),
        (["report", "--controllers", "raibert", "--n", "4", "--horizons", "5,1e6", "--out", "r"],
         "--horizons", "at most"),
        (["report", "--controllers", "raibert", "--n", "4", "--strobe-duration", "1e7",
          "--out", "r"], "--strobe-duration", "at most"),
    ],
)  # fmt: skip
def test_unreasonable_work_is_refused_with_its_limit(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
    option: str,
    text: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    _fails(capsys, argv, option, text)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- --workers


WORKER_COMMANDS = {
    "evaluate": ["evaluate", "--controller", "raibert", "--n", "4"],
    "map": ["map", "--controller", "raibert", "--grid", "4x4"],
    "report": ["report", "--controllers", "raibert", "--n", "4", "--out", "r"],
    "ceiling": ["ceiling", "--controller", "raibert", "--pool", "10", "--n", "1", "--out", "r"],
    "robustness": ["robustness", "--controller", "raibert", "--n", "4", "--out", "r"],
    "view": ["view", "d"],
}


@pytest.mark.parametrize("spelling", ["--workers", "--threads"])
@pytest.mark.parametrize("command", sorted(WORKER_COMMANDS))
def test_workers_under_either_spelling(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    command: str,
    spelling: str,
) -> None:
    """``--workers N`` is the one name for the cores the simulator uses; ``--threads N``, the
    older spelling, still works; an error names the spelling typed."""
    argv = WORKER_COMMANDS[command]
    args = build_parser().parse_args([*argv, spelling, "3"])
    assert args.workers == 3 and not hasattr(args, "threads")
    assert build_parser().parse_args(argv).workers == 0
    monkeypatch.chdir(tmp_path)
    if command == "view":
        (tmp_path / "d").mkdir()
    _fails(capsys, [*argv, spelling, "-1"], spelling, "must be 0 (all cores) or a positive count")
    assert [p.name for p in tmp_path.iterdir()] == (["d"] if command == "view" else [])


# --------------------------------------------------------------------------- output paths


@linux_only
@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["simulate", *DROP, "--out", UNWRITABLE], "--out"),
        (["simulate", *DROP, "--strobe", UNWRITABLE + ".png"], "--strobe"),
        (["simulate", *DROP, "--animate", UNWRITABLE + ".gif"], "--animate"),
        (["strobe", *DROP, "--out", UNWRITABLE + ".png"], "--out"),
        (["evaluate", "--controller", "raibert", "--n", "4", "--out", UNWRITABLE], "--out"),
        (["map", "--controller", "raibert", "--grid", "4x4", "--out", UNWRITABLE], "--out"),
        (["report", "--controllers", "raibert", "--n", "4", "--out", UNWRITABLE], "--out"),
        (["train", "--config", SMOKE, "--out", UNWRITABLE], "--out"),
        (["reproduce", "--budget", "smoke", "--method", "paper", "--out", UNWRITABLE], "--out"),
        (["ceiling", "--controller", "raibert", "--pool", "10", "--n", "1", "--out", UNWRITABLE],
         "--out"),
    ],
)  # fmt: skip
def test_output_path_that_cannot_be_created(
    capsys: pytest.CaptureFixture[str], argv: list[str], option: str
) -> None:
    _fails(capsys, argv, option, "cannot write in /proc")


@pytest.mark.parametrize(
    "command",
    [
        ["simulate", *DROP, "--out"],
        ["evaluate", "--controller", "raibert", "--n", "4", "--out"],
        ["map", "--controller", "raibert", "--grid", "4x4", "--out"],
        ["report", "--controllers", "raibert", "--n", "4", "--out"],
        ["train", "--config", SMOKE, "--out"],
        ["reproduce", "--budget", "smoke", "--method", "paper", "--out"],
        ["ceiling", "--controller", "raibert", "--pool", "10", "--n", "1", "--out"],
    ],
)
def test_output_directory_under_a_file_or_a_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, command: list[str]
) -> None:
    f = tmp_path / "file"
    f.write_text("keep\n")
    _fails(capsys, [*command, str(f / "sub")], "--out", "is a file, not a directory")
    _fails(capsys, [*command, str(f)], "--out", "must be a directory")
    assert f.read_text() == "keep\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_picture_paths_of_plot(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    _fails(capsys, ["plot", "map", str(tmp_path), "--dpi", "100000"], "--dpi", "[10, 1200]")
    ev = tmp_path / "ev"
    ev.mkdir()
    np.savez(
        ev / "results.npz",
        survival_times=np.linspace(0, 1, 11),
        survival=np.ones(5),  # the wrong length
        horizons=np.array([1.0]),
        config=np.array(json.dumps({"controllers": [{"label": "raibert"}]})),
    )
    _fails(capsys, ["plot", "survival", str(ev)], "DIR", "expected equal 1-D float arrays")
    z = dict(np.load(ev / "results.npz"))
    np.savez(ev / "results.npz", **{**z, "survival": np.ones(11)})
    _fails(capsys, ["plot", "survival", str(ev), "--out", str(tmp_path / "s.txt")], "--out", ".png")
    if sys.platform.startswith("linux"):
        _fails(
            capsys, ["plot", "survival", str(ev), "--out", UNWRITABLE + ".png"], "--out", "/proc"
        )
    grid = {"body_angle": np.zeros(2), "hip_angle": np.zeros(2), "success": np.zeros((2, 2))}
    np.savez(tmp_path / "m.npz", **grid, t_fall=np.full((2, 2), "x"), cause=np.zeros((2, 2)))
    _fails(capsys, ["plot", "map", str(tmp_path / "m.npz")], "DIR", "expected numbers")


# --------------------------------------------------------------------------- input files


def _damaged_files(tmp_path: Path) -> dict[str, Path]:
    from hopper.weights import shipped_weights_path

    good = shipped_weights_path("paper-learned").read_bytes()
    files = {
        "text": b"this is not an archive\n",
        "empty": b"",
        "truncated": good[: len(good) // 3],
        "pickle": __import__("pickle").dumps({"weights": np.zeros(302)}),
    }
    out = {}
    for name, data in files.items():
        path = tmp_path / f"{name}.npz"
        path.write_bytes(data)
        out[name] = path
    out["directory"] = tmp_path
    return out


@pytest.mark.parametrize("kind", ["text", "empty", "truncated", "pickle", "directory"])
def test_weights_that_are_not_a_weights_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, kind: str
) -> None:
    path = _damaged_files(tmp_path)[kind]
    line = _fails(
        capsys,
        ["simulate", "--controller", "network", "--weights", str(path), *DROP[2:]],
        "--weights",
        "a weights file is a .npz archive",
    )
    assert "allow_pickle" not in line
    # The same file given where a controller is named by its file.
    _fails(
        capsys,
        ["evaluate", "--controller", "raibert", "--compare", f"network:{path}", "--n", "4"],
        "--compare",
        "a weights file is a .npz archive",
    )


def test_weights_with_nan_or_the_wrong_shape(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from hopper.controllers import NetworkSpec
    from hopper.weights import save_weights

    spec = NetworkSpec()
    path = save_weights(tmp_path / "w.npz", np.zeros(spec.n_params), spec)
    z = dict(np.load(path))
    z["weights"] = np.full(spec.n_params, np.nan)
    np.savez(tmp_path / "nan.npz", **z)
    z["weights"] = np.zeros(7)
    np.savez(tmp_path / "short.npz", **z)
    z["weights"] = np.array(["a"] * spec.n_params)
    np.savez(tmp_path / "text.npz", **z)
    argv = ["simulate", "--controller", "network", *DROP[2:], "--weights"]
    _fails(capsys, [*argv, str(tmp_path / "nan.npz")], "--weights", "non-finite")
    _fails(capsys, [*argv, str(tmp_path / "short.npz")], "--weights", "has shape (7,)")
    _fails(capsys, [*argv, str(tmp_path / "text.npz")], "--weights", "a weights file is")


@pytest.mark.parametrize(
    ("arrays", "text"),
    [
        ({"body_angle": np.array([0.1, np.nan]), "hip_angle": np.zeros(2)}, "non-finite"),
        ({"body_angle": np.zeros((2, 2)), "hip_angle": np.zeros((2, 2))}, "1-D"),
        ({"body_angle": np.zeros(3), "hip_angle": np.zeros(2)}, "3 values"),
        ({"body_angle": np.array(["a", "b"]), "hip_angle": np.zeros(2)}, "expected numbers"),
        ({"body_angle": np.zeros(0), "hip_angle": np.zeros(0)}, "no starts"),
    ],
)
def test_start_files_with_bad_content(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, arrays: dict[str, np.ndarray], text: str
) -> None:
    np.savez(tmp_path / "s.npz", **arrays)
    argv = ["evaluate", "--controller", "raibert", "--starts", str(tmp_path / "s.npz")]
    _fails(capsys, argv, "--starts", text)


@pytest.mark.parametrize("kind", ["text", "empty", "truncated"])
def test_damaged_start_files(capsys: pytest.CaptureFixture[str], tmp_path: Path, kind: str) -> None:
    path = _damaged_files(tmp_path)[kind]
    argv = ["evaluate", "--controller", "raibert", "--starts", str(path)]
    line = _fails(capsys, argv, "--starts", "not a readable .npz file")
    assert "allow_pickle" not in line


# --------------------------------------------------------------------------- run directories


def _fake_run(tmp_path: Path) -> Path:
    """A run directory with a valid saved configuration and a checkpoint pointer."""
    run = tmp_path / "run"
    (run / "checkpoint" / "ckpt-000000").mkdir(parents=True)
    write_json(run / "config.json", {"config": load_config(SMOKE).to_dict()})
    write_json(run / "checkpoint" / "latest.json", {"number": 0, "dir": "ckpt-000000"})
    return run


@pytest.mark.parametrize("damage", ["pointer", "missing_state", "state", "arrays"])
def test_resume_from_a_damaged_checkpoint(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, damage: str
) -> None:
    from hopper.train import CHECKPOINT_FORMAT

    run = _fake_run(tmp_path)
    d = run / "checkpoint" / "ckpt-000000"
    state = {"format": CHECKPOINT_FORMAT, "counters": {}, "has_optimizer": False}
    if damage != "missing_state":
        write_json(d / "state.json", state)
    if damage == "pointer":
        (run / "checkpoint" / "latest.json").write_text('{"numb')
    elif damage == "state":
        (d / "state.json").write_text('{"format": "hop')
    elif damage == "arrays":
        # A state that passes, then the arrays cut short.
        (d / "arrays.npz").write_bytes(b"PK\x03\x04 cut")
    _fails(capsys, ["train", "--out", str(run), "--resume"], "--resume", "damaged or incomplete")


def test_resume_of_a_directory_from_another_command(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    ev = tmp_path / "ev"
    ev.mkdir()
    write_json(ev / "summary.json", {"n": 1})
    write_json(ev / "config.json", {"command": "evaluate"})
    _fails(capsys, ["train", "--out", str(ev), "--resume"], "--resume", "no checkpoint")
    mkdirs = ev / "checkpoint"
    mkdirs.mkdir()
    write_json(mkdirs / "latest.json", {"number": 0, "dir": "x"})
    _fails(capsys, ["train", "--out", str(ev), "--resume"], "--out", "output of hopper evaluate")
    (ev / "summary.json").unlink()
    _fails(capsys, ["train", "--out", str(ev), "--resume"], "--resume", "saved configuration")


@pytest.mark.parametrize(
    ("owner_files", "argv", "owner"),
    [
        (["summary.json", "config.json"], ["train", "--config", SMOKE], "evaluate"),
        (["log.jsonl", "config.json"], ["evaluate", "--controller", "raibert", "--n", "4"],
         "train"),
        (["log.jsonl", "config.json"], ["simulate", *DROP], "train"),
        (["trajectory.npz", "config.json"], ["evaluate", "--controller", "raibert", "--n", "4"],
         "simulate"),
        (["log.jsonl", "report.md"], ["reproduce", "--budget", "smoke", "--method", "paper"],
         "train"),
        (["steps/train.json", "report.md"], ["train", "--config", SMOKE], "reproduce"),
        (["data/evaluation/config.json", "report.md"], ["train", "--config", SMOKE], "report"),
    ],
)  # fmt: skip
def test_a_directory_another_command_wrote_is_not_overwritten(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    owner_files: list[str],
    argv: list[str],
    owner: str,
) -> None:
    out = tmp_path / "out"
    for name in owner_files:
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text("theirs\n")
    _fails(capsys, [*argv, "--out", str(out)], "--out", f"holds the output of hopper {owner}")
    for name in owner_files:
        assert (out / name).read_text() == "theirs\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--config", SMOKE],
        ["reproduce", "--budget", "smoke", "--method", "paper"],
        ["ceiling", "--controller", "raibert", "--pool", "10", "--n", "1"],
    ],
)
def test_two_runs_into_the_same_directory(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: list[str]
) -> None:
    out = tmp_path / "out"
    with output_lock("--out", out):  # the first run, still going
        _fails(capsys, [*argv, "--out", str(out)], "--out", "another hopper run is writing")
    assert list(out.iterdir()) == []
    # The lock is released with the first run: the directory is usable again.
    with output_lock("--out", out):
        pass
