"""An :class:`~hopper.analysis.ros.Evaluation` as one ``.npz`` file, and back.

The per-start arrays of :meth:`Evaluation.arrays` plus ``meta``, a JSON string with the
evaluation's description (controller, model, dt [s], horizons [s], the SHA-256 of the states,
confidence, threads, criterion, wall time [s]; the integrator's settings, ``numerics``, when it
is not RK4).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hopper.analysis.ros import Evaluation, json_ready
from hopper.io import read_npz, to_json, write_npz

__all__ = ["load_evaluation", "save_evaluation"]

_EVAL_META = (
    "controller", "model", "dt", "horizons", "states_sha256", "confidence", "threads", "criterion"
)  # fmt: skip


def save_evaluation(path: Path, ev: Evaluation) -> Path:
    """Write an :class:`Evaluation` (per-start arrays and its description) as one ``.npz``."""
    meta = {k: getattr(ev, k) for k in _EVAL_META}
    meta["wall_time"] = ev.wall_time
    # The integrator's settings when it is not RK4 (an RK4 file is as before they were kept).
    if ev.numerics is not None and ev.numerics.get("integrator", "rk4") != "rk4":
        meta["numerics"] = ev.numerics
    arrays = ev.arrays()
    arrays["meta"] = np.array(to_json(json_ready(meta), indent=None))
    return write_npz(path, **arrays)


def load_evaluation(path: Path) -> Evaluation:
    """Read an :class:`Evaluation` written by :func:`save_evaluation`."""
    z = read_npz(path)
    meta = json.loads(str(z["meta"][()]))
    half = "success_half" in z
    return Evaluation(
        controller=meta["controller"],
        model=meta["model"],
        dt=float(meta["dt"]),
        horizons=tuple(float(h) for h in meta["horizons"]),
        t_fall=z["t_fall"],
        fell=z["fell"].astype(np.bool_),
        cause=z["cause"],
        min_body_height=z["min_body_height"],
        success=z["success"].astype(np.bool_),
        body_clear=z["body_clear"].astype(np.bool_),
        states_sha256=str(meta["states_sha256"]),
        t_fall_half=z["t_fall_half"] if half else None,
        fell_half=z["fell_half"].astype(np.bool_) if half else None,
        success_half=z["success_half"].astype(np.bool_) if half else None,
        confidence=float(meta["confidence"]),
        threads=int(meta["threads"]),
        wall_time=float(meta["wall_time"]),
        criterion=str(meta.get("criterion", "com")),
        t_clear=z["t_clear"] if "t_clear" in z else None,
        t_upright=z["t_upright"] if "t_upright" in z else None,
        revolutions=z["revolutions"] if "revolutions" in z else None,
        numerics=meta.get("numerics"),
    )
