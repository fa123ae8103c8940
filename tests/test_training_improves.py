"""Training improves its own objective: a short seeded run of each method of ``hopper train``
ends better than it started, by a stated margin.

Each run is the real :class:`hopper.train.Trainer` on the real objective of its stage, the
shaped reward ``R(w, X0, T)`` (paper §3, :mod:`hopper.objective`) over 8 training starts at
T = 1 s (so R <= 8 s) with RK4 at dt = 1e-3 s, from the network pretrained by imitation of
Raibert's controller (§5.1): the paper's line search and downhill simplex (``schedule.method =
"paper"``, one stage of each), CMA-ES, OpenAI-ES and ARS, a few seconds each.  After the run,
``R`` is computed afresh on the same starts, and three gains must each be at least half of
what this seed measured (``Run.measured``):

* learned - start: the learned weights (``learned.npz``, the best candidate evaluated) over
  the starting weights;
* current - start: the point the optimiser ended at (``Trainer.current``: where the line
  search moved, the simplex's best vertex, the mean of CMA-ES, OpenAI-ES and ARS; what the
  next stage of the recipe continues from) over the start: a method whose update is broken
  may still draw a lucky candidate, but its mean does not move;
* learned - first batch: the learned weights over the best of the stage's first batch: the
  batches after the first, which depend on the losses told, find better weights.

Half, so that a method that stops learning fails while a change in the last bits of the
arithmetic does not.  The runs are deterministic (simulation budgets, seeded generators): on
this code they reproduce the measured figures to the last digit shown.  Every stage has a
simulation budget, so that a broken optimiser that never stops still ends (the line search,
OpenAI-ES and ARS stop on their own at half of it; CMA-ES and the simplex stop on it, as the
stages of configs/paper.toml do), and the test checks which criterion stopped the stage.

Seed 0 everywhere but the simplex: with seed 1 the simplex's iterations improve on its
initial vertices within the budget (+0.30 s), with seed 0 they do not (the best vertex stays
the best of the initial simplex, +0.73 s over the start), so only seed 1 tests its steps.
Breaking any optimiser's step makes its test fail: with ``tell`` doing nothing every run stops
on its budget with nothing learned; with the losses told in a shuffled order every method
misses at least one of its margins (checked when the margins were set).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hopper.config import TrainConfig, load_config
from hopper.evaluate.backends import SerialBackend
from hopper.objective import Task
from hopper.train import Trainer
from hopper.weights import load_weights

ROOT = Path(__file__).resolve().parents[1]
SMOKE = str(ROOT / "configs" / "smoke.toml")
T = 1.0  # the horizon of every stage [s]; R is at most 8 starts x 1 s = 8 s

# One stage at T = 1 s on 8 training starts, coarse steps, a two-start final report.
COMMON = [
    "objective.n_starts=8",
    "objective.integrator=rk4",
    "objective.dt=1e-3",
    "pretrain.horizon=1.0",
    "pretrain.max_iter=50",
    f"schedule.horizon_start={T}",
    f"schedule.horizon_stop={T}",
    f"schedule.final_horizon={T}",
    "eval.n=2",
    "eval.horizon=0.5",
    "eval.integrator=rk4",
    "eval.dt=1e-3",
    "run.backend=serial",
]
NO_SIMPLEX = ["simplex_loose.enabled=false", "simplex_strict.enabled=false"]


@dataclass(frozen=True)
class Run:
    """One method's run: its overrides, its stage kind and how the stage must stop, and what
    this seed measured [s of R]: how much the learned weights and the final point beat the
    start, and how much the learned weights beat the best of the stage's first batch."""

    overrides: tuple[str, ...]
    kind: str
    stop: dict[str, object]
    measured: tuple[float, float, float]
    seed: int = 0
    shared_start: bool = True


RUNS: dict[str, Run] = {
    # 5 lines of 9 samples (360 simulations).
    "line-search": Run(
        (
            "schedule.method=paper",
            *NO_SIMPLEX,
            "line_search.n_directions=5",
            "line_search.max_simulations=720",
        ),
        "line_search",
        {"n_directions": 5},
        measured=(0.9917, 0.9917, 0.4906),
    ),
    # The simplex of the 9-2-2 network (26 weights): the 303 vertices of the 9-25-2 network's
    # initial simplex alone would cost 2,424 simulations.
    "simplex": Run(
        (
            "schedule.method=paper",
            "network.n_hidden=2",
            "line_search.enabled=false",
            "simplex_strict.enabled=false",
            "simplex_loose.initial_step=0.5",
            "simplex_loose.max_iterations=1000",
            "simplex_loose.max_simulations=1000",
        ),
        "simplex_loose",
        {"budget": "simplex_loose.max_simulations"},
        measured=(0.8712, 0.8712, 0.3049),
        seed=1,
        shared_start=False,
    ),
    # 12 generations of 8 (768 simulations).
    "cma-es": Run(
        (
            "schedule.method=cma-es",
            "cmaes.popsize=8",
            "cmaes.sigma0=0.1",
            "cmaes.max_simulations=768",
        ),
        "cmaes",
        {"budget": "cmaes.max_simulations"},
        measured=(0.9878, 0.4295, 0.5582),
    ),
    # 12 iterations of 4 antithetic pairs and the mean (864 simulations).
    "openai-es": Run(
        (
            "schedule.method=openai-es",
            "openai_es.n_pairs=4",
            "openai_es.sigma=0.05",
            "openai_es.learning_rate=0.02",
            "openai_es.max_iterations=12",
            "openai_es.max_simulations=1728",
        ),
        "openai_es",
        {"max_iterations": 12},
        measured=(1.1960, 0.7695, 0.4166),
    ),
    # 12 iterations of 4 directions, the best 2 kept (864 simulations).
    "ars": Run(
        (
            "schedule.method=ars",
            "ars.n_directions=4",
            "ars.n_top=2",
            "ars.noise=0.05",
            "ars.step_size=0.05",
            "ars.max_iterations=12",
            "ars.max_simulations=1728",
        ),
        "ars",
        {"max_iterations": 12},
        measured=(1.0355, 0.6665, 0.2561),
    ),
}


def _config(*overrides: str) -> TrainConfig:
    return load_config(SMOKE, [*COMMON, *overrides])


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The pretrained 9-25-2 network of seed 0 (a run of the pretraining stage alone), the
    start of every run that shares it."""
    out = tmp_path_factory.mktemp("pretrain")
    cfg = _config("schedule.method=paper", *NO_SIMPLEX, "line_search.enabled=false")
    Trainer(cfg, out, backend=SerialBackend()).run()
    return out / "pretrained.npz"


def _rewards(tr: Trainer, W: np.ndarray) -> np.ndarray:
    return SerialBackend().evaluate(Task(tr.starts, T, tr.objective), np.atleast_2d(W))


@pytest.mark.parametrize("method", sorted(RUNS))
def test_a_short_seeded_run_beats_its_start(method: str, tmp_path: Path, pretrained: Path) -> None:
    run = RUNS[method]
    start = [f"pretrain.weights={json.dumps(str(pretrained))}"] if run.shared_start else []
    cfg = _config(*run.overrides, f"run.seed={run.seed}", *start)
    tr = Trainer(cfg, tmp_path, backend=SerialBackend())
    tr.run()

    stages = json.loads((tmp_path / "report.json").read_text())["training"]["stages"]
    assert [(s["stage"], s["horizon"]) for s in stages] == [("pretrain", None), (run.kind, T)]
    assert stages[1]["stop"] == run.stop

    w0, _, _ = load_weights(tmp_path / "pretrained.npz")
    learned, _, _ = load_weights(tmp_path / "learned.npz")
    assert tr.current is not None
    r_start, r_learned, r_current = _rewards(tr, np.stack([w0, learned, tr.current]))
    # The learned network is the best candidate the stage evaluated, with the R it logged.
    assert r_learned == pytest.approx(stages[1]["best_reward"], abs=1e-9)
    batches = [
        r
        for r in map(json.loads, (tmp_path / "log.jsonl").read_text().splitlines())
        if r["event"] == "batch"
    ]
    gains = (r_learned - r_start, r_current - r_start, r_learned - batches[0]["best_reward"])
    for what, gain, measured in zip(
        ("learned - start", "current - start", "learned - first batch"),
        gains,
        run.measured,
        strict=True,
    ):
        assert gain >= measured / 2, f"{method}: R({what}) = {gain:.4f} s, measured {measured}"


#: PPO (the deep-RL method of ``hopper train``, ``schedule.method = "ppo"``): shaped reward of
#: the deterministic policy on 32 fixed drops (seed 5, T = 2 s, RK4 at dt = 1e-3 s), before the
#: first update and after 400 simulated s of seeded training from a random actor.  Measured on
#: this code: 0.485 s before, 0.845 s after (+0.360 s); the test asks for half of that gain.
PPO_MEASURED_GAIN = 0.360


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_short_seeded_ppo_run_beats_its_start() -> None:
    pytest.importorskip("stable_baselines3")
    from hopper.initial_conditions import sample_starts
    from hopper.integrate import simulate
    from hopper.rl.ppo import PPOSettings, export_controller, train_ppo

    _, _, X = sample_starts(32, np.random.default_rng(5))

    def score(model, record):  # type: ignore[no-untyped-def]
        res = simulate(X, export_controller(model, record), dt=1e-3, horizon=2.0)
        return float(res.reward_shaped.mean())

    points: list[tuple[float, float]] = []
    settings = PPOSettings.smoke(
        sim_seconds=400.0, n_envs=8, n_steps=64, batch_size=128, n_epochs=4, horizon=2.0,
        sim_dt=1e-3, integrator="rk4", control_dt=0.01, learning_rate=1e-3,
    )  # fmt: skip
    # The callback runs at the end of each rollout, before that rollout's update: the first
    # point is the untrained actor.
    model, record = train_ppo(
        settings, on_rollout=lambda m, r: points.append((r["simulated_seconds"], score(m, r)))
    )
    start, end = points[0][1], score(model, record)
    assert points[0][0] < 10.0
    assert end - start >= 0.5 * PPO_MEASURED_GAIN, (start, end)
