"""Training configuration: frozen dataclasses read from TOML, with ``--set key=value`` overrides.

A configuration file has one table per section of :class:`TrainConfig` (``[run]``, ``[model]``,
``[network]``, ``[objective]``, ``[pretrain]``, ``[schedule]``, ``[line_search]``,
``[simplex_loose]``, ``[simplex_strict]``, ``[cmaes]``, ``[openai_es]``, ``[ars]``, ``[budget]``,
``[eval]``); every key is optional and defaults to the paper's recipe (Tedrake & Seung 2002 §5).
``schedule.method`` chooses the optimiser of the stages: ``"paper"`` (line search and simplex,
sections ``[line_search]``, ``[simplex_*]``) or one population method (``"cma-es"``,
``"openai-es"``, ``"ars"``, sections ``[cmaes]``, ``[openai_es]``, ``[ars]``).
Overrides use dotted keys, ``section.key=value``, with the value written as in TOML (``3``,
``0.5``, ``true``, ``[1.0, 2.0]``, ``"text"``; a bare word is taken as a string).

Everything is checked when the configuration is built, before any simulation: unknown keys,
wrong types, out-of-range values, horizons that are not whole numbers of steps, optimiser
settings (validated by the optimiser's own settings class), and a starting weights file whose
network specification differs from ``[network]``.  Errors are :class:`ConfigError`, which names
the dotted key, the value and what is allowed.

The optimiser sections hold a few keys of their own (``enabled``, ``max_simulations``,
``max_seconds``, and ``preset`` for the simplex) and pass every other key to the optimiser's
settings class (:class:`hopper.optim.LineSearchSettings`, :class:`hopper.optim.SimplexSettings`,
:class:`hopper.optim.CMAESSettings`, :class:`hopper.optim.OpenAIESSettings`,
:class:`hopper.optim.ARSSettings`).  The population sections hold every field of their settings
class, defaults filled in, so the resolved configuration (``config.json``) shows them all.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from hopper.adaptive import DEFAULT_INTEGRATOR
from hopper.controllers import NetworkSpec
from hopper.integrate import RewardParams, horizon_steps, integrator_keywords
from hopper.params import PRESETS, ModelParams, preset

__all__ = [
    "ConfigError",
    "TrainConfig",
    "apply_overrides",
    "load_config",
    "parse_override",
    "with_recorded_integrators",
    "without_rk4_keys",
]

#: What a recorded configuration (a run directory's ``config.json``, a step's configuration)
#: means by an absent ``integrator`` key: RK4.  The records leave the integrator's keys out at
#: RK4, as every record did before the integrator was a setting, so that those records and the
#: hashes made of them keep their meaning after the default became ``adaptive``.
RECORDED_INTEGRATOR = "rk4"


def with_recorded_integrators(data: Mapping[str, Any], sections: Sequence[str]) -> dict[str, Any]:
    """``data`` (a recorded ``{section: {key: value}}``) with ``integrator = "rk4"`` filled
    into each of ``sections`` that has no ``integrator`` key (:data:`RECORDED_INTEGRATOR`);
    read a record through this before building a configuration from it, so that a record
    written at RK4 is not read at today's default."""
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
    for name in sections:
        body = out.get(name, {})
        if isinstance(body, dict) and "integrator" not in body:
            out[name] = {**body, "integrator": RECORDED_INTEGRATOR}
    return out


def without_rk4_keys(section: dict[str, Any]) -> dict[str, Any]:
    """A section's record ``section`` without its ``integrator``, ``rtol`` and ``atol`` when
    they say RK4 (:data:`RECORDED_INTEGRATOR`), as records were before the integrator was a
    setting; :func:`with_recorded_integrators` reads them back."""
    if section.get("integrator") == RECORDED_INTEGRATOR:
        for key in ("integrator", "rtol", "atol"):
            del section[key]
    return section


class ConfigError(ValueError):
    """A bad configuration value: the dotted ``key``, the ``value`` and what is ``allowed``."""

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        super().__init__(f"{key} = {value!r}: {allowed}")
        self.key = key
        self.value = value
        self.allowed = allowed


def _f(default: Any, *, doc: str = "", unit: str = "", **checks: Any) -> Any:
    """A field with its checks (``min``, ``min_exclusive``, ``max``, ``choices``, ``length``)."""
    if isinstance(default, list | dict):
        value = default
        return field(
            default_factory=lambda: type(value)(value),
            metadata={"doc": doc, "unit": unit, **checks},
        )
    return field(default=default, metadata={"doc": doc, "unit": unit, **checks})


_NET = NetworkSpec()


@dataclass(frozen=True)
class RunSection:
    """How the run executes (none of it changes the result, except ``seed``)."""

    seed: int = _f(0, doc="root seed of every random choice of the run", min=0)
    backend: str = _f(
        "process", doc="evaluation backend", choices=("serial", "threads", "process", "dask")
    )
    scheduler: str = _f(
        "", doc="Dask scheduler address tcp://HOST:PORT (backend dask); empty: local"
    )
    workers: int = _f(0, doc="worker processes/threads; 0 = one per core", min=0)
    checkpoint_seconds: float = _f(
        120.0, doc="write a checkpoint at least this often", unit="s", min_exclusive=0.0
    )
    snapshot_every: int = _f(
        0,
        doc="save the best-so-far weights to snapshots/ whenever the cumulative simulation "
        "count crosses a multiple of this; 0 = never",
        min=0,
    )


@dataclass(frozen=True)
class ModelSection:
    """The plant (``spec/model.md`` §4)."""

    preset: str = _f("tedrake", doc="model parameter preset", choices=tuple(PRESETS))

    def params(self) -> ModelParams:
        return preset(self.preset)


@dataclass(frozen=True)
class NetworkSection:
    """The network controller (paper §4, ``spec/model.md`` §6)."""

    n_hidden: int = _f(25, doc="hidden units", min=1)
    # (``_f`` turns a list default into a default_factory that copies it.)
    input_shift: list[float] = _f(list(_NET.input_shift), doc="input shifts", length=9)  # noqa: RUF009
    input_scale: list[float] = _f(list(_NET.input_scale), doc="input scales", length=9)  # noqa: RUF009
    u0_range: list[float] = _f(list(_NET.u0_range), doc="torque range", length=2)  # noqa: RUF009
    u1_range: list[float] = _f(list(_NET.u1_range), doc="actuator speeds", length=2)  # noqa: RUF009

    def spec(self) -> NetworkSpec:
        return NetworkSpec(
            n_hidden=self.n_hidden,
            input_shift=tuple(self.input_shift),
            input_scale=tuple(self.input_scale),
            u0_range=(self.u0_range[0], self.u0_range[1]),
            u1_range=(self.u1_range[0], self.u1_range[1]),
        )


@dataclass(frozen=True)
class ObjectiveSection:
    """``R(w, X0, T)`` (paper §3) and the training starts (paper §5.3)."""

    n_starts: int = _f(50, doc="training starts |X0| (the paper: 50-100)", min=1)
    dt: float = _f(
        5e-4, doc="RK4 step of the training simulations (adaptive: their grid)", unit="s",
        min_exclusive=0.0,
    )  # fmt: skip
    integrator: str = _f(
        DEFAULT_INTEGRATOR, doc="integrator of the training simulations (adaptive: dt is its grid)",
        choices=("rk4", "adaptive"),
    )  # fmt: skip
    rtol: float = _f(1e-7, doc="adaptive integrator: relative tolerance", min_exclusive=0.0)
    atol: float = _f(1e-9, doc="adaptive integrator: absolute tolerance", min_exclusive=0.0)
    shaped: bool = _f(True, doc="shaped reward (paper §3) instead of plain min(t_f, T)")
    gamma: float = _f(0.05, doc="shaping weight", min=0.0)
    d_height: float = _f(2.0, doc="desired COM height", unit="m")
    d_hvel: float = _f(0.0, doc="desired horizontal COM velocity", unit="m/s")

    def reward(self) -> RewardParams:
        return RewardParams(gamma=self.gamma, d_height=self.d_height, d_hvel=self.d_hvel)


@dataclass(frozen=True)
class PretrainSection:
    """Pretraining by imitation of the autonomous Raibert controller (paper §5.1)."""

    enabled: bool = _f(True, doc="run the pretraining stage")
    weights: str = _f("", doc="start from this weights file instead of pretraining ('' = none)")
    horizon: float = _f(5.0, doc="Raibert rollout length", unit="s", min_exclusive=0.0)
    record_every: int = _f(40, doc="keep every k-th integrator step's state", min=1)
    mirror: bool = _f(True, doc="add mirror images of the visited states")
    max_iter: int = _f(2000, doc="L-BFGS-B iterations", min=1)
    init_scale: float = _f(1.0, doc="initial weight scale (x 1/sqrt(fan_in))", min_exclusive=0.0)


@dataclass(frozen=True)
class ScheduleSection:
    """The slowly expanding horizon (paper §5): ``start : step : stop``, then ``final``."""

    horizon_start: float = _f(0.5, unit="s", min_exclusive=0.0)
    horizon_stop: float = _f(4.75, unit="s", min_exclusive=0.0)
    horizon_step: float = _f(0.25, unit="s", min_exclusive=0.0)
    final_horizon: float = _f(
        5.0, doc="horizon of the strict simplex (last stage)", unit="s", min_exclusive=0.0
    )
    method: str = _f(
        "paper",
        doc="optimiser of the stages: the paper's line search + simplex, or a population method",
        choices=("paper", "cma-es", "openai-es", "ars"),
    )
    expanding: bool = _f(
        True,
        doc="population methods: one stage per horizon start : step : stop, then final_horizon; "
        "false: a single stage at final_horizon",
    )

    def horizons(self) -> list[float]:
        """``start, start + step, ..., <= stop`` (rounded to 1e-9 s)."""
        n = math.floor((self.horizon_stop - self.horizon_start) / self.horizon_step + 1e-9)
        return [round(self.horizon_start + i * self.horizon_step, 9) for i in range(n + 1)]


@dataclass(frozen=True)
class OptimizerSection:
    """An optimiser stage: whether it runs, its budget, and its optimiser settings.

    ``settings`` holds the keys passed to the optimiser's settings class; ``preset`` (simplex
    only) chooses :meth:`SimplexSettings.loose` or :meth:`~SimplexSettings.strict` as the base.
    """

    optimizer: ClassVar[str] = ""
    enabled: bool = _f(True, doc="run this stage")
    preset: str = _f("", doc="settings preset of the optimiser ('' = its defaults)")
    max_simulations: int = _f(0, doc="simulations per stage (candidates x starts); 0 = none", min=0)
    max_seconds: float = _f(0.0, doc="wall time per stage; 0 = none", unit="s", min=0.0)
    settings: dict[str, Any] = _f({}, doc="optimiser settings")  # noqa: RUF009


@dataclass(frozen=True)
class LineSearchSection(OptimizerSection):
    optimizer: ClassVar[str] = "line-search"


@dataclass(frozen=True)
class SimplexSection(OptimizerSection):
    optimizer: ClassVar[str] = "nelder-mead"


@dataclass(frozen=True)
class CMAESSection(OptimizerSection):
    optimizer: ClassVar[str] = "cma-es"


@dataclass(frozen=True)
class OpenAIESSection(OptimizerSection):
    optimizer: ClassVar[str] = "openai-es"


@dataclass(frozen=True)
class ARSSection(OptimizerSection):
    optimizer: ClassVar[str] = "ars"


#: ``schedule.method`` -> the section holding its settings (the paper's method has several).
METHOD_SECTIONS: dict[str, str] = {"cma-es": "cmaes", "openai-es": "openai_es", "ars": "ars"}


_S = typing.TypeVar("_S", bound=OptimizerSection)


def _population_section(cls: type[_S]) -> _S:
    """The section with every field of its optimiser's settings at the optimiser's default."""
    from hopper.optim import OPTIMIZERS

    return cls(settings=OPTIMIZERS[cls.optimizer].settings_class().to_dict())


@dataclass(frozen=True)
class BudgetSection:
    """Budget of the whole run; when exhausted, the remaining stages are skipped."""

    max_simulations: int = _f(0, doc="simulations in all (candidates x starts); 0 = none", min=0)
    max_seconds: float = _f(0.0, doc="wall time of the optimisation stages; 0 = none", min=0.0)


@dataclass(frozen=True)
class EvalSection:
    """The final report's ROS@T (``spec/metric.md``) on the frozen evaluation set."""

    n: int = _f(10000, doc="evaluation starts used (the first n of the frozen set)", min=1)
    horizon: float = _f(5.0, doc="ROS horizon T", unit="s", min_exclusive=0.0)
    dt: float = _f(
        1e-4, doc="RK4 step of the evaluation (adaptive: its grid)", unit="s", min_exclusive=0.0
    )
    success: str = _f(
        "com",
        doc="success criterion of the report's headline (metric.md §2); all three are reported",
        choices=("com", "clear", "upright"),
    )
    integrator: str = _f(
        DEFAULT_INTEGRATOR, doc="integrator of the evaluation (adaptive: dt is only its grid)",
        choices=("rk4", "adaptive"),
    )  # fmt: skip
    rtol: float = _f(1e-7, doc="adaptive integrator: relative tolerance", min_exclusive=0.0)
    atol: float = _f(1e-9, doc="adaptive integrator: absolute tolerance", min_exclusive=0.0)

    def integrator_options(self) -> dict[str, Any]:
        """Keywords of :func:`hopper.analysis.ros.evaluate_controller` for the integrator."""
        return integrator_keywords(self.integrator, self.rtol, self.atol)


_SIMPLEX_PRESETS = ("", "loose", "strict")


@dataclass(frozen=True)
class TrainConfig:
    """The resolved training configuration (every section, defaults filled in)."""

    run: RunSection = field(default_factory=RunSection)
    model: ModelSection = field(default_factory=ModelSection)
    network: NetworkSection = field(default_factory=NetworkSection)
    objective: ObjectiveSection = field(default_factory=ObjectiveSection)
    pretrain: PretrainSection = field(default_factory=PretrainSection)
    schedule: ScheduleSection = field(default_factory=ScheduleSection)
    line_search: LineSearchSection = field(default_factory=LineSearchSection)
    simplex_loose: SimplexSection = field(default_factory=lambda: SimplexSection(preset="loose"))
    simplex_strict: SimplexSection = field(default_factory=lambda: SimplexSection(preset="strict"))
    cmaes: CMAESSection = field(default_factory=lambda: _population_section(CMAESSection))
    openai_es: OpenAIESSection = field(default_factory=lambda: _population_section(OpenAIESSection))
    ars: ARSSection = field(default_factory=lambda: _population_section(ARSSection))
    budget: BudgetSection = field(default_factory=BudgetSection)
    eval: EvalSection = field(default_factory=EvalSection)

    #: Keys that change how a run executes but not its result (may differ on ``--resume``).
    EXECUTION_KEYS: ClassVar[tuple[str, ...]] = (
        "run.backend",
        "run.scheduler",
        "run.workers",
        "run.checkpoint_seconds",
    )

    #: Keys that may change on ``--resume``: the execution keys; the wall-time budgets, which
    #: make a run irreproducible whenever they are hit, so extending them costs nothing; and the
    #: final report's evaluation, which does not touch training (resuming a finished run
    #: evaluates and reports again).
    RESUME_KEYS: ClassVar[tuple[str, ...]] = (
        *EXECUTION_KEYS,
        "budget.max_seconds",
        "line_search.max_seconds",
        "simplex_loose.max_seconds",
        "simplex_strict.max_seconds",
        "cmaes.max_seconds",
        "openai_es.max_seconds",
        "ars.max_seconds",
        "eval.n",
        "eval.horizon",
        "eval.dt",
    )

    def __post_init__(self) -> None:
        _check_semantics(self)

    # -- derived objects ------------------------------------------------------------------

    def spec(self) -> NetworkSpec:
        return self.network.spec()

    def model_params(self) -> ModelParams:
        return self.model.params()

    def optimizer_settings(self, section: str) -> Any:
        """Optimiser settings of an optimiser section (``line_search``, ``simplex_loose``,
        ``simplex_strict``, ``cmaes``, ``openai_es``, ``ars``)."""
        sec: OptimizerSection = getattr(self, section)
        return _optimizer_settings(section, sec)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON/TOML-able) of every key."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            sec = getattr(self, f.name)
            d: dict[str, Any] = {}
            for g in dataclasses.fields(sec):
                v = getattr(sec, g.name)
                if g.name == "settings":
                    d.update(v)
                else:
                    d[g.name] = list(v) if isinstance(v, tuple) else v
            # The evaluation's integrator keys only when not RK4: the records of earlier runs
            # (and the steps hashed from them) keep their keys; :meth:`from_record` reads their
            # absence as RK4.
            out[f.name] = without_rk4_keys(d) if f.name == "eval" else d
        return out

    #: The sections whose ``integrator`` a record may leave out (:meth:`from_record`).
    INTEGRATOR_SECTIONS: ClassVar[tuple[str, ...]] = ("objective", "eval")

    @classmethod
    def from_record(cls, data: Mapping[str, Any]) -> TrainConfig:
        """:meth:`from_dict` of a recorded configuration (a run directory's ``config.json``):
        a section without an ``integrator`` key was recorded at RK4
        (:func:`with_recorded_integrators`)."""
        return cls.from_dict(with_recorded_integrators(data, cls.INTEGRATOR_SECTIONS))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Build and check a configuration from nested ``{section: {key: value}}``."""
        if not isinstance(data, Mapping):
            raise ConfigError("(top level)", data, "must be a table of sections")
        sections = {f.name: f for f in dataclasses.fields(cls)}
        hints = typing.get_type_hints(cls)
        unknown = sorted(set(data) - set(sections))
        if unknown:
            raise ConfigError(
                unknown[0], data[unknown[0]], f"unknown section; allowed: {', '.join(sections)}"
            )
        kwargs: dict[str, Any] = {}
        for name in sections:
            sec_cls = hints[name]
            raw = data.get(name, {})
            if not isinstance(raw, Mapping):
                raise ConfigError(name, raw, "must be a table of keys")
            kwargs[name] = _build_section(name, sec_cls, raw)
        return cls(**kwargs)


# --- building and checking ------------------------------------------------------------------


def _default_section(name: str, sec_cls: type) -> Any:
    f = {f.name: f for f in dataclasses.fields(TrainConfig)}[name]
    assert f.default_factory is not dataclasses.MISSING
    return f.default_factory()


def _build_section(name: str, sec_cls: type, raw: Mapping[str, Any]) -> Any:
    default = _default_section(name, sec_cls)
    hints = typing.get_type_hints(sec_cls)
    fields = {f.name: f for f in dataclasses.fields(sec_cls)}
    kwargs: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    is_opt = issubclass(sec_cls, OptimizerSection)
    for key, value in raw.items():
        dotted = f"{name}.{key}"
        if key == "settings" or key not in fields:
            if is_opt and key != "settings":
                extra[key] = value
                continue
            raise ConfigError(
                dotted,
                value,
                f"unknown key; allowed: {', '.join(k for k in fields if k != 'settings')}",
            )
        kwargs[key] = _coerce(dotted, value, hints[key], fields[key].metadata)
    if is_opt:
        kwargs["settings"] = {**default.settings, **extra}
    return dataclasses.replace(default, **kwargs)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(key: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    """Check ``value`` against the annotation ``tp`` and the field's checks; return it typed."""
    origin = typing.get_origin(tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, value, "must be true or false")
        out: Any = value
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, value, "must be an integer")
        out = value
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, value, "must be a number")
        out = float(value)
        if not math.isfinite(out):
            raise ConfigError(key, value, "must be finite")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, value, "must be a string")
        out = value
    elif origin is list:
        if not isinstance(value, list | tuple):
            raise ConfigError(key, value, "must be a list of numbers")
        out = [_coerce(f"{key}[{i}]", v, float, {}) for i, v in enumerate(value)]
        n = meta.get("length")
        if n is not None and len(out) != n:
            raise ConfigError(key, value, f"must have {n} entries")
        return out
    else:  # pragma: no cover - a field type this loader does not know is a bug
        raise TypeError(f"{key}: unsupported field type {tp!r}")
    _check_range(key, out, meta)
    return out


def _check_range(key: str, value: Any, meta: Mapping[str, Any]) -> None:
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(key, value, f"allowed: {', '.join(map(repr, meta['choices']))}")
    if "min" in meta and value < meta["min"]:
        raise ConfigError(key, value, f"must be >= {meta['min']}")
    if "min_exclusive" in meta and not value > meta["min_exclusive"]:
        raise ConfigError(key, value, f"must be > {meta['min_exclusive']}")
    if "max" in meta and value > meta["max"]:
        raise ConfigError(key, value, f"must be <= {meta['max']}")


_SETTINGS_FIELD = re.compile(r"^\w+\.(\w+) = ")


def _optimizer_settings(section: str, sec: OptimizerSection) -> Any:
    from hopper.optim import OPTIMIZERS

    cls = OPTIMIZERS[sec.optimizer].settings_class
    allowed = [f.name for f in dataclasses.fields(cls)]
    for k, v in sec.settings.items():
        if k not in allowed:
            own = [f.name for f in dataclasses.fields(OptimizerSection) if f.name != "settings"]
            raise ConfigError(
                f"{section}.{k}", v, f"unknown key; allowed: {', '.join(own + allowed)}"
            )
    if sec.preset and not hasattr(cls, sec.preset):
        raise ConfigError(f"{section}.preset", sec.preset, f"unknown preset of {cls.__name__}")
    try:
        if sec.preset:
            return getattr(cls, sec.preset)(**sec.settings)
        return cls.from_dict(sec.settings)
    except (TypeError, ValueError) as exc:
        m = _SETTINGS_FIELD.match(str(exc))
        key = f"{section}.{m.group(1)}" if m else section
        value = sec.settings.get(m.group(1)) if m else sec.settings
        raise ConfigError(key, value, str(exc)) from None


def _check_semantics(cfg: TrainConfig) -> None:
    """Cross-field checks, all before any simulation."""
    for name in ("simplex_loose", "simplex_strict"):
        sec = getattr(cfg, name)
        if sec.preset not in _SIMPLEX_PRESETS:
            raise ConfigError(f"{name}.preset", sec.preset, f"allowed: {_SIMPLEX_PRESETS}")
    for name, what in (
        ("line_search", "the line search"),
        ("cmaes", "CMA-ES"),
        ("openai_es", "the OpenAI evolution strategy"),
        ("ars", "ARS"),
    ):
        if getattr(cfg, name).preset:
            raise ConfigError(
                f"{name}.preset", getattr(cfg, name).preset, f"{what} has no presets; leave it ''"
            )
    for name in ("line_search", "simplex_loose", "simplex_strict", *METHOD_SECTIONS.values()):
        _optimizer_settings(name, getattr(cfg, name))
    try:
        spec = cfg.spec()
    except ValueError as exc:
        raise ConfigError("network", cfg.network, str(exc)) from None
    try:
        cfg.objective.reward()
    except ValueError as exc:
        raise ConfigError("objective", cfg.objective, str(exc)) from None
    s = cfg.schedule
    if s.horizon_stop < s.horizon_start:
        raise ConfigError(
            "schedule.horizon_stop",
            s.horizon_stop,
            f"must be >= schedule.horizon_start = {s.horizon_start}",
        )
    dt = cfg.objective.dt
    for i, T in enumerate(s.horizons()):
        _whole_steps("schedule.horizon_start" if i == 0 else "schedule.horizon_step", T, dt)
    _whole_steps("schedule.final_horizon", s.final_horizon, dt)
    _whole_steps("eval.horizon", cfg.eval.horizon, cfg.eval.dt)
    # The pretraining stage also compares Raibert's and the starting network's survival on the
    # training starts at eval.horizon, with the training step.
    _whole_steps("eval.horizon", cfg.eval.horizon, dt)
    _whole_steps("pretrain.horizon", cfg.pretrain.horizon, dt)
    if cfg.pretrain.weights:
        _check_weights_file("pretrain.weights", cfg.pretrain.weights, spec)


def _whole_steps(key: str, T: float, dt: float) -> None:
    try:
        horizon_steps(T, dt)
    except ValueError:
        raise ConfigError(key, T, f"horizons must be whole numbers of steps of dt = {dt}") from None


def _check_weights_file(key: str, path: str, spec: NetworkSpec) -> None:
    from hopper.weights import load_weights

    try:
        _, file_spec, _ = load_weights(path)
    except ValueError as exc:
        raise ConfigError(key, path, str(exc)) from None
    if file_spec != spec:
        diff = [k for k, v in spec.to_dict().items() if file_spec.to_dict().get(k) != v]
        raise ConfigError(
            key,
            path,
            f"its network specification does not match [network] (differs in {', '.join(diff)})",
        )


# --- files and overrides --------------------------------------------------------------------


def parse_override(text: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)``, the value read as TOML."""
    if "=" not in text:
        raise ConfigError(text, text, "an override must look like section.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    # Parts are names, or table numbers inside an array of tables (stages.2.horizon).
    if not re.fullmatch(r"[A-Za-z_]\w*(\.([A-Za-z_]\w*|[1-9][0-9]*))*\.[A-Za-z_]\w*", key):
        raise ConfigError(key, raw, "the key must be dotted, section.key")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word: a string
    return key, value


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` overrides to nested ``data`` (a new dict; ``data`` is not
    changed).  In an array of tables (``[[stages]]``) a part ``K`` names the K-th table,
    counted from 1: ``stages.2.horizon=20``."""
    out: dict[str, Any] = _copy_tables(data)
    for text in overrides:
        key, value = parse_override(text)
        parts = key.split(".")
        node: Any = out
        for p in parts[:-1]:
            if isinstance(node, list):
                if not (p.isdigit() and 1 <= int(p) <= len(node)):
                    raise ConfigError(key, value, f"{p}: a table number from 1 to {len(node)}")
                nxt = node[int(p) - 1]
            else:
                nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict | list):
                raise ConfigError(key, value, f"{p} is not a table")
            node = nxt
        if isinstance(node, list):
            raise ConfigError(key, value, f"{parts[-2]} is an array of tables: name one by number")
        node[parts[-1]] = value
    return out


def _copy_tables(data: Any) -> Any:
    # Tables and arrays of tables are copied; values are not (they are never changed in place).
    if isinstance(data, Mapping):
        return {k: _copy_tables(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_copy_tables(v) for v in data]
    return data


def read_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("--config", str(p), "no such file") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("--config", str(p), f"not a readable TOML file ({exc})") from None


def load_config(
    path: str | Path | None = None, overrides: Sequence[str] = (), **top: Any
) -> TrainConfig:
    """Read a TOML file (or the defaults), apply overrides, check everything.

    ``top`` holds dotted keys from other command-line options (``{"run.seed": 3}``), applied
    after the file and before ``overrides``.
    """
    data = read_toml(path) if path is not None else {}
    data = apply_overrides(data, [f"{k}={toml_value(v)}" for k, v in top.items()])
    data = apply_overrides(data, overrides)
    return TrainConfig.from_dict(data)


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def diff_keys(a: TrainConfig, b: TrainConfig, *, ignore: Sequence[str] = ()) -> list[str]:
    """Dotted keys whose values differ between two configurations."""
    da, db = a.to_dict(), b.to_dict()
    out = []
    for sec in da:
        for k in sorted(set(da[sec]) | set(db.get(sec, {}))):
            key = f"{sec}.{k}"
            if key in ignore:
                continue
            if da[sec].get(k) != db.get(sec, {}).get(k):
                out.append(key)
    return out
