"""The one place that chooses the compiler.

Numba compiles the kernel for the CPU.  With ``NUMBA_DISABLE_JIT=1`` numba's decorators return
the plain Python functions, so the same code runs (slowly) as ordinary Python: the tests use that
to check that the kernel is importable and correct without the compiler.

No ``fastmath``: results must be bit-identical however the batch is split (IEEE semantics, no
re-association or contraction into fused multiply-adds).
"""

from __future__ import annotations

import os

from numba import njit, prange  # noqa: F401  (re-exported)

JIT_DISABLED = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")
