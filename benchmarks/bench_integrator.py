"""Simulated seconds per CPU-second of ``evaluate_controller``: adaptive vs RK4, side by side.

For each controller, the same frozen-set starts (T = 5 s, one thread, so that CPU seconds are
the simulator's) are evaluated with the adaptive integrator at its defaults and with RK4 at
dt = 1e-4 s, alternating in one run (``--blocks`` blocks of the starts, every setting on each
block in a rotating order, so that the shared machine's drift falls on all settings alike);
CPU time is ``time.process_time``.  The simulated seconds
are ``sum(min(t_fall, T))``.  A separate ``simulate`` of the same starts with the adaptive
integrator gives the mean accepted step and the vector-field evaluations per simulated second
(RK4: 4 / dt = 40,000 per simulated second, step 1e-4 s).

    .venv/bin/python benchmarks/bench_integrator.py                  # raibert 4,000, learned 2,000
    .venv/bin/python benchmarks/bench_integrator.py --quick          # a tenth of the starts
    .venv/bin/python benchmarks/bench_integrator.py --tolerances 1e-7:1e-9,3e-7:1e-7
    .venv/bin/python benchmarks/bench_integrator.py --controllers learned

``--tolerances`` (rtol:atol or rtol:atol:rate_scale, comma-separated) times each setting in
the same alternation (its key in the output ``adaptive rtol:atol[:rate_scale]``); the step and
evaluation counts are the defaults'.

Prints one JSON object per controller.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from accuracy_integrator import parse_setting  # the same --tolerances syntax

from hopper.analysis.ros import evaluate_controller
from hopper.controllers import RaibertController
from hopper.evalset import frozen_starts
from hopper.integrate import simulate
from hopper.weights import load_controller, shipped_weights_path

DEFAULT = (("raibert", 4000), ("learned", 2000), ("paper-learned", 2000))


def controller(name: str):  # type: ignore[no-untyped-def]
    if name == "raibert":
        return RaibertController()
    return load_controller(shipped_weights_path(name))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a tenth of the starts")
    ap.add_argument("--horizon", type=float, default=5.0)
    ap.add_argument("--tolerances", default="", help="rtol:atol,... (default: the defaults)")
    ap.add_argument(
        "--controllers", default=",".join(name for name, _ in DEFAULT),
        help="comma-separated subset of: " + ", ".join(name for name, _ in DEFAULT),
    )  # fmt: skip
    ap.add_argument(
        "--blocks", type=int, default=8,
        help="the starts are timed in this many blocks, the settings alternating on each",
    )  # fmt: skip
    args = ap.parse_args()
    if args.blocks < 1:
        ap.error(f"--blocks: {args.blocks}; must be a positive count")
    chosen = [name.strip() for name in args.controllers.split(",") if name.strip()]
    known = dict(DEFAULT)
    for name in chosen:
        if name not in known:
            ap.error(f"--controllers: {name!r} is not one of {', '.join(known)}")
    starts = frozen_starts()
    T = args.horizon
    for name in chosen:
        n = known[name]
        n = n // 10 if args.quick else n
        X = starts.first(n).states
        c = controller(name)
        # Compile both paths outside the timing.
        evaluate_controller(c, X[:2], horizons=(0.1,), threads=1)
        evaluate_controller(c, X[:2], horizons=(0.1,), threads=1, integrator="adaptive")
        row: dict[str, object] = {"controller": name, "starts": n, "horizon": T}
        # (output key, its speed-ratio key, keywords of evaluate_controller)
        settings: list[tuple[str, str, dict[str, object]]] = [
            ("adaptive", "speed_ratio", {"integrator": "adaptive"})
        ]
        for text in filter(None, args.tolerances.split(",")):
            _, tol = parse_setting(text)
            key = ":".join(f"{float(v):g}" for v in text.split(":"))
            kw = {"integrator": "adaptive", "adaptive": tol}
            settings.append((f"adaptive {key}", f"speed_ratio {key}", kw))
        runs = [*settings, ("rk4", "", {})]
        cpu = {label: 0.0 for label, _, _ in runs}
        t_fall: dict[str, list[np.ndarray]] = {label: [] for label, _, _ in runs}
        success: dict[str, list[np.ndarray]] = {label: [] for label, _, _ in runs}
        # Block by block, every setting on the same block in a rotating order, so that a drift
        # of the shared machine's speed during the run falls on all settings alike.
        for i, block in enumerate(np.array_split(np.arange(n), min(args.blocks, n))):
            for j in range(len(runs)):
                label, _, kw = runs[(i + j) % len(runs)]
                t0 = time.process_time()
                ev = evaluate_controller(c, X[block], horizons=(T,), threads=1, **kw)  # type: ignore[arg-type]
                cpu[label] += time.process_time() - t0
                t_fall[label].append(ev.t_fall)
                success[label].append(ev.success[0])
        for label, _, _ in runs:
            falls = np.concatenate(t_fall[label])
            sim_s = float(np.minimum(falls, T).sum())
            row[label] = {
                "cpu_s": cpu[label],
                "simulated_s": sim_s,
                "sim_s_per_cpu_s": sim_s / cpu[label],
                "ros": float(np.concatenate(success[label]).mean()),
            }
        r = row["rk4"]
        for label, key, _ in settings:
            row[key] = row[label]["sim_s_per_cpu_s"] / r["sim_s_per_cpu_s"]  # type: ignore[index]
        res = simulate(X, c, horizon=T, threads=1, integrator="adaptive")
        assert res.steps is not None and res.evaluations is not None
        sim_s = float(np.minimum(res.t_fall, T).sum())
        row["mean_accepted_step_s"] = sim_s / float(res.steps.sum())
        row["evaluations_per_simulated_s"] = float(res.evaluations.sum()) / sim_s
        row["rk4_evaluations_per_simulated_s"] = 4.0 / 1e-4
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
