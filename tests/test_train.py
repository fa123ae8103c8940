"""``hopper train``: the smoke recipe end to end, exact resume after a kill or Ctrl-C, budgets,
configuration errors rejected before any simulation."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hopper.cli import main
from hopper.config import TrainConfig, load_config
from hopper.train import plan_stages
from hopper.weights import load_weights

ROOT = Path(__file__).resolve().parents[1]
SMOKE = str(ROOT / "configs" / "smoke.toml")
PAPER = str(ROOT / "configs" / "paper.toml")

# A smaller network (9-2-2, 26 parameters), shorter horizons and a short report keep the
# resume tests cheap; every stage of the recipe still runs.
TINY = [
    "--set", "network.n_hidden=2",
    "--set", "schedule.horizon_start=0.25",
    "--set", "schedule.horizon_stop=0.5",
    "--set", "schedule.final_horizon=0.5",
    "--set", "pretrain.horizon=0.5",
    "--set", "pretrain.max_iter=30",
    "--set", "eval.n=5",
    "--set", "eval.horizon=1.0",
    "--set", "simplex_loose.max_iterations=10",
    "--set", "simplex_strict.max_iterations=40",
]  # fmt: skip
# Keys whose values are wall-clock readings: the only ones allowed to differ after a resume.
CLOCK_KEYS = {"wall_seconds", "stage_seconds", "seconds"}


def _records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _without_clock(rec: Any) -> Any:
    if isinstance(rec, dict):
        return {k: _without_clock(v) for k, v in rec.items() if k not in CLOCK_KEYS}
    if isinstance(rec, list):
        return [_without_clock(v) for v in rec]
    return rec


def assert_same_run(a: Path, b: Path) -> None:
    """Two run directories hold the same training: weights to the bit, the log line for line
    and the report's results, all but the clock."""
    for name in ("best.npz", "learned.npz", "pretrained.npz"):
        wa, _, _ = load_weights(a / name)
        wb, _, _ = load_weights(b / name)
        assert np.array_equal(wa, wb), name
    ra = [_without_clock(r) for r in _records(a / "log.jsonl")]
    rb = [_without_clock(r) for r in _records(b / "log.jsonl")]
    assert ra == rb
    ja = json.loads((a / "report.json").read_text())
    jb = json.loads((b / "report.json").read_text())
    assert ja["results"] == jb["results"]


def _latest(out: Path) -> dict | None:
    try:
        ptr = json.loads((out / "checkpoint" / "latest.json").read_text())
        return {
            "number": ptr["number"],
            **json.loads((out / "checkpoint" / ptr["dir"] / "state.json").read_text()),
        }
    except (OSError, ValueError, KeyError):
        return None


def _hopper(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "hopper", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def _wait_for(out: Path, proc: subprocess.Popen[str], ok, timeout: float = 60.0) -> dict:  # type: ignore[no-untyped-def]
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        st = _latest(out)
        if st is not None and ok(st):
            return st
        if proc.poll() is not None:
            raise AssertionError(
                f"the run ended before the checkpoint appeared: {proc.communicate()}"
            )
        time.sleep(0.002)
    proc.kill()
    raise AssertionError("no suitable checkpoint appeared in time")


def test_smoke_configuration_trains_end_to_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "smoke"
    assert main(["train", "--config", SMOKE, "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().endswith("report.md")
    files = ("config.json", "starts.npz", "log.jsonl", "best.npz", "pretrained.npz")
    files += ("learned.npz", "learning_curve.png", "report.md", "report.json", "eval.npz")
    for name in files:
        assert (out / name).exists(), name
    cfg = TrainConfig.from_dict(json.loads((out / "config.json").read_text())["config"])
    assert cfg == load_config(SMOKE)
    report = json.loads((out / "report.json").read_text())
    assert set(report["results"]) == {"raibert", "pretrained", "learned"}
    # Files are named relative to the run directory.
    assert report["learning_curve"] == "learning_curve.png"
    assert str(tmp_path) not in (out / "report.json").read_text()
    # The reported ROS is what the controllers do on the first n frozen starts, re-simulated
    # here independently of the run.
    from hopper.controllers import make_controller
    from hopper.evalset import load_eval_set
    from hopper.integrate import simulate
    from hopper.weights import load_controller

    n_eval = cfg.eval.n
    states = load_eval_set().states[:n_eval]
    controllers = {
        "raibert": make_controller("raibert"),
        "pretrained": load_controller(out / "pretrained.npz"),
        "learned": load_controller(out / "learned.npz"),
    }
    for label, controller in controllers.items():
        sim = simulate(states, controller, dt=cfg.eval.dt, horizon=cfg.eval.horizon)
        r = report["results"][label]
        assert r["n"] == n_eval
        assert r["successes"] == int(np.count_nonzero(~sim.fell)), label
        assert r["ros"] == pytest.approx(r["successes"] / n_eval)
    # The log: every batch line carries the required fields; counters only grow; the reward is
    # within its bounds 0 <= R <= |X0| T; simulations = candidates x starts.
    batches = [r for r in _records(out / "log.jsonl") if r["event"] == "batch"]
    assert batches
    prev = 0
    for r in batches:
        for key in (
            "stage",
            "horizon",
            "candidates",
            "simulations",
            "best_reward",
            "mean_reward",
            "wall_seconds",
        ):
            assert key in r
        assert r["simulations"] == r["candidates"] * cfg.objective.n_starts
        assert r["simulations"] > prev
        prev = r["simulations"]
        assert 0.0 <= r["mean_reward"] <= r["best_reward"] + 1e-12 <= r["max_reward"] + 1e-9
    kinds = [s["stage"] for s in report["training"]["stages"]]
    assert kinds == [s.kind for s in plan_stages(cfg)]
    assert kinds == [
        "pretrain",
        "line_search",
        "simplex_loose",
        "line_search",
        "simplex_loose",
        "simplex_strict",
    ]
    # The learned weights are a loadable network of the configured shape, evaluated in the report.
    w, spec, meta = load_weights(out / "learned.npz")
    assert spec == cfg.spec() and w.shape == (302,)
    assert meta["training"]["best"]["kind"] == "simplex_strict"
    # The pretrained network's imitation error went down (paper §5.1).
    pre = report["training"]["pretrain"]
    assert pre["mse_after"] < pre["mse_before"]


def test_resume_after_kill_and_ctrl_c_equals_uninterrupted(tmp_path: Path) -> None:
    base = ["train", "--config", SMOKE, *TINY]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*base, "--backend", "serial", "--out", str(a)]) == 0

    # 1. Killed (SIGKILL) right after its first mid-stage checkpoint.
    p = _hopper(
        *base, "--backend", "serial", "--set", "run.checkpoint_seconds=0.001", "--out", str(b)
    )
    _wait_for(b, p, lambda st: st["has_optimizer"] and st["counters"]["stage_batches"] >= 1)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    killed_at = _latest(b)
    assert killed_at is not None and not (b / "report.json").exists()
    assert not killed_at["counters"]["finished"]

    # 2. Resumed on the process pool, then interrupted with Ctrl-C (SIGINT) mid-run.
    p = _hopper(*base, "--resume", "--backend", "process", "--workers", "1",
                "--set", "run.checkpoint_seconds=0.001", "--out", str(b))  # fmt: skip
    _wait_for(b, p, lambda st: st["number"] > killed_at["number"] + 2 and st["has_optimizer"])
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "checkpoint saved" in err and "--resume" in err
    assert _latest(b)["why"] == "interrupt"  # type: ignore[index]
    assert not (b / "report.json").exists()

    # 3. Resumed to the end, in this process.
    assert main([*base, "--resume", "--backend", "serial", "--out", str(b)]) == 0

    # Weights, the whole log line for line and the results, but for the clock.
    assert_same_run(a, b)


def test_budget_skips_the_remaining_stages(tmp_path: Path) -> None:
    out = tmp_path / "budget"
    args = ["train", "--config", SMOKE, *TINY, "--backend", "serial", "--out", str(out)]
    args += ["--set", "budget.max_simulations=50", "--set", "line_search.n_directions=5"]
    assert main(args) == 0
    report = json.loads((out / "report.json").read_text())
    stages = report["training"]["stages"]
    assert report["training"]["budget_exhausted"] == "budget.max_simulations"
    assert stages[1]["stop"] == {"budget": "budget.max_simulations"}
    assert all("skipped" in s for s in stages[2:])
    # Checked before each batch: at most one batch (9 candidates x 4 starts) past the limit.
    assert 50 <= report["training"]["simulations"] <= 50 + 9 * 4


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("line_search.n_directions=0", "line_search.n_directions"),
        ("line_search.no_such_key=1", "line_search.no_such_key"),
        ("objective.n_starts=2.5", "objective.n_starts"),
        ("objective.dt=-1e-3", "objective.dt"),
        ("run.backend=gpu", "run.backend"),
        ("schedule.final_horizon=5.0001", "schedule.final_horizon"),
        ("simplex_strict.xtol=-1", "simplex_strict.xtol"),
        ("network.u0_range=[1.0]", "network.u0_range"),
        ("nosection.key=1", "nosection"),
    ],
)
def test_configuration_errors_name_the_key_before_any_simulation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], override: str, key: str
) -> None:
    out = tmp_path / "never"
    assert main(["train", "--config", SMOKE, "--set", override, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert key in err and err.count("\n") == 1
    assert not out.exists()  # rejected before anything was written or simulated


def test_weights_file_with_another_network_is_rejected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hopper.controllers import NetworkSpec
    from hopper.weights import save_weights

    small = save_weights(tmp_path / "small.npz", np.zeros(38), NetworkSpec(n_hidden=3))
    out = tmp_path / "never"
    code = main(
        ["train", "--config", SMOKE, "--set", f'pretrain.weights="{small}"', "--out", str(out)]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "pretrain.weights" in err and "does not match" in err
    assert not out.exists()


def test_config_files_and_resume_rules(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paper = load_config(PAPER)
    # The paper's recipe (§5): 50 starts, T = 0.5 : 0.25 : 4.75 then 5, 75 directions.
    assert paper.objective.n_starts == 50
    assert paper.schedule.horizons() == [0.5 + 0.25 * i for i in range(18)]
    assert paper.schedule.final_horizon == 5.0
    assert paper.optimizer_settings("line_search").n_directions == 75
    assert (
        paper.optimizer_settings("simplex_strict").xtol
        < paper.optimizer_settings("simplex_loose").xtol
    )
    assert len(plan_stages(paper)) == 1 + 2 * 18 + 1
    # Resume needs a checkpoint; a fresh run refuses a used directory; a resumed run refuses a
    # changed configuration (but may change how it executes).
    out = tmp_path / "r"
    assert main(["train", "--config", SMOKE, "--out", str(out), "--resume"]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert main(["train", "--config", SMOKE, *TINY, "--set", "budget.max_simulations=1",
                 "--set", "eval.n=1",
                 "--backend", "serial", "--out", str(out)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["train", "--config", SMOKE, "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["train", "--out", str(out), "--resume", "--set", "objective.n_starts=9"]) == 2
    assert "objective.n_starts" in capsys.readouterr().err
    # Wall-time budgets may be extended on resume; the change is recorded.
    assert main(["train", "--out", str(out), "--resume", "--set", "budget.max_seconds=100"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["resumed_with"] == [{"budget.max_seconds": [0.0, 100.0]}]


# The paper's recipe, every stage, on the tiny network with few simplex iterations: about a
# second of training; 9 x 4 = 36 simulations per line-search batch, split among the workers.
BACKENDS = [*TINY, "--set", "simplex_loose.max_iterations=3",
            "--set", "simplex_strict.max_iterations=6"]  # fmt: skip


def _train_on(out: Path, capsys: pytest.CaptureFixture[str], *how: str) -> str:
    assert main(["train", "--config", SMOKE, *BACKENDS, *how, "--out", str(out)]) == 0
    return capsys.readouterr().err


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run on one worker, this process (the serial backend)."""
    out = tmp_path_factory.mktemp("one-worker") / "run"
    args = ["train", "--config", SMOKE, *BACKENDS, "--backend", "serial", "--workers", "1"]
    assert main([*args, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize(
    ("backend", "workers"),
    [
        ("process", "2"),
        pytest.param("dask", "2", marks=pytest.mark.skipif(
            importlib.util.find_spec("distributed") is None, reason="the dask extra is missing"
        )),
    ],
)  # fmt: skip
def test_workers_and_the_dask_backend_give_the_bits_of_one_worker(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    one_worker: Path,
    backend: str,
    workers: str,
) -> None:
    """``--workers 2`` on the process pool and ``--backend dask`` (a local cluster of two
    workers, started and shut down by the run) train exactly what one worker does."""
    out = tmp_path / backend
    err = _train_on(out, capsys, "--backend", backend, "--workers", workers)
    assert f"backend {backend} ({workers} workers)" in err
    run = json.loads((out / "config.json").read_text())["config"]["run"]
    assert (run["backend"], run["workers"]) == (backend, int(workers))
    assert_same_run(one_worker, out)


def test_the_final_evaluation_takes_the_adaptive_integrator(tmp_path: Path) -> None:
    """``eval.integrator = "adaptive"`` runs the report's evaluation with the event-located
    integrator: recorded in the configuration and the report, and its ROS is what a direct
    adaptive evaluation of the learned weights gives; under ``rk4`` the configuration carries
    no integrator keys for the evaluation, as earlier runs did."""
    from hopper.analysis.ros import evaluate_controller
    from hopper.controllers import NetworkController
    from hopper.evalset import first_frozen_starts
    from hopper.weights import load_controller

    out = tmp_path / "a"
    assert main(["train", "--config", SMOKE, *TINY, "--set", "budget.max_simulations=1",
                 "--set", "eval.n=4", "--set", "eval.integrator=adaptive",
                 "--backend", "serial", "--out", str(out)]) == 0  # fmt: skip
    cfg = TrainConfig.from_dict(json.loads((out / "config.json").read_text())["config"])
    assert cfg.eval.integrator == "adaptive"
    report = json.loads((out / "report.json").read_text())
    assert report["eval"]["integrator"] == "adaptive"
    learned = load_controller(out / "learned.npz")
    assert isinstance(learned, NetworkController)
    ev = evaluate_controller(
        learned, first_frozen_starts(4, cfg.model_params()).states, model=cfg.model_params(),
        horizons=(cfg.eval.horizon,), criterion=cfg.eval.success, integrator="adaptive",
        rtol=cfg.eval.rtol, atol=cfg.eval.atol,
    )  # fmt: skip
    assert report["results"]["learned"]["rmst"] == ev.summary()["rmst"]
    rk4 = load_config(SMOKE, ["eval.integrator=rk4"]).to_dict()["eval"]
    assert not {"integrator", "rtol", "atol"} & set(rk4)


def test_a_record_without_integrator_keys_reads_as_rk4() -> None:
    """The default integrator is ``adaptive``; a record (``config.json``) leaves the keys out
    at RK4, as every record did before the integrator was a setting, and is read back at RK4
    by :meth:`TrainConfig.from_record` (``--resume`` and ``hopper reproduce`` read records so),
    while a configuration file without them gets the default."""
    default = TrainConfig()
    assert default.objective.integrator == default.eval.integrator == "adaptive"
    assert default.to_dict()["eval"]["integrator"] == "adaptive"
    old = default.to_dict()
    for section in ("objective", "eval"):
        for key in ("integrator", "rtol", "atol"):
            old[section].pop(key, None)
    read = TrainConfig.from_record(old)
    assert read.objective.integrator == read.eval.integrator == "rk4"
    assert TrainConfig.from_dict(old).objective.integrator == "adaptive"
    # Written back, an RK4 record is the old one again (its hashes keep).
    back = read.to_dict()
    assert "integrator" not in back["eval"]
    assert back["objective"]["integrator"] == "rk4"
    # An explicit key wins over the rule.
    assert TrainConfig.from_record(default.to_dict()) == default


def test_every_shipped_recipe_says_the_integrator_its_results_were_computed_with() -> None:
    """The default integrator is ``adaptive``; the recipe files in ``configs/`` (but the smoke
    ones) produced the shipped results with RK4, and say so in every section that simulates,
    so that they still give those results."""
    import tomllib

    root = Path(__file__).resolve().parents[1] / "configs"
    files = [p for p in (*root.glob("*.toml"), *root.glob("compare/*.toml"))
             if "smoke" not in p.name]  # fmt: skip
    assert len(files) >= 10
    for path in files:
        data = tomllib.loads(path.read_text())
        sections = [s for s in ("objective", "ppo", "select", "eval") if s in data]
        assert sections, path.name
        for s in sections:
            assert data[s].get("integrator") == "rk4", f"{path.name} [{s}]"
