"""Reference evaluations of the fixed controllers, shipped with the package and verified on use.

Raibert's controller and the shipped ``learned`` have fixed weights, so a reproduction would
measure them to the same bits every time: with the default budget that is about a third of
``make run``'s wall time.  The package ships those measurements
(``hopper/data/reference/<step>-<key>.npz``, each the ``evaluation/<label>.npz`` or
``<label>_dt_half.npz`` a reproduction wrote, named by the step and the first 16 hex digits of
the SHA-256 of its configuration: controller with its weight file's hash, the starts' hash,
horizons, step, plant, criterion, integrator).  A step whose configuration has one re-simulates
every :data:`VERIFY_STRIDE`-th start and uses the file only if each of those starts gives the
same bits in every per-start array; otherwise (another compiler or CPU, changed code) it measures
everything, as without a reference.  ``hopper reproduce --fresh-references`` always measures.

``scripts/ship_references.py OUT`` writes the files from a reproduction's output directory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ros import Evaluation
from hopper.io import file_sha256, read_json, write_json
from hopper.reproduce.budgets import LEARNED, RAIBERT

__all__ = [
    "REFERENCE_DIR",
    "VERIFY_STRIDE",
    "Verification",
    "reference_name",
    "reference_path",
    "verify_reference",
    "write_references",
]

#: Where the package keeps its reference evaluations.
REFERENCE_DIR = Path(__file__).resolve().parents[1] / "data" / "reference"
#: Every k-th start is re-simulated to verify a reference (200 of the 10,000 frozen starts).
VERIFY_STRIDE = 50
#: The per-start arrays a verification compares, bit for bit.
_COMPARED = (
    "t_fall", "fell", "cause", "min_body_height", "success", "body_clear", "t_clear",
    "t_upright", "revolutions",
)  # fmt: skip


def reference_name(step: str, key: str) -> str:
    """The file name of step ``step``'s reference for configuration key ``key``."""
    return f"{step}-{key[:16]}.npz"


def reference_path(step: str, key: str, directory: Path | None = None) -> Path | None:
    """The reference file of step ``step`` with configuration key ``key`` in ``directory``
    (default :data:`REFERENCE_DIR`), if there is one."""
    path = (REFERENCE_DIR if directory is None else directory) / reference_name(step, key)
    return path if path.is_file() else None


@dataclass(frozen=True)
class Verification:
    """The outcome of re-simulating a reference's sample of starts.

    ``rows``: the starts re-simulated (indices into the reference's starts); ``mismatched``:
    the names of the per-start arrays that differ on them (empty: verified).
    """

    rows: np.ndarray
    mismatched: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.mismatched

    def to_dict(self) -> dict[str, Any]:
        return {
            "starts_resimulated": int(self.rows.size),
            "stride": VERIFY_STRIDE,
            "mismatched": list(self.mismatched),
            "verified": self.ok,
        }


def _column(a: np.ndarray | None, rows: np.ndarray, per_start_axis: int) -> np.ndarray | None:
    if a is None:
        return None
    return np.take(np.asarray(a), rows, axis=per_start_axis)


def verify_reference(reference: Evaluation, fresh: Evaluation, rows: np.ndarray) -> Verification:
    """Compare ``reference`` at ``rows`` with ``fresh``, a new evaluation of exactly those starts.

    Arrays are compared bit for bit (NaN equal to NaN); a horizons or starts-count mismatch
    counts as a mismatch of everything.
    """
    rows = np.asarray(rows, dtype=np.int64)
    if tuple(reference.horizons) != tuple(fresh.horizons) or fresh.t_fall.shape[0] != rows.size:
        return Verification(rows, ("horizons or starts",))
    bad = []
    for name in _COMPARED:
        ref = getattr(reference, name)
        new = getattr(fresh, name)
        axis = 1 if np.ndim(ref) == 2 else 0
        a = _column(ref, rows, axis)
        if a is None or new is None:
            if (a is None) != (new is None):
                bad.append(name)
            continue
        if a.shape != np.shape(new) or not np.array_equal(a, new, equal_nan=a.dtype.kind == "f"):
            bad.append(name)
    return Verification(rows, tuple(bad))


def write_references(out: Path, directory: Path | None = None) -> list[Path]:
    """Copy the evaluations of Raibert's controller and of ``learned`` (and their dt/2 checks)
    from a reproduction's output directory ``out`` into ``directory`` (default
    :data:`REFERENCE_DIR`) as reference files, and list them in its ``index.json``.

    Raises ``ValueError`` if ``out`` lacks one of those steps.
    """
    import shutil

    target = REFERENCE_DIR if directory is None else directory
    target.mkdir(parents=True, exist_ok=True)
    index_path = target / "index.json"
    index: dict[str, Any] = (
        read_json(index_path) if index_path.is_file() else {"format": "hopper-references-1"}
    )
    entries: dict[str, Any] = dict(index.get("files", {}))
    written = []
    for label in (RAIBERT, LEARNED):
        for step in (f"evaluate-{label}", f"dtcheck-{label}"):
            stamp = out / "steps" / f"{step}.json"
            if not stamp.is_file():
                raise ValueError(f"{out}: no step {step!r} (run hopper reproduce there first)")
            rec = read_json(stamp)
            source = out / rec["outputs"][0]
            path = target / reference_name(step, rec["key"])
            shutil.copyfile(source, path)
            entries[path.name] = {
                "step": step,
                "key": rec["key"],
                "config": rec["config"],
                "sha256": file_sha256(path),
                "measured": rec.get("provenance", {}),
            }
            written.append(path)
    write_json(index_path, {**index, "files": dict(sorted(entries.items()))})
    return written
