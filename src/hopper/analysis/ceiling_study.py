"""The ceiling study of one controller, resumable: its failures, their searches, the files.

:func:`run_study` evaluates the controller on a pool of starts at T (metric.md §1-§2: the first
starts of the frozen set at dt = 1e-4 s, or the results of a ``hopper evaluate --out``
directory), draws ``n`` of its failures with ``seed`` (:func:`hopper.analysis.ceiling_results.
select_failures`), searches each of them for an open-loop schedule that saves it
(:func:`hopper.analysis.ceiling.search_ceiling`) and writes under ``out``:

* ``ceiling.npz`` and ``ceiling.json`` (:func:`hopper.analysis.ceiling_results.write_results`:
  per start its frozen-set index, body and hip angle, the controller's t_f, the best open-loop
  t_f, saved at each step size, the schedule; the resolved configuration, seed and provenance);
* ``ceiling.png`` (the failures on the (φ, φ − θ) plane of the Figure-3 map, saved or not) and
  ``ceiling_strobe.png`` (one saved start replayed, if any; :mod:`hopper.viz.ceiling`);
* ``ceiling.evaluation.npz``, the controller's outcomes on the pool, keyed by the fingerprint
  of what produced them (controller, plant, starts, dt, T, criterion, world, integrator), so a
  run again in the same directory does not evaluate again;
* ``ceiling.progress.json``, each finished start recorded atomically under the fingerprint of
  the study's identity (:func:`hopper.analysis.ceiling_pool.study_config`), so the same study
  run again continues where a killed run stopped, with the same results.

Bad input raises a :class:`StudyError` subclass naming what is wrong (the command line maps
each to its option); warnings go to an optional callable as :class:`StudyWarning` instances,
progress to optional bars.  Nothing here prints.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ceiling import search_ceiling
from hopper.analysis.ceiling_pool import (
    EVALUATION_DT,
    FORMAT,
    Bars,
    StartPool,
    evaluate_pool,
    fingerprint,
    frozen_pool,
    no_bars,
    pool_from_evaluation,
    study_config,
)
from hopper.analysis.ceiling_results import StartResult, select_failures, summarise, write_results
from hopper.analysis.ceiling_settings import CeilingSettings
from hopper.analysis.ros import integrator_text, json_ready
from hopper.evalset import load_eval_set
from hopper.io import provenance
from hopper.named import NamedController
from hopper.params import ModelParams
from hopper.runner import ItemStore, KeyMismatchError
from hopper.world import FLAT, World

__all__ = [
    "EVALUATION_CACHE",
    "JSON_FILE",
    "NPZ_FILE",
    "PNG_FILE",
    "PROGRESS_FILE",
    "STROBE_FILE",
    "CeilingStudy",
    "EvaluationDirError",
    "EvaluationDirWarning",
    "FewFailuresWarning",
    "FrozenSetError",
    "NoFailuresError",
    "PoolSizeError",
    "ProgressFileError",
    "StudyError",
    "StudyWarning",
    "load_progress",
    "run_study",
    "save_progress",
    "summary_lines",
]

PROGRESS_FILE = "ceiling.progress.json"
EVALUATION_CACHE = "ceiling.evaluation.npz"
NPZ_FILE = "ceiling.npz"
JSON_FILE = "ceiling.json"
PNG_FILE = "ceiling.png"
STROBE_FILE = "ceiling_strobe.png"


class StudyError(ValueError):
    """A study that cannot run; the message says why (the caller names the setting)."""


class EvaluationDirError(StudyError):
    """The evaluation directory does not hold this controller's outcomes on this plant."""


class FrozenSetError(StudyError):
    """The frozen evaluation set cannot be loaded for the plant."""


class PoolSizeError(StudyError):
    """The pool size is not within the frozen set."""


class NoFailuresError(StudyError):
    """The controller meets the criterion from every start of the pool."""


class ProgressFileError(StudyError):
    """The output directory's progress file is another study's or unreadable."""


class StudyWarning(UserWarning):
    """Something the user should know; the study goes on."""


class EvaluationDirWarning(StudyWarning):
    """About the evaluation directory (e.g. simulated at another step)."""


class FewFailuresWarning(StudyWarning):
    """Fewer failures than asked for: all of them are studied."""


@dataclass(frozen=True)
class CeilingStudy:
    """What a study found and wrote.

    Attributes
    ----------
    summary : JSON-ready summary (:func:`hopper.analysis.ceiling_results.summarise`, with
        ``wall_time_s.this_run`` [s] and ``resumed_starts``).
    files : the paths written: ``.npz``, ``.json``, then the pictures.
    pool_size, pool_failures : starts in the pool, and the controller's failures among them.
    resumed : starts read back from the progress file instead of searched.
    wall_time : this run's search [s].
    """

    summary: dict[str, Any]
    files: tuple[Path, ...]
    pool_size: int
    pool_failures: int
    resumed: int
    wall_time: float


# --------------------------------------------------------------------------- the pool


def _load_pool(
    nc: NamedController,
    model: ModelParams,
    settings: CeilingSettings,
    world: World,
    evaluation: str | None,
    pool_size: int | None,
    warn: Callable[[StudyWarning], object],
) -> StartPool:
    if evaluation is not None:
        try:
            return pool_from_evaluation(
                evaluation, label=nc.label, weights_sha256=nc.weights_sha256, model=model,
                horizon=settings.horizon, criterion=settings.success_criterion, world=world,
                reference_dt=EVALUATION_DT, warn=lambda text: warn(EvaluationDirWarning(text)),
                integrator=settings.integrator,
            )  # fmt: skip
        except ValueError as exc:
            raise EvaluationDirError(str(exc)) from None
    try:
        es = load_eval_set(model)
    except ValueError as exc:
        raise FrozenSetError(str(exc)) from None
    n = es.n if pool_size is None else pool_size
    if not 1 <= n <= es.n:
        raise PoolSizeError(f"must lie in [1, {es.n}]")
    return frozen_pool(es, n)


# --------------------------------------------------------------------------- progress file


def _progress_store(path: Path, key: str) -> ItemStore:
    return ItemStore(path, key, FORMAT, key_field="fingerprint", items_field="results")


def load_progress(path: Path, key: str) -> dict[int, StartResult]:
    """The starts a study with fingerprint ``key`` finished, by position (empty: no file).

    Raises :class:`ProgressFileError` if ``path`` holds another study or is unreadable.
    """
    try:
        items = _progress_store(path, key).load()
        return {i: StartResult.from_dict(r) for i, r in items.items()}
    except KeyMismatchError:
        raise ProgressFileError(
            "holds a run with other options (controller, seed, n, search settings or "
            "starts); use another --out, or --fresh to discard it"
        ) from None
    except (ValueError, KeyError, TypeError) as exc:
        raise ProgressFileError(f"{path.name} is unreadable ({exc}); --fresh discards it") from None


def save_progress(path: Path, key: str, results: dict[int, StartResult]) -> None:
    """Record the finished starts (by position) atomically under fingerprint ``key``."""
    _progress_store(path, key).save({i: results[i].to_dict() for i in results})


# --------------------------------------------------------------------------- the study


def run_study(
    nc: NamedController,
    settings: CeilingSettings,
    model: ModelParams,
    out: Path,
    *,
    n: int,
    seed: int,
    preset: str,
    plant_changes: dict[str, Any],
    world: World = FLAT,
    evaluation: str | None = None,
    pool_size: int | None = None,
    workers: int = 1,
    concurrent: int = 8,
    fresh: bool = False,
    bars: Bars = no_bars,
    warn: Callable[[StudyWarning], object] | None = None,
) -> CeilingStudy:
    """Study ``n`` failures of ``nc`` drawn with ``seed`` and write the files into ``out``.

    The pool is the evaluation directory ``evaluation`` if given, else the first
    ``pool_size`` starts of the frozen set (None: all) with the controller evaluated on them.
    ``preset`` and ``plant_changes`` describe the plant ``model`` in the configuration;
    ``workers`` are the simulation threads, ``concurrent`` the starts searched together
    (speed only); ``fresh`` discards the recorded progress.  ``bars("evaluate" | "ceiling",
    total)`` gives the progress callbacks; ``warn`` receives :class:`StudyWarning`.

    Raises :class:`StudyError` (see its subclasses) on input the study cannot use.
    """
    say = warn if warn is not None else (lambda w: None)
    if evaluation is not None and pool_size is not None:
        raise PoolSizeError("give either --evaluation DIR or --pool N, not both")
    pool = _load_pool(nc, model, settings, world, evaluation, pool_size, say)
    if evaluation is None:
        evaluate_pool(
            pool, nc, model, settings.horizon, settings.success_criterion,
            out / EVALUATION_CACHE, world=world, threads=workers, bars=bars,
            integrator=settings.simulate_options,
        )  # fmt: skip

    # One generator, in this order: the draw of the failures, then one seed per start.
    rng = np.random.default_rng(seed)
    if pool.success.all():
        raise NoFailuresError(f"has no failure among the {pool.n} starts")
    index = select_failures(pool.success, n, rng)
    if index.size < n:
        few = f"only {index.size} failures among the {pool.n} starts; studying all of them"
        say(FewFailuresWarning(few))
    x0 = pool.states[index]
    config, identity = study_config(
        pool, index, settings, seed=seed, n_requested=n, controller=nc.describe(),
        model=model, preset=preset, world=world, plant_changes=plant_changes,
    )  # fmt: skip
    key = fingerprint(identity)
    progress_path = out / PROGRESS_FILE
    done = {} if fresh else load_progress(progress_path, key)
    results: dict[int, StartResult] = dict(done)

    start = time.perf_counter()
    with bars("ceiling", int(index.size)) as bar:
        if bar is not None and done:
            bar(len(done))

        def record(r: StartResult) -> None:
            results[r.position] = r
            save_progress(progress_path, key, results)
            if bar is not None:
                bar(1)

        found = search_ceiling(
            x0, rng=rng, settings=settings, model=model, controller=nc.controller,
            done=done, progress=record, concurrent=concurrent, threads=workers,
            world=None if world.nominal else world,
        )  # fmt: skip
    wall = time.perf_counter() - start

    controller_t = pool.t_fall[index]
    summary = summarise(
        found, settings, controller_t_fall=controller_t,
        pool_successes=int(pool.success.sum()), pool_size=pool.n,
    )  # fmt: skip
    summary["wall_time_s"]["this_run"] = wall
    summary["resumed_starts"] = len(done)
    body, hip = pool.body_angle[index], pool.hip_angle[index]
    config["threads"] = workers
    config["concurrent"] = concurrent
    config["provenance"] = provenance()
    config = json_ready(config)
    npz, js = write_results(
        out / NPZ_FILE, out / JSON_FILE, config=config, summary=summary, results=found,
        index=index, body_angle=body, hip_angle=hip, controller_t_fall=controller_t,
        settings=settings,
    )  # fmt: skip
    pictures = _write_pictures(pool, index, found, controller_t, settings, model, nc, world, out)
    return CeilingStudy(
        summary=summary, files=(npz, js, *pictures), pool_size=pool.n,
        pool_failures=pool.n - int(pool.success.sum()), resumed=len(done), wall_time=wall,
    )  # fmt: skip


def _write_pictures(
    pool: StartPool,
    index: np.ndarray,
    found: list[StartResult],
    controller_t: np.ndarray,
    settings: CeilingSettings,
    model: ModelParams,
    nc: NamedController,
    world: World,
    out: Path,
) -> list[Path]:
    """``ceiling.png`` and, if a start was saved, ``ceiling_strobe.png``; the paths written."""
    # Lazy: matplotlib is needed only once the search is done.
    from hopper.viz.ceiling import plot_ceiling, plot_ceiling_strobe
    from hopper.viz.maps import save_figure

    body, hip = pool.body_angle[index], pool.hip_angle[index]
    saved = np.array([r.saved for r in found])
    fig = plot_ceiling(
        pool.body_angle, pool.hip_angle, pool.success, body, hip, saved,
        np.array([r.saved_search for r in found]),
        np.array([r.min_body_height > 0.0 for r in found]), label=nc.label,
        horizon=settings.horizon, dt_search=settings.dt_search, dt_confirm=settings.dt_confirm,
        criterion=settings.success_criterion,
        open_loop=settings.open_loop if settings.upright else None,
    )  # fmt: skip
    pictures = [save_figure(fig, out / PNG_FILE)]
    strobe = plot_ceiling_strobe(
        found, pool.states[index], controller_t, body, hip, settings, model, nc.label,
        nc.controller, None if world.nominal else world,
    )  # fmt: skip
    if strobe is not None:
        pictures.append(save_figure(strobe, out / STROBE_FILE))
    return pictures


def summary_lines(
    study: CeilingStudy, settings: CeilingSettings, *, label: str, seed: int
) -> list[str]:
    """The study in a few lines of text for a terminal (the summary's headline numbers)."""
    s = study.summary
    lines = [
        f"hopper ceiling: {s['n']} failures of {label} at T = {settings.horizon:g} s "
        f"(of {study.pool_failures} among {study.pool_size} starts; seed {seed})",
        f"  criterion: {settings.criterion} for T = {settings.horizon:g} s",
        f"  saved (a schedule meets it at dt {settings.dt_confirm:g} s): {s['saved']} "
        f"({s['saved_fraction']:.1%}, 95% [{s['saved_ci_low']:.1%}, {s['saved_ci_high']:.1%}]); "
        f"at dt {settings.dt_search:g} s: {s['saved_at_dt_search']}",
    ]
    if settings.integrator != "rk4":
        lines.append(
            f"  simulated with {integrator_text(settings.simulate_options)}; the two dt are "
            "the grids of the hold segments"
        )
    ns = s["not_saved_best_t_fall"]
    if s["not_saved"]:
        lines.append(
            f"  nothing found: {s['not_saved']} (best t_f median {ns['median']:.2f} s, "
            f"range {ns['min']:.2f}-{ns['max']:.2f} s)"
        )
    else:
        lines.append("  nothing found: 0")
    lines.append(f"  saved with the body clear of the ground: {s['saved_body_clear']}")
    e = s["saved_end_state"]
    if e is not None:
        lines.append(
            f"  saved schedules at T: median |x_com_dot| {e['median_abs_com_x_velocity']:.2f} m/s, "
            f"median |phi| {e['median_abs_body_angle']:.2f} rad; body above hip in "
            f"{e['body_above_hip']}, |x_com_dot| < 1 m/s in {e['com_x_velocity_below_1']}"
        )
    pool = s["pool"]
    resumed = f" ({study.resumed} starts resumed)" if study.resumed else ""
    lines += [
        f"  implied ceiling on these {study.pool_size} starts: ROS@{settings.horizon:g}s >= "
        f"{pool['ceiling_ros_estimate']:.1%} (95% [{pool['ceiling_ros_ci_low']:.1%}, "
        f"{pool['ceiling_ros_ci_high']:.1%}]; the controller: {pool['controller_ros']:.1%})",
        f"  rollouts per start: median {s['evaluations']['median']:.0f}; "
        f"search time {s['wall_time_s']['per_start']:.2f} s per start; "
        f"this run {study.wall_time:.1f} s{resumed}",
        "wrote " + ", ".join(str(p) for p in study.files),
    ]
    return lines
