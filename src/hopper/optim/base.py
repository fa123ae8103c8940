"""The ask/tell contract shared by every derivative-free optimiser, settings, state files.

An optimiser proposes a batch of candidate points, the caller evaluates them (in any order, on
any machine) and reports the losses; the optimiser never sees the objective. This is the
pycma ``ask``/``tell``/``stop`` contract (Hansen, pycma) with the explicit, frozen
hyper-parameters of evosax, so the objective and the evaluator backend stay independent of the
algorithm (Tedrake & Seung 2002 §5: "it can be implemented efficiently with a distributed
algorithm").

Conventions
-----------
* Losses are **minimised**. To maximise a reward ``R``, tell ``-R``.
* ``ask()`` returns a ``(k, n)`` float64 batch; ``k`` may change from call to call. Asking again
  before ``tell()`` returns the same batch (so a crash between the two loses nothing).
* ``tell(X, losses)`` needs exactly that batch and ``(k,)`` losses. ``NaN`` losses (a diverged
  simulation) are treated as ``+inf``: the worst possible value, never selected if anything
  finite is available. ``-inf`` is refused: it would poison every average and comparison.
* ``stop()`` is ``{}`` while running, else a dict of termination reasons mapped to the limit
  that was reached (pycma's convention), e.g. ``{"maxiter": 100}``.
* ``state_dict()`` holds NumPy arrays and JSON-able scalars only (no pickle), including the
  random generator's ``bit_generator.state``; :meth:`Optimizer.from_state_dict` resumes
  bit-identically. :func:`save_state`/:func:`load_state` put it in one ``.npz``.

Randomness comes only from the ``numpy.random.Generator`` passed in; the optimiser owns it from
then on (give it a generator of its own, e.g. ``np.random.default_rng(seed)`` or a spawned one).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar, NoReturn, Self

import numpy as np

STATE_FORMAT = "hopper-optim-1"

#: Every concrete optimiser class, by its ``name`` (filled by ``Optimizer.__init_subclass__``),
#: so that a saved state can be turned back into the right class.
_CLASSES: dict[str, type[Optimizer]] = {}

#: Bit generators whose state can be restored by name.
_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


# --------------------------------------------------------------------------------------------
# Settings: frozen, validated hyper-parameters
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Settings:
    """Base class of the frozen hyper-parameter dataclasses (one per optimiser).

    Subclasses validate their fields in ``__post_init__`` with the ``check_*`` helpers below,
    which also normalise the type (``int``, ``float``, ``str``) so that ``to_dict()`` is plain
    JSON.
    """

    def to_dict(self) -> dict[str, Any]:
        """Plain ``{field: value}`` (JSON-able)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Self:
        """Build from ``to_dict()`` output; unknown keys are an error naming the allowed ones."""
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise ValueError(
                f"{cls.__name__}: unknown setting(s) {unknown}; allowed: {', '.join(allowed)}"
            )
        return cls(**values)

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed (validated like the constructor)."""
        return self.from_dict({**self.to_dict(), **changes})


def _fail(obj: object, field: str, value: object, allowed: str) -> NoReturn:
    raise ValueError(f"{type(obj).__name__}.{field} = {value!r}: must be {allowed}")


def check_int(
    obj: object, field: str, *, minimum: int | None = None, allow_none: bool = False
) -> None:
    """Validate ``obj.field`` as an integer (not a bool) ``>= minimum``; store it as ``int``."""
    value = getattr(obj, field)
    what = "an integer" + (f" >= {minimum}" if minimum is not None else "")
    if allow_none:
        what += " or None"
        if value is None:
            return
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        _fail(obj, field, value, what)
    if minimum is not None and int(value) < minimum:
        _fail(obj, field, value, what)
    object.__setattr__(obj, field, int(value))


def check_float(
    obj: object,
    field: str,
    *,
    minimum: float | None = None,
    positive: bool = False,
    allow_none: bool = False,
) -> None:
    """Validate ``obj.field`` as a finite real (``> 0`` if ``positive``, ``>= minimum``)."""
    value = getattr(obj, field)
    what = "a finite number"
    if positive:
        what += " > 0"
    if minimum is not None:
        what += f" >= {minimum}"
    if allow_none:
        what += " or None"
        if value is None:
            return
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        _fail(obj, field, value, what)
    x = float(value)
    if not math.isfinite(x) or (positive and x <= 0) or (minimum is not None and x < minimum):
        _fail(obj, field, value, what)
    object.__setattr__(obj, field, x)


def check_choice(obj: object, field: str, choices: tuple[str, ...]) -> None:
    """Validate ``obj.field`` as one of ``choices``."""
    value = getattr(obj, field)
    if not isinstance(value, str) or value not in choices:
        _fail(obj, field, value, "one of " + ", ".join(repr(c) for c in choices))


def check_bool(obj: object, field: str, *, allow_none: bool = False) -> None:
    """Validate ``obj.field`` as a bool (NumPy bools accepted)."""
    value = getattr(obj, field)
    if allow_none and value is None:
        return
    if not isinstance(value, bool | np.bool_):
        _fail(obj, field, value, "True or False" + (" or None" if allow_none else ""))
    object.__setattr__(obj, field, bool(value))


# --------------------------------------------------------------------------------------------
# Random generator state as JSON
# --------------------------------------------------------------------------------------------


def _to_jsonable(obj: Any) -> Any:
    # Some bit generators (MT19937) keep an array in their state: tag it so it comes back as one.
    if isinstance(obj, dict):
        return {k: _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": obj.dtype.str}
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _from_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        if set(obj) == {"__ndarray__", "dtype"}:
            return np.array(obj["__ndarray__"], dtype=np.dtype(obj["dtype"]))
        return {k: _from_jsonable(v) for k, v in obj.items()}
    return obj


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """The generator's ``bit_generator.state`` as JSON-able data."""
    return dict(_to_jsonable(rng.bit_generator.state))


def rng_from_state(state: Mapping[str, Any]) -> np.random.Generator:
    """A generator continuing exactly where the one saved by :func:`rng_state` stopped.

    Only the stream is restored, not the ``SeedSequence`` it was made from (optimisers here
    never spawn).
    """
    name = state.get("bit_generator") if isinstance(state, Mapping) else None
    if name not in _BIT_GENERATORS:
        raise ValueError(
            f"rng state names bit generator {name!r}; allowed: {', '.join(_BIT_GENERATORS)}"
        )
    bit_generator = getattr(np.random, str(name))()
    bit_generator.state = _from_jsonable(dict(state))
    return np.random.Generator(bit_generator)


# --------------------------------------------------------------------------------------------
# The optimiser contract
# --------------------------------------------------------------------------------------------


def as_point(x: Any, *, name: str = "x0") -> np.ndarray:
    """A finite ``(n,)`` float64 copy of ``x`` (``n >= 1``), or a ``ValueError`` naming it."""
    try:
        a = np.array(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 1-D array of numbers; got {x!r:.80}") from None
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; entries {np.flatnonzero(~np.isfinite(a))[:5]}")
    return a


def _required(state: Mapping[str, Any], key: str) -> Any:
    try:
        return state[key]
    except KeyError:
        raise ValueError(f"optimiser state is missing {key!r}") from None


class Optimizer(ABC):
    """Ask/tell minimiser of a loss over ``R^n`` (abstract).

    Parameters
    ----------
    x0 : (n,) array_like
        Starting point (finite).
    rng : numpy.random.Generator
        The only source of randomness; the optimiser draws from it from now on.
    settings : Settings subclass of this optimiser, optional
        Frozen hyper-parameters; ``None`` means the defaults (``settings_class()``).

    Subclasses define ``name``, ``settings_class``, and implement ``_ask``, ``_tell``, ``_stop``,
    ``current``, ``_state_extra`` and ``_load_extra``. The base class checks the batches,
    converts NaN losses to ``+inf``, counts evaluations and keeps the best point.
    """

    name: ClassVar[str]
    settings_class: ClassVar[type[Settings]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            known = _CLASSES.get(cls.name)
            if known is not None and known.__qualname__ != cls.__qualname__:
                raise TypeError(f"optimizer name {cls.name!r} is taken by {known.__qualname__}")
            _CLASSES[cls.name] = cls

    def __init__(
        self, x0: Any, *, rng: np.random.Generator, settings: Settings | None = None
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator; got {type(rng).__name__}")
        if settings is None:
            settings = self.settings_class()
        elif not isinstance(settings, self.settings_class):
            raise TypeError(
                f"settings for {self.name!r} must be {self.settings_class.__name__}; "
                f"got {type(settings).__name__}"
            )
        self._settings: Settings = settings
        self._rng = rng
        self._x0 = as_point(x0)
        self._pending: np.ndarray | None = None
        self._n_evaluations = 0
        self._n_batches = 0
        # Before any evaluation the best point is x0 with loss +inf (pycma does the same).
        self._best_x = self._x0.copy()
        self._best_loss = math.inf

    # -- the contract ------------------------------------------------------------------------

    @property
    def settings(self) -> Settings:
        """The frozen hyper-parameters."""
        return self._settings

    @property
    def dimension(self) -> int:
        """``n``, the number of coordinates."""
        return int(self._x0.size)

    def ask(self) -> np.ndarray:
        """Candidates to evaluate as one batch.

        Returns
        -------
        X : (k, n) float64
            A fresh copy; asking again before :meth:`tell` returns the same batch.

        Raises
        ------
        RuntimeError
            If :meth:`stop` is non-empty.
        """
        if self._pending is None:
            reasons = self.stop()
            if reasons:
                raise RuntimeError(f"{self.name}: cannot ask, the optimiser stopped: {reasons}")
            X = np.array(self._ask(), dtype=np.float64)
            if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] != self.dimension:
                raise AssertionError(f"{self.name}._ask returned shape {X.shape}")  # a bug
            self._pending = X
        return self._pending.copy()

    def tell(self, X: Any, losses: Any) -> None:
        """Report the losses of the batch returned by the last :meth:`ask`.

        Parameters
        ----------
        X : (k, n) array
            Exactly the array from the last ``ask()`` (same shape, same values, same order).
        losses : (k,) array_like of float
            Values to minimise. ``NaN`` counts as ``+inf``; ``-inf`` is an error.
        """
        if self._pending is None:
            raise RuntimeError(f"{self.name}: tell() without a pending ask()")
        X_arr = np.asarray(X)
        expected = self._pending.shape
        if X_arr.shape != expected:
            raise ValueError(
                f"X has shape {X_arr.shape}; expected {expected}, the array from the last ask()"
            )
        if not np.array_equal(X_arr, self._pending):
            raise ValueError(
                "X differs from the array returned by the last ask(); pass exactly those "
                "candidates, in the same order"
            )
        f_in = np.asarray(losses)
        if f_in.dtype.kind not in "biuf":
            raise ValueError(f"losses must be real numbers; got dtype {f_in.dtype}")
        f = f_in.astype(np.float64)  # a copy: the caller's array is never modified
        if f.shape != (expected[0],):
            raise ValueError(f"losses has shape {f.shape}; expected ({expected[0]},), one per row")
        if np.any(f == -np.inf):
            raise ValueError(
                f"losses contain -inf at rows {np.flatnonzero(f == -np.inf)[:5]}; "
                "allowed: finite values, +inf or NaN (both mean 'worst')"
            )
        f[np.isnan(f)] = np.inf
        i = int(np.argmin(f))
        if f[i] < self._best_loss:  # strict: on ties the earlier point stays best
            self._best_loss = float(f[i])
            self._best_x = self._pending[i].copy()
        self._n_evaluations += int(f.size)
        self._n_batches += 1
        pending, self._pending = self._pending, None
        self._tell(pending, f)

    def stop(self) -> dict[str, Any]:
        """``{}`` while running, else ``{reason: limit}`` (e.g. ``{"n_directions": 75}``)."""
        return self._stop()

    @property
    def best(self) -> tuple[np.ndarray, float]:
        """``(x (n,), loss)``: the best point evaluated so far (``(x0, inf)`` before any)."""
        return self._best_x.copy(), self._best_loss

    @property
    def n_evaluations(self) -> int:
        """Number of losses told so far (every row of every batch)."""
        return self._n_evaluations

    @property
    def n_batches(self) -> int:
        """Number of ``tell()`` calls so far."""
        return self._n_batches

    @property
    @abstractmethod
    def current(self) -> np.ndarray:
        """``(n,)``: the optimiser's own current point (line search: the point it moved to;
        simplex: the best vertex). Can differ from :attr:`best`."""

    # -- state -------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly: NumPy arrays at the top level, other values
        JSON-able (nested dicts/lists hold no arrays)."""
        state: dict[str, Any] = {
            "format": STATE_FORMAT,
            "class": self.name,
            "settings": self._settings.to_dict(),
            "rng": rng_state(self._rng),
            "x0": self._x0.copy(),
            "pending": None if self._pending is None else self._pending.copy(),
            "n_evaluations": self._n_evaluations,
            "n_batches": self._n_batches,
            "best_x": self._best_x.copy(),
            "best_loss": self._best_loss,
        }
        extra = self._state_extra()
        clash = sorted(set(extra) & set(state))
        if clash:
            raise AssertionError(f"{self.name} state keys clash with the base: {clash}")  # a bug
        state.update(extra)
        return state

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any]) -> Optimizer:
        """Rebuild an optimiser from :meth:`state_dict`; it continues bit-identically.

        Called on :class:`Optimizer` it builds whatever class the state names; called on a
        subclass it also checks that the state is of that class.
        """
        fmt = _required(state, "format")
        if fmt != STATE_FORMAT:
            raise ValueError(f"optimiser state format {fmt!r}; expected {STATE_FORMAT!r}")
        name = _required(state, "class")
        target = _CLASSES.get(name)
        if target is None:
            raise ValueError(f"optimiser state is of class {name!r}; known: {sorted(_CLASSES)}")
        if not issubclass(target, cls):
            raise ValueError(f"optimiser state is of class {name!r}, not {cls.__name__}")
        obj = target.__new__(target)
        obj._settings = target.settings_class.from_dict(_required(state, "settings"))
        obj._rng = rng_from_state(_required(state, "rng"))
        obj._x0 = as_point(_required(state, "x0"))
        pending = _required(state, "pending")
        obj._pending = None if pending is None else np.array(pending, dtype=np.float64)
        obj._n_evaluations = int(_required(state, "n_evaluations"))
        obj._n_batches = int(_required(state, "n_batches"))
        obj._best_x = np.array(_required(state, "best_x"), dtype=np.float64)
        obj._best_loss = float(_required(state, "best_loss"))
        try:
            obj._load_extra(state)
        except KeyError as exc:
            raise ValueError(f"optimiser state is missing {exc.args[0]!r}") from None
        return obj

    # -- what subclasses provide -------------------------------------------------------------

    @abstractmethod
    def _ask(self) -> np.ndarray:
        """The next batch ``(k, n)``; called only when nothing is pending and not stopped."""

    @abstractmethod
    def _tell(self, X: np.ndarray, losses: np.ndarray) -> None:
        """Consume a checked batch: ``X`` is the pending array, ``losses`` float64 without NaN
        or -inf."""

    @abstractmethod
    def _stop(self) -> dict[str, Any]:
        """Termination reasons, ``{}`` while running."""

    @abstractmethod
    def _state_extra(self) -> dict[str, Any]:
        """Subclass state (arrays at the top level, other values JSON-able)."""

    @abstractmethod
    def _load_extra(self, state: Mapping[str, Any]) -> None:
        """Restore what ``_state_extra`` saved (``self._settings`` etc. are already set)."""


# --------------------------------------------------------------------------------------------
# Driving an optimiser, saving and loading its state
# --------------------------------------------------------------------------------------------


def run(
    optimizer: Optimizer,
    f_batch: Callable[[np.ndarray], Any],
    *,
    max_evaluations: int | None = None,
) -> tuple[np.ndarray, float]:
    """Ask, evaluate, tell until ``optimizer.stop()`` (or the evaluation budget) says so.

    Parameters
    ----------
    optimizer : Optimizer
        Used in place (a pending batch, e.g. after :func:`load_state`, is evaluated first).
    f_batch : callable ``(k, n) -> (k,)``
        Losses of a batch. It receives a read-only array.
    max_evaluations : int, optional
        Stop once this many losses have been told in total; checked before each batch, so
        the last batch may overshoot by up to its size minus one.

    Returns
    -------
    x : (n,) float64, loss : float
        ``optimizer.best``.
    """
    if max_evaluations is not None and (
        isinstance(max_evaluations, bool)
        or not isinstance(max_evaluations, numbers.Integral)
        or max_evaluations < 1
    ):
        raise ValueError(f"max_evaluations = {max_evaluations!r}: must be an integer >= 1 or None")
    while not optimizer.stop():
        if max_evaluations is not None and optimizer.n_evaluations >= max_evaluations:
            break
        X = optimizer.ask()
        X.setflags(write=False)  # a batch function that edits X in place would break tell()
        optimizer.tell(X, f_batch(X))
    return optimizer.best


def save_state(path: str | os.PathLike[str], optimizer: Optimizer) -> Path:
    """Write ``optimizer.state_dict()`` to one ``.npz`` atomically; returns its path.

    Layout (readable with ``allow_pickle=False``): every top-level array of the state under its
    own key, and ``meta``, a 0-d string array holding JSON ``{"format", "class", "state":
    <the non-array entries>, "array_keys", "provenance"}``. A missing ``.npz`` suffix is added.
    """
    from hopper.io import atomic_path, provenance, to_json

    state = optimizer.state_dict()
    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    scalars = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    if "meta" in arrays:
        raise AssertionError("'meta' is reserved in state files")  # a bug in a subclass
    for key, a in arrays.items():
        if a.dtype.kind not in "biuf":
            raise AssertionError(f"state array {key!r} has dtype {a.dtype}")  # a bug
    meta = {
        "format": STATE_FORMAT,
        "class": optimizer.name,
        "state": scalars,
        "array_keys": sorted(arrays),
        "provenance": provenance(),
    }
    # Python's json writes +inf as Infinity and reads it back, which a best loss may need.
    text = to_json(meta, indent=None)
    target = Path(path)
    if target.suffix != ".npz":
        target = target.with_name(target.name + ".npz")
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, meta=np.array(text), **arrays)  # type: ignore[arg-type]
    return target


def load_state(path: str | os.PathLike[str]) -> Optimizer:
    """Read a file written by :func:`save_state`; the optimiser continues bit-identically."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ValueError(f"{p}: an optimiser state file needs 'meta'; found {z.files}")
            meta = json.loads(str(z["meta"][()]))
            arrays = {k: np.array(z[k]) for k in z.files if k != "meta"}
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except (OSError, EOFError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: not a readable optimiser state file ({exc})") from None
    except ValueError as exc:
        if str(exc).startswith(str(p)):
            raise
        raise ValueError(f"{p}: not a readable optimiser state file ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != STATE_FORMAT:
        raise ValueError(f"{p}: not an optimiser state file of format {STATE_FORMAT!r}")
    missing = sorted(set(meta.get("array_keys", [])) - set(arrays))
    if missing:
        raise ValueError(f"{p}: arrays {missing} are missing")
    state = dict(meta["state"])
    state.update(arrays)
    try:
        return Optimizer.from_state_dict(state)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
