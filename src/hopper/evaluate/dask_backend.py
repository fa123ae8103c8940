"""Evaluation over a Dask distributed cluster (``pip install hopper[dask]``).

:class:`DaskBackend` implements the :class:`~hopper.evaluate.backends.Backend` protocol on a
``dask.distributed`` cluster: either a local cluster of worker processes that the backend starts
and owns, or an external scheduler (``tcp://HOST:8786``) with workers on other machines.

How the work is cut, and why the bits do not change
---------------------------------------------------
As in the local process pool, the objective's constant part (the starts and the configuration,
:meth:`hopper.objective.Task.base_key`) is sent to the cluster once, as one task with a content
key; the training loop evaluates the same starts at a growing horizon (paper §5.2), so a new
horizon does not send the starts again.  Each work item carries only a few weight rows, the
horizon and a block of start indices, and returns that block of the ``(P, N)`` per-start matrix
(:func:`hopper.objective.reward_matrix`).  The blocks are gathered in a fixed order, placed by
index, and the matrix is reduced with :func:`hopper.objective.sum_rewards`, the function every
backend uses.  A trajectory's numbers depend only on its own start and weights, never on the
batch it ran in, so the result is the same as :class:`~hopper.evaluate.backends.SerialBackend`'s
to the last bit -- on one machine, or on machines with the same CPU architecture and the same
versions of NumPy, numba and the C library (the kernel's ``sin``/``cos`` come from the C math
library).

Faults
------
* A worker lost in the middle of an evaluation: the scheduler runs its unfinished work items
  again on the remaining workers (and recomputes the task data if it held the only copy); the
  items are pure functions of their inputs, so the result does not change.
* A scheduler that cannot be reached: :class:`ClusterError` (a :class:`ConnectionError`) naming
  the address and the time waited, after at most about ``connect_timeout`` seconds.
* The scheduler lost during an evaluation, or no worker left for ``no_worker_timeout`` seconds:
  :class:`ClusterError`.  The training loop checkpoints after every stage and periodically, and
  a resumed run computes exactly what the uninterrupted one would have (:mod:`hopper.train`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import os
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from hopper.controllers import Controller
from hopper.evaluate.backends import Backend, plan_chunks
from hopper.integrate import RewardParams, SimulationResult, SuccessParams, simulate
from hopper.objective import ObjectiveConfig, Task, reward_matrix
from hopper.params import ModelParams
from hopper.world import World

__all__ = ["DEFAULT_PORT", "ClusterError", "DaskBackend"]

#: The port ``dask scheduler`` listens on by default.
DEFAULT_PORT = 8786

#: How often a waiting evaluation looks at the cluster's health [s].
_POLL_SECONDS = 1.0
#: How often the number of worker threads (which shapes the work items) is asked again [s].
_WORKERS_REFRESH_SECONDS = 5.0


class ClusterError(ConnectionError):
    """The Dask cluster cannot be reached, has no workers, or was lost during an evaluation."""


def _require_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "the dask backend needs dask.distributed; install it with "
            "`pip install 'hopper[dask]'` (or `pip install 'dask[distributed]'`)"
        ) from exc
    return distributed


# --- functions that run on the workers --------------------------------------------------------
# Module-level functions, so that Dask pickles them by reference: the workers import them from
# the installed ``hopper`` package (which is why every machine needs ``hopper[dask]``).


def _task_data(starts: np.ndarray, config: ObjectiveConfig) -> tuple[np.ndarray, ObjectiveConfig]:
    """Worker: hold the objective's constant part (the result is what dependents receive)."""
    return starts, config


def _run_block(
    data: tuple[np.ndarray, ObjectiveConfig],
    horizon: float,
    W_rows: np.ndarray,
    lo: int,
    hi: int,
) -> np.ndarray:
    """Worker: per-start rewards of ``W_rows (r, n_params)`` on starts ``[lo, hi)``.

    Returns ``(r, hi - lo)``.
    """
    starts, config = data
    return reward_matrix(Task(starts[lo:hi], horizon, config), W_rows, threads=1)


def _simulate_block(
    x0: np.ndarray,
    controller: Controller,
    weight_index: np.ndarray | None,
    options: dict[str, Any],
) -> SimulationResult:
    """Worker: :func:`hopper.integrate.simulate` on one block of starts, one thread."""
    return simulate(x0, controller, weight_index=weight_index, threads=1, **options)


def _warm_up() -> float:
    """Worker: run the compiled kernel once (numba compiles it, or loads its cache) [s taken]."""
    from hopper.controllers import RaibertController
    from hopper.initial_conditions import drop_states

    t0 = time.perf_counter()
    x0 = drop_states(np.array([0.05]), np.array([0.1]))
    cfg = ObjectiveConfig()
    reward_matrix(Task(x0, 10 * cfg.dt, cfg), np.zeros((1, cfg.spec.n_params)), threads=1)
    simulate(x0, RaibertController(), dt=cfg.dt, horizon=10 * cfg.dt, threads=1)
    return time.perf_counter() - t0


# --- connecting --------------------------------------------------------------------------------


def _probe_scheduler(address: str, timeout: float) -> dict[str, Any]:
    """Connect to ``address``, ask who it is, and return its identity, within ``timeout`` [s].

    ``distributed.Client``'s own timeout bounds the TCP connection but not the handshake, so a
    server that accepts and never answers would block it for ever; this probe runs the same
    handshake under a hard deadline, in its own thread and event loop.
    """
    from distributed.comm import connect

    async def ask() -> dict[str, Any]:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            reply = await comm.read()
        finally:
            await comm.close()
        if not isinstance(reply, dict):
            raise OSError(f"unexpected reply {type(reply).__name__}")
        return reply

    result: dict[str, Any] = {}

    def target() -> None:
        try:
            result["identity"] = asyncio.run(asyncio.wait_for(ask(), timeout + 1.0))
        except BaseException as exc:
            result["error"] = exc

    thread = threading.Thread(target=target, name="hopper-dask-probe", daemon=True)
    thread.start()
    thread.join(timeout + 3.0)
    if thread.is_alive() or "identity" not in result:
        exc = result.get("error")
        if exc is None or isinstance(exc, asyncio.TimeoutError | TimeoutError):
            why = "no answer"
        else:
            why = f"{type(exc).__name__}: {exc}"
        raise ClusterError(
            f"cannot reach a dask scheduler at {address!r} within connect_timeout={timeout:g} s "
            f"({why}); start one with `dask scheduler` and check the address and the firewall"
        ) from (exc if isinstance(exc, Exception) else None)
    identity = result["identity"]
    if identity.get("type") not in ("Scheduler",):
        raise ClusterError(
            f"{address!r} answers as a {identity.get('type', 'non-dask')!s} server, not a dask "
            "scheduler; pass the scheduler's address (the one `dask scheduler` prints)"
        )
    return identity


# --- the backend -------------------------------------------------------------------------------


class DaskBackend(Backend):
    """Evaluate ``R(w, X0, T)`` on a Dask distributed cluster (local or remote).

    Parameters
    ----------
    scheduler : address of a running scheduler, ``"tcp://HOST:PORT"`` (``"HOST:PORT"`` means
        TCP); ``None`` starts a local cluster on 127.0.0.1 that this backend owns and shuts
        down in :meth:`close`.
    workers : with ``scheduler=None``, the number of local worker processes (one thread each;
        default ``os.cpu_count()``); with a scheduler address, how many workers to wait for
        before the first evaluation (default 1).
    connect_timeout : bound on reaching the scheduler and on waiting for ``workers`` workers [s].
    chunk_size : smallest work item, in trajectories, that the planner aims at
        (:func:`hopper.evaluate.backends.plan_chunks`); a Dask task costs a few milliseconds
        (``benchmarks/bench_dask.py``), so items are larger than the process pool's.  Does
        not affect the result.
    retries : how many times a work item that raised is run again (a lost worker's items are
        rerun by the scheduler whatever this is).
    no_worker_timeout : an evaluation that has no worker to run on for this long raises
        :class:`ClusterError` instead of waiting for ever [s].
    warm_up : run the kernel once on every worker at connection, so that numba's first-call
        compilation (slow without a cache) is not charged to the first evaluation.

    Raises
    ------
    ClusterError
        When the scheduler cannot be reached or has too few workers within ``connect_timeout``.
    """

    name = "dask"

    def __init__(
        self,
        scheduler: str | None = None,
        *,
        workers: int | None = None,
        connect_timeout: float = 10.0,
        chunk_size: int = 32,
        retries: int = 2,
        no_worker_timeout: float = 120.0,
        warm_up: bool = True,
    ) -> None:
        distributed = _require_distributed()
        if scheduler is not None and not (isinstance(scheduler, str) and scheduler.strip()):
            raise ValueError(
                f"scheduler={scheduler!r} must be an address such as 'tcp://HOST:{DEFAULT_PORT}' "
                "or None (a local cluster)"
            )
        if workers is not None and not (
            isinstance(workers, int | np.integer) and not isinstance(workers, bool) and workers >= 1
        ):
            raise ValueError(f"workers={workers!r} must be a positive integer or None")
        for label, value in (
            ("connect_timeout", connect_timeout),
            ("no_worker_timeout", no_worker_timeout),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label}={value!r} must be a positive number of seconds")
        if not (isinstance(chunk_size, int | np.integer) and chunk_size >= 1):
            raise ValueError(f"chunk_size={chunk_size!r} must be a positive integer")
        if not (isinstance(retries, int | np.integer) and retries >= 0):
            raise ValueError(f"retries={retries!r} must be a non-negative integer")

        self.connect_timeout = float(connect_timeout)
        self.chunk_size = int(chunk_size)
        self.retries = int(retries)
        self.no_worker_timeout = float(no_worker_timeout)
        self._cluster: Any = None
        self._client: Any = None
        self._task_key: str | None = None
        self._task_future: Any = None
        self.warm_up_seconds: dict[str, float] = {}

        if scheduler is None:
            n = int(workers) if workers is not None else (os.cpu_count() or 1)
            self._cluster = distributed.LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                # The scheduler serves its health and metrics pages even without a dashboard,
                # on 8787 unless told otherwise: a free port, so that clusters do not collide.
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
            )
            try:
                self._client = distributed.Client(
                    self._cluster, timeout=self.connect_timeout, set_as_default=False
                )
                self._client.wait_for_workers(n, timeout=max(self.connect_timeout, 60.0))
            except BaseException:
                self.close()
                raise
            self.address: str = self._cluster.scheduler_address
            self.owned = True
        else:
            address = scheduler.strip()
            if "://" not in address:
                address = f"tcp://{address}"
            self.address = address
            self.owned = False
            _probe_scheduler(address, self.connect_timeout)
            try:
                self._client = distributed.Client(
                    address, timeout=self.connect_timeout, set_as_default=False
                )
            except Exception as exc:
                raise ClusterError(
                    f"cannot connect to the dask scheduler at {address!r} within "
                    f"connect_timeout={self.connect_timeout:g} s ({type(exc).__name__}: {exc})"
                ) from exc
            need = int(workers) if workers is not None else 1
            try:
                self._client.wait_for_workers(need, timeout=self.connect_timeout)
            except TimeoutError as exc:
                have = self._n_threads()
                self.close()
                raise ClusterError(
                    f"the dask scheduler at {address!r} has {have} worker thread(s) after "
                    f"connect_timeout={self.connect_timeout:g} s; {need} worker(s) needed: start "
                    f"them with `dask worker {address}`"
                ) from exc
        self.workers: int = max(1, self._n_threads())
        self._workers_checked = time.monotonic()
        if warm_up:
            self.warm_up()

    # -- life cycle (the context manager and the reduction come from Backend) ---------------

    def close(self) -> None:
        """Disconnect; shut down the local cluster if this backend started it (idempotent).

        An external cluster keeps running (its workers and scheduler belong to whoever started
        them); only this client's data is released.
        """
        client, self._client = self._client, None
        cluster, self._cluster = self._cluster, None
        self._task_future = self._task_key = None
        if client is not None:
            try:
                client.close(timeout=self.connect_timeout)
            except Exception:
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=max(self.connect_timeout, 30.0))
            except Exception:
                pass

    @property
    def client(self) -> Any:
        """The ``distributed.Client`` (for inspection; the backend owns it)."""
        if self._client is None:
            raise RuntimeError("the dask backend is closed")
        return self._client

    def describe(self) -> dict[str, Any]:
        import dask
        import distributed

        return {
            "backend": self.name,
            "workers": self.workers,
            "scheduler": self.address,
            "local_cluster": self.owned,
            "dask": dask.__version__,
            "distributed": distributed.__version__,
        }

    def warm_up(self) -> dict[str, float]:
        """Run the kernel once on every current worker; returns seconds taken per worker."""
        out = self.client.run(_warm_up, on_error="return")
        self.warm_up_seconds = {k: float(v) for k, v in out.items() if isinstance(v, float)}
        return self.warm_up_seconds

    # -- health ----------------------------------------------------------------------------------

    def _n_threads(self) -> int:
        try:
            return int(sum(self.client.nthreads().values()))
        except Exception:
            return 0

    def _refresh_workers(self) -> int:
        """``self.workers``, asked of the scheduler at most every few seconds.

        Asking costs a round trip that also delays the next submission by one of the client's
        send intervals (~10 ms), too much for every simplex step; the count only shapes the
        plan of work items, never the result.
        """
        now = time.monotonic()
        if now - self._workers_checked >= _WORKERS_REFRESH_SECONDS:
            self.workers = max(1, self._n_threads())
            self._workers_checked = now
        return self.workers

    def _check_running(self) -> None:
        status = getattr(self.client, "status", "closed")
        if status != "running":
            raise ClusterError(
                f"lost the connection to the dask scheduler at {self.address!r} (client status "
                f"{status!r}); a training run can be resumed from its last checkpoint"
            )

    def _wait(self, futures: list[Any]) -> None:
        """Wait for every future; raise :class:`ClusterError` if the cluster goes away."""
        import distributed

        no_worker_since: float | None = None
        while True:
            try:
                # ``wait`` finds its client through the context (this one is not the default).
                with self.client.as_current():
                    distributed.wait(futures, timeout=_POLL_SECONDS)
                return
            except TimeoutError:
                pass
            self._check_running()
            if self._n_threads() == 0:
                now = time.monotonic()
                no_worker_since = now if no_worker_since is None else no_worker_since
                if now - no_worker_since >= self.no_worker_timeout:
                    raise ClusterError(
                        f"the dask scheduler at {self.address!r} has had no worker for "
                        f"{self.no_worker_timeout:g} s (no_worker_timeout); start workers with "
                        f"`dask worker {self.address}`"
                    )
            else:
                no_worker_since = None

    def _gather(self, futures: list[Any]) -> list[Any]:
        """Results of ``futures`` in their order; cluster loss becomes :class:`ClusterError`."""
        from distributed.client import FutureCancelledError, FuturesCancelledError

        try:
            self._wait(futures)
            return list(self.client.gather(futures))
        except (FutureCancelledError, FuturesCancelledError) as exc:
            raise ClusterError(
                f"dask cancelled the evaluation on {self.address!r} ({exc}); a training run can "
                "be resumed from its last checkpoint"
            ) from exc
        except BaseException:
            # Ctrl-C or a failure: take the remaining work items off the cluster.
            try:
                self.client.cancel(futures)
            except Exception:
                pass
            raise

    # -- the objective --------------------------------------------------------------------------

    def _task_data_future(self, task: Task) -> Any:
        """The cluster-side copy of ``task``'s starts and configuration (sent once per key)."""
        key = task.base_key()
        if self._task_future is None or self._task_key != key:
            self._task_future = None  # release the previous task's data
            self._task_future = self.client.submit(
                _task_data,
                task.starts,
                task.config,
                key=f"hopper-task-{key[:40]}",
                pure=False,
                retries=self.retries,
            )
            self._task_key = key
        return self._task_future

    def evaluate_matrix(self, task: Task, W: np.ndarray) -> np.ndarray:
        """``(P, n_params)`` weights -> ``(P, N)`` per-start rewards [s]."""
        n_params = task.config.spec.n_params
        Wa = np.ascontiguousarray(np.asarray(W, dtype=np.float64))
        if Wa.ndim != 2 or Wa.shape[1] != n_params or Wa.shape[0] < 1:
            raise ValueError(f"W has shape {np.shape(W)}; expected (P>=1, {n_params})")
        if not np.all(np.isfinite(Wa)):
            raise ValueError("W contains non-finite weights")
        self._check_running()
        P, N = Wa.shape[0], task.n_starts
        self._refresh_workers()
        data = self._task_data_future(task)
        items = plan_chunks(P, N, self.workers, min_chunk=self.chunk_size)
        futures = [
            self.client.submit(
                _run_block,
                data,
                task.horizon,
                Wa[r0:r1],
                s0,
                s1,
                pure=False,
                retries=self.retries,
            )
            for r0, r1, s0, s1 in items
        ]
        blocks = self._gather(futures)
        out = np.full((P, N), np.nan)
        for (r0, r1, s0, s1), block in zip(items, blocks, strict=True):
            # Placed by index: the matrix does not depend on where or when a block ran.
            out[r0:r1, s0:s1] = block
        return out

    # -- plain simulations (ROS evaluation, maps) ----------------------------------------------

    def simulate(
        self,
        x0: np.ndarray,
        controller: Controller,
        *,
        model: ModelParams | None = None,
        dt: float = 1e-4,
        horizon: float = 5.0,
        reward: RewardParams | None = None,
        record_every: int = 0,
        weight_index: np.ndarray | None = None,
        threads: int = 1,
        upright_horizons: Sequence[float] | None = None,
        success: SuccessParams | None = None,
        stop_on: str = "com",
        world: World | None = None,
    ) -> SimulationResult:
        """:func:`hopper.integrate.simulate` with the starts spread over the cluster.

        Same arguments and the same bits as :func:`hopper.integrate.simulate`, so it can stand
        in for it in the ROS evaluation and the maps; ``threads`` is accepted for that reason
        and ignored (each worker runs one thread).  Each block of starts is sent once, with the
        controller (a few kilobytes); the blocks are concatenated in order.

        Returns
        -------
        :class:`hopper.integrate.SimulationResult` for all ``B`` starts.
        """
        del threads
        X = np.ascontiguousarray(np.asarray(x0, dtype=np.float64))
        single = X.ndim == 1
        X2 = X.reshape(1, -1) if single else X
        B = X2.shape[0]
        widx = None
        if weight_index is not None:
            widx = np.asarray(weight_index, dtype=np.int64).reshape(-1)
            if widx.shape[0] != B:
                raise ValueError(
                    f"weight_index has shape {np.shape(weight_index)}; expected ({B},)"
                )
        options: dict[str, Any] = {
            "model": model,
            "dt": dt,
            "horizon": horizon,
            "reward": reward,
            "record_every": record_every,
            "upright_horizons": upright_horizons,
            "success": success,
            "stop_on": stop_on,
            "world": world,
        }
        if B == 0 or single:
            return simulate(x0, controller, weight_index=weight_index, threads=1, **options)
        self._check_running()
        self._refresh_workers()
        # About 8 items per thread for balance (early falls finish early), none below chunk_size.
        block = max(self.chunk_size, math.ceil(B / (8 * self.workers)))
        bounds = [(lo, min(B, lo + block)) for lo in range(0, B, block)]
        futures = [
            self.client.submit(
                _simulate_block,
                X2[lo:hi],
                controller,
                None if widx is None else widx[lo:hi],
                options,
                pure=False,
                retries=self.retries,
            )
            for lo, hi in bounds
        ]
        parts: list[SimulationResult] = self._gather(futures)
        return _concatenate(parts)


def _concatenate(parts: list[SimulationResult]) -> SimulationResult:
    """One :class:`SimulationResult` from results on consecutive blocks of starts."""
    first = parts[0]
    # Arrays of the same value for every block; the other arrays hold one row per start, and
    # what is not an array (step, horizon, settings) is the same for every block.
    shared = {"times", "upright_horizons"}
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(first):
        values = [getattr(p, f.name) for p in parts]
        if f.name not in shared and isinstance(values[0], np.ndarray):
            changes[f.name] = np.concatenate(values, axis=0)
    return dataclasses.replace(first, **changes)
