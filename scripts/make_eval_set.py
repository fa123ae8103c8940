"""Regenerate the frozen evaluation set (``spec/metric.md`` §1) and print its SHA-256.

Usage::

    .venv/bin/python scripts/make_eval_set.py            # write to a temporary file, compare
    .venv/bin/python scripts/make_eval_set.py --out FILE # write FILE

The file is a pure function of the seed and the sampling code: regenerating it must give the
same bytes, and so the hash pinned in ``hopper.evalset.EVAL_SET_SHA256``.  The script says
whether it does.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from hopper.evalset import (
    EVAL_SET_PATH,
    EVAL_SET_SEED,
    EVAL_SET_SHA256,
    EVAL_SET_SIZE,
    file_sha256,
    generate_eval_set,
    write_eval_set,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="where to write the .npz")
    parser.add_argument("--seed", type=int, default=EVAL_SET_SEED)
    parser.add_argument("--n", type=int, default=EVAL_SET_SIZE)
    args = parser.parse_args(argv)
    arrays = generate_eval_set(seed=args.seed, n=args.n)
    if args.out is None:
        with tempfile.TemporaryDirectory() as tmp:
            digest = write_eval_set(Path(tmp) / EVAL_SET_PATH.name, arrays)
        where = "(not kept)"
    else:
        digest = write_eval_set(args.out, arrays)
        where = str(args.out)
    print(f"sha256 {digest}  n={args.n} seed={args.seed}  {where}")
    print(f"pinned {EVAL_SET_SHA256}  ({'same' if digest == EVAL_SET_SHA256 else 'DIFFERENT'})")
    if EVAL_SET_PATH.exists():
        packaged = file_sha256(EVAL_SET_PATH)
        print(f"packaged file {EVAL_SET_PATH} has sha256 {packaged}")
    return 0 if digest == EVAL_SET_SHA256 else 1


if __name__ == "__main__":
    sys.exit(main())
