"""Weight files: round trip, and every kind of malformed file gets a clear error (no pickle)."""

from __future__ import annotations

import io
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from hopper.cli import main
from hopper.commands.common import CLIError, resolve_controller
from hopper.config import ConfigError, load_config
from hopper.controllers import NetworkController, NetworkSpec
from hopper.io import provenance
from hopper.weights import load_network_controller, load_weights, save_weights


def _weights(spec: NetworkSpec, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=spec.n_params)


def _write_npz(path: Path, **arrays: np.ndarray) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    return path


def _meta(spec: NetworkSpec) -> np.ndarray:
    return np.array(json.dumps({"format": "hopper-weights-1", "network": spec.to_dict()}))


def test_round_trip_is_exact_and_keeps_the_description(tmp_path: Path) -> None:
    spec = NetworkSpec(u0_range=(-200.0, 250.0), input_scale=(2.0,) * 9)
    w = _weights(spec)
    path = save_weights(tmp_path / "w", w, spec, model={"preset": "tedrake"}, extra={"seed": 7})
    assert path.suffix == ".npz" and path.with_suffix(".json").exists()
    w2, spec2, meta = load_weights(path)
    assert np.array_equal(w, w2)
    assert spec2 == spec
    assert meta["seed"] == 7 and meta["model"] == {"preset": "tedrake"}
    assert meta["provenance"]["hopper_version"] == provenance()["hopper_version"]
    # The sidecar is the same description in readable form.
    assert json.loads(path.with_suffix(".json").read_text())["network"] == spec.to_dict()
    ctrl = load_network_controller(path)
    assert isinstance(ctrl, NetworkController)
    assert np.array_equal(ctrl.weights[0], w)


def test_missing_arrays(tmp_path: Path) -> None:
    spec = NetworkSpec()
    p = _write_npz(tmp_path / "m.npz", weights=_weights(spec))
    with pytest.raises(ValueError, match="needs arrays 'weights' and 'meta'"):
        load_weights(p)
    p = _write_npz(tmp_path / "w.npz", meta=_meta(spec))
    with pytest.raises(ValueError, match="needs arrays"):
        load_weights(p)


def test_wrong_shape(tmp_path: Path) -> None:
    spec = NetworkSpec()
    p = _write_npz(tmp_path / "s.npz", weights=np.zeros(301), meta=_meta(spec))
    with pytest.raises(ValueError, match=r"shape \(301,\).*\(302,\)"):
        load_weights(p)
    p = _write_npz(tmp_path / "s2.npz", weights=np.zeros((2, 302)), meta=_meta(spec))
    with pytest.raises(ValueError, match="shape"):
        load_weights(p)


def test_spec_mismatch_between_weights_and_their_description(tmp_path: Path) -> None:
    # 302 weights described as a 9-3-2 network (38 parameters).
    p = _write_npz(tmp_path / "x.npz", weights=np.zeros(302), meta=_meta(NetworkSpec(n_hidden=3)))
    with pytest.raises(ValueError, match=r"9-3-2.*\(38,\)"):
        load_weights(p)


def test_spec_mismatch_with_the_training_configuration(tmp_path: Path) -> None:
    small = NetworkSpec(n_hidden=3)
    path = save_weights(tmp_path / "small.npz", _weights(small), small)
    with pytest.raises(ConfigError) as err:
        load_config(None, [f'pretrain.weights="{path}"'])
    assert err.value.key == "pretrain.weights"
    assert "n_hidden" in str(err.value)
    # A matching file is accepted.
    assert load_config(None, [f'pretrain.weights="{path}"', "network.n_hidden=3"])


def test_non_finite_weights(tmp_path: Path) -> None:
    spec = NetworkSpec()
    w = _weights(spec)
    w[5] = np.nan
    p = _write_npz(tmp_path / "n.npz", weights=w, meta=_meta(spec))
    with pytest.raises(ValueError, match="non-finite"):
        load_weights(p)
    with pytest.raises(ValueError):
        save_weights(tmp_path / "bad.npz", np.zeros(10), spec)


def test_not_an_npz(tmp_path: Path) -> None:
    p = tmp_path / "t.npz"
    p.write_text("this is not a zip archive\n")
    with pytest.raises(ValueError, match=r"not a \.npz archive; a weights file is a \.npz") as e:
        load_weights(p)
    assert "allow_pickle" not in str(e.value)
    # Empty, truncated and a directory: each says what a weights file must be.
    (tmp_path / "empty.npz").write_bytes(b"")
    spec = NetworkSpec()
    good = save_weights(tmp_path / "good.npz", _weights(spec), spec).read_bytes()
    (tmp_path / "cut.npz").write_bytes(good[: len(good) // 2])
    for bad in ("empty.npz", "cut.npz", "."):
        with pytest.raises(ValueError, match=r"a weights file is a \.npz archive"):
            load_weights(tmp_path / bad)
    with pytest.raises(ValueError, match="no such weights file"):
        load_weights(tmp_path / "absent.npz")


def test_malformed_description(tmp_path: Path) -> None:
    spec = NetworkSpec()
    p = _write_npz(tmp_path / "d.npz", weights=_weights(spec), meta=np.array("{not json"))
    with pytest.raises(ValueError, match="malformed network specification"):
        load_weights(p)
    bad = {"network": {**spec.to_dict(), "colour": "red"}}
    p = _write_npz(tmp_path / "k.npz", weights=_weights(spec), meta=np.array(json.dumps(bad)))
    with pytest.raises(ValueError, match="malformed network specification"):
        load_weights(p)


class _Boom:
    """Unpickling this would run code: the loader must never do it."""

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (print, ("unpickled!",))


def test_pickled_object_array_is_rejected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = NetworkSpec()
    obj = np.empty(1, dtype=object)
    obj[0] = _Boom()
    buf = io.BytesIO()
    np.savez(buf, weights=obj, meta=_meta(spec))
    p = tmp_path / "pickle.npz"
    p.write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match=r"pickled Python objects, never loaded") as e:
        load_weights(p)
    assert "allow_pickle" not in str(e.value)
    assert "unpickled!" not in capsys.readouterr().out
    # A raw pickle renamed to .npz is not an archive at all.
    p2 = tmp_path / "raw.npz"
    p2.write_bytes(pickle.dumps({"weights": np.zeros(302)}))
    with pytest.raises(ValueError):
        load_weights(p2)


def test_command_line_accepts_weights_and_reports_bad_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = NetworkSpec()
    path = save_weights(tmp_path / "w.npz", _weights(spec) * 0.1, spec)
    ctrl = resolve_controller("network", str(path))
    assert isinstance(ctrl, NetworkController)
    assert resolve_controller(None, str(path)).name == "network"
    bad = tmp_path / "bad.npz"
    bad.write_text("nope")
    with pytest.raises(CLIError, match="--weights"):
        resolve_controller("network", str(bad))
    # Through a command: a clear one-line error and exit status 2.
    code = main(
        [
            "simulate",
            "--controller",
            "network",
            "--weights",
            str(bad),
            "--body-angle",
            "0",
            "--hip-angle",
            "0",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "--weights" in err and "a weights file is a .npz archive" in err
    assert "allow_pickle" not in err and "Traceback" not in err


def test_a_derived_weight_file_keeps_the_record_and_says_where_it_came_from(
    tmp_path: Path,
) -> None:
    """``save_derived_weights``: the source's training record is kept, the new specification
    written, and the note names the source by path and hash (scripts/add_reflex.py,
    scripts/mirror_pair.py)."""
    import dataclasses

    from hopper.controllers.reflex import RightingReflex
    from hopper.io import file_sha256
    from hopper.weights import load_any_weights, save_derived_weights, shipped_weights_path

    source = shipped_weights_path("learned-pair")
    w, spec, meta = load_any_weights(source)
    out = save_derived_weights(
        tmp_path / "derived.npz", source, w, dataclasses.replace(spec, reflex=RightingReflex()),
        meta, note_key="reflex_added", note={"what": "a test"},
    )  # fmt: skip
    w2, spec2, meta2 = load_any_weights(out)
    assert np.array_equal(w, w2) and spec2.reflex == RightingReflex()
    assert meta2["reflex_added"]["what"] == "a test"
    assert file_sha256(source) in meta2["reflex_added"]["from"]
    for key in set(meta) - {"format", "network", "provenance"}:
        assert meta2[key] == meta[key], key
