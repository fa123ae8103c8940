"""Atomic writes keep the old file when a write fails; ``hopper --version``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hopper
from hopper.cli import main
from hopper.io import atomic_path, read_json, read_npz, write_json, write_npz


def test_atomic_path_keeps_the_old_file_when_the_write_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "data.json"
    write_json(target, {"version": 1})
    with pytest.raises(RuntimeError, match="disk full"), atomic_path(target) as tmp:
        tmp.write_text('{"version": 2, "trunc')  # half written, then the failure
        raise RuntimeError("disk full")
    assert read_json(target) == {"version": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.json"]  # no temporary left
    # A write that cannot be serialised fails the same way.
    with pytest.raises(TypeError):
        write_json(target, {"version": object()})
    assert read_json(target) == {"version": 1}
    npz = write_npz(tmp_path / "a.npz", x=np.arange(3))

    def half_then_fail(fh, **arrays):  # type: ignore[no-untyped-def]
        fh.write(b"PK\x03\x04 half an archive")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", half_then_fail)
    with pytest.raises(OSError, match="No space left"):
        write_npz(npz, x=np.arange(5))
    assert np.array_equal(read_npz(npz)["x"], np.arange(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "data.json"]


def test_atomic_path_replaces_on_success(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "data.json"
    write_json(target, {"version": 1})
    write_json(target, {"version": 2})
    assert read_json(target) == {"version": 2}
    assert sorted(p.name for p in target.parent.iterdir()) == ["data.json"]


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"hopper {hopper.__version__}"
