"""Accuracy of the integrators on frozen-set starts against a tighter reference.

For each controller, simulate the first ``--starts`` starts of the frozen evaluation set to
``--horizon`` seconds with RK4 at dt = 1e-4 s (the default path) and the adaptive
Dormand-Prince 5(4) at the given tolerances, and compare with the same adaptive scheme at
rtol = 1e-10, atol = 1e-12 and a ground band of 1e-11 m (the reference; cross-checked with
RK4 at dt = 1e-6 on a few starts): t_fall error over the starts where either run falls
(median, 99th percentile, max, with t_fall capped at the horizon) and outcome flips at 5 s and
at the horizon.

    .venv/bin/python benchmarks/accuracy_integrator.py --starts 1000 --horizon 20 --threads 2

``--tolerances`` takes ``rtol:atol`` or ``rtol:atol:rate_scale`` (the rates' absolute
tolerance is ``atol * rate_scale``, :class:`hopper.adaptive.AdaptiveSettings`).  ``--tighter``
also compares the reference with the same scheme ten times tighter (rtol 1e-11, atol 1e-13):
the flips between the two are the floor that the closed loop's own sensitivity sets, and every
setting is also compared on the *determinate* starts only, those whose fall time the two
references give to within 1e-6 s (so that the figures measure the integrator, not the chaos of
the closed loop).  ``--cache DIR`` keeps the references' fall times (keyed by controller,
starts and horizon) for later runs.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from hopper.adaptive import AdaptiveSettings
from hopper.controllers import RaibertController
from hopper.evalset import load_eval_set
from hopper.integrate import simulate
from hopper.weights import load_controller, shipped_weights_path

CONTROLLERS = ("raibert", "paper-learned", "learned")
REFERENCE = AdaptiveSettings(rtol=1e-10, atol=1e-12, rate_scale=1.0, ground_band=1e-11)
TIGHTER = AdaptiveSettings(rtol=1e-11, atol=1e-13, rate_scale=1.0, ground_band=1e-12)


def parse_setting(text: str) -> tuple[str, AdaptiveSettings]:
    """``rtol:atol`` or ``rtol:atol:rate_scale`` -> (label, settings)."""
    values = [float(v) for v in text.split(":")]
    if len(values) not in (2, 3):
        raise SystemExit(f"--tolerances: {text!r}; expected rtol:atol or rtol:atol:rate_scale")
    label = f"adaptive rtol={values[0]:g} atol={values[1]:g}"
    kw = {"rtol": values[0], "atol": values[1]}
    if len(values) == 3:
        label += f" rate_scale={values[2]:g}"
        kw["rate_scale"] = values[2]
    return label, AdaptiveSettings(**kw)


def reference_fall_times(  # type: ignore[no-untyped-def]
    name: str,
    X: np.ndarray,
    c,
    T: float,
    threads: int,
    settings: AdaptiveSettings,
    cache: Path | None,
    tag: str,
) -> np.ndarray:
    """The fall times under ``settings``, from ``cache`` when it holds them."""
    path = None if cache is None else cache / f"{tag}_{name}_{len(X)}_{T:g}.npy"
    if path is not None and path.exists():
        return np.load(path)
    res = simulate(X, c, horizon=T, threads=threads, integrator="adaptive", adaptive=settings)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, res.t_fall)
    return res.t_fall


def controller(name: str):  # type: ignore[no-untyped-def]
    if name == "raibert":
        return RaibertController()
    return load_controller(shipped_weights_path(name))


def compare(
    t: np.ndarray, t_ref: np.ndarray, T: float, keep: np.ndarray | None = None
) -> dict[str, float | int]:
    """Fall-time errors and outcome flips of ``t`` against ``t_ref`` (over ``keep`` only)."""
    if keep is not None:
        t, t_ref = t[keep], t_ref[keep]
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
    ap.add_argument("--tighter", action="store_true", help="the reference against 10x tighter")
    ap.add_argument("--cache", type=Path, default=None, help="keep the reference fall times")
    ap.add_argument("--skip-rk4", action="store_true", help="do not rerun RK4 at dt = 1e-4")
    args = ap.parse_args()
    X = load_eval_set().states[: args.starts]
    T = args.horizon
    table: dict[str, dict[str, object]] = {}
    for name in args.controllers:
        c = controller(name)
        row: dict[str, object] = {}
        t0 = time.perf_counter()
        # The reference resolves every graze of the foot (no ground band beyond its atol).
        ref_t = reference_fall_times(name, X, c, T, args.threads, REFERENCE, args.cache, "ref")
        row["reference_wall_s"] = time.perf_counter() - t0
        keep = None
        if args.tighter:
            tight = reference_fall_times(name, X, c, T, args.threads, TIGHTER, args.cache, "tight")
            row["tighter reference rtol=1e-11 atol=1e-13"] = compare(tight, ref_t, T)
            keep = np.abs(np.minimum(tight, T) - np.minimum(ref_t, T)) <= 1e-6
            row["determinate starts"] = int(keep.sum())
        runs: list[tuple[str, np.ndarray]] = []
        if not args.skip_rk4:
            runs.append(("rk4 dt=1e-4", simulate(X, c, horizon=T, threads=args.threads).t_fall))
        for text in filter(None, args.tolerances.split(",")):
            label, settings = parse_setting(text)
            ad = simulate(X, c, horizon=T, threads=args.threads, integrator="adaptive",
                          adaptive=settings)  # fmt: skip
            runs.append((label, ad.t_fall))
        for label, t_fall in runs:
            row[label] = compare(t_fall, ref_t, T)
            if keep is not None:
                row[f"{label}, determinate starts"] = compare(t_fall, ref_t, T, keep)
        # Cross-check of the reference: RK4 at dt = 1e-6 on the first starts that fall early.
        early = np.flatnonzero(ref_t < 3.0)[: args.check_starts]
        checks = []
        for i in early:
            fine = simulate(X[i], c, horizon=min(T, 3.0), dt=1e-6)
            checks.append([int(i), float(ref_t[i]), float(fine.t_fall)])
        row["reference vs rk4 dt=1e-6 (start, t_ref, t_rk4)"] = checks
        table[name] = row
        print(name, json.dumps(row, indent=1), flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"starts": args.starts, "horizon": T, "table": table}, fh, indent=1)


if __name__ == "__main__":
    main()
