"""How far the hip turns in a drop's first seconds: the righting reflex's use of the hip joint.

The model has no hip joint limit (nothing in model.md §2-3 bounds it: the two links turn
freely about the hip), and the righting reflex (:mod:`hopper.controllers.reflex`) uses that: in
the free fall it turns the leg about the hip, more than once for drops near upside down, to turn
the body with zero angular momentum.  A real hopper's hip has a range; this measures what the
controllers ask of it, on the first ``--n`` frozen starts::

    .venv/bin/python scripts/hip_travel.py --controller learned --controller learned-pair \\
        --n 1000 --window 1.5 --out docs/results/righting_reflex/hip_travel.json

Per controller and start, over ``[0, window]`` s: the range of the hip angle
``alpha = phi - theta`` (max - min, rad), its total travel (the integral of ``|alpha_dot|``,
rad) and the largest ``|alpha_dot|`` (rad/s); the JSON has their quantiles, overall and for
``|phi_0| > 2`` rad, and the share of starts whose range exceeds one turn.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from hopper import __version__
from hopper.evalset import frozen_starts
from hopper.integrate import simulate
from hopper.io import provenance, write_json
from hopper.named import controller_by_name
from hopper.state import PHI, PHI_DOT, THETA, THETA_DOT

QUANTILES = (0.5, 0.9, 0.99, 1.0)


def hip_measures(trajectory: np.ndarray) -> dict[str, np.ndarray]:
    """Range [rad], travel [rad] and peak rate [rad/s] of the hip angle per row.

    ``trajectory`` (B, K, 12) states every step (NaN after a run's end).
    """
    alpha = trajectory[:, :, PHI] - trajectory[:, :, THETA]
    rate = trajectory[:, :, PHI_DOT] - trajectory[:, :, THETA_DOT]
    travel = np.nansum(np.abs(np.diff(alpha, axis=1)), axis=1)
    return {
        "range": np.nanmax(alpha, axis=1) - np.nanmin(alpha, axis=1),
        "travel": travel,
        "peak_rate": np.nanmax(np.abs(rate), axis=1),
    }


def _quantiles(values: np.ndarray) -> dict[str, float]:
    return {f"q{round(q * 100)}": float(np.quantile(values, q)) for q in QUANTILES}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", action="append", required=True, help="a controller name")
    p.add_argument("--n", type=int, default=1000, help="first n frozen starts")
    p.add_argument("--window", type=float, default=1.5, help="seconds from the drop")
    p.add_argument("--dt", type=float, default=5e-4, help="RK4 step [s]")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, required=True, help="JSON file")
    args = p.parse_args(argv)
    if args.window <= 0:
        print(f"hip_travel: --window {args.window!r}: must be positive", file=sys.stderr)
        return 2
    starts = frozen_starts(args.n)
    phi0 = np.abs(np.angle(np.exp(1j * starts.body_angle)))
    far = phi0 > 2.0
    out: dict[str, Any] = {
        "version": __version__,
        "provenance": provenance(),
        "starts": starts.describe(),
        "window_s": args.window,
        "dt": args.dt,
        "integrator": "rk4",
        "controllers": {},
    }
    for name in args.controller:
        res = simulate(
            starts.states,
            controller_by_name(name, None),
            dt=args.dt,
            horizon=args.window,
            record_every=1,
            threads=args.threads,
        )
        assert res.trajectory is not None
        m = hip_measures(res.trajectory)
        entry: dict[str, Any] = {
            key: {"all": _quantiles(v), "phi0_above_2": _quantiles(v[far])} for key, v in m.items()
        }
        entry["share_range_above_one_turn"] = float(np.mean(m["range"] > 2 * math.pi))
        entry["share_range_above_one_turn_phi0_above_2"] = float(
            np.mean(m["range"][far] > 2 * math.pi)
        )
        entry["n_phi0_above_2"] = int(far.sum())
        out["controllers"][name] = entry
        print(
            f"{name}: range median {entry['range']['all']['q50']:.2f} rad, "
            f"max {entry['range']['all']['q100']:.2f}; |phi0|>2: median "
            f"{entry['range']['phi0_above_2']['q50']:.2f}; > 1 turn "
            f"{100 * entry['share_range_above_one_turn']:.1f}%; peak rate median "
            f"{entry['peak_rate']['all']['q50']:.1f} rad/s, "
            f"max {entry['peak_rate']['all']['q100']:.1f}"
        )
    write_json(args.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
