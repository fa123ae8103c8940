"""Evaluation backends return the same bits (design.md: "every backend returns the same bits")."""

from __future__ import annotations

import numpy as np
import pytest

from hopper.evaluate import Backend, ProcessPoolBackend, SerialBackend, make_backend
from hopper.evaluate.backends import ThreadBackend, evaluate_population, plan_chunks
from hopper.initial_conditions import sample_starts
from hopper.objective import (
    ObjectiveConfig,
    Task,
    reward_matrix,
    sum_rewards,
)


@pytest.fixture(scope="module")
def task() -> Task:
    return Task(sample_starts(6, np.random.default_rng(21))[2], 0.75, ObjectiveConfig())


@pytest.fixture(scope="module")
def W() -> np.ndarray:
    rng = np.random.default_rng(8)
    W = rng.normal(0.0, 0.8, size=(5, 302))
    W[4] *= 20.0  # bang-bang outputs: violent, early falls
    return W


@pytest.mark.parametrize(("P", "N", "workers"), [(1, 1, 2), (5, 6, 2), (100, 3, 2), (2, 50, 4)])
def test_chunk_plan_covers_every_pair_once(P: int, N: int, workers: int) -> None:
    seen = np.zeros((P, N), dtype=int)
    for r0, r1, s0, s1 in plan_chunks(P, N, workers):
        assert 0 <= r0 < r1 <= P and 0 <= s0 < s1 <= N
        seen[r0:r1, s0:s1] += 1
    assert np.all(seen == 1)
    # Without a minimum size there are enough items for the dynamic hand-out to balance.
    assert len(plan_chunks(P, N, workers, min_chunk=1)) >= min(P * N, 4 * workers)


def test_backends_agree_bit_for_bit(task: Task, W: np.ndarray) -> None:
    with SerialBackend() as serial:
        ref_matrix = serial.evaluate_matrix(task, W)
        ref = serial.evaluate(task, W)
    assert np.array_equal(ref, evaluate_population(task, W))
    with ThreadBackend(2) as threads:
        assert np.array_equal(threads.evaluate(task, W), ref)
    with ProcessPoolBackend(workers=2, min_chunk=1) as pool:
        assert isinstance(pool, Backend)
        assert np.array_equal(pool.evaluate_matrix(task, W), ref_matrix)
        assert np.array_equal(pool.evaluate(task, W), ref)
        # A new horizon reuses the workers; new starts restart them with the new task.
        longer = task.with_horizon(1.0)
        assert np.array_equal(
            pool.evaluate(longer, W[:2]), sum_rewards(reward_matrix(longer, W[:2]))
        )
        other = Task(task.starts[:2], 0.5, task.config)
        assert np.array_equal(pool.evaluate(other, W), evaluate_population(other, W))
    # Each row's reward depends on that row only.
    assert np.array_equal(evaluate_population(task, W[2:3]), ref[2:3])


def test_make_backend_and_errors(task: Task) -> None:
    assert isinstance(make_backend("serial"), SerialBackend)
    assert make_backend("threads", 2).workers == 2
    pool = make_backend("process", 0)
    assert isinstance(pool, ProcessPoolBackend) and pool.workers >= 1
    pool.close()
    with pytest.raises(ValueError, match="backend='gpu'"):
        make_backend("gpu")
    with pytest.raises(ValueError, match="workers"):
        ProcessPoolBackend(workers=-1)
    with pytest.raises(ValueError, match="context"):
        ProcessPoolBackend(context="fork")
    with SerialBackend() as b, pytest.raises(ValueError, match="W has shape"):
        b.evaluate(task, np.zeros((2, 7)))
