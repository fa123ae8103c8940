"""Files the commands write name other files the same way on every machine: relative to the
output directory, the shipped weights by their place in the package, no absolute path of the
machine they were made on (``hopper.io.report_path``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hopper.cli import main
from hopper.controllers import NetworkSpec
from hopper.io import report_path
from hopper.weights import save_weights, shipped_weights_path

ROOT = Path(__file__).resolve().parents[1]


def _no_machine_paths(text: str, *dirs: Path) -> None:
    for d in (ROOT, *dirs):
        assert str(d) not in text, f"{d} in {text[:2000]}"


def test_report_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    assert report_path(out / "trained.npz", out) == "trained.npz"
    assert report_path(out / "a" / "b.npz", out) == "a/b.npz"
    assert report_path(shipped_weights_path("learned")) == "hopper/data/learned.npz"
    assert (
        report_path(shipped_weights_path("paper-learned"), out) == "hopper/data/paper_learned.npz"
    )
    monkeypatch.chdir(tmp_path)
    # Relative paths are relative to where the command ran, also the output directory.
    assert report_path("out/trained.npz", "out") == "trained.npz"
    assert report_path("w/x.npz", "out") == "w/x.npz"
    assert report_path("../x.npz") == "../x.npz"
    # Absolute ones: relative to the current directory inside it, else the file's name.
    assert report_path(tmp_path / "w" / "x.npz") == "w/x.npz"
    assert report_path("/elsewhere/runs/best.npz", out) == "best.npz"


def test_map_and_simulate_name_weights_without_machine_paths(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = NetworkSpec(n_hidden=2)
    weights = save_weights(tmp_path / "w.npz", np.zeros(spec.n_params), spec)
    run = tmp_path / "elsewhere"
    run.mkdir()
    monkeypatch.chdir(run)  # the weights file lies outside the current directory
    out = tmp_path / "map"
    argv = ["map", "--controller", "learned", "--compare", str(weights), "--grid", "2x2",
            "--horizon", "0.01", "--dt", "1e-3", "--threads", "1", "--out", str(out),
            "--json"]  # fmt: skip
    assert main(argv) == 0
    config = json.loads((out / "map.json").read_text())
    assert config["controller"]["weights_file"] == "hopper/data/learned.npz"
    assert config["compare"]["weights_file"] == "w.npz"
    assert len(config["compare"]["weights_sha256"]) == 64
    _no_machine_paths((out / "map.json").read_text(), tmp_path)
    # The page finds the weights by the name the map records, next to the map directory.
    assert main(["view", str(out), "--every", "2", "--threads", "1"]) == 0
    assert (out / "view.html").is_file()
    capsys.readouterr()

    sim = tmp_path / "sim"
    argv = ["simulate", "--controller", "learned", "--body-angle", "0.3", "--hip-angle", "-0.6",
            "--horizon", "0.01", "--dt", "1e-3", "--out", str(sim), "--json"]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["weights"] == (
        "hopper/data/learned.npz"
    )
    text = (sim / "config.json").read_text()
    assert json.loads(text)["controller"]["weights_file"] == "hopper/data/learned.npz"
    _no_machine_paths(text, tmp_path)


def test_evaluate_names_its_starts_file_as_given(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "s.csv").write_text("body_angle,hip_angle\n0.0,0.0\n0.3,-0.6\n")
    monkeypatch.chdir(tmp_path)
    for given in ("s.csv", str(tmp_path / "s.csv")):
        argv = ["evaluate", "--controller", "raibert", "--starts", given, "--horizon", "0.5",
                "--dt", "1e-3", "--threads", "1", "--json", "--out", "ev"]  # fmt: skip
        assert main(argv) == 0
        capsys.readouterr()
        for name in ("config.json", "summary.json"):
            text = (tmp_path / "ev" / name).read_text()
            assert '"file": "s.csv"' in text
            _no_machine_paths(text, tmp_path)
