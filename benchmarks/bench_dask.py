"""Scaling and overhead of the Dask backend, against the local backends in the same run.

Scaling: one population of 9-25-2 networks (random weights) on training-like starts (paper
§5.3 distribution, dt = 5e-4, T = 2 s, plain reward) is evaluated by

* ``serial`` (this process, one thread), the baseline of the ratios;
* ``process`` with 1 and 2 worker processes (the local pool);
* ``dask`` on a local cluster of 1 and 2 worker processes (one thread each; a cluster across
  machines adds the network's latency on top of this);

and every result is checked to be bit-identical to the serial one.

Overhead per task: a population of ``P`` candidates on one start at a horizon of 10 steps, cut
into one work item per candidate (``chunk_size = 1`` / ``min_chunk = 1``), so that the wall time
is almost all per-item cost: submitting, scheduling, moving the weights and the result.  Also
the latency of one evaluation of one item (a simplex step asks for one or two candidates).

Usage::

    python benchmarks/bench_dask.py            # ~2 minutes on 2 cores
    python benchmarks/bench_dask.py --quick    # smaller population, one repetition

Prints one JSON object per measurement, then a summary table.  Needs ``hopper[dask]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hopper.evaluate.backends import ProcessPoolBackend, SerialBackend
from hopper.evaluate.dask_backend import DaskBackend
from hopper.initial_conditions import sample_starts
from hopper.objective import ObjectiveConfig, Task

DT = 5e-4


def _emit(record: dict[str, Any]) -> None:
    print(json.dumps(record), flush=True)


def _timed(fn: Callable[[], Any], reps: int) -> tuple[list[float], Any]:
    walls, out = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return walls, out


def _make(kind: str, workers: int, *, fine: bool = False) -> Any:
    if kind == "serial":
        return SerialBackend()
    if kind == "process":
        return ProcessPoolBackend(workers, min_chunk=1 if fine else 16)
    return DaskBackend(workers=workers, chunk_size=1 if fine else 32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller population, 1 repetition")
    parser.add_argument("--reps", type=int, default=None, help="repetitions per measurement")
    args = parser.parse_args()
    reps = args.reps or (1 if args.quick else 3)

    rng = np.random.default_rng(20020502)
    # Plain reward min(t_f, T): the sum of the matrix is the simulated time.
    cfg = ObjectiveConfig(dt=DT, shaped=False)
    n_starts, P = (20, 8) if args.quick else (50, 16)
    _, _, X = sample_starts(n_starts, rng, cfg.model)
    W = rng.normal(0.0, 0.3, size=(P, cfg.spec.n_params))
    task = Task(X, 2.0, cfg)
    tiny_P = 32 if args.quick else 96
    tiny_task = Task(X[:1], 10 * DT, cfg)
    W_tiny = rng.normal(0.0, 0.3, size=(tiny_P, cfg.spec.n_params))

    base = {"cpu_count": os.cpu_count(), "dt": DT, "reps": reps}
    configs = [("serial", 1), ("process", 1), ("process", 2), ("dask", 1), ("dask", 2)]
    reference = None
    tiny_reference = None
    summary: list[dict[str, Any]] = []
    serial_wall = None
    for kind, workers in configs:
        # -- scaling ---------------------------------------------------------------------
        t0 = time.perf_counter()
        backend = _make(kind, workers)
        try:
            backend.evaluate(Task(X[:2], 10 * DT, cfg), W[:2])  # start-up and compilation
            startup = time.perf_counter() - t0
            walls, M = _timed(lambda b=backend: b.evaluate_matrix(task, W), reps)
        finally:
            backend.close()
        if reference is None:
            reference = M
        wall = statistics.median(walls)
        serial_wall = serial_wall or wall
        simulated = float(np.sum(M))
        rec = {
            **base,
            "bench": "scaling",
            "backend": kind,
            "workers": workers,
            "candidates": P,
            "starts": n_starts,
            "horizon_s": task.horizon,
            "startup_s": round(startup, 3),
            "wall_s": round(wall, 3),
            "walls_s": [round(w, 3) for w in walls],
            "speedup_vs_serial": round(serial_wall / wall, 3),
            "identical_to_serial": bool(np.array_equal(M, reference)),
            "simulated_s": round(simulated, 2),
            "sim_s_per_wall_s": round(simulated / wall, 1),
        }
        _emit(rec)

        # -- overhead per work item -------------------------------------------------------
        if kind == "serial":
            walls, R = _timed(lambda: SerialBackend().evaluate(tiny_task, W_tiny), reps)
            items = 1
        else:
            backend = _make(kind, workers, fine=True)
            try:
                backend.evaluate(tiny_task, W_tiny[:2])
                walls, R = _timed(lambda b=backend: b.evaluate(tiny_task, W_tiny), reps)
                one, _ = _timed(lambda b=backend: b.evaluate(tiny_task, W_tiny[:1]), 5 * reps)
            finally:
                backend.close()
            items = tiny_P
        if tiny_reference is None:
            tiny_reference = R
        wall_tiny = statistics.median(walls)
        rec2 = {
            **base,
            "bench": "overhead",
            "backend": kind,
            "workers": workers,
            "items": items,
            "wall_s": round(wall_tiny, 4),
            "per_item_ms": round(1e3 * wall_tiny / items, 3),
            "one_item_latency_ms": round(1e3 * statistics.median(one), 2)
            if kind != "serial"
            else None,
            "identical_to_serial": bool(np.array_equal(R, tiny_reference)),
        }
        _emit(rec2)
        summary.append({**rec, "per_item_ms": rec2["per_item_ms"],
                        "latency_ms": rec2["one_item_latency_ms"]})  # fmt: skip

    print()
    print(f"{'backend':<10} {'workers':>7} {'startup s':>9} {'wall s':>8} {'speedup':>8} "
          f"{'ms/item':>8} {'latency ms':>10} {'identical':>9}")  # fmt: skip
    for r in summary:
        lat = "-" if r["latency_ms"] is None else f"{r['latency_ms']:.1f}"
        print(
            f"{r['backend']:<10} {r['workers']:>7} {r['startup_s']:>9.2f} {r['wall_s']:>8.2f} "
            f"{r['speedup_vs_serial']:>8.2f} {r['per_item_ms']:>8.2f} {lat:>10} "
            f"{r['identical_to_serial']!s:>9}"
        )


if __name__ == "__main__":
    main()
