"""``run.snapshot_every``: the best weights so far, saved whenever the cumulative simulation count
crosses a multiple of it; the same files after a kill and resume; off by default."""

from __future__ import annotations

import fnmatch
import json
import math
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hopper.config import ConfigError, TrainConfig, load_config
from hopper.evaluate.backends import SerialBackend, evaluate_population
from hopper.io import read_npz
from hopper.objective import Task
from hopper.train import Trainer
from hopper.weights import load_weights

ROOT = Path(__file__).resolve().parents[1]
SMOKE = str(ROOT / "configs" / "smoke.toml")

# A 9-2-2 network (26 parameters), 4 starts, horizons 0.25 and 0.5: every stage runs in about
# a second.  Batch sizes: CMA-ES 6 x 4 = 24 simulations, three batches a stage; the paper's line
# search 9 x 4 = 36 per line, its simplex 27 x 4 = 108 first, then 4 x 4 = 16 per iteration.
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
METHODS = {
    "cma-es": ["schedule.method=cma-es", "cmaes.popsize=6", "cmaes.max_simulations=60"],
    "paper": ["simplex_loose.max_iterations=3", "simplex_strict.max_iterations=6"],
}


def _config(method: str, *extra: str) -> TrainConfig:
    return load_config(SMOKE, [*TINY, *METHODS[method], *extra])


def _batches(out: Path) -> list[dict[str, Any]]:
    lines = [json.loads(s) for s in (out / "log.jsonl").read_text().splitlines()]
    return [r for r in lines if r["event"] == "batch"]


def _snapshots(out: Path) -> dict[int, Path]:
    d = out / "snapshots"
    return {int(p.stem.split("-")[1]): p for p in sorted(d.glob("sims-*.npz"))}


class Killed(Exception):  # noqa: N818 - an outcome, as a kill
    """What a kill looks like to the trainer: the run stops where it is, no checkpoint."""


class KillAt(SerialBackend):
    """The serial backend, raising :class:`Killed` at its ``at``-th call (0: never)."""

    def __init__(self, at: int = 0) -> None:
        super().__init__()
        self.at = at
        self.calls = 0

    def evaluate(self, task: Any, W: np.ndarray) -> np.ndarray:
        self.calls += 1
        if self.calls == self.at:
            raise Killed
        return super().evaluate(task, W)


@pytest.mark.parametrize(("method", "every"), [("cma-es", 50), ("paper", 100)])
def test_snapshots_hold_the_best_weights_at_each_crossing(
    tmp_path: Path, method: str, every: int
) -> None:
    cfg = _config(method, f"run.snapshot_every={every}")
    out = tmp_path / method
    # A stale file from an earlier run in the same directory must not survive a new run.
    (out / "snapshots").mkdir(parents=True)
    (out / "snapshots" / "sims-99999999.npz").write_bytes(b"stale")
    trainer = Trainer(cfg, out)
    trainer.run()

    batches = _batches(out)
    counts = [0] + [r["simulations"] for r in batches]
    # A snapshot for exactly the batches whose count passed a multiple of `every`.
    pairs = list(zip(counts[:-1], counts[1:], batches, strict=True))
    crossing = {b: r for a, b, r in pairs if b // every > a // every}
    snaps = _snapshots(out)
    assert len(crossing) >= 2 and set(snaps) == set(crossing)
    assert {r["stage_index"] for r in crossing.values()} != {crossing[min(crossing)]["stage_index"]}

    starts = np.asarray(read_npz(out / "starts.npz")["states"])
    # The objective the training evaluated (its integrator, reward, plant and network).
    objective = trainer.objective
    for count, path in snaps.items():
        rec = crossing[count]
        w, spec, meta = load_weights(path)
        assert spec == cfg.spec() and w.shape == (spec.n_params,)
        info = meta["training"]
        assert info["simulations"] == count and info["horizon"] == rec["horizon"]
        assert info["stage"]["index"] == rec["stage_index"]
        assert info["stage"]["kind"] == rec["stage"]
        # The best so far: simulated again on the training starts at the stage's horizon, the
        # weights score the best reward the log reports for that batch, which is the best
        # candidate of the stage so far.
        stage_so_far = [
            r["batch_best_reward"]
            for r in batches
            if r["stage_index"] == rec["stage_index"] and r["simulations"] <= count
        ]
        assert rec["best_reward"] == max(stage_so_far)
        R = evaluate_population(Task(starts, rec["horizon"], objective), w[None, :])
        assert float(R[0]) == pytest.approx(rec["best_reward"], rel=0, abs=1e-9)
        # Simulated time bound: simulations x horizon, summed over the batches so far.
        bound = math.fsum((b - a) * r["horizon"] for a, b, r in pairs if b <= count)
        assert info["simulated_seconds_max"] == pytest.approx(bound)


def test_a_killed_run_resumed_writes_the_same_snapshots(tmp_path: Path) -> None:
    cfg = _config("cma-es", "run.snapshot_every=50", "run.checkpoint_seconds=1e6")
    a, b = tmp_path / "a", tmp_path / "b"
    Trainer(cfg, a).run()

    # Killed in the third batch of stage 2: the last checkpoint is the end of stage 1
    # (72 simulations), and the snapshot at 120 was written after it.
    with pytest.raises(Killed):
        Trainer(cfg, b, backend=KillAt(6)).run()
    ptr = json.loads((b / "checkpoint" / "latest.json").read_text())
    state = json.loads((b / "checkpoint" / ptr["dir"] / "state.json").read_text())
    at_checkpoint = state["counters"]["simulations"]
    after = [n for n in _snapshots(b) if n > at_checkpoint]
    assert after, "the kill should come after a snapshot that the checkpoint has not seen"
    # Remove it: the resumed run must write it again, from the batches it replays.
    for n in after:
        _snapshots(b)[n].unlink()
    Trainer(cfg, b).run(resume=True)

    sa, sb = _snapshots(a), _snapshots(b)
    assert set(sa) == set(sb) and len(sa) >= 2
    for n in sa:
        wa, _, ma = load_weights(sa[n])
        wb, _, mb = load_weights(sb[n])
        assert np.array_equal(wa, wb), n
        ta, tb = dict(ma["training"]), dict(mb["training"])
        ta.pop("wall_seconds"), tb.pop("wall_seconds")
        assert ta == tb


def test_snapshots_are_off_by_default_and_checked(tmp_path: Path) -> None:
    cfg = _config("cma-es")
    assert cfg.run.snapshot_every == 0
    Trainer(cfg, tmp_path / "off").run()
    assert not (tmp_path / "off" / "snapshots").exists()
    with pytest.raises(ConfigError) as exc:
        _config("cma-es", "run.snapshot_every=-1")
    assert exc.value.key == "run.snapshot_every"
    with pytest.raises(ConfigError) as exc:
        _config("cma-es", "run.snapshot_every=2.5")
    assert exc.value.key == "run.snapshot_every"


# A `hopper train` that SIGKILLs itself in the middle of its `nth` atomic write of a file
# named `pattern`: the temporary file beside the target is left half written, the target as
# it was, exactly what a kill during the write leaves.
_DIE_IN_WRITE = """
import contextlib, fnmatch, os, signal, sys
from pathlib import Path
import hopper.io, hopper.weights
pattern, nth, argv = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
real, seen = hopper.io.atomic_path, [0]
@contextlib.contextmanager
def dying(path):
    with real(path) as tmp:
        yield tmp
        if fnmatch.fnmatch(Path(path).name, pattern):
            seen[0] += 1
            if seen[0] == nth:
                with open(tmp, "r+b") as fh:
                    fh.truncate(tmp.stat().st_size // 2)
                os.kill(os.getpid(), signal.SIGKILL)
hopper.io.atomic_path = hopper.weights.atomic_path = dying
from hopper.cli import main
sys.exit(main(argv))
"""


def _argv(method: str, out: Path, *extra: str) -> list[str]:
    sets = [*TINY, *METHODS[method], *extra]
    return ["train", "--config", SMOKE, *(a for s in sets for a in ("--set", s)), "--out", str(out)]


@pytest.mark.parametrize(
    ("method", "every", "pattern", "nth"),
    [
        # The third snapshot (of five), in stage 2 of CMA-ES.
        ("cma-es", 25, "sims-*.npz", 3),
        # The pointer of the third checkpoint (after the first line search), in the paper's
        # recipe: the commit of a checkpoint whose directory is complete.
        ("paper", 100, "latest.json", 3),
    ],
)
def test_sigkill_during_a_write_leaves_the_previous_files_and_resumes(
    tmp_path: Path, method: str, every: int, pattern: str, nth: int
) -> None:
    from hopper.cli import main

    extra = (f"run.snapshot_every={every}",)
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(_argv(method, a, *extra)) == 0
    ref = _snapshots(a)

    p = subprocess.run(
        [sys.executable, "-c", _DIE_IN_WRITE, pattern, str(nth), *_argv(method, b, *extra)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == -signal.SIGKILL, p.stderr
    # Every file under its own name is whole: the snapshots written before the kill are the
    # ones of the uninterrupted run, bit for bit (the one being written is absent) ...
    snaps = _snapshots(b)
    assert snaps and len(snaps) < len(ref) and set(snaps) <= set(ref)
    for n, path in snaps.items():
        assert np.array_equal(load_weights(path)[0], load_weights(ref[n])[0]), n
    # ... and the checkpoint before the one being committed is the latest, complete.
    if pattern == "latest.json":
        assert json.loads((b / "checkpoint" / "latest.json").read_text())["number"] == nth - 2
    Trainer(_config(method, *extra), b).verify_checkpoint()
    assert not (b / "learned.npz").exists()
    # ... while the write killed left its half-written file, under a temporary name.
    where = b / "snapshots" if pattern.startswith("sims") else b / "checkpoint"
    partial = [q for q in where.iterdir() if fnmatch.fnmatch(q.name, "." + pattern + ".*")]
    assert len(partial) == 1 and partial[0].stat().st_size > 0

    # Resumed, it ends where the uninterrupted run did: the same snapshots and weights.
    assert main([*_argv(method, b, *extra), "--resume"]) == 0
    got = _snapshots(b)
    assert set(got) == set(ref)
    for n in ref:
        assert np.array_equal(load_weights(got[n])[0], load_weights(ref[n])[0]), n
    for name in ("best.npz", "learned.npz"):
        assert np.array_equal(load_weights(b / name)[0], load_weights(a / name)[0]), name
