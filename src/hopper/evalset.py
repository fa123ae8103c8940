"""The frozen held-out evaluation set of ``spec/metric.md`` §1.

``N = 10,000`` starts drawn once from the paper's drop distribution (§5.3, ``spec/model.md`` §7)
with a fixed seed and stored in the package as ``data/eval_set_v1.npz``.  Every ROS@T headline is
measured on this file, so the metric does not depend on numpy's random streams; the file's
SHA-256 is pinned here and checked on every load.  Training draws its starts from other seeds;
nothing trains on this set.

File layout (``np.load(..., allow_pickle=False)``):

* ``body_angle`` (N,) float64: phi [rad], U[-pi, pi];
* ``hip_angle`` (N,) float64: phi - theta [rad], U[-pi/2 + 0.25, pi/2 - 0.25];
* ``states_tedrake`` (N, 12) float64: the full initial states on the ``tedrake`` preset;
* ``seed`` () int64: the seed of ``numpy.random.default_rng`` that drew the angles;
* ``meta`` () unicode: JSON describing the distribution and the generator.

``scripts/make_eval_set.py`` regenerates the file; :func:`write_eval_set` writes it with fixed
zip timestamps so the same angles always give the same bytes (and the same hash).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.initial_conditions import (
    BODY_ANGLE_RANGE,
    HIP_ANGLE_RANGE,
    drop_states,
    sample_angles,
)
from hopper.io import atomic_path, file_sha256
from hopper.params import PRESETS, ModelParams
from hopper.starts import StartSet, random_starts

#: Version of the frozen set; a new set gets a new file name, never a new content under this one.
EVAL_SET_VERSION = 1
#: Number of starts (metric.md §1).
EVAL_SET_SIZE = 10_000
#: Seed of ``numpy.random.default_rng`` that drew the angles (body angles first, then hip
#: angles, as :func:`hopper.initial_conditions.sample_angles` does).
EVAL_SET_SEED = 20021005
#: The packaged file.
EVAL_SET_PATH = Path(__file__).resolve().parent / "data" / f"eval_set_v{EVAL_SET_VERSION}.npz"
#: SHA-256 of the packaged file's bytes.
EVAL_SET_SHA256 = "ab4f9f04d432246a55d05f49db1bf17352318884931abc529ccb2a0a4e4f064f"

# Stored states are compared with the ones regenerated from the angles: the same formula
# (model.md §7) on the same inputs; a larger difference means the initial-condition geometry
# has changed since the set was frozen.
_STATE_TOLERANCE = 1e-12
# A fixed timestamp in the zip entries (the earliest the format allows) makes the bytes a pure
# function of the arrays.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True, eq=False)
class EvalSet(StartSet):
    """The frozen evaluation set, with states for one model: a :class:`~hopper.starts.StartSet`
    plus the file's metadata.

    Attributes
    ----------
    body_angle, hip_angle : (N,) phi and phi - theta [rad].
    states : (N, 12) initial states on the requested model.
    source : what a report records about its starts (metric.md §1): kind, version, file name,
        ``n``, seed and the file's SHA-256.
    seed : seed that drew the angles.
    sha256 : SHA-256 of the data file (hex).
    states_tedrake : (N, 12) the stored states on the ``tedrake`` preset.
    path : the data file.
    version : format version.
    """

    seed: int
    sha256: str
    states_tedrake: np.ndarray
    path: Path
    version: int = EVAL_SET_VERSION


def generate_eval_set(seed: int = EVAL_SET_SEED, n: int = EVAL_SET_SIZE) -> dict[str, np.ndarray]:
    """The arrays of the evaluation set drawn with ``seed`` (see the module docstring)."""
    rng = np.random.default_rng(seed)
    phi, alpha = sample_angles(n, rng)
    meta = {
        "format": f"hopper-eval-set-{EVAL_SET_VERSION}",
        "n": int(n),
        "seed": int(seed),
        "generator": "numpy.random.default_rng(seed) (PCG64); body angles drawn first, "
        "then hip angles, one uniform call each",
        "distribution": {
            "body_angle": {"law": "uniform", "range": list(BODY_ANGLE_RANGE), "unit": "rad"},
            "hip_angle": {"law": "uniform", "range": list(HIP_ANGLE_RANGE), "unit": "rad"},
            "source": "Tedrake & Seung 2002, section 5.3; spec/model.md section 7",
        },
        "states_tedrake": "drop_states(body_angle, hip_angle) on the tedrake preset: "
        "velocities 0, r = r_s0, a = 0, whole-robot COM at rest at (0, 2.0 m)",
    }
    return {
        "body_angle": phi,
        "hip_angle": alpha,
        "states_tedrake": drop_states(phi, alpha, PRESETS["tedrake"]),
        "seed": np.array(seed, dtype=np.int64),
        "meta": np.array(json.dumps(meta, sort_keys=True)),
    }


def write_eval_set(path: str | os.PathLike[str], arrays: dict[str, np.ndarray]) -> str:
    """Write ``arrays`` as an uncompressed ``.npz`` with fixed timestamps; returns its SHA-256.

    ``np.savez`` stamps each zip entry with the current time, so two runs would differ in bytes;
    here every entry carries the same fixed date, and the bytes depend on the arrays alone.
    """
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, mode="w", compression=zipfile.ZIP_STORED) as zf:
            for name, value in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(value), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_STORED
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())
        digest = file_sha256(tmp)
        # A data file for everyone to read (the temporary file is created private).
        os.chmod(tmp, 0o644)
    return digest


def load_eval_set(
    model: ModelParams | None = None,
    *,
    path: str | os.PathLike[str] | None = None,
    expected_sha256: str | None = EVAL_SET_SHA256,
) -> EvalSet:
    """Load the frozen evaluation set and build its initial states for ``model``.

    Parameters
    ----------
    model : plant the states are built for (default: the ``tedrake`` preset).  On ``tedrake``
        the stored states are used as they are; otherwise they are rebuilt from the stored
        angles with :func:`hopper.initial_conditions.drop_states`.
    path : data file (default: the packaged ``eval_set_v1.npz``).
    expected_sha256 : the hash the file must have (default: the pinned one); ``None`` skips the
        check (for inspecting a candidate file).

    Raises
    ------
    ValueError
        If the file is missing or unreadable, its hash differs from ``expected_sha256``, an
        array is malformed, or the stored states disagree with the stored angles.
    """
    model = model if model is not None else PRESETS["tedrake"]
    p = Path(path) if path is not None else EVAL_SET_PATH
    try:
        digest = file_sha256(p)
    except OSError as exc:
        raise ValueError(f"{p}: cannot read the evaluation set ({exc})") from None
    if expected_sha256 is not None and digest != expected_sha256:
        raise ValueError(
            f"{p}: SHA-256 {digest} differs from the pinned {expected_sha256}; the frozen "
            "evaluation set has been altered (regenerate it with scripts/make_eval_set.py)"
        )
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: np.array(z[k]) for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{p}: not a readable evaluation set ({exc})") from None
    missing = {"body_angle", "hip_angle", "states_tedrake", "seed"} - set(arrays)
    if missing:
        raise ValueError(f"{p}: missing arrays {sorted(missing)}")
    phi = np.asarray(arrays["body_angle"], dtype=np.float64)
    alpha = np.asarray(arrays["hip_angle"], dtype=np.float64)
    stored = np.asarray(arrays["states_tedrake"], dtype=np.float64)
    n = phi.shape[0] if phi.ndim == 1 else -1
    if phi.ndim != 1 or alpha.shape != phi.shape or stored.shape != (n, 12):
        raise ValueError(
            f"{p}: body_angle {phi.shape}, hip_angle {alpha.shape} and states_tedrake "
            f"{stored.shape} must be (N,), (N,) and (N, 12)"
        )
    rebuilt_tedrake = drop_states(phi, alpha, PRESETS["tedrake"])
    if not np.allclose(rebuilt_tedrake, stored, rtol=0.0, atol=_STATE_TOLERANCE):
        worst = float(np.max(np.abs(rebuilt_tedrake - stored)))
        raise ValueError(
            f"{p}: stored states differ from drop_states(body_angle, hip_angle) by up to "
            f"{worst:.3g}; the initial-condition geometry (model.md §7) has changed"
        )
    states = stored.copy() if model == PRESETS["tedrake"] else drop_states(phi, alpha, model)
    for a in (phi, alpha, stored, states):
        a.setflags(write=False)
    seed = int(arrays["seed"])
    source: dict[str, Any] = {
        "source": "frozen evaluation set",
        "version": EVAL_SET_VERSION,
        "file": p.name,
        "n": int(phi.shape[0]),
        "seed": seed,
        "sha256": digest,
    }
    return EvalSet(
        body_angle=phi,
        hip_angle=alpha,
        states=states,
        source=source,
        seed=seed,
        sha256=digest,
        states_tedrake=stored,
        path=p,
    )


#: Seed of the starts used in place of the frozen set when it cannot be loaded: a stream apart
#: from every training stream and from the frozen set's own seed.
FALLBACK_EVAL_SEED = 20020502


def frozen_starts(n: int | None = None, model: ModelParams | None = None) -> StartSet:
    """The first ``n`` starts of the frozen evaluation set (all of it when ``n`` is None).

    The description is the set's, with ``subset = "first n of N"`` and ``n`` when ``n < N``
    (:meth:`hopper.starts.StartSet.first`).  For the commands and scripts where a missing set
    is an error; :func:`first_frozen_starts` falls back to random starts instead.

    Raises
    ------
    ValueError
        If the set cannot be loaded (see :func:`load_eval_set`) or ``n`` is not in ``[1, N]``.
    """
    es = load_eval_set(model)
    if n is None:
        return es
    if not 1 <= n <= es.n:
        raise ValueError(f"n={n!r}: the frozen evaluation set has {es.n} starts")
    return es.first(n)


def first_frozen_starts(n: int, model: ModelParams | None = None) -> StartSet:
    """The first ``n`` starts of the frozen evaluation set, for training reports.

    The description is the set's with ``used = n`` (the whole set's ``n`` kept).  If the frozen
    set cannot be loaded, or has fewer than ``n`` starts, ``n`` starts drawn with
    :data:`FALLBACK_EVAL_SEED` are used instead, and the description says so and why
    (metric.md §1: nothing trains on either).
    """
    try:
        es = load_eval_set(model)
        if n > es.n:
            raise ValueError(f"eval.n = {n}: the frozen set has only {es.n} starts")
        return es.first(n, {**es.describe(), "used": n})
    except (ImportError, ValueError) as exc:
        st = random_starts(n, FALLBACK_EVAL_SEED, model)
        source = {
            "source": "fallback: random starts (the frozen evaluation set was not available)",
            "reason": str(exc),
            "seed": FALLBACK_EVAL_SEED,
            "n": n,
            "used": n,
        }
        return StartSet(st.body_angle, st.hip_angle, st.states, source)
