"""The ``hopper`` command line: ``hopper COMMAND --help`` describes each command."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from hopper import __version__
from hopper.commands.common import CLIError

#: Sub-command modules under :mod:`hopper.commands`, in the order ``--help`` lists them.
COMMANDS = (
    "simulate",
    "strobe",
    "evaluate",
    "map",
    "plot",
    "report",
    "train",
    "reproduce",
    "ceiling",
    "robustness",
    "export",
    "view",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hopper",
        description="Simulate Raibert's planar hopper, measure and learn controllers "
        "that keep it balanced (Tedrake & Seung 2002).",
    )
    parser.add_argument("--version", action="version", version=f"hopper {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"hopper.commands.{name.replace('-', '_')}")
        except ModuleNotFoundError as exc:
            if exc.name != f"hopper.commands.{name.replace('-', '_')}":
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        print(f"hopper {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hopper {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
