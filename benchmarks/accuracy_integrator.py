"""Accuracy of the integrators on frozen-set starts against a tighter reference.

For each controller, simulate the first ``--starts`` starts of the frozen evaluation set to
``--horizon`` seconds with RK4 at dt = 1e-4 s (the default path) and the adaptive
Dormand-Prince 5(4) at the given tolerances, and compare with the same adaptive scheme at
rtol = 1e-10, atol = 1e-12 and a ground band of 1e-11 m (the reference; cross-checked with
RK4 at dt = 1e-6 on a few starts): t_fall error over the starts where either run falls
(median, 99th percentile, max, with t_fall capped at the horizon) and outcome flips at 5 s and
at the horizon.

    .venv/bin/python benchmarks/accuracy_integrator.py --starts 1000 --horizon 20 --threads 2
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hopper.adaptive import AdaptiveSettings
from hopper.controllers import RaibertController
from hopper.evalset import load_eval_set
from hopper.integrate import simulate
from hopper.weights import load_controller, shipped_weights_path

CONTROLLERS = ("raibert", "paper-learned", "learned")
REFERENCE = AdaptiveSettings(rtol=1e-10, atol=1e-12, ground_band=1e-11)


def controller(name: str):  # type: ignore[no-untyped-def]
    if name == "raibert":
        return RaibertController()
    return load_controller(shipped_weights_path(name))


def compare(t: np.ndarray, t_ref: np.ndarray, T: float) -> dict[str, float | int]:
    a = np.minimum(t, T)
    b = np.minimum(t_ref, T)
    either = (a < T) | (b < T)
    err = np.abs(a - b)[either]
    out: dict[str, float | int] = {"n_fallen_either": int(either.sum())}
    if err.size:
        out.update(
            median=float(np.median(err)),
            p99=float(np.percentile(err, 99)),
            max=float(err.max()),
        )
    for h in sorted({5.0, T}):
        # Success at h: no fall up to h (at the horizon itself: no fall at all).
        ok_a = a >= T if h >= T else a > h
        ok_b = b >= T if h >= T else b > h
        out[f"flips_{h:g}s"] = int(np.count_nonzero(ok_a != ok_b))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=1000)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--tolerances", default="1e-7:1e-9,1e-6:1e-8", help="rtol:atol,...")
    ap.add_argument("--check-starts", type=int, default=3, help="RK4 dt=1e-6 cross-checks")
    ap.add_argument("--out", default=None, help="write the table as JSON here")
    args = ap.parse_args()
    X = load_eval_set().states[: args.starts]
    T = args.horizon
    table: dict[str, dict[str, object]] = {}
    for name in args.controllers:
        c = controller(name)
        row: dict[str, object] = {}
        t0 = time.perf_counter()
        # The reference resolves every graze of the foot (no ground band beyond its atol).
        ref = simulate(X, c, horizon=T, threads=args.threads, integrator="adaptive",
                       adaptive=REFERENCE)  # fmt: skip
        row["reference_wall_s"] = time.perf_counter() - t0
        rk = simulate(X, c, horizon=T, threads=args.threads)
        row["rk4 dt=1e-4"] = compare(rk.t_fall, ref.t_fall, T)
        for pair in args.tolerances.split(","):
            rt, at = (float(v) for v in pair.split(":"))
            ad = simulate(X, c, horizon=T, threads=args.threads, integrator="adaptive", rtol=rt,
                          atol=at)  # fmt: skip
            row[f"adaptive rtol={rt:g} atol={at:g}"] = compare(ad.t_fall, ref.t_fall, T)
        # Cross-check of the reference: RK4 at dt = 1e-6 on the first starts that fall early.
        early = np.flatnonzero(ref.t_fall < 3.0)[: args.check_starts]
        checks = []
        for i in early:
            fine = simulate(X[i], c, horizon=min(T, 3.0), dt=1e-6)
            checks.append([int(i), float(ref.t_fall[i]), float(fine.t_fall)])
        row["reference vs rk4 dt=1e-6 (start, t_ref, t_rk4)"] = checks
        table[name] = row
        print(name, json.dumps(row, indent=1), flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"starts": args.starts, "horizon": T, "table": table}, fh, indent=1)


if __name__ == "__main__":
    main()
