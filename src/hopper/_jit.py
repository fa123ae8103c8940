"""The one place that chooses the compiler and where its cache lives.

Numba compiles the kernel for the CPU.  With ``NUMBA_DISABLE_JIT=1`` numba's decorators return
the plain Python functions, so the same code runs (slowly) as ordinary Python: the tests use that
to check that the kernel is importable and correct without the compiler.

No ``fastmath``: results must be bit-identical however the batch is split (IEEE semantics, no
re-association or contraction into fused multiply-adds).

Caching: numba's on-disk cache is keyed by the source file of each compiled entry point only, so
after an edit of a callee in another module (say the controller) a cached caller would keep the
old code.  The cache directory is therefore keyed by a hash of every kernel source file; a change
anywhere in the kernel compiles afresh.  ``NUMBA_CACHE_DIR`` set by the user is respected.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numba
from numba import njit, prange  # noqa: F401  (re-exported)

#: Threads numba may use (its NUMBA_NUM_THREADS: all cores unless the user says otherwise).
MAX_THREADS: int = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]

JIT_DISABLED = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")

_PACKAGE_DIR = Path(__file__).resolve().parent
_KERNEL_SOURCES = (
    "_jit.py",
    "params.py",
    "state.py",
    "dynamics.py",
    "observe.py",
    "integrate.py",
    "adaptive.py",
    "controllers/kernel.py",
    "controllers/raibert.py",
    "controllers/network.py",
    "controllers/mlp.py",
    "controllers/ranges.py",
    "world.py",
    "sensing.py",
)


def _kernel_hash() -> str:
    h = hashlib.sha256()
    for name in _KERNEL_SOURCES:
        path = _PACKAGE_DIR / name
        h.update(name.encode())
        if path.exists():
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _choose_cache_dir() -> str | None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    key = _kernel_hash()
    candidates = [
        _PACKAGE_DIR / "__pycache__" / "numba" / key,
        Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "hopper" / "numba" / key,
    ]
    for c in candidates:
        try:
            c.mkdir(parents=True, exist_ok=True)
            probe = c / ".probe"
            probe.touch()
            probe.unlink()
            return str(c)
        except OSError:
            continue
    return None


_cache_dir = _choose_cache_dir()
if _cache_dir is not None:
    numba.config.CACHE_DIR = _cache_dir  # type: ignore[attr-defined]


def njit_noalloc(fn: Any = None, **options: Any) -> Any:
    """``numba.njit(cache=True)`` for a kernel function that allocates no array (views of its
    arguments are fine): numba's reference counting (NRT) is switched off in it, so the arrays
    passed to it and to the functions it calls cost no atomic increments and decrements.  In
    the adaptive integrator those were half of the CPU time (``NRT_decref`` under ``perf``);
    the arithmetic, and so every bit of the results, is the same.  A function that allocates
    fails to compile under it.  Use as ``@njit_noalloc`` or ``@njit_noalloc(inline="always")``.
    """
    options = {"cache": True, **options, "_nrt": False}
    if fn is None:
        return njit(**options)
    return njit(**options)(fn)


def run_batch(serial: Any, threaded: Any, inputs: tuple, outputs: tuple, *, threads: int) -> None:
    """Run a batched driver: ``serial(inputs, outputs)`` on one thread, else ``threaded`` on
    ``threads`` numba threads (0: every core), with the thread count restored afterwards.

    Both drivers call the same row function, so the outputs are the same bits either way.
    Small chunks: trajectories end at very different times, so rows are handed out finely.
    """
    n_rows = inputs[0].shape[0]
    if threads == 1 or n_rows <= 1:
        serial(inputs, outputs)
        return
    n_threads = MAX_THREADS if threads <= 0 else int(threads)
    previous = numba.get_num_threads()
    numba.set_num_threads(min(n_threads, MAX_THREADS))
    try:
        with numba.parallel_chunksize(4):
            threaded(inputs, outputs)
    finally:
        numba.set_num_threads(previous)
