"""Start sets: initial states with where they came from (:class:`StartSet`).

One type for every set of starts: read from a file (``hopper evaluate --starts FILE``,
:func:`read_starts`), drawn at random (:func:`random_starts`), or the frozen evaluation set
(:mod:`hopper.evalset`).

A start is a pair ``(phi, phi - theta)`` [rad]; the full initial state follows from
:func:`hopper.initial_conditions.drop_states` (``spec/model.md`` §7).  Start files come in two
formats:

* ``.npz`` with 1-D float arrays ``body_angle`` and ``hip_angle`` of one length (other arrays
  are ignored), read without pickle;
* ``.csv`` with a header row naming the columns ``body_angle`` and ``hip_angle`` (other
  columns are ignored; blank lines and lines starting with ``#`` are skipped).

Every problem with a file is a ``ValueError`` naming the file and what is wrong.
"""

from __future__ import annotations

import csv
import hashlib
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.initial_conditions import HIP_ANGLE_RANGE, drop_states, sample_starts
from hopper.io import file_sha256, report_path
from hopper.params import ModelParams

COLUMNS = ("body_angle", "hip_angle")


@dataclass(frozen=True, eq=False)
class StartSet:
    """Initial states with a description of where they came from.

    Every start set of the project is one of these: read from a file (:func:`read_starts`),
    drawn at random (:func:`random_starts`), or the frozen evaluation set of ``spec/metric.md``
    §1 (:func:`hopper.evalset.load_eval_set`, whose :class:`~hopper.evalset.EvalSet` is a
    ``StartSet`` with the file's metadata; :func:`hopper.evalset.frozen_starts` and
    :func:`hopper.evalset.first_frozen_starts` give its first ``n``).

    Attributes
    ----------
    body_angle, hip_angle : (N,) phi and phi - theta [rad].
    states : (N, 12) initial states on the requested model (``spec/model.md`` §7).
    source : JSON-ready description of the set, written as ``"starts"`` in ``config.json``
        (``"source"`` says which kind: ``"file"``, ``"sampled"``, ``"frozen evaluation set"``).
    """

    body_angle: np.ndarray
    hip_angle: np.ndarray
    states: np.ndarray
    source: dict[str, Any]

    @property
    def n(self) -> int:
        return int(self.states.shape[0])

    @property
    def n_hip_out_of_range(self) -> int:
        """Starts whose hip angle lies outside the paper's range (the area of §3 assumes it)."""
        lo, hi = HIP_ANGLE_RANGE
        return int(np.count_nonzero((self.hip_angle < lo) | (self.hip_angle > hi)))

    @property
    def title(self) -> str:
        """One line naming the set, for report pages."""
        s = self.source
        if s["source"] == "frozen evaluation set":
            return (
                f"frozen evaluation set v{s['version']} ({s['n']} starts, "
                f"sha256 {s['sha256'][:12]}…)"
            )
        if s["source"] == "file":
            return f"{s['file']} ({s['n']} starts, sha256 {s['sha256'][:12]}…)"
        return f"{s['n']} random starts (seed {s['seed']})"

    def describe(self) -> dict[str, Any]:
        """What a report records about its starts: a copy of :attr:`source`."""
        return dict(self.source)

    def first(self, n: int, source: dict[str, Any] | None = None) -> StartSet:
        """The first ``n`` starts (views of these arrays), described by ``source``.

        The default description is this set's with ``subset = "first n of N"`` and ``n = n``
        added when ``n < N`` (unchanged when ``n = N``).

        Raises
        ------
        ValueError
            If ``n`` is not an integer in ``[0, N]``.
        """
        if not (isinstance(n, int | np.integer) and 0 <= n <= self.n):
            raise ValueError(f"n={n!r}: the start set has {self.n} starts")
        if source is None:
            source = self.describe()
            if n < self.n:
                source.update(subset=f"first {n} of {self.n}", n=int(n))
        return StartSet(self.body_angle[:n], self.hip_angle[:n], self.states[:n], source)


def states_sha256(states: np.ndarray) -> str:
    """SHA-256 of a batch of initial states (float64, C order): identifies a start set."""
    a = np.ascontiguousarray(np.asarray(states, dtype=np.float64))
    return hashlib.sha256(a.tobytes()).hexdigest()


def random_starts(n: int, seed: int, model: ModelParams | None = None) -> StartSet:
    """``n`` starts drawn from the paper's distribution (§5.3) with ``default_rng(seed)``.

    The angles come from :func:`hopper.initial_conditions.sample_starts` (body angles first,
    then hip angles), so the seed fixes the set bit for bit.
    """
    phi, alpha, states = sample_starts(n, np.random.default_rng(seed), model)
    source: dict[str, Any] = {
        "source": "sampled",
        "n": n,
        "seed": seed,
        "generator": "numpy.random.default_rng(seed); paper §5.3 distribution",
        "sha256": states_sha256(states),
    }
    return StartSet(phi, alpha, states, source)


def _read_npz(p: Path) -> dict[str, np.ndarray]:
    try:
        if p.is_file() and not zipfile.is_zipfile(p):
            raise ValueError("not an .npz archive (a zip file of .npy arrays)")
        with np.load(p, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise ValueError("not an .npz archive")
            missing = [c for c in COLUMNS if c not in z.files]
            if missing:
                raise ValueError(
                    f"{p}: missing array(s) {missing}; an .npz of starts needs 1-D arrays "
                    f"{list(COLUMNS)} (found {z.files})"
                )
            out = {}
            for c in COLUMNS:
                a = z[c]
                if a.dtype.kind not in "fiu":
                    raise ValueError(f"{p}: array {c!r} has dtype {a.dtype}; expected numbers")
                out[c] = np.asarray(a, dtype=np.float64)
            return out
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{p}: not a readable .npz file ({exc})") from None
    except ValueError as exc:
        if str(exc).startswith(str(p)):
            raise
        raise ValueError(f"{p}: not a readable .npz file ({exc})") from None


def _read_csv(p: Path) -> dict[str, np.ndarray]:
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: not a readable text file ({exc})") from None
    rows = [
        (i, row)
        for i, row in enumerate(csv.reader(text.splitlines()), start=1)
        if row and any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#")
    ]
    if not rows:
        raise ValueError(f"{p}: empty; a .csv of starts needs a header with {list(COLUMNS)}")
    header_line, header = rows[0]
    names = [h.strip() for h in header]
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        raise ValueError(
            f"{p}: missing column(s) {missing} in the header {names} (line {header_line}); "
            f"a .csv of starts needs columns {list(COLUMNS)}"
        )
    idx = [names.index(c) for c in COLUMNS]
    values: list[list[float]] = [[], []]
    for line, row in rows[1:]:
        if len(row) != len(names):
            raise ValueError(f"{p}: line {line} has {len(row)} fields; the header has {len(names)}")
        for k, j in enumerate(idx):
            cell = row[j].strip()
            try:
                values[k].append(float(cell))
            except ValueError:
                raise ValueError(
                    f"{p}: line {line}, column {COLUMNS[k]!r}: {cell!r} is not a number"
                ) from None
    return {c: np.asarray(v, dtype=np.float64) for c, v in zip(COLUMNS, values, strict=True)}


def read_start_angles(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(body_angle (N,), hip_angle (N,))`` [rad] from an ``.npz`` or ``.csv`` file."""
    p = Path(path)
    if not p.exists():
        raise ValueError(f"{p}: no such file")
    if p.is_dir():
        raise ValueError(f"{p}: is a directory, not a .npz or .csv file of starts")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        arrays = _read_npz(p)
    elif suffix == ".csv":
        arrays = _read_csv(p)
    else:
        raise ValueError(f"{p}: unknown format {suffix or '(none)'!r}; allowed: .npz, .csv")
    phi, alpha = arrays["body_angle"], arrays["hip_angle"]
    for c, a in arrays.items():
        if a.ndim != 1:
            raise ValueError(f"{p}: {c!r} has shape {a.shape}; expected a 1-D array (N,)")
    if phi.shape != alpha.shape:
        raise ValueError(
            f"{p}: body_angle has {phi.shape[0]} values but hip_angle has {alpha.shape[0]}; "
            "expected one of each per start"
        )
    if phi.size == 0:
        raise ValueError(f"{p}: no starts (0 rows)")
    for c, a in arrays.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(
                f"{p}: {c!r} has {bad.size} non-finite value(s), the first at row {bad[0]} "
                f"({a[bad[0]]!r}); angles must be finite numbers [rad]"
            )
    return phi, alpha


def read_starts(path: str | os.PathLike[str], model: ModelParams | None = None) -> StartSet:
    """Read a start file and build its initial states for ``model`` (default ``tedrake``).

    The description records the file (as :func:`hopper.io.report_path` gives it), ``n`` and the
    SHA-256 of its bytes.
    """
    phi, alpha = read_start_angles(path)
    p = Path(path)
    source = {"source": "file", "file": report_path(p), "n": int(phi.shape[0]),
              "sha256": file_sha256(p)}  # fmt: skip
    return StartSet(phi, alpha, drop_states(phi, alpha, model), source)
