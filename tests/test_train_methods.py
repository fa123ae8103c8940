"""``hopper train`` with the population methods (``schedule.method``): CMA-ES, OpenAI-ES and ARS
train end to end, each stage continues from the previous one's point, resume after Ctrl-C
equals the uninterrupted run, and configuration errors name the key before any simulation."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hopper.cli import main
from hopper.config import TrainConfig, load_config
from hopper.evaluate.backends import SerialBackend
from hopper.optim import make_optimizer
from hopper.train import Trainer, TrainingInterrupted, plan_stages
from hopper.weights import load_weights
from test_train import _records, _without_clock, assert_same_run

ROOT = Path(__file__).resolve().parents[1]
SMOKE = str(ROOT / "configs" / "smoke.toml")
PAPER = str(ROOT / "configs" / "paper.toml")
CMAES = str(ROOT / "configs" / "cmaes.toml")

# A 9-2-2 network (26 parameters), 4 starts, horizons 0.25 and 0.5, a 5-start report: every
# stage runs, in a few seconds.
TINY = [
    "network.n_hidden=2",
    "schedule.horizon_start=0.25",
    "schedule.horizon_stop=0.5",
    "schedule.final_horizon=0.5",
    "pretrain.horizon=0.5",
    "pretrain.max_iter=30",
    "eval.n=5",
    "eval.horizon=1.0",
    "run.backend=serial",
]
# Per method: its overrides, its stage kind, the rows of each batch, and the stop reason of a
# stage.  CMA-ES is bounded by its per-stage simulation budget (6 x 4 = 24 simulations a batch,
# so 60 allows three batches), the others by their iteration limit.
METHODS: dict[str, tuple[list[str], str, int, dict[str, Any]]] = {
    "cma-es": (
        ["cmaes.popsize=6", "cmaes.sigma0=0.2", "cmaes.max_simulations=60"],
        "cmaes",
        6,
        {"budget": "cmaes.max_simulations"},
    ),
    "openai-es": (
        ["openai_es.n_pairs=3", "openai_es.sigma=0.1", "openai_es.max_iterations=3"],
        "openai_es",
        7,
        {"max_iterations": 3},
    ),
    "ars": (
        ["ars.n_directions=3", "ars.n_top=2", "ars.noise=0.1", "ars.max_iterations=3"],
        "ars",
        7,
        {"max_iterations": 3},
    ),
}


def _config(method: str, *extra: str) -> TrainConfig:
    return load_config(SMOKE, [*TINY, f"schedule.method={method}", *METHODS[method][0], *extra])


class Recorder(SerialBackend):
    """The serial backend, keeping every batch: ``(horizon, W, rewards)``; optionally raising
    ``KeyboardInterrupt`` (what Ctrl-C does during an evaluation) at the ``interrupt_at``-th
    call, before evaluating."""

    def __init__(self, interrupt_at: int = 0) -> None:
        super().__init__()
        self.calls: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.interrupt_at = interrupt_at

    def evaluate(self, task: Any, W: np.ndarray) -> np.ndarray:
        if self.interrupt_at and len(self.calls) + 1 == self.interrupt_at:
            raise KeyboardInterrupt
        rewards = super().evaluate(task, W)
        self.calls.append((task.horizon, np.array(W), np.array(rewards)))
        return rewards


@pytest.mark.parametrize("method", sorted(METHODS))
def test_population_method_trains_end_to_end(tmp_path: Path, method: str) -> None:
    _, kind, rows, stop = METHODS[method]
    cfg = _config(method)
    out = tmp_path / method
    rec = Recorder()
    result = Trainer(cfg, out, backend=rec).run()

    # The plan: pretrain, then one stage per horizon of the schedule.
    report = json.loads((out / "report.json").read_text())
    stages = report["training"]["stages"]
    assert [(s["stage"], s["horizon"]) for s in stages] == [
        ("pretrain", None),
        (kind, 0.25),
        (kind, 0.5),
    ]
    for s in stages[1:]:
        assert s["stop"] == stop
    assert set(report["results"]) == {"raibert", "pretrained", "learned"}
    # The resolved configuration, every setting of the method included, is saved.
    saved = json.loads((out / "config.json").read_text())["config"]
    assert TrainConfig.from_dict(saved) == cfg
    assert saved["schedule"]["method"] == method
    assert set(cfg.optimizer_settings(kind).to_dict()) <= set(saved[kind])

    # Replay the recorded batches through fresh optimisers: stage i starts at the point stage
    # i - 1 ended at (the pretrained weights for the first), with the generator of its seed key.
    pretrained, _, _ = load_weights(out / "pretrained.npz")
    x = pretrained
    settings = cfg.optimizer_settings(kind).to_dict()
    name = getattr(cfg, kind).optimizer
    calls = list(rec.calls)
    for s in stages[1:]:
        rng = np.random.default_rng(
            np.random.SeedSequence(cfg.run.seed, spawn_key=(2, s["stage_index"]))
        )
        opt = make_optimizer(name, x, rng=rng, **settings)
        batches = [c for c in calls if c[0] == s["horizon"]]
        assert len(batches) * rows == s["stage_candidates"]
        for _, W, R in batches:
            assert W.shape == (rows, cfg.spec().n_params)
            assert np.array_equal(opt.ask(), W)
            opt.tell(W, -R)
        assert opt.stop() or "budget" in s["stop"]
        x = opt.current
        last_stage_batches = batches
    assert (
        sum(len(c[2]) for c in calls) * cfg.objective.n_starts == report["training"]["simulations"]
    )

    # The learned network is the last stage's best evaluated candidate.
    W_all = np.concatenate([W for _, W, _ in last_stage_batches])
    R_all = np.concatenate([R for _, _, R in last_stage_batches])
    learned, _, meta = load_weights(out / "learned.npz")
    assert np.array_equal(learned, W_all[int(np.argmax(R_all))])
    assert np.array_equal(learned, result.weights)
    assert meta["training"]["best"]["kind"] == kind
    assert meta["training"]["best"]["reward"] == pytest.approx(float(R_all.max()))

    # The log: one line per batch, simulations = candidates x starts, growing.
    batch_lines = [r for r in _records(out / "log.jsonl") if r["event"] == "batch"]
    assert len(batch_lines) == len(calls)
    for r in batch_lines:
        assert r["stage"] == kind
        assert r["simulations"] == r["candidates"] * cfg.objective.n_starts
        assert 0.0 <= r["mean_reward"] <= r["best_reward"] + 1e-12 <= r["max_reward"] + 1e-9


def test_cma_es_resume_after_ctrl_c_equals_uninterrupted(tmp_path: Path) -> None:
    # Periodic checkpoints after every batch as well, so resuming replays CMA-ES from a state
    # saved in the middle of a stage.
    cfg = _config("cma-es", "run.checkpoint_seconds=0.001")
    a, b = tmp_path / "a", tmp_path / "b"
    Trainer(cfg, a, backend=Recorder()).run()

    # Ctrl-C during the second batch of stage 1, then during the first batch of stage 2 of the
    # resumed session (3 batches per stage), then to the end.
    with pytest.raises(TrainingInterrupted):
        Trainer(cfg, b, backend=Recorder(interrupt_at=2)).run()
    ptr = json.loads((b / "checkpoint" / "latest.json").read_text())
    state = json.loads((b / "checkpoint" / ptr["dir"] / "state.json").read_text())
    assert state["why"] == "interrupt" and state["has_optimizer"]
    assert state["stage"]["kind"] == "cmaes" and state["counters"]["stage_batches"] == 1
    with pytest.raises(TrainingInterrupted):
        Trainer(cfg, b, backend=Recorder(interrupt_at=4)).run(resume=True)
    ptr = json.loads((b / "checkpoint" / "latest.json").read_text())
    state = json.loads((b / "checkpoint" / ptr["dir"] / "state.json").read_text())
    assert state["stage"]["index"] == 2 and state["counters"]["stage_batches"] == 1
    assert not (b / "report.json").exists()
    Trainer(cfg, b, backend=Recorder()).run(resume=True)

    assert_same_run(a, b)
    ja = json.loads((a / "report.json").read_text())
    jb = json.loads((b / "report.json").read_text())
    assert _without_clock(ja["training"]) == _without_clock(jb["training"])


def test_plans_and_the_cmaes_configuration() -> None:
    paper = load_config(PAPER)
    horizons = [0.5 + 0.25 * i for i in range(18)]
    for method, kind in (("cma-es", "cmaes"), ("openai-es", "openai_es"), ("ars", "ars")):
        cfg = load_config(PAPER, [f"schedule.method={method}"])
        plan = plan_stages(cfg)
        assert [s.kind for s in plan] == ["pretrain"] + [kind] * 19
        assert [s.horizon for s in plan[1:]] == [*horizons, 5.0]
        single = plan_stages(
            load_config(PAPER, [f"schedule.method={method}", "schedule.expanding=false"])
        )
        assert [(s.kind, s.horizon) for s in single] == [("pretrain", None), (kind, 5.0)]
        off = plan_stages(
            load_config(PAPER, [f"schedule.method={method}", f"{kind}.enabled=false"])
        )
        assert [s.kind for s in off] == ["pretrain"]
    # The paper's method ignores the population sections.
    assert plan_stages(paper) == plan_stages(load_config(PAPER, ["cmaes.sigma0=0.5"]))

    cfg = load_config(CMAES)
    assert cfg.schedule.method == "cma-es" and cfg.schedule.expanding
    assert cfg.objective.n_starts == 50 and cfg.pretrain.enabled
    s = cfg.optimizer_settings("cmaes")
    assert s.diagonal and 0.1 <= s.sigma0 <= 0.3
    # A budget comparable to the paper recipe's 488,150 simulations (seed 0): every stage is
    # capped by cmaes.max_simulations, which a whole number of batches reaches exactly.
    n_stages = len(plan_stages(cfg)) - 1
    popsize = s.popsize or 4 + int(3 * np.log(cfg.spec().n_params))
    per_batch = popsize * cfg.objective.n_starts
    per_stage = -(-cfg.cmaes.max_simulations // per_batch) * per_batch
    assert 0.9 * 488_150 <= n_stages * per_stage <= 1.1 * 488_150


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("schedule.method=simulated-annealing", "schedule.method"),
        ("schedule.expanding=1", "schedule.expanding"),
        ("cmaes.sigma0=0", "cmaes.sigma0"),
        ("cmaes.diagonal=3", "cmaes.diagonal"),
        ("cmaes.max_simulations=-5", "cmaes.max_simulations"),
        ("openai_es.no_such_key=1", "openai_es.no_such_key"),
        ("openai_es.update=rmsprop", "openai_es.update"),
        ("ars.n_top=9", "ars.n_top"),
        ("ars.preset=fast", "ars.preset"),
    ],
)
def test_method_configuration_errors_name_the_key_before_any_simulation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], override: str, key: str
) -> None:
    out = tmp_path / "never"
    assert main(["train", "--config", SMOKE, "--set", override, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert key in err and err.count("\n") == 1
    assert not out.exists()
