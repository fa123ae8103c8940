"""``benchmarks/compare_methods.py`` at a tiny budget: every method starts from the same
pretrained weights, the curve's ROS values are the evaluations of the saved weights, the outputs
agree with each other, and the harness continues after an interruption with the same result."""

from __future__ import annotations

import importlib.util
import json
import statistics
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from hopper.analysis.ros import evaluate_controller
from hopper.controllers import NetworkController, RaibertController
from hopper.evalset import load_eval_set
from hopper.weights import load_weights

ROOT = Path(__file__).resolve().parents[1]


def _module() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "compare_methods", ROOT / "benchmarks" / "compare_methods.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["compare_methods"] = mod
    spec.loader.exec_module(mod)
    return mod


cm = _module()

# A 9-2-2 network, 4 training starts, horizons 0.25, 0.5 then 0.75 s, 400 simulations: the
# paper's recipe runs two one-line line searches and a 27-vertex simplex, CMA-ES one generation
# of 20 x 4 per stage.  Evaluations: 20 frozen starts, T = 1 s, dt = 5e-4 s.
SETS = [
    "network.n_hidden=2",
    "objective.n_starts=4",
    "pretrain.horizon=0.5",
    "pretrain.max_iter=30",
    "schedule.horizon_start=0.25",
    "schedule.horizon_stop=0.5",
    "schedule.horizon_step=0.25",
    "schedule.final_horizon=0.75",
]
N_EVAL, EVAL_DT, EVAL_T, BUDGET = 20, 5e-4, 1.0, 400
ARGS = ["--seeds", "0", "--budget", str(BUDGET), "--n-eval", str(N_EVAL)]
ARGS += ["--eval-dt", str(EVAL_DT), "--eval-horizon", str(EVAL_T), "--backend", "serial"]
ARGS += ["--workers", "1"] + [a for s in SETS for a in ("--set", s)]
METHODS = ["--methods", "paper", "cma-es"]


def _read(path: Path) -> Any:
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def done(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    assert cm.main([*METHODS, *ARGS, "--out", str(out)]) == 0
    return out


def test_every_run_starts_from_the_same_pretrained_weights(done: Path) -> None:
    res = _read(done / "results.json")
    assert [(r["method"], r["seed"]) for r in res["runs"]] == [("paper", 0), ("cma-es", 0)]
    w0, _, _ = load_weights(done / "pretrain" / "seed-0" / "pretrained.npz")
    for r in res["runs"]:
        w, _, meta = load_weights(done / r["run_dir"] / "pretrained.npz")
        assert np.array_equal(w, w0)
        assert meta["training"]["source"] == "weights file"
        assert r["curve"][0]["kind"] == "pretrained" and r["curve"][0]["simulations"] == 0
    assert len({r["curve"][0]["weights_sha256"] for r in res["runs"]}) == 1
    # Paths are named relative to --out (the runs) or the source tree (the configurations).
    assert res["options"]["config_dir"] == "configs/compare"
    paper = res["runs"][0]
    assert paper["run_dir"] == "runs/paper/seed-0"
    assert paper["resolved_config"] == "runs/paper/seed-0/config.json"
    assert paper["config_file"] == "configs/compare/paper.toml"
    assert 'pretrain.weights="pretrain/seed-0/pretrained.npz"' in paper["overrides"]
    text = (done / "results.json").read_text()
    assert str(done) not in text and str(done.resolve()) not in text and str(ROOT) not in text


def test_curves_are_evaluations_of_the_saved_weights(done: Path) -> None:
    res = _read(done / "results.json")
    states = load_eval_set().states[:N_EVAL]

    def successes(controller: Any) -> int:
        ev = evaluate_controller(controller, states, dt=EVAL_DT, horizons=(EVAL_T,), threads=1)
        return ev.successes()

    assert res["raibert"]["successes"] == successes(RaibertController())
    assert res["eval"]["set"]["used"] == N_EVAL
    for r in res["runs"]:
        d = done / r["run_dir"]
        report = _read(d / "report.json")["training"]
        log = [json.loads(s) for s in (d / "log.jsonl").read_text().splitlines()]
        batches = [x for x in log if x["event"] == "batch"]
        # Simulations: what the run reports and its log; the budget holds up to one batch.
        assert r["simulations"] == report["simulations"] == batches[-1]["simulations"]
        steps = np.diff([0] + [b["simulations"] for b in batches])
        assert r["simulations"] < BUDGET + steps.max()
        # Simulated time: upper bound from the stages' own records, lower bound below it.
        upper = sum(s["stage_simulations"] * s["horizon"] for s in r["stages"] if s["horizon"])
        assert r["simulated_seconds_max"] == pytest.approx(upper)
        assert 0 < r["simulated_seconds_min"] <= r["simulated_seconds_max"]

        curve = r["curve"]
        sims = [p["simulations"] for p in curve]
        assert sims == sorted(set(sims)) and sims[-1] == r["simulations"]
        snaps = sorted(int(p.stem.split("-")[1]) for p in (d / "snapshots").glob("*.npz"))
        assert [p["simulations"] for p in curve if p["kind"] == "snapshot"] == snaps
        assert len(snaps) >= 2
        assert [p.get("final", False) for p in curve] == [False] * (len(curve) - 1) + [True]
        for p in curve:
            assert p["n"] == N_EVAL and p["ros"] == p["successes"] / N_EVAL
            assert p["ros_ci_low"] <= p["ros"] <= p["ros_ci_high"]
        # Two points simulated again here, directly: the last snapshot and the final weights.
        for rel in (curve[-2]["file"], "learned.npz"):
            w, spec, _ = load_weights(d / rel)
            point = next(p for p in curve if p["file"] == rel) if rel != "learned.npz" else None
            expected = successes(NetworkController(w, spec=spec))
            got = point["successes"] if point is not None else r["final"]["successes"]
            assert got == expected, rel


def test_table_and_summary_agree_with_the_runs(done: Path) -> None:
    res = _read(done / "results.json")
    text = (done / "table.md").read_text()
    for r in res["runs"]:
        f = r["final"]
        row = f"| {r['method']} | {r['seed']} | {100 * f['ros']:.2f}% |"
        assert row in text
        assert f"| {r['simulations']:,} |" in text
    for s in res["summary"]:
        finals = [r["final"]["ros"] for r in res["runs"] if r["method"] == s["method"]]
        assert s["ros_median"] == statistics.median(finals)
        assert s["ros_min"] == min(finals) and s["ros_max"] == max(finals)
        assert f"| {s['method']} | {len(finals)} | {100 * s['ros_median']:.2f}% |" in text
    assert (done / "compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_value_at_is_the_last_point_at_or_before() -> None:
    curve = [
        {"simulations": 0, "ros": 0.1},
        {"simulations": 105, "ros": 0.2},
        {"simulations": 210, "ros": 0.3},
        {"simulations": 260, "ros": 0.4},
    ]
    got = [cm.value_at(curve, x)["ros"] for x in (0, 100, 105, 209, 260, 400)]
    assert got == [0.1, 0.1, 0.2, 0.2, 0.4, 0.4]
    other = [{"simulations": 0, "ros": 0.0}, {"simulations": 100, "ros": 0.5}]
    assert cm.curve_grid([{"curve": curve}, {"curve": other}]) == [0, 100, 105, 210, 260]


def test_rerun_skips_finished_work_and_plot_only_redraws(done: Path) -> None:
    before = _read(done / "results.json")
    logs = {p: p.read_bytes() for p in done.glob("runs/*/seed-0/log.jsonl")}
    evals = sorted(p.name for p in (done / "evals").glob("*.json"))
    # One evaluation lost (a kill during it): recomputed, with the same outcome.
    lost = done / "evals" / evals[-1]
    lost_summary = _read(lost)["summary"]
    lost.unlink()
    assert cm.main([*METHODS, *ARGS, "--out", str(done)]) == 0
    assert {p: p.read_bytes() for p in logs} == logs
    assert sorted(p.name for p in (done / "evals").glob("*.json")) == evals
    assert _read(lost)["summary"]["successes"] == lost_summary["successes"]
    after = _read(done / "results.json")
    for a, b in zip(before["runs"], after["runs"], strict=True):
        assert [p["weights_sha256"] for p in a["curve"]] == [
            p["weights_sha256"] for p in b["curve"]
        ]
        assert [p["successes"] for p in a["curve"]] == [p["successes"] for p in b["curve"]]

    table = (done / "table.md").read_text()
    (done / "table.md").unlink()
    (done / "compare.png").unlink()
    assert cm.main([*METHODS, *ARGS, "--out", str(done), "--plot-only"]) == 0
    assert (done / "table.md").read_text() == table
    assert (done / "compare.png").exists()


def test_an_interrupted_comparison_continues_to_the_same_result(
    done: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hopper.evaluate.backends import SerialBackend

    out = tmp_path / "again"
    original = SerialBackend.evaluate
    calls = {"n": 0}

    def interrupting(self: Any, task: Any, W: np.ndarray) -> np.ndarray:
        calls["n"] += 1
        if calls["n"] == 2:  # Ctrl-C during the second batch of CMA-ES
            raise KeyboardInterrupt
        return original(self, task, W)

    monkeypatch.setattr(SerialBackend, "evaluate", interrupting)
    args = ["--methods", "cma-es", *ARGS, "--out", str(out)]
    assert cm.main(args) == 130
    run = out / "runs" / "cma-es" / "seed-0"
    assert cm._run_state(run) == "partial" and not (out / "results.json").exists()
    monkeypatch.setattr(SerialBackend, "evaluate", original)
    assert cm.main(args) == 0

    ref = next(r for r in _read(done / "results.json")["runs"] if r["method"] == "cma-es")
    got = _read(out / "results.json")["runs"][0]
    assert [p["weights_sha256"] for p in got["curve"]] == [
        p["weights_sha256"] for p in ref["curve"]
    ]
    assert got["simulations"] == ref["simulations"]


def test_errors_name_the_option(
    done: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Another budget into a directory that holds runs of this one: refused, nothing touched.
    assert cm.main([*METHODS, *ARGS[:2], "--budget", "320", *ARGS[4:], "--out", str(done)]) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and "budget.max_simulations" in err
    assert err.count("\n") == 1
    for bad, option in (
        (["--methods", "sgd"], "--methods"),
        (["--n-eval", "0"], "--n-eval"),
        (["--budget", "0"], "--budget"),
        (["--seeds", "1", "1"], "--seeds"),
        (["--set", "cmaes.sigma0=0"], "cmaes.sigma0"),
    ):
        assert cm.main([*bad, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert option in err and err.count("\n") == 1, err
    assert cm.main(["--plot-only", "--out", str(tmp_path / "empty")]) == 2
    assert "results.json" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_the_four_configurations_share_schedule_start_and_budget() -> None:
    from hopper.config import load_config
    from hopper.train import plan_stages

    cfgs = {m: load_config(cm.CONFIG_DIR / f) for m, f in cm.METHOD_FILES.items()}
    ref = cfgs["paper"].to_dict()
    for m, cfg in cfgs.items():
        d = cfg.to_dict()
        assert cfg.schedule.method == m
        for sec in ("model", "network", "objective", "pretrain", "budget", "eval"):
            assert d[sec] == ref[sec], (m, sec)
        assert cfg.budget.max_simulations == 50_000 and cfg.objective.n_starts == 50
        assert cfg.objective.dt == 5e-4 and cfg.spec().n_params == 302
        horizons = [s.horizon for s in plan_stages(cfg)[1:]]
        assert horizons == [1.0, 2.0, 3.0, 4.0, 5.0], m
    # Population methods: an equal stage budget of B / 5, a whole number of batches.
    n = 50
    batch = {
        "cma-es": cfgs["cma-es"].optimizer_settings("cmaes").popsize * n,
        "openai-es": (2 * cfgs["openai-es"].optimizer_settings("openai_es").n_pairs + 1) * n,
        "ars": (2 * cfgs["ars"].optimizer_settings("ars").n_directions + 1) * n,
    }
    for m, b in batch.items():
        sec = getattr(cfgs[m], cm.METHOD_SECTIONS[m])
        assert sec.max_simulations == 10_000 and sec.max_simulations % b == 0, m
    assert cfgs["cma-es"].optimizer_settings("cmaes").diagonal
    assert cfgs["cma-es"].optimizer_settings("cmaes").sigma0 == 0.2
    # The paper's recipe: whole lines at T = 1..4, the simplex's initial 303 vertices and whole
    # speculative iterations of 4 at T = 5, within B.
    p = cfgs["paper"]
    line = p.optimizer_settings("line_search").n_samples * n
    assert p.line_search.max_simulations % line == 0
    first = (p.spec().n_params + 1) * n
    rest = p.simplex_strict.max_simulations - first
    assert rest > 0 and rest % (4 * n) == 0
    total = 4 * p.line_search.max_simulations + p.simplex_strict.max_simulations
    assert 50_000 - 4 * n < total <= 50_000
    assert not p.simplex_loose.enabled
