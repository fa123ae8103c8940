"""Files: atomic writes, JSON with provenance, weight files, start files.

Everything is read without pickle (``allow_pickle=False``), so a file from elsewhere cannot run
code; a malformed file gets a ``ValueError`` that names the file and what is wrong.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import math
import os
import platform
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

import hopper


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def report_path(path: str | os.PathLike[str], base: str | os.PathLike[str] | None = None) -> str:
    """``path`` as a report or a configuration file records it: the same on every machine.

    * a path under ``base`` (the output directory): relative to it, e.g. ``trained.npz``;
    * a file of the installed package (the shipped weights): ``hopper/data/learned.npz``;
    * any other relative path: as given (relative to where the command ran);
    * an absolute path under the current directory: relative to that;
    * any other absolute path: its file name alone (another machine's directories mean nothing
      here; the SHA-256 recorded next to a file identifies it).
    """
    p = Path(path)
    absolute = Path(os.path.abspath(p))
    if base is not None:
        root = Path(os.path.abspath(base))
        if absolute.is_relative_to(root):
            return absolute.relative_to(root).as_posix()
    package = Path(hopper.__file__).resolve().parent
    resolved = absolute.resolve()
    if resolved.is_relative_to(package):
        return (Path(package.name) / resolved.relative_to(package)).as_posix()
    if not p.is_absolute():
        return p.as_posix()
    cwd = Path.cwd()
    if absolute.is_relative_to(cwd):
        return absolute.relative_to(cwd).as_posix()
    return p.name


def provenance() -> dict[str, Any]:
    """Package version, Python/NumPy/numba versions, host and time, for every output file."""
    import numba

    return {
        "hopper_version": hopper.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
        "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    A crash mid-write leaves the old file (or none), never a truncated one.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=target.suffix)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates the file 0600; give the result the usual permissions (umask applied).
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot write {type(o).__name__} as JSON")


def _finite_json(obj: Any) -> Any:
    """Replace non-finite floats by the strings "inf", "-inf", "nan" (strict JSON has none)."""
    if isinstance(obj, float | np.floating):
        v = float(obj)
        if math.isfinite(v):
            return v
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite_json(obj.tolist())
    return obj


def to_json(obj: Any, *, indent: int | None = 2) -> str:
    """Strict JSON text: numpy scalars and arrays converted, non-finite floats as strings."""
    return json.dumps(
        _finite_json(obj), indent=indent, default=_json_default, sort_keys=False, allow_nan=False
    )


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as JSON atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(to_json(obj) + "\n")
    return Path(path)


def read_json(path: str | os.PathLike[str]) -> Any:
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: not a readable JSON file ({exc})") from None


def write_npz(path: str | os.PathLike[str], **arrays: np.ndarray) -> Path:
    """Write arrays to a compressed ``.npz`` atomically; returns the path."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    return Path(path)


def read_npz(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` without pickle."""
    p = Path(path)
    try:
        if p.is_file() and not zipfile.is_zipfile(p):
            raise ValueError("not a .npz archive (a zip file of .npy arrays)")
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{p}: not a readable .npz file ({exc})") from None
