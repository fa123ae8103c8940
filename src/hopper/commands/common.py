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

from hopper.controllers import Controller
from hopper.errors import OptionError
from hopper.named import (
    CONTROLLER_CHOICES,
    MissingWeightsError,
    UnknownControllerError,
    controller_by_name,
    ignores_weights,
)
from hopper.params import PRESETS, ModelParams, preset
from hopper.weights import SHIPPED_WEIGHTS
from hopper.world import (
    FLAT,
    PARAM_NAMES,
    World,
    changed_plant,
    check_delay,
    parse_delay,
    parse_obs_noise,
    parse_param,
    parse_push,
    parse_terrain,
)

#: A bad command-line value: ``option``, ``value`` and what is allowed (one class with the
#: library's :class:`hopper.errors.OptionError`).
CLIError = OptionError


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


#: What to install when an optional extra is missing.
DASK_EXTRA = 'needs the optional extra "dask": pip install "hopper[dask]"'


def require_dask(option: str, value: Any) -> None:
    """Raise :class:`CLIError` naming ``option`` unless dask.distributed imports.

    Call it before anything is simulated, so a missing extra fails in an instant.
    """
    try:
        from hopper.evaluate.dask_backend import _require_distributed

        _require_distributed()
    except ImportError:
        raise CLIError(option, value, DASK_EXTRA) from None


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


def add_model_options(p: argparse.ArgumentParser, *, sensing: bool = True) -> None:
    """``--preset``, ``--param NAME=VALUE`` (repeatable), ``--terrain SPEC``, ``--push T:DV``
    (repeatable), ``--obs-noise SCALE[,seed=S]``, ``--delay SECONDS``: the plant, the world
    around it (``spec/model.md`` §4, §11) and what a sampled controller senses.

    Read them with :func:`model_from_args` and :func:`world_from_args`; ``sensing=False``: the
    command takes ``--obs-noise`` and ``--delay`` only to refuse them, and says so in its help.
    """
    p.add_argument(
        "--preset",
        default="tedrake",
        help=f"plant parameters: one of {', '.join(PRESETS)} (default: tedrake)",
    )
    add_disturbance_options(p, sensing=sensing)


def add_disturbance_options(
    p: argparse.ArgumentParser, *, supported: bool = True, sensing: bool = True
) -> None:
    """``--param``, ``--terrain``, ``--push``, ``--obs-noise``, ``--delay`` alone (see
    :func:`add_model_options`).

    ``supported=False``: the command takes them only to refuse them (:func:`refuse_world_options`),
    and says so in its help.
    """
    later = "" if supported else " (not supported by this command yet)"
    sensing_later = "" if supported and sensing else " (not supported by this command)"
    p.add_argument(
        "--param", action="append", default=None, metavar="NAME=VALUE",
        help="change one plant parameter of the preset, e.g. --param M=12 (repeatable; "
        f"NAME one of {', '.join(PARAM_NAMES)}; model.md §11){later}",
    )  # fmt: skip
    p.add_argument(
        "--terrain", default="flat", metavar="SPEC",
        help="ground: flat (default) or steps:height=H,width=W,seed=S[,edge=E], random steps "
        f"of heights U[-H, H] m and width W m, level under the drop (model.md §11){later}",
    )  # fmt: skip
    p.add_argument(
        "--push", action="append", default=None, metavar="T:DV",
        help="at T s every point of the robot gains DV m/s of horizontal velocity "
        f"(repeatable; model.md §11){later}",
    )  # fmt: skip
    p.add_argument(
        "--obs-noise", default=None, metavar="SCALE[,seed=S]",
        help="Gaussian noise on the state a sampled controller reads at each sample: SCALE "
        "times 1 mm (x_ft, y_ft, r), 0.01 rad (theta, phi), 0.05 m/s (x_ft_dot, y_ft_dot, "
        "r_dot), 0.1 rad/s (theta_dot, phi_dot), drawn from seed S (default 0) and each "
        f"start; needs control_period > 0 (learned, robust, learned-com){sensing_later}",
    )  # fmt: skip
    p.add_argument(
        "--delay", default=None, metavar="SECONDS",
        help="actuation delay: the controls held from t are those computed from the state "
        "at t - SECONDS (the first ones until then); a whole number of control periods of a "
        f"sampled controller{sensing_later}",
    )  # fmt: skip


def _allowed(option: str, text: str, message: str) -> str:
    """``message`` of a :mod:`hopper.world` parser without its ``OPTION[=TEXT]:`` prefix."""
    for prefix in (f"{option}={text!r}: ", f"{option}: "):
        if message.startswith(prefix):
            return message[len(prefix) :]
    return message


def param_changes_from_args(args: argparse.Namespace) -> list[tuple[str, float]]:
    """The ``--param NAME=VALUE`` changes, in the order given (errors: :class:`CLIError`)."""
    changes: list[tuple[str, float]] = []
    for text in getattr(args, "param", None) or ():
        try:
            changes.append(parse_param(text))
        except ValueError as exc:
            raise CLIError("--param", text, _allowed("--param", text, str(exc))) from None
    return changes


def model_from_args(args: argparse.Namespace) -> ModelParams:
    """The ``--preset`` plant with the ``--param`` changes applied."""
    name = getattr(args, "preset", "tedrake")
    try:
        model = preset(name)
    except ValueError:
        raise CLIError("--preset", name, f"allowed: {', '.join(PRESETS)}") from None
    changes = param_changes_from_args(args)
    try:
        return changed_plant(model, changes)
    except ValueError as exc:
        texts = list(getattr(args, "param", None) or ())
        bad, message = " ".join(texts), str(exc)
        for text, change in zip(texts, changes, strict=True):
            try:  # name the one change that is non-physical on its own, if there is one
                changed_plant(model, [change])
            except ValueError as one:
                bad, message = text, str(one)
                break
        raise CLIError("--param", bad, _allowed("--param", bad, message)) from None


def world_from_args(args: argparse.Namespace) -> World:
    """The ``--terrain`` and ``--push`` world (:data:`hopper.world.FLAT` when neither is given)."""
    text = getattr(args, "terrain", None) or "flat"
    try:
        terrain = parse_terrain(text)
    except ValueError as exc:
        raise CLIError("--terrain", text, _allowed("--terrain", text, str(exc))) from None
    pushes = []
    for push in getattr(args, "push", None) or ():
        try:
            pushes.append(parse_push(push))
        except ValueError as exc:
            raise CLIError("--push", push, _allowed("--push", push, str(exc))) from None
    noise_text = getattr(args, "obs_noise", None)
    noise = None
    if noise_text is not None:
        try:
            noise = parse_obs_noise(noise_text)
        except ValueError as exc:
            message = _allowed("--obs-noise", noise_text, str(exc))
            raise CLIError("--obs-noise", noise_text, message) from None
    delay_text = getattr(args, "delay", None)
    try:
        delay = 0.0 if delay_text is None else parse_delay(str(delay_text))
    except ValueError as exc:
        text = str(delay_text)
        raise CLIError("--delay", text, _allowed("--delay", text, str(exc))) from None
    if terrain is None and not pushes and noise is None and delay == 0.0:
        return FLAT
    return World(terrain=terrain, pushes=tuple(pushes), sensor_noise=noise, delay=delay)


def check_world_controller(
    args: argparse.Namespace, world: World, controller: Controller, label: str
) -> None:
    """Raise :class:`CLIError` naming ``--obs-noise`` or ``--delay`` if ``controller`` (called
    ``label``) cannot have them: it is not sampled, or the delay is not a whole number of its
    control periods."""
    if not world.sensing:
        return
    period = float(getattr(controller, "control_period", 0.0))
    noisy = world.sensor_noise is not None
    option, value = ("--obs-noise", args.obs_noise) if noisy else ("--delay", args.delay)
    if not period > 0:
        raise CLIError(
            option, value, f"needs a sampled controller (control_period > 0); {label} evaluates "
            "at every stage",
        )  # fmt: skip
    try:
        check_delay(world.delay, period)
    except ValueError:
        raise CLIError(
            "--delay", args.delay, f"must be a whole number of {label}'s control period "
            f"{period:g} s",
        ) from None  # fmt: skip


def refuse_world_options(args: argparse.Namespace, command: str, where: str) -> None:
    """Raise :class:`CLIError` if ``--param``, ``--push``, ``--obs-noise``, ``--delay`` or a
    ``--terrain`` other than flat was given: ``command`` does not support them yet (``where``:
    what it runs on instead)."""
    why = f"is not supported by hopper {command} yet; {where}"
    for option, values in (
        ("--param", getattr(args, "param", None)),
        ("--push", getattr(args, "push", None)),
    ):
        if values:
            raise CLIError(option, values[0], why)
    for option, value in (
        ("--obs-noise", getattr(args, "obs_noise", None)),
        ("--delay", getattr(args, "delay", None)),
    ):
        if value is not None:
            raise CLIError(option, value, why)
    terrain = getattr(args, "terrain", None)
    if terrain is not None and terrain.strip() != "flat":
        raise CLIError("--terrain", terrain, why)


def add_controller_options(p: argparse.ArgumentParser, *, required: bool = True) -> None:
    p.add_argument(
        "--controller",
        required=required,
        help=f"controller: one of {', '.join(CONTROLLER_CHOICES)} (network needs --weights), "
        "or a weights file FILE.npz (the same as --controller network --weights FILE.npz)",
    )
    p.add_argument("--weights", default=None, help="weights file (.npz) of a network controller")


@contextlib.contextmanager
def controller_errors(option: str, name: str | None, weights: str | None) -> Iterator[None]:
    """Around a :mod:`hopper.named` call: warn of an ignored ``--weights``, and turn its errors
    into :class:`CLIError` naming ``option`` (the name) or ``--weights`` (the file)."""
    if weights is not None and ignores_weights(name):
        kind = "the shipped controller" if name in SHIPPED_WEIGHTS else "controller"
        warn(f"--weights is ignored for {kind} {name!r}")
    try:
        yield
    except MissingWeightsError:
        raise CLIError(option, name, "the network controller needs --weights FILE") from None
    except UnknownControllerError as exc:
        raise CLIError(option, name, str(exc)) from None
    except ValueError as exc:
        # The file that could not be read: --weights, or the --controller that named one.
        if weights is None:
            raise CLIError(option, name, str(exc)) from None
        raise CLIError("--weights", weights, str(exc)) from None


def resolve_controller(
    name: str | None, weights: str | None, *, option: str = "--controller"
) -> Controller:
    """The controller named on the command line (a weights file implies ``network``)."""
    with controller_errors(option, name, weights):
        return controller_by_name(name, weights)


def add_success_option(p: argparse.ArgumentParser, default: str = "com") -> None:
    """``--success {com,clear,upright}``: the criterion the headline figures refer to."""
    from hopper.integrate import CRITERIA

    p.add_argument(
        "--success",
        choices=CRITERIA,
        default=default,
        help="success criterion of the headline figures (metric.md §2): com (the paper's: the "
        "COM stays above the ground), clear (also hip and body), upright (clear, and upright "
        f"and nearly still through the last second); all three are reported (default: {default})",
    )


#: What ``--workers`` means on every command that simulates.
WORKERS_HELP = "cores the simulator uses (default 0: all cores; 1: serial, one thread)"


class _CountOption(argparse.Action):
    """Stores the value and the spelling typed (``--workers`` or ``--threads``), so an error
    names the option the user wrote."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_option", option_string)


def add_workers_option(
    p: argparse.ArgumentParser | argparse._ArgumentGroup, *, help: str = WORKERS_HELP
) -> None:
    """``--workers N`` (how many cores the simulator uses); ``--threads N`` is the older
    spelling, still accepted.  The value is ``args.workers``."""
    p.add_argument(
        "--workers", "--threads", dest="workers", type=int, default=0, metavar="N",
        action=_CountOption, help=help,
    )  # fmt: skip


def check_workers(args: argparse.Namespace) -> int:
    """``args.workers`` if it is 0 or positive; else a :class:`CLIError` naming the option."""
    if args.workers < 0:
        option = getattr(args, "workers_option", None) or "--workers"
        raise CLIError(option, args.workers, "must be 0 (all cores) or a positive count")
    return int(args.workers)
