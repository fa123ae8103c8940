"""Options and checks shared by the sub-commands.

Bad input raises :class:`CLIError`, which the entry point turns into one line naming the option,
the value and what is allowed, and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hopper.controllers import CONTROLLER_NAMES, Controller, make_controller
from hopper.params import PRESETS, ModelParams, preset
from hopper.weights import SHIPPED_WEIGHTS


class CLIError(Exception):
    """A bad command-line value: ``option``, ``value`` and what is allowed."""

    def __init__(self, option: str, value: Any, allowed: str) -> None:
        super().__init__(f"{option} {value!s}: {allowed}")
        self.option = option
        self.value = value
        self.allowed = allowed


def warn(message: str) -> None:
    """A warning for the user on stderr (the CLI reports; the library does not)."""
    print(f"hopper: warning: {message}", file=sys.stderr)


def positive_float(option: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise CLIError(option, value, "must be a positive finite number")
    return value


# --------------------------------------------------------------------------- limits

#: Longest horizon any command simulates [s] (the paper's longest is 5 s, ours 20 s).
MAX_HORIZON = 1000.0
#: Most RK4 steps of one trajectory (horizon / dt): 10^8 steps take minutes for one drop.
MAX_STEPS = 10**8
#: Most starts (or map cells) one command simulates: 100 times the frozen evaluation set.
MAX_STARTS = 10**6


def check_horizon(option: str, horizon: float, dt: float, *, dt_option: str = "--dt") -> float:
    """A positive horizon of at most :data:`MAX_HORIZON` and :data:`MAX_STEPS` steps of ``dt``."""
    positive_float(option, horizon)
    if horizon > MAX_HORIZON:
        raise CLIError(option, f"{horizon:g}", f"must be at most {MAX_HORIZON:g} s")
    if horizon / dt > MAX_STEPS:
        raise CLIError(
            dt_option, f"{dt:g}",
            f"horizon {horizon:g} s would take {horizon / dt:.3g} steps; at most "
            f"{MAX_STEPS:.0e} steps per trajectory (raise {dt_option} or shorten the horizon)",
        )  # fmt: skip
    return horizon


def check_count(option: str, n: int, what: str = "starts", *, value: Any = None) -> int:
    """A count of simulations from 1 to :data:`MAX_STARTS` (``value``: what the user typed)."""
    if not 1 <= n <= MAX_STARTS:
        shown = n if value is None else f"{value} ({n:,} {what})"
        raise CLIError(option, shown, f"must be a number of {what} from 1 to {MAX_STARTS:,}")
    return n


# --------------------------------------------------------------------------- outputs


def _probe_directory(option: str, path: Path, directory: Path) -> None:
    """Raise :class:`CLIError` unless a file can be created in the existing ``directory``."""
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".hopper-write-test.")
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        raise CLIError(
            option, path, f"cannot write in {directory} ({reason}); name a writable place"
        ) from None
    os.close(fd)
    os.unlink(tmp)


def _existing_ancestor(option: str, path: Path) -> Path:
    """The nearest existing ancestor of ``path``, which must be a directory."""
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise CLIError(option, path, f"cannot be created: {parent} is a file, not a directory")
    return parent


#: Files that show which command wrote a directory (any one of them suffices).
DIRECTORY_MARKERS: dict[str, tuple[str, ...]] = {
    "simulate": ("trajectory.npz",),
    "evaluate": ("summary.json", "results.npz"),
    "train": ("checkpoint", "log.jsonl", "starts.npz"),
    "reproduce": ("steps",),
    "report": ("data/evaluation",),
}
#: Commands whose outputs share file names (config.json, report.md): one must not overwrite
#: the other's directory.
CONFLICTS: dict[str, frozenset[str]] = {
    "simulate": frozenset({"evaluate", "train"}),
    "evaluate": frozenset({"simulate", "train"}),
    "train": frozenset({"simulate", "evaluate", "reproduce", "report"}),
    "reproduce": frozenset({"train", "report"}),
    "report": frozenset({"train", "reproduce"}),
}


def directory_owner(path: Path) -> str | None:
    """The command whose outputs ``path`` holds, judged by :data:`DIRECTORY_MARKERS`."""
    for command, markers in DIRECTORY_MARKERS.items():
        if any((path / m).exists() for m in markers):
            return command
    return None


def check_output_dir(
    option: str, value: str | os.PathLike[str], *, command: str | None = None
) -> Path:
    """An output directory that exists and is writable, or can be created (nothing is made).

    With ``command``, a directory holding another command's outputs whose file names this one
    would overwrite (``config.json``, ``report.md``) is refused.  Call it before anything is
    simulated, so a bad ``--out`` fails in an instant.
    """
    path = Path(value)
    if path.exists():
        if not path.is_dir():
            raise CLIError(option, path, "must be a directory (it is an existing file)")
        owner = directory_owner(path) if command is not None else None
        if command is not None and owner in CONFLICTS.get(command, ()):
            raise CLIError(
                option, path,
                f"holds the output of hopper {owner}, which hopper {command} would overwrite; "
                "name another directory",
            )  # fmt: skip
        _probe_directory(option, path, path)
    else:
        _probe_directory(option, path, _existing_ancestor(option, path))
    return path


def check_output_file(option: str, value: str | os.PathLike[str]) -> Path:
    """An output file that can be written (its directory exists and is writable, or can be made)."""
    path = Path(value)
    if path.is_dir():
        raise CLIError(option, path, "must be a file name (it is an existing directory)")
    if path.exists() and not os.access(path, os.W_OK):
        raise CLIError(option, path, "exists and is not writable")
    parent = path.absolute().parent
    if parent.exists():
        if not parent.is_dir():
            raise CLIError(option, path, f"cannot be created: {parent} is a file")
        _probe_directory(option, path, parent)
    else:
        _probe_directory(option, path, _existing_ancestor(option, path))
    return path


@contextlib.contextmanager
def output_lock(option: str, directory: Path) -> Iterator[Path]:
    """Create ``directory`` and hold an exclusive lock on it while the block runs.

    A second run writing into the same directory meanwhile gets a :class:`CLIError` instead of
    interleaving its files with the first run's.  The lock dies with the process (even on
    SIGKILL); no lock file is left behind.
    """
    import fcntl

    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(directory, os.O_RDONLY)
    except OSError as exc:
        raise CLIError(option, directory, f"cannot be created ({exc.strerror})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise CLIError(
                option, directory,
                "another hopper run is writing to this directory; wait for it or use another",
            ) from None  # fmt: skip
        yield directory
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- options


def add_model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--preset",
        default="tedrake",
        help=f"plant parameters: one of {', '.join(PRESETS)} (default: tedrake)",
    )


def model_from_args(args: argparse.Namespace) -> ModelParams:
    try:
        return preset(args.preset)
    except ValueError:
        raise CLIError("--preset", args.preset, f"allowed: {', '.join(PRESETS)}") from None


#: Controllers that need no weights file: the built-in ones and those shipped as package data.
NAMED_CONTROLLERS = (*CONTROLLER_NAMES, *SHIPPED_WEIGHTS)
CONTROLLER_CHOICES = (*NAMED_CONTROLLERS, "network")


def add_controller_options(p: argparse.ArgumentParser, *, required: bool = True) -> None:
    p.add_argument(
        "--controller",
        required=required,
        help=f"controller: one of {', '.join(CONTROLLER_CHOICES)} (network needs --weights)",
    )
    p.add_argument("--weights", default=None, help="weights file (.npz) of a network controller")


def resolve_controller(
    name: str | None, weights: str | None, *, option: str = "--controller"
) -> Controller:
    """The controller named on the command line (a weights file implies ``network``)."""
    if name is None and weights is not None:
        name = "network"
    if name in SHIPPED_WEIGHTS:
        from hopper.weights import load_controller, shipped_weights_path

        if weights is not None:
            warn(f"--weights is ignored for the shipped controller {name!r}")
        return load_controller(shipped_weights_path(name))
    if name == "network" or (weights is not None and name not in NAMED_CONTROLLERS):
        if weights is None:
            raise CLIError(option, name, "the network controller needs --weights FILE")
        from hopper.weights import load_controller

        try:
            return load_controller(weights)
        except ValueError as exc:
            raise CLIError("--weights", weights, str(exc)) from None
    if name not in CONTROLLER_NAMES:
        raise CLIError(option, name, f"allowed: {', '.join(CONTROLLER_CHOICES)}")
    if weights is not None:
        warn(f"--weights is ignored for controller {name!r}")
    return make_controller(name)


def add_success_option(p: argparse.ArgumentParser) -> None:
    """``--success {com,clear,upright}``: the criterion the headline figures refer to."""
    from hopper.integrate import CRITERIA

    p.add_argument(
        "--success",
        choices=CRITERIA,
        default="com",
        help="success criterion of the headline figures (metric.md §2): com (the paper's: the "
        "COM stays above the ground), clear (also hip and body), upright (clear, and upright "
        "and nearly still through the last second); all three are reported (default: com)",
    )
