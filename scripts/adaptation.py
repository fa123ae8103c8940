"""The paper's "adjusting online": retrain a controller on one changed plant or terrain.

The paper hopes its controller could be adjusted "to account for small changes in the model".
Given one condition of the robustness suite (a plant change or a step terrain), this trains PPO
on that condition twice, from the same seed and budget:

* ``fine-tune``: from a trained Stable-Baselines3 policy (``--start``, its actor and critic),
  with the settings of ``--config`` (default ``configs/ppo_upright_20s.toml``);
* ``scratch``: the project's recipe from the start (``--scratch-config``, default
  ``configs/ppo.toml``: behaviour cloning of the held Raibert controller, then PPO);

and every ``--every`` simulated seconds measures ROS@T of the deterministic policy on the
condition, from the suite's first ``--n`` frozen starts (recomputed for the changed plant), under
``com`` and ``upright`` (metric.md §2).  The table gives, for each run, ROS against simulated
seconds of training and the first budget at which it reaches the target (``--target``, default:
the starting controller's own nominal ROS on the same starts, less 2 points).

Usage::

    python scripts/adaptation.py --condition steps-8cm-s1 --start DIR/policy.zip \
        --budget 30000 --every 10000 --n 300 --out docs/results/adaptation/steps-8cm-s1

Writes ``adaptation.json`` (configuration, the curves) and ``adaptation.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

from hopper.analysis.robustness import run_suite, select_conditions
from hopper.analysis.ros import json_ready
from hopper.io import provenance, write_json
from hopper.rl.ppo import PPOSettings, export_controller, train_ppo

CRITERIA = ("com", "upright")


def _settings(base: dict[str, Any], condition: Any, **changes: Any) -> PPOSettings:
    d = dict(base)
    d.update(changes)
    d["plant"] = dict(condition.changes)
    t = condition.world.terrain
    d["terrain"] = "flat" if t is None else t.spec()
    return PPOSettings.from_dict(d)


def _measure(controller: Any, condition: Any, n: int, horizon: float, dt: float) -> dict[str, Any]:
    ((_, ev),) = run_suite(controller, [condition], n=n, horizon=horizon, dt=dt, threads=1)
    return {c: ev.criterion_summary(c, horizon) for c in CRITERIA}


def _train(label: str, settings: PPOSettings, args: argparse.Namespace, condition: Any) -> dict:
    points: list[dict[str, Any]] = []
    next_at = [0.0]

    def on_rollout(model: Any, record: dict[str, Any]) -> None:
        sim = float(record["simulated_seconds"])
        if sim + 1e-9 < next_at[0]:
            return
        ctrl = export_controller(model, record)
        m = _measure(ctrl, condition, args.n, args.horizon, args.dt)
        points.append({"simulated_s": sim, "wall_s": float(record["wall_s"]), **m})
        print(
            f"adaptation: {label}: {sim:8.0f} sim-s  "
            + "  ".join(f"{c} {100 * m[c]['ros']:.1f}%" for c in CRITERIA),
            file=sys.stderr,
            flush=True,
        )
        next_at[0] = sim + args.every

    t0 = time.perf_counter()
    model, record = train_ppo(settings, on_rollout=on_rollout)
    final = export_controller(model, record)
    m = _measure(final, condition, args.n, args.horizon, args.dt)
    points.append({"simulated_s": float(record["simulated_seconds"]),
                   "wall_s": time.perf_counter() - t0, **m})  # fmt: skip
    shown = "  ".join(f"{c} {100 * m[c]['ros']:.1f}%" for c in CRITERIA)
    print(f"adaptation: {label}: final {shown}", file=sys.stderr, flush=True)
    return {"settings": settings.to_dict(), "warm_start": record.get("warm_start"),
            "points": points}  # fmt: skip


def _first_reaching(points: list[dict[str, Any]], criterion: str, target: float) -> float | None:
    for p in points:
        if p[criterion]["ros"] >= target:
            return float(p["simulated_s"])
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--condition", required=True, help="a suite condition (plant or terrain)")
    ap.add_argument("--start", required=True, help="Stable-Baselines3 policy.zip to fine-tune")
    ap.add_argument(
        "--start-controller",
        default="learned",
        help="the same controller by name or weights file, for its nominal ROS",
    )
    ap.add_argument(
        "--config",
        default="configs/ppo_upright_20s.toml",
        help="fine-tuning settings (ppo section)",
    )
    ap.add_argument(
        "--scratch-config", default="configs/ppo.toml", help="the recipe from scratch (ppo section)"
    )
    ap.add_argument("--budget", type=float, default=30000.0, help="simulated seconds per run")
    ap.add_argument("--every", type=float, default=10000.0, help="simulated s between measures")
    ap.add_argument("--n", type=int, default=300, help="frozen starts per measure")
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=5e-4, help="RK4 step of the measures [s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", default="fine-tune,scratch")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    (condition,) = select_conditions(args.condition)
    if condition.world.pushes:
        ap.error("--condition: pushes are not a plant or terrain change")
    base = tomllib.loads(Path(args.config).read_text())["ppo"]
    base.update(sim_seconds=args.budget, seed=args.seed)
    scratch = tomllib.loads(Path(args.scratch_config).read_text())["ppo"]
    scratch.update(sim_seconds=args.budget, seed=args.seed)

    from hopper.named import controller_by_name  # the CLI's own controller names

    name = args.start_controller
    start_ctrl = (
        controller_by_name(None, name) if name.endswith(".npz") else controller_by_name(name, None)
    )
    (nominal,) = select_conditions("nominal")
    start_nominal = _measure(start_ctrl, nominal, args.n, args.horizon, args.dt)
    start_changed = _measure(start_ctrl, condition, args.n, args.horizon, args.dt)
    targets = {c: start_nominal[c]["ros"] - 0.02 for c in CRITERIA}
    print(f"adaptation: {args.start_controller} nominal "
          + "  ".join(f"{c} {100 * start_nominal[c]['ros']:.1f}%" for c in CRITERIA)
          + f"; on {condition.name} "
          + "  ".join(f"{c} {100 * start_changed[c]['ros']:.1f}%" for c in CRITERIA),
          file=sys.stderr, flush=True)  # fmt: skip

    runs: dict[str, Any] = {}
    for label in [r.strip() for r in args.runs.split(",") if r.strip()]:
        if label == "fine-tune":
            s = _settings(base, condition, warm_start=str(Path(args.start)))
        elif label == "scratch":
            s = _settings(scratch, condition)
        else:
            ap.error(f"--runs: {label!r}; allowed fine-tune, scratch")
        runs[label] = _train(label, s, args, condition)
        runs[label]["reaches_target_at_s"] = {
            c: _first_reaching(runs[label]["points"], c, targets[c]) for c in CRITERIA
        }

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = {
        "condition": condition.to_dict(),
        "start": {
            "policy": str(args.start),
            "controller": args.start_controller,
            "nominal": start_nominal,
            "on_condition": start_changed,
        },
        "targets": targets,
        "measure": {
            "n": args.n,
            "horizon": args.horizon,
            "dt": args.dt,
            "starts": "first n frozen starts, recomputed for the plant",
        },
        "budget_sim_seconds": args.budget,
        "runs": runs,
        "command": " ".join(sys.argv),
        "provenance": provenance(),
    }
    write_json(out / "adaptation.json", json_ready(data))
    lines = [
        f"# Adapting to `{condition.name}` ({condition.describe()})",
        "",
        f"ROS@{args.horizon:g}s on the first {args.n} frozen starts (dt {args.dt:g} s). "
        f"`{args.start_controller}` measures "
        + ", ".join(f"{c} {100 * start_nominal[c]['ros']:.1f}%" for c in CRITERIA)
        + " nominally and "
        + ", ".join(f"{c} {100 * start_changed[c]['ros']:.1f}%" for c in CRITERIA)
        + " on this condition; target: nominal - 2 points.",
        "",
        "| run | simulated s | " + " | ".join(f"{c} ROS" for c in CRITERIA) + " |",
        "|---|---:|" + "---:|" * len(CRITERIA),
    ]
    for label, run in runs.items():
        for p in run["points"]:
            cells = " | ".join(
                f"{100 * p[c]['ros']:.1f}% [{100 * p[c]['ros_ci_low']:.1f}, "
                f"{100 * p[c]['ros_ci_high']:.1f}]"
                for c in CRITERIA
            )
            lines.append(f"| {label} | {p['simulated_s']:.0f} | {cells} |")
    lines += ["", "First budget reaching the target [simulated s]:", ""]
    for label, run in runs.items():
        r = run["reaches_target_at_s"]
        when = [
            f"{c} {'not within the budget' if r[c] is None else f'{r[c]:.0f}'}" for c in CRITERIA
        ]
        lines.append(f"- {label}: " + ", ".join(when))
    (out / "adaptation.md").write_text("\n".join(lines) + "\n")
    print(f"adaptation: wrote {out}/adaptation.json, adaptation.md", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
