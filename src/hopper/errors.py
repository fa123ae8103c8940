"""The one error of a bad user-given value, shared by the command line and the scripts.

``hopper.commands`` raises it as ``CLIError`` (the same class); ``benchmarks/`` and
``scripts/`` raise it for their own options, so nothing outside the command line imports
``hopper.commands``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["OptionError"]


class OptionError(Exception):
    """A bad option value: ``option``, ``value`` and what is allowed.

    ``str(error)`` is ``"<option> <value>: <allowed>"``, the one-line message the command line
    prints before exiting with status 2.
    """

    def __init__(self, option: str, value: Any, allowed: str) -> None:
        super().__init__(f"{option} {value!s}: {allowed}")
        self.option = option
        self.value = value
        self.allowed = allowed
