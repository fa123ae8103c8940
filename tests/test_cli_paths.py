"""Command-line paths with real users that no other test takes: ``evaluate --dt-check`` and
``--horizon``, ``report --no-map``, the options of ``plot``, ``train --seed``, and the exit 2
of a missing optional extra (dask, rl)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread

from hopper.cli import main
from hopper.controllers import make_controller
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.weights import load_controller, load_weights, shipped_weights_path

ROOT = Path(__file__).resolve().parents[1]
SMOKE = str(ROOT / "configs" / "smoke.toml")
PPO_SMOKE = str(ROOT / "configs" / "ppo_smoke.toml")


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict[str, Any]:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)  # type: ignore[no-any-return]


def _one_error_line(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, err
    return err


# --------------------------------------------------------------------------- evaluate


def test_evaluate_dt_check_reports_the_flips(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The paper's network at a coarse step: many of its outcomes change at dt/2.
    dt, T, n, seed = 2e-3, 5.0, 30, 2
    plain = ["evaluate", "--controller", "paper-learned", "--n", str(n), "--seed", str(seed),
             "--dt", str(dt), "--horizon", str(T), "--workers", "1"]  # fmt: skip
    argv = [*plain, "--dt-check"]
    _, _, states = sample_starts(n, np.random.default_rng(seed))
    net = load_controller(shipped_weights_path("paper-learned"))
    coarse = simulate(states, net, dt=dt, horizon=T)
    fine = simulate(states, net, dt=dt / 2, horizon=T)
    flips = int(np.count_nonzero(coarse.fell != fine.fell))
    assert flips >= 5  # the case this test is about

    d = _json(capsys, [*argv, "--json", "--out", str(tmp_path / "ev")])
    assert d["successes"] == int(np.count_nonzero(~coarse.fell))
    assert d["dt_flips"] == flips and d["dt_flip_fraction"] == pytest.approx(flips / n)
    assert d["dt_check"] == {"dt_half": dt / 2, "flips": [flips], "flip_fraction": [flips / n]}
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["dt_flips"] == flips and summary["dt_check"] == d["dt_check"]
    # The text output says it too.
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert (
        f"outcome flips at dt/2 = {dt / 2:g} s: T={T:g}s {flips} ({100 * flips / n:.2f}%)" in text
    )
    # Without --dt-check nothing is claimed.
    d = _json(capsys, [*plain, "--json"])
    assert "dt_flips" not in d and d["dt_check"] is None


def test_evaluate_horizon_is_the_headline(capsys: pytest.CaptureFixture[str]) -> None:
    n, seed, dt = 30, 2, 1e-3
    _, _, states = sample_starts(n, np.random.default_rng(seed))
    raibert = make_controller("raibert")
    argv = ["evaluate", "--controller", "raibert", "--n", str(n), "--seed", str(seed),
            "--dt", str(dt), "--workers", "1", "--json"]  # fmt: skip
    for T in (0.5, 1.5):
        ref = simulate(states, raibert, dt=dt, horizon=T)
        d = _json(capsys, [*argv, "--horizon", str(T)])
        assert d["horizon"] == T and d["horizons"] == [T]
        assert d["successes"] == int(np.count_nonzero(~ref.fell))
        assert d["rmst"] == pytest.approx(float(np.mean(ref.reward_plain)))
    # Further horizons come after the headline, which stays first.
    d = _json(capsys, [*argv, "--horizon", "1.5", "--horizons", "0.5,3"])
    assert d["horizon"] == 1.5 and d["horizons"] == [1.5, 0.5, 3.0]
    by = {b["horizon"]: b["successes"] for b in d["by_horizon"]}
    assert by[1.5] == d["successes"]
    for T in (0.5, 3.0):
        assert by[T] == int(np.count_nonzero(~simulate(states, raibert, dt=dt, horizon=T).fell))


# --------------------------------------------------------------------------- report, plot


def test_report_without_the_map(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    argv = ["report", "--controllers", "raibert,none", "--n", "20", "--seed", "3",
            "--dt", "1e-3", "--horizons", "1", "--workers", "1", "--no-dt-check",
            "--strobe-duration", "0.5", "--no-map", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    md = (out / "report.md").read_text()
    assert "## Measurements" in md and "## Survival" in md
    assert "## Map (Figure 3)" not in md and "map.png" not in md
    assert not (out / "map.png").exists() and not (out / "data" / "map").exists()
    assert (out / "survival.png").exists() and (out / "data" / "evaluation").is_dir()


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small map directory and an evaluation directory, to redraw."""
    root = tmp_path_factory.mktemp("saved")
    common = ["--dt", "1e-3", "--horizon", "1", "--workers", "1"]
    assert main(["map", "--controller", "raibert", "--grid", "8x4", *common,
                 "--out", str(root / "map"), "--json"]) == 0  # fmt: skip
    assert main(["evaluate", "--controller", "raibert", "--compare", "none", "--n", "20",
                 *common, "--horizons", "2", "--json", "--out", str(root / "ev")]) == 0  # fmt: skip
    return root / "map", root / "ev"


def test_plot_map_dpi(
    saved: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    map_dir, _ = saved
    shapes = {}
    for dpi in (50, 100):
        out = tmp_path / f"dpi{dpi}"
        assert main(["plot", "map", str(map_dir), "--out", str(out), "--dpi", str(dpi)]) == 0
        assert str(out / "map.png") in capsys.readouterr().out
        shapes[dpi] = (imread(out / "map.png").shape, imread(out / "map_tf.png").shape)
    for k in range(2):
        (h50, w50, _), (h100, w100, _) = shapes[50][k], shapes[100][k]
        assert abs(2 * h50 - h100) <= 2 and abs(2 * w50 - w100) <= 2
    # The map's .npz file names the map as well as its directory; the default is DIR itself.
    assert main(["plot", "map", str(map_dir / "map.npz"), "--dpi", "50"]) == 0
    assert imread(map_dir / "map.png").shape == shapes[50][0]


def test_plot_survival_log_and_formats(
    saved: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hopper.viz.survival as survival

    _, ev = saved
    figures: list[Any] = []
    original = survival.plot_survival

    def recording(*args: Any, **kwargs: Any) -> Any:
        figures.append(original(*args, **kwargs))
        return figures[-1]

    monkeypatch.setattr(survival, "plot_survival", recording)
    assert main(["plot", "survival", str(ev), "--out", str(tmp_path / "lin.png")]) == 0
    assert main(["plot", "survival", str(ev), "--log", "--out", str(tmp_path / "log.png")]) == 0
    assert [f.axes[0].get_yscale() for f in figures] == ["linear", "log"]
    assert (tmp_path / "lin.png").read_bytes() != (tmp_path / "log.png").read_bytes()
    # Both curves (raibert and none) are drawn, over the horizons evaluated.
    labels = [line.get_label() for line in figures[0].axes[0].get_lines()]
    assert any("raibert" in s for s in labels) and any("none" in s for s in labels)
    for suffix, magic in ((".svg", b"<?xml"), (".pdf", b"%PDF")):
        path = tmp_path / f"s{suffix}"
        assert main(["plot", "survival", str(ev / "results.npz"), "--out", str(path)]) == 0
        assert path.read_bytes().startswith(magic)


# --------------------------------------------------------------------------- train --seed

# Pretraining and one line of the 9-2-2 network on 2 starts at T = 0.25 s, a 2-start report.
TINY = [
    "network.n_hidden=2", "objective.n_starts=2", "pretrain.horizon=0.5",
    "pretrain.max_iter=10", "schedule.horizon_start=0.25", "schedule.horizon_stop=0.25",
    "schedule.final_horizon=0.25", "line_search.n_directions=1", "simplex_loose.enabled=false",
    "simplex_strict.enabled=false", "eval.n=2", "eval.horizon=0.5", "eval.dt=5e-4",
]  # fmt: skip


def _train(out: Path, seed: int) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    sets = [a for s in TINY for a in ("--set", s)]
    argv = ["train", "--config", SMOKE, *sets, "--backend", "serial", "--progress", "never",
            "--seed", str(seed), "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    w, _, _ = load_weights(out / "learned.npz")
    starts = np.load(out / "starts.npz")["states"]
    return w, starts, json.loads((out / "report.json").read_text())


def test_train_seed(tmp_path: Path) -> None:
    w1, s1, r1 = _train(tmp_path / "a", 1)
    w1b, s1b, r1b = _train(tmp_path / "b", 1)
    w2, s2, _ = _train(tmp_path / "c", 2)
    # The same seed: the same bits.
    assert w1.tobytes() == w1b.tobytes() and s1.tobytes() == s1b.tobytes()
    assert r1["results"] == r1b["results"]
    assert r1["training"]["best"] == r1b["training"]["best"]
    # Another seed: other starts, another network.
    assert not np.array_equal(s1, s2) and not np.array_equal(w1, w2)
    for name, seed in (("a", 1), ("c", 2)):
        config = json.loads((tmp_path / name / "config.json").read_text())
        assert config["config"]["run"]["seed"] == seed and config["seeds"]["run.seed"] == seed


# --------------------------------------------------------------------------- missing extras


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--controller", "raibert", "--n", "2", "--horizon", "0.5", "--backend",
         "dask"],
        ["map", "--controller", "raibert", "--grid", "2x2", "--horizon", "0.5", "--backend",
         "dask"],
        ["train", "--config", SMOKE, "--backend", "dask"],
    ],
    ids=["evaluate", "map", "train"],
)  # fmt: skip
def test_missing_dask_extra_exits_2_before_any_work(
    argv: list[str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # what a missing package does
    out = tmp_path / "out"
    _one_error_line(
        capsys, [*argv, "--out", str(out)], "--backend dask", 'pip install "hopper[dask]"'
    )
    assert not out.exists()
    # The same through the configuration key.
    if argv[0] == "train":
        _one_error_line(
            capsys,
            ["train", "--config", SMOKE, "--set", 'run.backend="dask"', "--out", str(out)],
            "config key run.backend",
            "hopper[dask]",
        )
        assert not out.exists()


def test_missing_rl_extra_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    out = tmp_path / "ppo"
    argv = ["train", "--config", PPO_SMOKE, "--out", str(out)]
    _one_error_line(capsys, argv, "--config", "hopper[rl]")
    assert not out.exists()
