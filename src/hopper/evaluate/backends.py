"""Evaluation backends: in-process, numba threads, and a local process pool.

Every backend computes the full ``(P, N)`` matrix of per-start rewards with
:func:`hopper.objective.reward_matrix` on some split of the ``(candidate, start)`` pairs, and
reduces it with :func:`hopper.objective.sum_rewards` (a correctly rounded sum).  A trajectory's
numbers never depend on the batch it was simulated in, so all backends return the same bits.

The process pool follows the pattern of schwimmbad's pools and pycma's parallel evaluator: the
objective's constant part (the starts and the configuration) goes to each worker once, through
the pool's initializer; each work item carries only the weight rows, the horizon and a block of
start indices.  Work items are small and handed out dynamically, because trajectories that fall
early finish early (paper §3: runs end when the robot falls).
"""

from __future__ import annotations

import abc
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
from concurrent.futures import FIRST_EXCEPTION, Future, ProcessPoolExecutor, wait
from types import TracebackType
from typing import Any

import numpy as np

from hopper.objective import ObjectiveConfig, Task, reward_matrix, sum_rewards

__all__ = [
    "Backend",
    "ProcessPoolBackend",
    "SerialBackend",
    "ThreadBackend",
    "evaluate_population",
]


class Backend(abc.ABC):
    """Where ``R(w, X0, T)`` is computed: the one base of every evaluation backend.

    A backend is a context manager owning its resources (processes, a cluster client; the
    distributed engine in :mod:`hopper.evaluate.dask_backend` is a subclass too). A subclass
    implements :meth:`evaluate_matrix`, which must return the same bits as
    :class:`SerialBackend` for the same inputs; the reduction to ``R`` is done here, once.
    """

    name: str = "base"
    workers: int = 1

    def __enter__(self) -> Backend:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:  # noqa: B027 (optional hook: in-process backends hold nothing)
        """Release workers (nothing to do in-process)."""

    @abc.abstractmethod
    def evaluate_matrix(self, task: Task, W: np.ndarray) -> np.ndarray:
        """``(P, n_params)`` weights -> ``(P, N)`` per-start rewards [s]."""

    def evaluate(self, task: Task, W: np.ndarray) -> np.ndarray:
        """``R`` of every row of ``W (P, n_params)``: ``(P,)`` [s]."""
        return sum_rewards(self.evaluate_matrix(task, W))

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "workers": self.workers}


class SerialBackend(Backend):
    """In this process, one thread: the whole ``P x N`` batch in one :func:`simulate` call."""

    name = "serial"

    def __init__(self) -> None:
        self.workers = 1

    def evaluate_matrix(self, task: Task, W: np.ndarray) -> np.ndarray:
        return reward_matrix(task, W, threads=1)


class ThreadBackend(Backend):
    """In this process on ``workers`` numba threads (0: every core); no start-up cost."""

    name = "threads"

    def __init__(self, workers: int = 0) -> None:
        self.workers = _resolve_workers(workers)

    def evaluate_matrix(self, task: Task, W: np.ndarray) -> np.ndarray:
        return reward_matrix(task, W, threads=self.workers)


# --- the process pool ------------------------------------------------------------------------

#: Worker-side copy of the objective's constant part, set once by the pool initializer.
_WORKER: dict[str, Any] = {}


def _init_worker(key: str, starts: np.ndarray, config: ObjectiveConfig) -> None:
    # Ctrl-C goes to the whole process group; the parent alone handles it (it checkpoints and
    # shuts the pool down), so workers ignore it instead of printing tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A parent killed outright (SIGKILL) cannot shut its pool down: leave with it.
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_with, args=(parent.sentinel,), daemon=True).start()
    _WORKER["key"] = key
    _WORKER["starts"] = starts
    _WORKER["config"] = config


def _exit_with(sentinel: int) -> None:
    multiprocessing.connection.wait([sentinel])
    os._exit(0)


def _run_chunk(key: str, horizon: float, W_rows: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Worker: per-start rewards of ``W_rows`` on starts ``[lo, hi)``, ``(rows, hi - lo)``."""
    if _WORKER.get("key") != key:
        raise RuntimeError("worker holds a different task than the one requested")
    task = Task(_WORKER["starts"][lo:hi], horizon, _WORKER["config"])
    return reward_matrix(task, W_rows, threads=1)


def _resolve_workers(workers: int) -> int:
    if not (isinstance(workers, int | np.integer) and workers >= 0):
        raise ValueError(f"workers={workers!r} must be a non-negative integer (0: every core)")
    return int(workers) if workers > 0 else (os.cpu_count() or 1)


def plan_chunks(
    P: int, N: int, workers: int, *, min_chunk: int = 16
) -> list[tuple[int, int, int, int]]:
    """Split the ``P x N`` pairs into work items ``(row_lo, row_hi, start_lo, start_hi)``.

    Aims at no fewer than ``4 workers`` items (so that the dynamic hand-out balances early
    falls) of about ``min_chunk`` trajectories or more (so that the per-item overhead stays
    small).  The plan does not affect the result, only the speed.
    """
    target = 4 * workers
    n_blocks = max(1, min(N, math.ceil(target / max(P, 1))))
    block = math.ceil(N / n_blocks)
    rows = max(1, min(math.ceil(min_chunk / block), math.ceil(P * n_blocks / target)))
    items = []
    for r0 in range(0, P, rows):
        for s0 in range(0, N, block):
            items.append((r0, min(P, r0 + rows), s0, min(N, s0 + block)))
    return items


class ProcessPoolBackend(Backend):
    """A local pool of ``workers`` processes (0: one per core), the default backend.

    Parameters
    ----------
    workers : number of processes (0: ``os.cpu_count()``).
    context : ``"spawn"`` (default) or ``"forkserver"``; not ``"fork"``, which is unsafe with
        numba's threading layer and with threads in the parent.
    min_chunk : smallest work item, in trajectories, that :func:`plan_chunks` aims at.

    The pool starts lazily on the first :meth:`evaluate` and restarts only when the starts or
    the configuration change (a new horizon is sent with each work item).
    """

    name = "process"

    def __init__(self, workers: int = 0, *, context: str = "spawn", min_chunk: int = 16) -> None:
        if context not in ("spawn", "forkserver"):
            raise ValueError(f"context={context!r} is not allowed; choose 'spawn' or 'forkserver'")
        self.workers = _resolve_workers(workers)
        self.context = context
        self.min_chunk = int(min_chunk)
        self._pool: ProcessPoolExecutor | None = None
        self._key: str | None = None

    def _ensure_pool(self, task: Task) -> ProcessPoolExecutor:
        key = task.base_key()
        if self._pool is None or self._key != key:
            self.close()
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context(self.context),
                initializer=_init_worker,
                initargs=(key, task.starts, task.config),
            )
            self._key = key
        return self._pool

    def evaluate_matrix(self, task: Task, W: np.ndarray) -> np.ndarray:
        Wa = np.ascontiguousarray(np.asarray(W, dtype=np.float64))
        if Wa.ndim != 2 or Wa.shape[1] != task.config.spec.n_params:
            raise ValueError(f"W has shape {Wa.shape}; expected (P, {task.config.spec.n_params})")
        P, N = Wa.shape[0], task.n_starts
        pool = self._ensure_pool(task)
        key = task.base_key()
        out = np.full((P, N), np.nan)
        futures: dict[Future[np.ndarray], tuple[int, int, int, int]] = {}
        try:
            for item in plan_chunks(P, N, self.workers, min_chunk=self.min_chunk):
                r0, r1, s0, s1 = item
                futures[pool.submit(_run_chunk, key, task.horizon, Wa[r0:r1], s0, s1)] = item
            done, _ = wait(futures, return_when=FIRST_EXCEPTION)
            for fut in done:
                exc = fut.exception()
                if exc is not None:
                    raise exc
            for fut, (r0, r1, s0, s1) in futures.items():
                # Placed by index: the assembled matrix does not depend on completion order.
                out[r0:r1, s0:s1] = fut.result()
        except BaseException:
            # Interrupted or failed: drop queued work and the pool (it may be broken).
            for fut in futures:
                fut.cancel()
            self._terminate()
            raise
        return out

    def _terminate(self) -> None:
        pool, self._pool, self._key = self._pool, None, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)

    def close(self) -> None:
        """Shut the pool down (idempotent)."""
        pool, self._pool, self._key = self._pool, None, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "workers": self.workers, "context": self.context}


def evaluate_population(task: Task, W: np.ndarray, backend: Backend | None = None) -> np.ndarray:
    """``R(w, X0, T)`` for every row of ``W (P, n_params)``: ``(P,)`` rewards [s] (maximised).

    ``backend`` decides where the simulations run (default: in this process, one thread); every
    backend returns the same bits.
    """
    if backend is None:
        with SerialBackend() as serial:
            return serial.evaluate(task, W)
    return backend.evaluate(task, W)
