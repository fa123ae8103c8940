"""What a reproduction does: its budgets (``configs/reproduce/<name>.toml``) and settings.

A :class:`Budget` says how much each step does; the three of the project (``smoke``,
``default``, ``paper``) are TOML files under ``configs/reproduce/``, one key per field of
:class:`Budget` and one ``[configs.<method>]`` table per network method.
:class:`ReproduceSettings` are what ``hopper reproduce`` parses: method, budget, seed.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hopper.adaptive import DEFAULT_INTEGRATOR
from hopper.analysis.ros import ADAPTIVE_OPTIONS, integrator_key, json_ready
from hopper.integrate import CRITERIA

__all__ = [
    "BUDGETS",
    "BUDGET_DIR",
    "INTEGRATORS",
    "LABELS",
    "METHODS",
    "PRESET",
    "Budget",
    "ReproduceSettings",
    "config_path",
    "load_budget",
]

#: Training methods, by name.
METHODS = ("ppo", "paper", "cma-es")
#: Labels of the three controllers in every table and file name.
TRAINED, RAIBERT, LEARNED = "trained", "raibert", "learned"
LABELS = (TRAINED, RAIBERT, LEARNED)
#: The plant of the frozen evaluation set's stored states (model.md §4).
PRESET = "tedrake"
#: The integrators a reproduction may simulate with.
INTEGRATORS = ("rk4", "adaptive")
#: Where the budgets are, relative to the repository.
BUDGET_DIR = "configs/reproduce"

_REPO_ROOT = Path(__file__).resolve().parents[3]


def config_path(relative: str) -> Path:
    """A configuration file named relative to the repository (or the working directory)."""
    for base in (_REPO_ROOT, Path.cwd()):
        p = base / relative
        if p.is_file():
            return p
    raise ValueError(
        f"{relative}: configuration file not found under {_REPO_ROOT} or {Path.cwd()}; run "
        "from a checkout of the repository"
    )


@dataclass(frozen=True)
class Budget:
    """How much each step of a reproduction does.

    Attributes
    ----------
    name : ``smoke``, ``default`` or ``paper`` (the file's name).
    configs : per method (``ppo`` and the network methods), the configuration file of
        ``hopper train`` (relative to the repository) and its ``--set`` overrides.
    n_eval : evaluation starts, the first ``n_eval`` of the frozen set (None: all 10,000).
    horizons : T [s] of the evaluation; the first is the headline (metric.md §2).
    eval_dt : RK4 step of the evaluations, strobes and animation [s].
    dt_check_n : starts (the first ones) re-simulated at ``eval_dt / 2`` to the headline
        horizon, for the fraction of outcomes that flip (metric.md §3).
    map_grid : ``(n_body, n_hip)`` cells of the map (metric.md §4).
    map_dt : RK4 step of the maps [s].
    strobe_duration, strobe_interval : length of the strobe [s] and time between robots [s].
    animation_duration, animation_fps : length [s] and frame rate of the GIF (real time).
    """

    name: str
    configs: dict[str, tuple[str, tuple[str, ...]]]
    n_eval: int | None
    horizons: tuple[float, ...]
    eval_dt: float
    dt_check_n: int
    map_grid: tuple[int, int]
    map_dt: float
    strobe_duration: float
    strobe_interval: float
    animation_duration: float
    animation_fps: int

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["configs"] = {k: {"file": f, "set": list(s)} for k, (f, s) in self.configs.items()}
        return json_ready(d)  # type: ignore[no-any-return]

    @classmethod
    def from_toml(cls, name: str, doc: dict[str, Any]) -> Budget:
        """The budget ``name`` from a parsed TOML document (no ``n_eval``: every start)."""
        fields = {f.name for f in dataclasses.fields(cls)} - {"name"}
        unknown = sorted(set(doc) - fields)
        missing = sorted(fields - set(doc) - {"n_eval"})
        if unknown or missing:
            raise ValueError(f"budget {name}: unknown keys {unknown}, missing keys {missing}")
        absent = sorted(set(METHODS) - set(doc["configs"]))
        if absent:
            raise ValueError(f"budget {name}: no [configs.{absent[0]}] table")
        n_eval = doc.get("n_eval")
        return cls(
            name=name,
            configs={
                m: (str(c["file"]), tuple(str(s) for s in c.get("set", ())))
                for m, c in doc["configs"].items()
            },
            n_eval=None if n_eval is None else int(n_eval),
            horizons=tuple(float(h) for h in doc["horizons"]),
            eval_dt=float(doc["eval_dt"]),
            dt_check_n=int(doc["dt_check_n"]),
            map_grid=(int(doc["map_grid"][0]), int(doc["map_grid"][1])),
            map_dt=float(doc["map_dt"]),
            strobe_duration=float(doc["strobe_duration"]),
            strobe_interval=float(doc["strobe_interval"]),
            animation_duration=float(doc["animation_duration"]),
            animation_fps=int(doc["animation_fps"]),
        )


def load_budget(path: Path) -> Budget:
    """The budget in a TOML file, named after the file."""
    with open(path, "rb") as fh:
        return Budget.from_toml(path.stem, tomllib.load(fh))


def _load_budgets() -> dict[str, Budget]:
    # In the order of the work they do, for the CLI's help and error messages.
    out: dict[str, Budget] = {}
    for name in ("smoke", "default", "paper"):
        try:
            path = config_path(f"{BUDGET_DIR}/{name}.toml")
        except ValueError:
            continue  # outside a checkout: `hopper reproduce` says which budgets it found
        out[name] = load_budget(path)
    return out


#: The budgets of ``configs/reproduce/``, by name.
BUDGETS: dict[str, Budget] = _load_budgets()


@dataclass(frozen=True)
class ReproduceSettings:
    """What :func:`hopper.reproduce.reproduce` does.

    Attributes
    ----------
    method : one of :data:`METHODS`.
    budget : one of :data:`BUDGETS`.
    seed : training seed (PPO's starts and network, or ``run.seed`` of ``hopper train``).
    n_eval : evaluation starts (the first ``n_eval`` of the frozen set); None: the budget's.
    workers : simulator threads and training workers (0: every core); changes no result.
    success : criterion of the headline figures, maps and strobe (metric.md §2); every
        table shows all three.
    integrator : of every simulation of the pipeline: ``"adaptive"`` (default,
        :data:`hopper.adaptive.DEFAULT_INTEGRATOR`: the event-locating Dormand-Prince 5(4) of
        :mod:`hopper.adaptive` for the training's ``objective.integrator`` or
        ``ppo.integrator`` (a PPO recipe's checkpoint selection keeps its own), the
        evaluations, the dt/2 check (then the tolerances a factor 32 tighter at the same grid),
        the maps and the strobe; the budget's steps are then only grids) or ``"rk4"`` (the
        budget's steps, and the training configurations' own: the results shipped before the
        default changed).
    rtol, atol : the adaptive integrator's tolerances (None: its defaults), in the training
        too; max_step : its largest step [s] in the measuring steps (the training
        configurations have no such key: their adaptive steps keep the default bound).  All
        three None under ``rk4``.
    references : take the evaluations of Raibert's controller and of ``learned`` (fixed
        weights) from the package's reference files where one matches a step's configuration,
        after re-simulating a sample of its starts to the same bits
        (:mod:`hopper.reproduce.references`); False measures them in full.  Changes no result.
    """

    method: str = "ppo"
    budget: str = "default"
    seed: int = 0
    n_eval: int | None = None
    workers: int = 0
    success: str = "upright"
    integrator: str = DEFAULT_INTEGRATOR
    rtol: float | None = None
    atol: float | None = None
    max_step: float | None = None
    references: bool = True

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method={self.method!r}; allowed: {', '.join(METHODS)}")
        if self.budget not in BUDGETS:
            raise ValueError(
                f"budget={self.budget!r}; allowed: {', '.join(BUDGETS)} "
                f"(the files of {BUDGET_DIR}/)"
            )
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed={self.seed!r} must be a non-negative integer")
        if self.n_eval is not None and not (isinstance(self.n_eval, int) and self.n_eval >= 1):
            raise ValueError(f"n_eval={self.n_eval!r} must be a positive number of starts")
        if not (isinstance(self.workers, int) and self.workers >= 0):
            raise ValueError(f"workers={self.workers!r} must be 0 (every core) or a positive count")
        if self.success not in CRITERIA:
            raise ValueError(f"success={self.success!r}; allowed: {', '.join(CRITERIA)}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator={self.integrator!r}; allowed: {', '.join(INTEGRATORS)}")
        for name in ADAPTIVE_OPTIONS:
            v = getattr(self, name)
            if v is None:
                continue
            if self.integrator != "adaptive":
                raise ValueError(f"{name}={v!r} applies to integrator='adaptive' only")
            if isinstance(v, bool) or not (isinstance(v, int | float) and 0 < v < math.inf):
                raise ValueError(f"{name}={v!r} must be a positive finite number")

    @property
    def plan(self) -> Budget:
        """The budget, with ``n_eval`` applied."""
        b = BUDGETS[self.budget]
        return b if self.n_eval is None else dataclasses.replace(b, n_eval=self.n_eval)

    @property
    def simulate_options(self) -> dict[str, Any]:
        """The integrator keywords of the measuring steps' simulations (none under RK4)."""
        if self.integrator == "rk4":
            return {}
        given = {k: getattr(self, k) for k in ADAPTIVE_OPTIONS if getattr(self, k) is not None}
        return {"integrator": self.integrator, **given}

    def to_dict(self) -> dict[str, Any]:
        """The settings; the integrator only when it is not RK4 (``integrator`` and
        ``adaptive``, the settings given), so a default run's report step keeps its hash."""
        d = {
            k: v
            for k, v in dataclasses.asdict(self).items()
            if k not in ("integrator", *ADAPTIVE_OPTIONS)
        }
        d.update(integrator_key(self.simulate_options))
        # Changes no result: kept out of the records (and the report step's hash) at its default.
        if self.references:
            del d["references"]
        return d
