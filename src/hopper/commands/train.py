"""``hopper train``: learn a network controller with the paper's recipe (Tedrake & Seung §5).

    hopper train --config configs/paper.toml --out out/run1
    hopper train --config configs/smoke.toml --set line_search.n_directions=4 --out out/s
    hopper train --out out/run1 --resume        # continue after a kill or Ctrl-C

The configuration (every key, see :mod:`hopper.config`) is checked in full before anything is
simulated.  ``--seed``, ``--workers`` and ``--backend`` are shorthands for ``--set run.seed=...``
etc.  ``--resume`` reads the configuration saved in the run directory; a ``--config``/``--set``
given with it must agree with it, except for the keys that only change how the run executes
(backend, workers, checkpoint interval) and the wall-time budgets (``TrainConfig.RESUME_KEYS``;
the changes are noted in ``config.json``).  Ctrl-C writes a checkpoint and exits (status 130).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path
from typing import Any

from hopper.commands.common import (
    CLIError,
    add_disturbance_options,
    check_output_dir,
    output_lock,
    refuse_world_options,
    require_dask,
)

_DESCRIPTION = textwrap.fill(
    "Learn a network controller with the recipe of Tedrake & Seung 2002 §5: pretrain to "
    "imitate Raibert's controller, then a line search and a loosely converged simplex at each "
    "horizon T = 0.5 : 0.25 : 4.75, then a simplex at T = 5 forced to converge. Writes a run "
    "directory with the resolved configuration, a JSON-lines log, checkpoints, the best "
    "weights, a learning curve and a report of ROS@5s against Raibert's controller. "
    "With schedule.method = cma-es, openai-es or ars (configs/cmaes.toml) a population "
    "optimiser runs one stage per horizon instead.",
    width=78,
)
_EPILOG = """examples:
  hopper train --config configs/paper.toml --out out/run1
  hopper train --config configs/smoke.toml --set line_search.n_directions=4 --out out/s
  hopper train --out out/run1 --resume      # after a kill or Ctrl-C: the same result
  hopper train --config configs/cmaes.toml --out out/cma   # CMA-ES under the same schedule
  hopper train --config configs/paper.toml --backend dask --scheduler tcp://HOST:8786 --out o
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train",
        help="learn a network controller (paper §5 recipe), resumable",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", default=None, help="TOML configuration file (default: built-in)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one key, e.g. --set line_search.n_directions=10 (repeatable)",
    )
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument(
        "--workers", type=int, default=None, metavar="N",
        help="cores the training uses: the backend's workers, or the simulator's threads for "
        "PPO (0: one per core; default: the configuration's run.workers / ppo.threads)",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=None, help="root seed of the run")
    p.add_argument(
        "--backend",
        default=None,
        help="evaluation backend: serial, threads, process or dask (default: the configuration's)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="Dask scheduler for --backend dask (default: start a local cluster)",
    )
    p.add_argument(
        "--success",
        choices=("com", "clear", "upright"),
        default=None,
        help="criterion of the final report's headline (metric.md §2; --set eval.success=...)",
    )
    p.add_argument(
        "--progress",
        choices=("auto", "always", "never"),
        default="auto",
        help="progress bars on stderr (auto: when stderr is a terminal)",
    )
    add_disturbance_options(p, supported=False)
    p.set_defaults(func=run)


def _shorthands(args: argparse.Namespace, keys: dict[str, str]) -> dict[str, Any]:
    """The dotted configuration keys that ``--seed``, ``--workers`` etc. stand for, when given.

    ``keys`` maps an option's attribute name to its key (``{"seed": "run.seed"}``).
    """
    return {key: getattr(args, a) for a, key in keys.items() if getattr(args, a) is not None}


def _cli_config(args: argparse.Namespace, base: dict[str, Any] | None) -> Any:
    from hopper.config import ConfigError, TrainConfig, apply_overrides, load_config

    top = _shorthands(
        args,
        {
            "seed": "run.seed",
            "workers": "run.workers",
            "backend": "run.backend",
            "scheduler": "run.scheduler",
            "success": "eval.success",
        },
    )
    try:
        if base is not None and args.config is None:
            from hopper.config import toml_value

            data = apply_overrides(base, [f"{k}={toml_value(v)}" for k, v in top.items()])
            return TrainConfig.from_dict(apply_overrides(data, args.overrides))
        return load_config(args.config, args.overrides, **top)
    except ConfigError as exc:
        option = "--config" if exc.key == "--config" else f"config key {exc.key}"
        raise CLIError(option, repr(exc.value), exc.allowed) from None


def _record_resume(out: Path, old: Any, new: Any) -> None:
    """Note in ``config.json`` which keys a resumed session changed (wall-time budgets etc.)."""
    from hopper.config import diff_keys
    from hopper.io import read_json, write_json

    keys = diff_keys(old, new)
    if not keys:
        return
    doc = read_json(out / "config.json")
    o, n = old.to_dict(), new.to_dict()
    changes = {}
    for k in keys:
        sec, name = k.split(".", 1)
        changes[k] = [o[sec].get(name), n[sec].get(name)]
    doc.setdefault("resumed_with", []).append(changes)
    write_json(out / "config.json", doc)


def _is_ppo(args: argparse.Namespace) -> bool:
    """Whether this run is PPO: the saved configuration's method, or the given one's."""
    from hopper.config import ConfigError, apply_overrides, read_toml
    from hopper.rl.run import is_ppo_config

    if args.resume:
        from hopper.io import read_json

        try:
            return is_ppo_config(read_json(Path(args.out) / "config.json")["config"])
        except (OSError, ValueError, KeyError, TypeError):
            return False
    try:
        data = read_toml(args.config) if args.config is not None else {}
        return is_ppo_config(apply_overrides(data, args.overrides))
    except ConfigError as exc:
        option = "--config" if exc.key == "--config" else f"config key {exc.key}"
        raise CLIError(option, repr(exc.value), exc.allowed) from None


def run(args: argparse.Namespace) -> int:
    refuse_world_options(
        args, "train",
        "the plant and the ground come from the configuration (model.preset; PPO: ppo.preset, "
        "ppo.plant, ppo.terrain), without pushes",
    )  # fmt: skip
    if _is_ppo(args):
        return _run_ppo(args)
    if args.resume and not (Path(args.out) / "checkpoint" / "latest.json").exists():
        raise CLIError("--resume", str(args.out), "no checkpoint in this run directory")
    out = check_output_dir("--out", args.out, command="train")
    if not args.resume:
        # The whole configuration, and the extra its backend needs, before the directory is made.
        _require_backend(args, _cli_config(args, None))
    # One run at a time in a run directory: a second gets an error, not mixed files.
    with output_lock("--out", out):
        return _run(args, out)


def _require_backend(args: argparse.Namespace, cfg: Any) -> None:
    """Exit 2 before any simulation if the configuration's backend needs a missing extra."""
    if cfg.run.backend == "dask":
        require_dask("--backend" if args.backend else "config key run.backend", "dask")


def _run(args: argparse.Namespace, out: Path) -> int:
    from hopper.config import ConfigError, TrainConfig, diff_keys, with_recorded_integrators
    from hopper.io import read_json
    from hopper.train import CheckpointError, Trainer, TrainingInterrupted

    saved: dict[str, Any] | None = None
    if args.resume:
        try:
            # A recorded section without integrator keys was run at RK4 (the records leave
            # them out there), whatever today's default.
            saved = with_recorded_integrators(
                read_json(out / "config.json")["config"], TrainConfig.INTEGRATOR_SECTIONS
            )
            saved_cfg = TrainConfig.from_dict(saved)
        except (ValueError, KeyError, TypeError) as exc:
            raise CLIError(
                "--resume", str(out), f"unreadable saved configuration ({exc})"
            ) from None
        cfg = _cli_config(args, saved)
        changed = diff_keys(cfg, saved_cfg, ignore=TrainConfig.RESUME_KEYS)
        if changed:
            raise CLIError(
                "--resume",
                str(out),
                f"the configuration differs from the saved one in {', '.join(changed)}; "
                f"only {', '.join(TrainConfig.RESUME_KEYS)} may change",
            )
        _record_resume(out, saved_cfg, cfg)
    else:
        cfg = _cli_config(args, None)
        if (out / "checkpoint" / "latest.json").exists():
            raise CLIError(
                "--out", str(out), "holds a run already; use --resume or another directory"
            )
    _require_backend(args, cfg)
    progress = args.progress == "always" or (args.progress == "auto" and sys.stderr.isatty())
    trainer = Trainer(cfg, out, progress=progress)
    if args.resume:
        try:
            trainer.verify_checkpoint()
        except CheckpointError as exc:
            raise CLIError("--resume", str(out), str(exc)) from None
    print(
        f"hopper train: {len(trainer.stages)} stages, {cfg.objective.n_starts} starts, "
        f"backend {cfg.run.backend} ({cfg.run.workers or 'all'} workers) -> {out}",
        file=sys.stderr,
    )
    try:
        result = trainer.run(resume=args.resume)
    except TrainingInterrupted as exc:
        print(f"hopper train: {exc}; continue with --resume", file=sys.stderr)
        return 130
    except CheckpointError as exc:
        raise CLIError("--resume", str(out), str(exc)) from None
    except ConfigError as exc:
        raise CLIError(f"config key {exc.key}", repr(exc.value), exc.allowed) from None
    except ConnectionError as exc:
        # The Dask cluster could not be reached or went away; checkpoints are intact.
        print(f"hopper train: cluster error: {exc}; continue with --resume", file=sys.stderr)
        return 2
    res = result.report["results"]
    tr = result.report["training"]
    parts = [f"{k} {v['ros']:.4f}" for k, v in res.items()]
    print(
        f"hopper train: done: {tr['simulations']} simulations in {tr['wall_seconds']:.0f} s; "
        f"ROS@{result.report['eval']['horizon']:g}s on {res['raibert']['n']} eval starts: "
        + ", ".join(parts),
        file=sys.stderr,
    )
    print(str(out / "report.md"))
    return 0


def _ppo_config(args: argparse.Namespace, base: dict[str, Any] | None) -> Any:
    from hopper.config import ConfigError, apply_overrides, read_toml, toml_value
    from hopper.rl.run import ppo_config_from_dict

    for option, value in (("--backend", args.backend), ("--scheduler", args.scheduler)):
        if value is not None:
            raise CLIError(option, value, "PPO steps its hoppers in this process (no backend)")
    # --workers is the simulator's threads: PPO has no pool of workers.
    top = _shorthands(
        args, {"seed": "run.seed", "workers": "ppo.threads", "success": "eval.success"}
    )
    try:
        data = base if base is not None else read_toml(args.config)
        data = apply_overrides(data, [f"{k}={toml_value(v)}" for k, v in top.items()])
        return ppo_config_from_dict(apply_overrides(data, args.overrides))
    except ConfigError as exc:
        option = "--config" if exc.key == "--config" else f"config key {exc.key}"
        raise CLIError(option, repr(exc.value), exc.allowed) from None


def _run_ppo(args: argparse.Namespace) -> int:
    """``hopper train`` with ``schedule.method = "ppo"`` (:mod:`hopper.rl.run`)."""
    from hopper.config import ConfigError, with_recorded_integrators
    from hopper.io import read_json
    from hopper.rl.ppo import require_rl
    from hopper.rl.run import (
        INTEGRATOR_SECTIONS,
        PPORunConfig,
        has_checkpoint,
        ppo_config_from_dict,
        run_ppo,
        training_totals,
    )

    try:
        require_rl()
    except ImportError as exc:
        raise CLIError("--config", str(args.config), str(exc)) from None
    out = Path(args.out)
    if args.resume:
        if not has_checkpoint(out):
            raise CLIError("--resume", str(out), "no checkpoint in this run directory")
        # A recorded section without integrator keys was run at RK4, whatever today's default.
        saved = with_recorded_integrators(read_json(out / "config.json")["config"],
                                          INTEGRATOR_SECTIONS)  # fmt: skip
        cfg = _ppo_config(args, saved if args.config is None else None)
        try:
            old = ppo_config_from_dict(saved)
        except ConfigError as exc:
            raise CLIError(
                "--resume", str(out), f"unreadable saved configuration ({exc})"
            ) from None
        changed = cfg.changed_keys(old)
        if changed:
            raise CLIError(
                "--resume",
                str(out),
                f"the configuration differs from the saved one in {', '.join(changed)}; only "
                f"{', '.join(PPORunConfig.RESUME_KEYS)} may change",
            )
    else:
        cfg = _ppo_config(args, None)
        out = check_output_dir("--out", args.out, command="train")
        if has_checkpoint(out):
            raise CLIError(
                "--out", str(out), "holds a run already; use --resume or another directory"
            )

    def log(msg: str) -> None:
        print(f"hopper train: {msg}", file=sys.stderr, flush=True)

    with output_lock("--out", out):
        try:
            report = run_ppo(cfg, out, resume=args.resume, log=log)
        except KeyboardInterrupt:
            log(f"interrupted; checkpoint in {out}; continue with --resume")
            return 130
    res = report["results"]
    T = cfg.eval.horizons[-1]
    parts = []
    for name, s in res.items():
        by = next(b for b in s["by_horizon"] if b["horizon"] == T)
        parts.append(
            f"{name} " + ", ".join(f"{c} {by['criteria'][c]['ros']:.4f}" for c in by["criteria"])
        )
    total = training_totals(report["training"])
    log(
        f"done: {total['simulated_seconds']:.0f} simulated s in {total['wall_s']:.0f} s; "
        f"ROS@{T:g}s on {cfg.eval.n} frozen starts: " + "; ".join(parts)
    )
    print(str(out / "report.md"))
    return 0
