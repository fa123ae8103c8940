"""Where the objective is evaluated: one interface, several backends.

``backend.evaluate(task, W) -> (P,)`` computes ``R(w, X0, T)`` (:mod:`hopper.objective`) for a
population ``W (P, n_params)``; every backend returns the same bits for the same inputs.  A
backend is a context manager that owns its workers.  Backends: ``serial`` (this process) and
``process`` (a local pool of processes, the default, one per core); a distributed engine
implements the same :class:`~hopper.evaluate.backends.Backend` protocol.
"""

from hopper.evaluate.backends import (
    BACKENDS,
    Backend,
    ProcessPoolBackend,
    SerialBackend,
    make_backend,
)

__all__ = ["BACKENDS", "Backend", "ProcessPoolBackend", "SerialBackend", "make_backend"]
