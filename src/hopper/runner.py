"""Resumable work: records keyed by the hash of what produced them, and a runner of named steps.

Four pieces, each usable alone:

* :func:`config_key` hashes a configuration (any JSON-ready mapping) to a SHA-256 hex key;
* :func:`read_record` / :func:`write_record` keep one keyed record per file (``.json``: a
  mapping; ``.npz``: arrays), and :func:`read_record` answers None when the file is absent,
  unreadable or holds another key, so a cache is trusted only for the work it describes;
* :class:`ItemStore` keeps the finished items of a long loop (one record per item, all in one
  file, rewritten atomically after each), so a killed loop continues where it stopped;
* :class:`StepRunner` runs named steps: each writes its outputs and then ``steps/<name>.json``
  with its configuration's key; a step whose stamp holds the same key and whose outputs all
  exist is skipped.  A step's configuration includes the keys of the steps it reads, so
  changing an earlier step redoes the later ones.

Every file is written atomically (:func:`hopper.io.atomic_path`): a crash leaves the old record
or none, never a truncated one.  Nothing prints; progress goes to an optional :class:`Progress`.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hopper.analysis.ros import json_ready
from hopper.io import provenance, read_json, read_npz, write_json, write_npz

__all__ = [
    "ItemStore",
    "KeyMismatchError",
    "Progress",
    "StepRunner",
    "config_key",
    "read_record",
    "write_record",
]


def config_key(config: Mapping[str, Any]) -> str:
    """SHA-256 (64 hex digits) of a configuration's JSON text with sorted keys."""
    text = json.dumps(json_ready(config), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


# --------------------------------------------------------------------------- keyed records


def read_record(path: Path, key: str, *, field: str = "key") -> dict[str, Any] | None:
    """The record in ``path`` if its ``field`` equals ``key``; None if absent, corrupt or other.

    ``.npz`` files give their arrays (``field`` is a 0-d string array); any other name is read
    as a JSON object.
    """
    if not path.is_file():
        return None
    try:
        rec: Any = read_npz(path) if path.suffix == ".npz" else read_json(path)
    except ValueError:
        return None
    if not isinstance(rec, dict) or field not in rec:
        return None
    return rec if str(rec[field]) == key else None


def write_record(path: Path, key: str, record: Mapping[str, Any], *, field: str = "key") -> Path:
    """Write ``record`` with ``field = key`` to ``path`` atomically (``.npz``: arrays)."""
    if path.suffix == ".npz":
        arrays = {k: np.asarray(v) for k, v in record.items()}
        arrays[field] = np.array(key)
        return write_npz(path, **arrays)
    return write_json(path, {**record, field: key})


class KeyMismatchError(ValueError):
    """An :class:`ItemStore` file holds the items of another configuration."""


@dataclass(frozen=True)
class ItemStore:
    """The finished items of one configuration, in one JSON file rewritten after each item.

    The file holds ``{"format": format, key_field: key, items_field: [item, ...]}``, the items
    sorted by their ``position``.
    """

    path: Path
    key: str
    format: str
    key_field: str = "key"
    items_field: str = "items"

    def load(self) -> dict[int, dict[str, Any]]:
        """The recorded items by position; empty if there is no file.

        Raises
        ------
        KeyMismatchError
            If the file holds another configuration's items.
        ValueError
            If the file is unreadable or not such a store.
        """
        if not self.path.exists():
            return {}
        saved = read_json(self.path)
        try:
            if saved.get("format") != self.format:
                raise ValueError(f"not a {self.format} file")
            if saved.get(self.key_field) != self.key:
                raise KeyMismatchError(f"{self.path.name} holds another configuration's items")
            return {int(r["position"]): dict(r) for r in saved[self.items_field]}
        except (AttributeError, KeyError, TypeError) as exc:
            raise ValueError(f"{self.path.name}: {exc!r}") from None

    def save(self, items: Mapping[int, Mapping[str, Any]]) -> Path:
        """Write every item (each a mapping with its ``position``), atomically."""
        return write_json(
            self.path,
            {
                "format": self.format,
                self.key_field: self.key,
                self.items_field: [dict(items[i]) for i in sorted(items)],
            },
        )


# --------------------------------------------------------------------------- steps


class Progress(Protocol):
    """Where a runner reports progress (the CLI draws tqdm bars on stderr)."""

    def begin(self, step: str, description: str, total: int | None, unit: str) -> None:
        """A step starts; ``total`` units of work (None: unknown)."""

    def advance(self, n: int) -> None:
        """``n`` more units of the current step are done."""

    def end(self, step: str, *, skipped: bool, seconds: float) -> None:
        """A step has finished (or was skipped: its outputs were up to date)."""


@dataclass
class StepRunner:
    """Runs named steps in ``out``, skipping those whose outputs exist with the same config.

    Attributes
    ----------
    out : the directory; outputs are named relative to it, stamps go to ``out/steps/``.
    progress : where to report progress (None: nowhere).
    log : the record of every step run or skipped by this runner, in order.
    """

    out: Path
    progress: Progress | None = None
    log: list[dict[str, Any]] = field(default_factory=list)

    def stamp_path(self, name: str) -> Path:
        return self.out / "steps" / f"{name}.json"

    def up_to_date(self, name: str, key: str, outputs: Sequence[str]) -> dict[str, Any] | None:
        """The stamp of step ``name`` if it holds ``key`` and every output exists, else None."""
        old = read_record(self.stamp_path(name), key)
        if old is None or not all((self.out / o).exists() for o in outputs):
            return None
        return old

    def run(
        self,
        name: str,
        description: str,
        config: dict[str, Any],
        outputs: Sequence[str],
        fn: Callable[[], dict[str, Any]],
        *,
        total: int | None = None,
        unit: str = "sim",
    ) -> dict[str, Any]:
        """Run ``fn`` (which writes ``outputs``, relative to ``out``) unless up to date.

        Returns the step's record: its configuration, key, outputs, the ``info`` that ``fn``
        returned, the wall time [s] and whether this call skipped it (``skipped``).
        """
        key = config_key(config)
        old = self.up_to_date(name, key, outputs)
        if old is not None:
            if self.progress is not None:
                self.progress.end(name, skipped=True, seconds=0.0)
            rec = {**old, "skipped": True}
            self.log.append(rec)
            return rec
        if self.progress is not None:
            self.progress.begin(name, description, total, unit)
        t0 = time.perf_counter()
        info = fn()
        seconds = time.perf_counter() - t0
        rec = {
            "step": name,
            "key": key,
            "config": json_ready(config),
            "outputs": list(outputs),
            "info": json_ready(info),
            "wall_s": seconds,
            "provenance": provenance(),
        }
        write_json(self.stamp_path(name), rec)
        if self.progress is not None:
            self.progress.end(name, skipped=False, seconds=seconds)
        rec = {**rec, "skipped": False}
        self.log.append(rec)
        return rec

    def advance(self, n: int) -> None:
        """``n`` more units of the current step are done (for ``fn``'s progress callbacks)."""
        if self.progress is not None:
            self.progress.advance(n)
