"""The pool of starts the ceiling study draws a controller's failures from (metric.md §1-§2).

A pool is a set of drops (body angle, hip angle, states) with the controller's outcome on each
at the study's horizon under its criterion: either the first starts of the frozen evaluation
set (:func:`frozen_pool`, the outcomes filled in by :func:`evaluate_pool`, which evaluates the
controller or reads them back from its cache) or the results of a ``hopper evaluate --out``
directory (:func:`pool_from_evaluation`, the outcomes read back).

Errors are ``ValueError`` whose message says what is wrong with the evaluation directory (the
command line prefixes the option).  Nothing here prints; the one file written is the cache
:func:`evaluate_pool` is given.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ceiling_settings import CeilingSettings
from hopper.analysis.ros import (
    ProgressCallback,
    evaluate_controller,
    integrator_key,
    integrator_record,
    json_ready,
    states_sha256,
)
from hopper.evalset import EvalSet
from hopper.initial_conditions import drop_states
from hopper.io import read_json, read_npz, to_json
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.runner import read_record, write_record
from hopper.starts import StartSet
from hopper.world import FLAT, World

__all__ = [
    "EVALUATION_DT",
    "FORMAT",
    "Bars",
    "StartPool",
    "criterion_t_fall",
    "evaluate_pool",
    "fingerprint",
    "frozen_pool",
    "no_bars",
    "pool_from_evaluation",
    "study_config",
]

#: Step of the controller's evaluation on the pool [s] (the accuracy reference of model.md §9).
EVALUATION_DT = 1e-4
#: Format of the study's files (its configuration and progress).
FORMAT = "hopper-ceiling-1"

#: Opens a progress bar ``(desc, total)``; yields a callback taking a count, or None.
Bars = Callable[[str, int], AbstractContextManager[ProgressCallback | None]]


class StartPool:
    """The starts the failures are drawn from, and the controller's outcomes on them.

    Attributes
    ----------
    starts : the drops (:class:`hopper.starts.StartSet`: angles on the Figure-3 plane, (N, 12)
        states and the JSON-ready description written in the config).
    t_fall : (N,) the controller's first violation of the criterion [s], capped at T.
    success : (N,) bool, the controller met the criterion at T.

    Not frozen: the outcomes are filled in after the starts (evaluated or read from a cache).
    """

    def __init__(self, starts: StartSet) -> None:
        self.starts = starts
        self.t_fall = np.zeros(0)
        self.success = np.zeros(0, dtype=np.bool_)

    @property
    def body_angle(self) -> np.ndarray:
        """(N,) φ [rad]."""
        return self.starts.body_angle

    @property
    def hip_angle(self) -> np.ndarray:
        """(N,) φ − θ [rad]."""
        return self.starts.hip_angle

    @property
    def states(self) -> np.ndarray:
        """(N, 12) the drops."""
        return self.starts.states

    @property
    def source(self) -> dict[str, Any]:
        """Where the starts came from (JSON-ready)."""
        return self.starts.source

    @property
    def n(self) -> int:
        """Number of starts ``N``."""
        return self.starts.n


def criterion_t_fall(
    criterion: str,
    t_fall: np.ndarray,
    fell: np.ndarray,
    t_clear: np.ndarray,
    t_upright: np.ndarray,
    horizon: float,
) -> np.ndarray:
    """(n,) first violation [s] of a criterion other than ``com`` on ``[0, T]``, capped at T.

    ``t_upright`` (n,) is the first upright violation in T's last second (metric.md §2).
    """
    clear = np.minimum(t_clear, np.where(fell, t_fall, np.inf))
    t = clear if criterion == "clear" else np.where(clear <= horizon, clear, t_upright)
    return np.minimum(t, horizon)


def frozen_pool(eval_set: EvalSet, n: int) -> StartPool:
    """The first ``n`` starts of the frozen evaluation set (outcomes not yet filled in)."""
    es = eval_set
    source = {**es.describe(), "pool": n, "pool_rule": "the first N starts of the set"}
    return StartPool(StartSet(es.body_angle[:n], es.hip_angle[:n], es.states[:n], source))


def pool_from_evaluation(
    directory: str,
    *,
    label: str,
    weights_sha256: str | None,
    model: ModelParams,
    horizon: float,
    criterion: str,
    world: World = FLAT,
    reference_dt: float | None = None,
    warn: Callable[[str], object] | None = None,
    integrator: str = "rk4",
) -> StartPool:
    """The pool and outcomes of a ``hopper evaluate --out`` directory.

    The directory must evaluate the controller ``label`` (with weights ``weights_sha256``) on
    ``model`` in ``world``, with ``horizon`` among its horizons and, for a ``criterion`` other
    than ``com``, the outcomes under it.  ``source["evaluation_dt"]`` is its step [s];
    ``warn`` is called with a message if that is not ``reference_dt`` [s], or if its
    integrator is not ``integrator`` (the study's).
    """
    d = Path(directory)
    try:
        arrays = read_npz(d / "results.npz")
        config = read_json(d / "config.json")
    except ValueError as exc:
        raise ValueError(f"needs hopper evaluate --out files: {exc}") from None
    try:
        first = config["controllers"][0]
        own_label = first.get("label")
        dt = float(config["dt"])
        horizons = [float(h) for h in arrays["horizons"]]
        phi = np.asarray(arrays["body_angle"], dtype=np.float64)
        alpha = np.asarray(arrays["hip_angle"], dtype=np.float64)
        success = np.asarray(arrays["success"], dtype=np.bool_)
        t_fall = np.asarray(arrays["t_fall"], dtype=np.float64)
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise ValueError(f"not a hopper evaluate output ({exc})") from None
    if own_label != label or first.get("weights_sha256") != weights_sha256:
        raise ValueError(f"evaluates controller {own_label!r}, not --controller {label!r}")
    if json_ready(config.get("model")) != json_ready(model.to_dict()):
        raise ValueError("was evaluated on another plant than --preset/--param")
    # Evaluations written before the world was recorded were all on flat ground.
    if json_ready(config.get("world") or FLAT.to_dict()) != json_ready(world.to_dict()):
        raise ValueError("was evaluated in another world than --terrain/--push")
    rows = [i for i, h in enumerate(horizons) if math.isclose(h, horizon)]
    if not rows:
        raise ValueError(f"has horizons {horizons}; T = {horizon:g} s is needed")
    # Evaluations written before the integrator was recorded were all RK4.
    own_integrator = str((config.get("numerics") or {}).get("integrator", "rk4"))
    if warn is not None and own_integrator != integrator:
        warn(f"{directory} was simulated with the {own_integrator} integrator, not {integrator}")
    elif reference_dt is not None and warn is not None and not math.isclose(dt, reference_dt):
        warn(f"{directory} was simulated at dt {dt:g} s, not {reference_dt:g} s")
    states = drop_states(phi, alpha, model)
    source = {"evaluation": str(d), **config.get("starts", {})}
    pool = StartPool(StartSet(phi, alpha, states, source))
    pool.success = success[rows[0]]
    pool.t_fall = t_fall
    own = config.get("success_criterion", "com")
    if criterion != "com" or own != "com":
        try:
            pool.success = np.asarray(arrays[f"success_{criterion}"], dtype=np.bool_)[rows[0]]
            if criterion != "com":
                pool.t_fall = criterion_t_fall(
                    criterion, t_fall, np.asarray(arrays["fell"], dtype=np.bool_),
                    np.asarray(arrays["t_clear"], dtype=np.float64),
                    np.asarray(arrays["t_upright"], dtype=np.float64)[rows[0]], horizon,
                )  # fmt: skip
        except KeyError:
            raise ValueError(f"does not record the criterion --success {criterion}") from None
    pool.source["evaluation_dt"] = dt
    if own_integrator != "rk4":
        pool.source["evaluation_integrator"] = own_integrator
    return pool


def study_config(
    pool: StartPool,
    index: np.ndarray,
    settings: CeilingSettings,
    *,
    seed: int,
    n_requested: int,
    controller: dict[str, Any],
    model: ModelParams,
    preset: str,
    world: World,
    plant_changes: dict[str, Any],
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The configuration of a study of the failures ``index`` (n,) of ``pool``, and its identity.

    ``controller`` is the controller's description; ``plant_changes`` the changes of the plant
    from its preset.  Returns ``(config, identity)``: ``config`` is written with the results;
    ``identity`` is what a run's fingerprint is taken over (the configuration without the
    world of a flat run, so those keep the fingerprints they had before the world was
    recorded, and without the plant changes, which are in ``model`` already; plus ``index``).
    ``config`` also records the integrator (:func:`hopper.analysis.ros.integrator_record`).
    """
    config: dict[str, Any] = {
        "command": "ceiling",
        "format": FORMAT,
        "controller": controller,
        "model": model.to_dict(),
        "preset": preset,
        "settings": settings.to_dict(),
        "seed": seed,
        "n_requested": n_requested,
        "n": int(index.size),
        "selection": "numpy.random.default_rng(seed).choice of the failures at T, without "
        "replacement, sorted; then one search seed per start from the same generator",
        "pool": pool.source,
        "pool_size": pool.n,
        "pool_states_sha256": states_sha256(pool.states),
        "evaluation_dt": pool.source.get("evaluation_dt", EVALUATION_DT),
        "warm_start": settings.warm_start,
        "success_criterion": settings.success_criterion,
    }
    if not world.nominal:
        config["world"] = world.to_dict()
    identity = {**config, "index": index}
    config["world"] = world.to_dict()
    config["plant_changes"] = plant_changes
    # In the identity through the settings, which name the integrator unless it is RK4.
    config.update(integrator_record(settings.simulate_options))
    return config, identity


def fingerprint(obj: Any) -> str:
    """SHA-256 (64 hex digits) of ``obj``'s compact JSON text (the key of the evaluation cache
    and of the study's progress file; the serialisation is fixed so existing files still
    resume)."""
    return hashlib.sha256(to_json(json_ready(obj), indent=None).encode()).hexdigest()


def no_bars(desc: str, total: int) -> AbstractContextManager[ProgressCallback | None]:
    """No progress bar: yields no callback."""
    return contextlib.nullcontext(None)


def evaluate_pool(
    pool: StartPool,
    nc: NamedController,
    model: ModelParams,
    horizon: float,
    criterion: str,
    cache: Path,
    *,
    world: World = FLAT,
    threads: int = 1,
    bars: Bars = no_bars,
    integrator: Mapping[str, Any] | None = None,
) -> None:
    """Fill in the controller's outcomes on the pool at ``horizon`` [s] under ``criterion``.

    Read from ``cache`` (``.npz``) when it holds the outcomes of the same controller, plant,
    starts, step, horizon, criterion, world and integrator; else evaluated at dt = 1e-4 s
    (with ``integrator``: the keywords ``integrator``, ``rtol``, ``atol``, ``max_step`` of
    :func:`hopper.analysis.ros.evaluate_controller`; default RK4) on ``threads`` cores
    (progress on ``bars("evaluate", N)``) and written to ``cache``.
    """
    what = {
        "controller": nc.describe(),
        "model": model.to_dict(),
        "states_sha256": states_sha256(pool.states),
        "dt": EVALUATION_DT,
        "horizon": horizon,
    }
    # Only what differs from the first studies enters the key, so their caches still match.
    if criterion != "com":
        what["criterion"] = criterion
    if not world.nominal:
        what["world"] = world.to_dict()
    what.update(integrator_key(integrator))
    key = fingerprint(what)
    c = read_record(cache, key, field="fingerprint")
    if c is not None and {"t_fall", "success"} <= c.keys():
        pool.t_fall = np.asarray(c["t_fall"], dtype=np.float64)
        pool.success = np.asarray(c["success"], dtype=np.bool_)
        return
    with bars("evaluate", pool.n) as progress:
        ev = evaluate_controller(
            nc.controller, pool.states, model=model, world=world, dt=EVALUATION_DT,
            horizons=(horizon,), threads=threads, progress=progress, criterion=criterion,
            **dict(integrator or {}),
        )  # fmt: skip
    pool.t_fall = ev.t_fall
    if criterion != "com":
        pool.t_fall = np.minimum(ev.failure_time(criterion, horizon), ev.horizons[0])
    pool.success = ev.success[0]
    write_record(cache, key, {"t_fall": pool.t_fall, "success": ev.success[0]}, field="fingerprint")
