"""``hopper report``: the page, its tables against the saved data, and its pictures."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from hopper.analysis.stats import wilson_interval
from hopper.cli import main
from hopper.controllers import NetworkSpec
from hopper.weights import save_weights

DT = "5e-4"


def _check_picture(path: Path) -> None:
    assert path.exists() and path.stat().st_size > 10_000
    rgb = imread(path)[..., :3]
    assert rgb.shape[0] > 200 and rgb.shape[1] > 300
    assert rgb.std() > 0.05  # not blank


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report")
    argv = ["report", "--controllers", "raibert,none", "--n", "120", "--seed", "9",
            "--grid", "12x6", "--dt", DT, "--horizons", "5,10", "--threads", "1",
            "--html", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    return out


def test_report_page_and_pictures(report: Path) -> None:
    md = (report / "report.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert {"map.png", "map_tf.png", "survival.png", "strobe_raibert.png"} <= set(images)
    for name in images:
        _check_picture(report / name)
    headings = ("Measurements", "Paired comparisons", "Map (Figure 3)",
                "A hard recovery (Figure 2)", "Survival", "Configuration")  # fmt: skip
    for heading in headings:
        assert f"## {heading}" in md
    html = (report / "report.html").read_text()
    n_tables = sum(line.startswith("|---") for line in md.splitlines())
    assert html.count("<table>") == n_tables >= 6 and "map.png" in html


def test_report_table_matches_the_saved_data(report: Path) -> None:
    md = (report / "report.md").read_text()
    z = np.load(report / "data" / "evaluation" / "results.npz", allow_pickle=False)
    for label, suffix in (("raibert", ""), ("none", "_b")):
        success = z["success" + suffix]
        k, n = int(success[0].sum()), success.shape[1]
        lo, hi = wilson_interval(k, n)
        row = next(line for line in md.splitlines() if line.startswith(f"| {label} | "))
        assert f"{100 * k / n:.2f}% [{100 * lo:.2f}%, {100 * hi:.2f}%] ({k}/{n})" in row
        rmst = float(np.mean(np.minimum(z["t_fall" + suffix], 5.0)))
        assert f"| {rmst:.3f} |" in row
        flips = int(np.count_nonzero(success[0] != z["success_half" + suffix][0]))
        assert row.rstrip().endswith(f"{flips} ({100 * flips / n:.2f}%) |")
    # Paired: the zero controller never balances, so "only B" is 0 and "only A" is raibert's k.
    k_a = int(z["success"][0].sum())
    assert f"| raibert vs none | 5 | 0 | {k_a} | 0 |" in md


def test_report_strobe_is_the_hardest_recovery(report: Path) -> None:
    z = np.load(report / "data" / "evaluation" / "results.npz", allow_pickle=False)
    ok = np.flatnonzero(z["success"][0])
    i = int(ok[np.argmax(np.abs(z["body_angle"][ok]))])
    md = (report / "report.md").read_text()
    assert f"start {i} of the set: φ = {z['body_angle'][i]:.3f} rad" in md
    summary = json.loads((report / "report.json").read_text())
    assert [c["label"] for c in summary["controllers"]] == ["raibert", "none"]
    assert summary["starts"]["seed"] == 9


def test_report_with_a_network_puts_raibert_in_black(tmp_path: Path) -> None:
    spec = NetworkSpec()
    w = np.random.default_rng(1).normal(0.0, 0.3, spec.n_params)
    weights = save_weights(tmp_path / "net.npz", w, spec)
    out = tmp_path / "rep"
    argv = ["report", "--controllers", f"raibert,network:{weights}", "--n", "30",
            "--grid", "8x4", "--dt", DT, "--horizons", "5", "--threads", "1",
            "--no-dt-check", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    config = json.loads((out / "data" / "map" / "map.json").read_text())
    # The paper's convention: learned controller gray (A), Raibert black (B).
    assert config["controller"]["name"] == "network" and config["compare"]["name"] == "raibert"
    md = (out / "report.md").read_text()
    assert "network:net" in md and "not checked" in md
    assert "median and range over several independent training runs" in md


@pytest.mark.parametrize(
    ("controllers", "message"),
    [("raibert,raibert", "only once"), ("raibert,bogus", "--controllers bogus"), (",", "at least")],
)
def test_report_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], controllers: str, message: str
) -> None:
    argv = ["report", "--controllers", controllers, "--n", "5", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
