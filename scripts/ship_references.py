"""Ship a reproduction's evaluations of the fixed controllers as the package's references.

    .venv/bin/python scripts/ship_references.py out/reproduce

copies ``evaluation/raibert.npz``, ``evaluation/learned.npz`` and their dt/2 checks into
``src/hopper/data/reference/``, named by each step's configuration key, and lists them in its
``index.json`` (:mod:`hopper.reproduce.references`).  A later ``hopper reproduce`` with the same
configuration re-simulates every 50th start of such a file and, if the bits agree, uses it
instead of measuring the controller again.  Run it whenever ``learned`` or the default budget
changes (the old files then match no configuration and can be deleted).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hopper.reproduce.references import write_references


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path, help="output directory of hopper reproduce")
    args = p.parse_args(argv)
    try:
        paths = write_references(args.out)
    except (OSError, ValueError) as exc:
        print(f"ship_references: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
