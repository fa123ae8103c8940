"""Network weight files: one ``.npz`` holding the flat vector and its JSON description.

Layout of ``FILE.npz`` (read with ``allow_pickle=False``):

* ``weights``: ``(n_params,)`` float64, the flat vector of :mod:`hopper.controllers.network`;
* ``meta``: a 0-d unicode array holding JSON with ``network`` (the :class:`NetworkSpec`:
  hidden units, input scalings, output ranges; or, with ``"kind": "mlp"``, the
  :class:`hopper.controllers.MlpSpec` of an MLP controller), ``model`` (the plant it was
  trained on),
  ``provenance`` (package version, time) and anything else the writer adds (training config,
  seed, scores).

A human-readable copy of ``meta`` is written beside it as ``FILE.json``.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from hopper.controllers import MlpController, MlpSpec, NetworkController, NetworkSpec
from hopper.io import atomic_path, file_sha256, provenance, to_json, write_json

#: What a weights file must be, for error messages.
WEIGHTS_FILE_FORMAT = (
    "a weights file is a .npz archive (written by hopper train or hopper.weights.save_weights) "
    "holding a float64 array 'weights' and a JSON text array 'meta'"
)


def save_weights(
    path: str | os.PathLike[str],
    weights: np.ndarray,
    spec: NetworkSpec | MlpSpec,
    *,
    model: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write a weight file (and its ``.json`` sidecar) atomically; returns the ``.npz`` path."""
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (spec.n_params,):
        raise ValueError(f"weights has shape {w.shape}; expected ({spec.n_params},)")
    meta: dict[str, Any] = {
        "format": "hopper-weights-1",
        "network": spec.to_dict(),
        "model": model,
        "provenance": provenance(),
    }
    if extra:
        meta.update(extra)
    target = Path(path)
    if target.suffix != ".npz":
        target = target.with_suffix(".npz")
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, weights=w, meta=np.array(to_json(meta, indent=None)))
    write_json(target.with_suffix(".json"), meta)
    return target


def save_derived_weights(
    path: str | os.PathLike[str],
    source: str | os.PathLike[str],
    weights: np.ndarray,
    spec: NetworkSpec | MlpSpec,
    meta: dict[str, Any],
    *,
    note_key: str,
    note: dict[str, Any],
) -> Path:
    """Write a weight file made from the file ``source`` (its ``meta`` as read by
    :func:`load_any_weights`): the source's training record kept, and under ``note_key`` where
    it came from (path and SHA-256) and ``note`` (what changed)."""
    extra = {k: v for k, v in meta.items() if k not in ("format", "network", "model", "provenance")}
    extra[note_key] = {"from": f"{source} (SHA-256 {file_sha256(source)})", **note}
    return save_weights(path, weights, spec, model=meta.get("model"), extra=extra)


def load_weights(path: str | os.PathLike[str]) -> tuple[np.ndarray, NetworkSpec, dict[str, Any]]:
    """Read ``(weights (n_params,), spec, meta)`` of a 9-H-2 network file.

    ``ValueError`` naming the file if it is malformed or holds another kind of controller.
    """
    w, spec, meta = load_any_weights(path)
    if not isinstance(spec, NetworkSpec):
        raise ValueError(
            f"{path}: holds an MLP controller ({_architecture(spec)}), not the paper's 9-H-2 "
            "network"
        )
    return w, spec, meta


def load_any_weights(
    path: str | os.PathLike[str],
) -> tuple[np.ndarray, NetworkSpec | MlpSpec, dict[str, Any]]:
    """Read ``(weights (n_params,), spec, meta)`` of a network or MLP file."""
    p = Path(path)
    if not p.exists():
        raise ValueError(f"{p}: no such weights file")
    if p.is_dir():
        raise ValueError(f"{p}: is a directory; {WEIGHTS_FILE_FORMAT}")
    try:
        if not zipfile.is_zipfile(p):
            raise ValueError(f"{p}: not a .npz archive; {WEIGHTS_FILE_FORMAT}")
        with np.load(p, allow_pickle=False) as z:
            if "weights" not in z.files or "meta" not in z.files:
                raise ValueError(
                    f"{p}: a weights file needs arrays 'weights' and 'meta'; found {z.files}"
                )
            w = np.array(z["weights"], dtype=np.float64)
            meta_text = str(z["meta"][()])
    except FileNotFoundError:
        raise ValueError(f"{p}: no such weights file") from None
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{p}: damaged .npz ({exc}); {WEIGHTS_FILE_FORMAT}") from None
    except ValueError as exc:
        if str(exc).startswith(str(p)):
            raise
        reason = "holds pickled Python objects, never loaded" if "pickle" in str(exc) else exc
        raise ValueError(f"{p}: unreadable ({reason}); {WEIGHTS_FILE_FORMAT}") from None
    try:
        meta = json.loads(meta_text)
        net = meta["network"]
        spec: NetworkSpec | MlpSpec = (
            MlpSpec.from_dict(net) if net.get("kind") == "mlp" else NetworkSpec.from_dict(net)
        )
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{p}: malformed network specification in 'meta' ({exc})") from None
    if w.shape != (spec.n_params,):
        raise ValueError(
            f"{p}: 'weights' has shape {w.shape} but the specification "
            f"({_architecture(spec)}) needs ({spec.n_params},)"
        )
    if not np.all(np.isfinite(w)):
        raise ValueError(f"{p}: 'weights' contains non-finite values")
    return w, spec, meta


def _architecture(spec: NetworkSpec | MlpSpec) -> str:
    if isinstance(spec, MlpSpec):
        return spec.architecture
    return f"9-{spec.n_hidden}-2"


def load_network_controller(path: str | os.PathLike[str]) -> NetworkController:
    """A :class:`NetworkController` from a weight file."""
    w, spec, _ = load_weights(path)
    return NetworkController(w, spec=spec)


def load_controller(path: str | os.PathLike[str]) -> NetworkController | MlpController:
    """The controller a weight file holds: the paper's network or an MLP."""
    w, spec, _ = load_any_weights(path)
    if isinstance(spec, MlpSpec):
        return MlpController(w, spec=spec)
    return NetworkController(w, spec=spec)


def save_controller(
    path: str | os.PathLike[str],
    controller: NetworkController | MlpController,
    *,
    row: int = 0,
    model: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write weight row ``row`` of a network or MLP controller (see :func:`save_weights`)."""
    return save_weights(path, controller.weights[row], controller.spec, model=model, extra=extra)


#: Controllers shipped with the package, by command-line name: weight files under
#: ``hopper/data`` (each with its ``.json`` sidecar holding the training configuration and
#: scores).  ``learned`` is the best controller found under the ``upright`` criterion
#: (metric.md §2): the righting reflex of :mod:`hopper.controllers.reflex` in a drop's first
#: flight, then ``learned-pair`` (``docs/results/righting_reflex/``).  ``learned-pair`` is a
#: gated pair of MLPs (``configs/ppo_recovery.toml``, ``docs/results/ppo_recovery/``), shipped
#: as ``learned`` before the reflex, whose inner network, acting within 2 rad of upright, is
#: the upright-hopping policy shipped as ``learned`` before it (``docs/results/ppo_upright_20s/``);
#: ``learned-com`` is the PPO policy that was shipped as ``learned`` before the criteria
#: existed: it keeps the COM up from most drops by spinning its body around the hip, and almost
#: never ends upright (``docs/results/ppo_h20_seed0/``); ``paper-learned`` is the 9-25-2
#: network of the paper's recipe (``configs/paper.toml``, seed 0, ``docs/results/paper_seed0/``);
#: ``robust`` is the same righting reflex in front of one network trained behind it over
#: random plants, terrain and pushes (``configs/ppo_robust_reflex.toml``, three rounds from the
#: robust upright network of ``configs/ppo_robust.toml``; ``docs/results/robust_reflex_trained/``,
#: where the network alone is kept as ``network.npz``): at 89% or more upright on every
#: condition of the robustness suite (``docs/results/robustness_trained_n400/``).  The
#: ``robust`` before it, the reflex in front of a gated pair trained without it, is kept as
#: ``docs/results/robust_reflex/robust.npz``.
SHIPPED_WEIGHTS: dict[str, str] = {
    "learned": "learned.npz",
    "learned-pair": "learned_pair.npz",
    "learned-com": "learned_com.npz",
    "paper-learned": "paper_learned.npz",
    "robust": "robust.npz",
}


def shipped_weights_path(name: str) -> Path:
    """Path of a shipped weight file (``ValueError`` naming the allowed names)."""
    try:
        file = SHIPPED_WEIGHTS[name]
    except KeyError:
        raise ValueError(
            f"controller={name!r} is not shipped; choose one of {sorted(SHIPPED_WEIGHTS)}"
        ) from None
    return Path(__file__).resolve().parent / "data" / file
