"""The compiled MLP controller: four hidden units summed at a time against one at a time.

``hopper.controllers.mlp.mlp_action`` sums four hidden units' inputs side by side (four
independent chains of additions, each in its inputs' order, so the bits are those of one unit
at a time).  This times it against the same network evaluated one unit at a time (the form it
had before: ``mlp_action_summed(..., four=False)``), in one process, on the shipped gated
pair's two 64-64 networks, over states drawn around the drops, and checks that both give the
same bits.

    .venv/bin/python benchmarks/bench_mlp.py            # 20,000 states, best of 5 rounds

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from hopper._jit import njit
from hopper.controllers.mlp import mlp_action_summed, mlp_scratch_size
from hopper.weights import load_controller, shipped_weights_path


@njit(cache=False)
def _all(four, X, w, netspec, out):  # type: ignore[no-untyped-def]
    scratch = np.empty(mlp_scratch_size(netspec))
    for b in range(X.shape[0]):
        a0, a1 = mlp_action_summed(X[b], w, netspec, four, scratch)
        out[b, 0] = a0
        out[b, 1] = a1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    c = load_controller(shipped_weights_path("learned-pair"))
    packed = c.netspec_array()
    w_all = np.ascontiguousarray(c.weights[0])
    n = w_all.size // 2
    rng = np.random.default_rng(0)
    scale = np.array([1.0, 1.0, 3.0, 3.0, 0.3, 2.0, 2.0, 5.0, 5.0, 1.0, 0.1, 1.0])
    X = rng.normal(size=(args.states, 12)) * scale
    row: dict[str, object] = {"states": args.states, "rounds": args.rounds, "networks": []}
    for w in (np.ascontiguousarray(w_all[:n]), np.ascontiguousarray(w_all[n:])):
        a = np.empty((len(X), 2))
        b = np.empty((len(X), 2))
        _all(True, X, w, packed, a)
        _all(False, X, w, packed, b)
        best = {"blocked": math.inf, "one_at_a_time": math.inf}
        for _ in range(args.rounds):
            for key, four, out in (("one_at_a_time", False, b), ("blocked", True, a)):
                t0 = time.perf_counter()
                _all(four, X, w, packed, out)
                best[key] = min(best[key], time.perf_counter() - t0)
        row["networks"].append(
            {  # type: ignore[union-attr]
                "us_per_state_blocked": best["blocked"] / len(X) * 1e6,
                "us_per_state_one_at_a_time": best["one_at_a_time"] / len(X) * 1e6,
                "speedup": best["one_at_a_time"] / best["blocked"],
                "bit_identical": bool(np.array_equal(a, b)),
            }
        )
    print(json.dumps(row))


if __name__ == "__main__":
    main()
