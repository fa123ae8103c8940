"""Where the objective is evaluated: one interface, several backends.

``backend.evaluate(task, W) -> (P,)`` computes ``R(w, X0, T)`` (:mod:`hopper.objective`) for a
population ``W (P, n_params)``; every backend returns the same bits for the same inputs.  A
backend is a context manager that owns its workers.  Backends: ``serial`` (this process) and
``process`` (a local pool of processes, the default, one per core); a distributed engine
implements the same :class:`~hopper.evaluate.backends.Backend` protocol.
"""

from __future__ import annotations

from typing import Any

from hopper.evaluate.backends import (
    Backend,
    ProcessPoolBackend,
    SerialBackend,
    ThreadBackend,
)

__all__ = ["BACKENDS", "Backend", "ProcessPoolBackend", "SerialBackend", "make_backend"]


#: Backend names accepted by :func:`make_backend` (and ``hopper train --backend``).
BACKENDS = ("serial", "threads", "process", "dask")


def make_backend(name: str = "process", workers: int = 0, scheduler: str = "") -> Any:
    """A backend by name: ``serial``, ``threads``, ``process`` (default) or ``dask``.

    ``workers``: 0 means one per core (for ``dask`` without a scheduler: local worker
    processes; with one: how many workers to wait for).  ``scheduler``: a Dask scheduler
    address ``tcp://HOST:PORT``; empty starts a local cluster.
    """
    if name == "dask":
        from hopper.evaluate.dask_backend import DaskBackend

        return DaskBackend(scheduler or None, workers=workers or None)
    if scheduler:
        raise ValueError(f"scheduler={scheduler!r} needs backend 'dask', not {name!r}")
    if name == "serial":
        return SerialBackend()
    if name == "threads":
        return ThreadBackend(workers)
    if name == "process":
        return ProcessPoolBackend(workers)
    raise ValueError(f"backend={name!r} is not known; choose one of {list(BACKENDS)}")
