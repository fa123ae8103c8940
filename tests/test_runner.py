"""The resumable step runner and its keyed records (:mod:`hopper.runner`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hopper.io import read_json, write_json
from hopper.runner import (
    ItemStore,
    KeyMismatchError,
    StepRunner,
    config_key,
    read_record,
    write_record,
)


class _Counting:
    """A step that writes ``out.txt`` and counts its calls."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.calls = 0

    def __call__(self) -> dict[str, Any]:
        self.calls += 1
        (self.out / "out.txt").write_text(f"call {self.calls}")
        return {"calls": self.calls}


class _Events:
    def __init__(self) -> None:
        self.events: list[tuple[Any, ...]] = []

    def begin(self, step: str, description: str, total: int | None, unit: str) -> None:
        self.events.append(("begin", step, total, unit))

    def advance(self, n: int) -> None:
        self.events.append(("advance", n))

    def end(self, step: str, *, skipped: bool, seconds: float) -> None:
        self.events.append(("end", step, skipped))


def _run(runner: StepRunner, fn: _Counting, config: dict[str, Any]) -> dict[str, Any]:
    return runner.run("write", "write a file", config, ["out.txt"], fn)


def test_config_key_ignores_key_order_and_sees_values() -> None:
    assert config_key({"a": 1, "b": [1.0, 2.0]}) == config_key({"b": [1.0, 2.0], "a": 1})
    assert config_key({"a": 1}) != config_key({"a": 2})
    assert len(config_key({})) == 64


def test_a_step_up_to_date_is_skipped(tmp_path: Path) -> None:
    fn, ev = _Counting(tmp_path), _Events()
    runner = StepRunner(tmp_path, ev)
    first = _run(runner, fn, {"x": 1})
    assert fn.calls == 1 and not first["skipped"] and first["info"] == {"calls": 1}
    stamp = read_json(tmp_path / "steps" / "write.json")
    assert stamp["key"] == config_key({"x": 1}) and stamp["outputs"] == ["out.txt"]
    again = _run(StepRunner(tmp_path, ev), fn, {"x": 1})
    assert fn.calls == 1 and again["skipped"] and again["info"] == {"calls": 1}
    assert ev.events[-1] == ("end", "write", True)
    assert [r["skipped"] for r in runner.log] == [False]


def test_a_changed_configuration_reruns(tmp_path: Path) -> None:
    fn = _Counting(tmp_path)
    _run(StepRunner(tmp_path), fn, {"x": 1})
    rec = _run(StepRunner(tmp_path), fn, {"x": 2})
    assert fn.calls == 2 and not rec["skipped"]
    assert read_json(tmp_path / "steps" / "write.json")["key"] == config_key({"x": 2})


def test_a_missing_output_reruns(tmp_path: Path) -> None:
    fn = _Counting(tmp_path)
    _run(StepRunner(tmp_path), fn, {"x": 1})
    (tmp_path / "out.txt").unlink()
    rec = _run(StepRunner(tmp_path), fn, {"x": 1})
    assert fn.calls == 2 and not rec["skipped"] and (tmp_path / "out.txt").exists()


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", '{"step": "write"}', ""])
def test_a_corrupt_stamp_counts_as_absent(tmp_path: Path, text: str) -> None:
    fn = _Counting(tmp_path)
    _run(StepRunner(tmp_path), fn, {"x": 1})
    (tmp_path / "steps" / "write.json").write_text(text)
    rec = _run(StepRunner(tmp_path), fn, {"x": 1})
    assert fn.calls == 2 and not rec["skipped"]
    assert read_json(tmp_path / "steps" / "write.json")["key"] == config_key({"x": 1})


def test_a_failing_step_writes_no_stamp(tmp_path: Path) -> None:
    def fail() -> dict[str, Any]:
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        StepRunner(tmp_path).run("write", "fails", {"x": 1}, [], fail)
    assert not (tmp_path / "steps" / "write.json").exists()


def test_progress_sees_begin_advance_end(tmp_path: Path) -> None:
    ev = _Events()
    runner = StepRunner(tmp_path, ev)

    def fn() -> dict[str, Any]:
        runner.advance(3)
        return {}

    runner.run("count", "count", {}, [], fn, total=3, unit="cell")
    assert ev.events == [("begin", "count", 3, "cell"), ("advance", 3), ("end", "count", False)]


@pytest.mark.parametrize("name", ["cache.json", "cache.npz"])
def test_keyed_records_answer_only_for_their_key(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    assert read_record(path, "k") is None
    write_record(path, "k", {"a": np.arange(3)}, field="fingerprint")
    rec = read_record(path, "k", field="fingerprint")
    assert rec is not None and list(rec["a"]) == [0, 1, 2]
    assert read_record(path, "other", field="fingerprint") is None
    path.write_bytes(b"garbage")
    assert read_record(path, "k", field="fingerprint") is None


def test_item_store_resumes_and_refuses_another_configuration(tmp_path: Path) -> None:
    path = tmp_path / "progress.json"
    store = ItemStore(path, "k1", "fmt-1", key_field="fingerprint", items_field="results")
    assert store.load() == {}
    store.save({1: {"position": 1, "v": "b"}, 0: {"position": 0, "v": "a"}})
    saved = read_json(path)
    assert saved["format"] == "fmt-1" and saved["fingerprint"] == "k1"
    assert [r["position"] for r in saved["results"]] == [0, 1]
    assert store.load() == {0: {"position": 0, "v": "a"}, 1: {"position": 1, "v": "b"}}
    with pytest.raises(KeyMismatchError):
        ItemStore(path, "k2", "fmt-1", key_field="fingerprint", items_field="results").load()
    write_json(path, {"format": "fmt-0"})
    with pytest.raises(ValueError) as info:
        store.load()
    assert not isinstance(info.value, KeyMismatchError)
    path.write_text("{")
    with pytest.raises(ValueError):
        store.load()
