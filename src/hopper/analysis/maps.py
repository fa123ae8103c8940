"""Maps of the region of stability over the (phi, phi - theta) rectangle (metric.md §4).

The paper's Figure 3 plots, over the start rectangle, where each of two controllers keeps its
balance for T = 5 s.  Here the rectangle is sampled at the centres of a regular
``n_body x n_hip`` grid (:func:`hopper.initial_conditions.grid_angles`), so the fraction of
successful cells estimates the same ROS as the Monte Carlo evaluation; the raw success and
``t_f`` arrays are saved so every figure can be redrawn, and any cell replayed, without
simulating the map again.

Saved layout (``DIR/map.npz`` with ``DIR/map.json`` beside it):

* ``body_angle`` (n_body,), ``hip_angle`` (n_hip,): the cell centres [rad];
* ``success`` (n_body, n_hip) bool, ``t_fall`` (n_body, n_hip) [s], ``cause`` (n_body, n_hip)
  int8 for controller A; ``success_b``, ``t_fall_b``, ``cause_b`` for B if compared;
* ``success_com``, ``success_clear``, ``success_upright`` (n_body, n_hip) bool: A's success
  under each criterion of metric.md §2 (``success`` is the one named by ``config["criterion"]``,
  and ``t_fall`` its time of failure, T where it did not fail); absent in older maps;
* ``config``: 0-d unicode JSON, the same as ``map.json`` (controllers, model, world, dt, horizon,
  grid, criterion, provenance).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ros import (
    ProgressCallback,
    Simulator,
    evaluate_controller,
    json_ready,
    numerics_config,
)
from hopper.controllers import Controller
from hopper.initial_conditions import (
    BODY_ANGLE_RANGE,
    HIP_ANGLE_RANGE,
    drop_states,
    grid_angles,
)
from hopper.integrate import CRITERIA
from hopper.io import provenance, read_npz, to_json, write_json, write_npz
from hopper.params import ModelParams
from hopper.world import FLAT, World

#: The default grid (metric.md §4): 2-degree cells in phi, about 1.7-degree cells in phi - theta.
DEFAULT_GRID = (180, 90)
MAP_FILE = "map.npz"
MAP_CONFIG_FILE = "map.json"


def parse_grid(text: str) -> tuple[int, int]:
    """``"180x90"`` -> ``(180, 90)``; ``ValueError`` otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if not m:
        raise ValueError(f"grid={text!r} must look like NBODYxNHIP, e.g. 180x90")
    n_body, n_hip = int(m.group(1)), int(m.group(2))
    if n_body < 1 or n_hip < 1:
        raise ValueError(f"grid={text!r} needs at least one cell along each axis")
    return n_body, n_hip


@dataclass(frozen=True, eq=False)
class MapData:
    """A map of one controller (A), optionally with a second one (B) on the same grid.

    Attributes
    ----------
    body_angle : (n_body,) cell centres in phi [rad].
    hip_angle : (n_hip,) cell centres in phi - theta [rad].
    success, t_fall, cause : (n_body, n_hip) outcomes of A at ``horizon``.
    success_b, t_fall_b, cause_b : the same for B, or None.
    config : controllers (``controller``, ``compare``), ``model``, ``dt``, ``horizon``, ``grid``,
        ``criterion`` (of ``success``; ``com`` when absent).
    criteria_success : A's (n_body, n_hip) success under each criterion (``com``, ``clear``,
        ``upright``), or None.
    """

    body_angle: np.ndarray
    hip_angle: np.ndarray
    success: np.ndarray
    t_fall: np.ndarray
    cause: np.ndarray
    config: dict[str, Any] = field(default_factory=dict)
    success_b: np.ndarray | None = None
    t_fall_b: np.ndarray | None = None
    cause_b: np.ndarray | None = None
    criteria_success: dict[str, np.ndarray] | None = None

    def __post_init__(self) -> None:
        shape = (self.body_angle.shape[0], self.hip_angle.shape[0])
        for name in ("success", "t_fall", "cause", "success_b", "t_fall_b", "cause_b"):
            v = getattr(self, name)
            if v is not None and v.shape != shape:
                raise ValueError(f"{name} has shape {v.shape}; expected {shape} (n_body, n_hip)")
        if (self.success_b is None) != (self.t_fall_b is None):
            raise ValueError("success_b and t_fall_b must be given together")
        for name, v in (self.criteria_success or {}).items():
            if name not in CRITERIA or v.shape != shape:
                raise ValueError(f"criteria_success[{name!r}] must be one of {CRITERIA}, {shape}")

    @property
    def criterion(self) -> str:
        """The success criterion of ``success`` (metric.md §2)."""
        return str(self.config.get("criterion", "com"))

    @property
    def shape(self) -> tuple[int, int]:
        return self.success.shape  # type: ignore[return-value]

    @property
    def has_comparison(self) -> bool:
        return self.success_b is not None

    @property
    def horizon(self) -> float:
        """T [s] (from the configuration; else the longest fall time, which is T if any cell
        balanced)."""
        return float(self.config.get("horizon", np.max(self.t_fall)))

    @property
    def fraction(self) -> float:
        """Fraction of cells where A succeeds (the grid estimate of ROS@T)."""
        return float(np.mean(self.success))

    @property
    def fraction_b(self) -> float | None:
        return None if self.success_b is None else float(np.mean(self.success_b))

    @property
    def cell_area(self) -> float:
        """Area of one cell [rad^2]."""
        n_body, n_hip = self.shape
        return (
            (BODY_ANGLE_RANGE[1] - BODY_ANGLE_RANGE[0])
            * (HIP_ANGLE_RANGE[1] - HIP_ANGLE_RANGE[0])
            / (n_body * n_hip)
        )

    def label(self, which: str = "a") -> str:
        key = "controller" if which == "a" else "compare"
        c = self.config.get(key) or {}
        return str(c.get("label") or c.get("name") or ("A" if which == "a" else "B"))

    def cell_angles(self, i: int, j: int) -> tuple[float, float]:
        """``(phi, phi - theta)`` [rad] of cell ``(i, j)``, to replay it."""
        return float(self.body_angle[i]), float(self.hip_angle[j])

    def with_comparison(self, other: MapData) -> MapData:
        """This map as A with ``other``'s A as B (same grid, horizon and dt)."""
        if not (
            np.array_equal(self.body_angle, other.body_angle)
            and np.array_equal(self.hip_angle, other.hip_angle)
        ):
            raise ValueError("the two maps are on different grids")
        for key in ("horizon", "dt"):
            if self.config.get(key) != other.config.get(key):
                raise ValueError(
                    f"the two maps differ in {key}: "
                    f"{self.config.get(key)} vs {other.config.get(key)}"
                )
        # Maps written before the world was recorded were all on flat ground.
        worlds = [m.config.get("world") or FLAT.to_dict() for m in (self, other)]
        if json_ready(worlds[0]) != json_ready(worlds[1]):
            raise ValueError("the two maps differ in their terrain or pushes")
        config = dict(self.config)
        config["compare"] = other.config.get("controller")
        config["fraction_b"] = other.fraction
        return MapData(
            body_angle=self.body_angle,
            hip_angle=self.hip_angle,
            success=self.success,
            t_fall=self.t_fall,
            cause=self.cause,
            config=config,
            success_b=other.success,
            t_fall_b=other.t_fall,
            cause_b=other.cause,
            criteria_success=self.criteria_success,
        )

    def save(self, directory: str | os.PathLike[str]) -> Path:
        """Write ``map.npz`` and ``map.json`` under ``directory``; returns the ``.npz`` path."""
        d = Path(directory)
        arrays: dict[str, np.ndarray] = {
            "body_angle": self.body_angle,
            "hip_angle": self.hip_angle,
            "success": self.success,
            "t_fall": self.t_fall,
            "cause": self.cause,
        }
        if self.success_b is not None:
            assert self.t_fall_b is not None and self.cause_b is not None
            arrays.update(success_b=self.success_b, t_fall_b=self.t_fall_b, cause_b=self.cause_b)
        for name, v in (self.criteria_success or {}).items():
            arrays[f"success_{name}"] = v
        config = dict(self.config)
        config.setdefault("provenance", provenance())
        config = json_ready(config)
        arrays["config"] = np.array(to_json(config, indent=None))
        path = write_npz(d / MAP_FILE, **arrays)
        write_json(d / MAP_CONFIG_FILE, config)
        return path


def load_map(path: str | os.PathLike[str]) -> MapData:
    """Read a map saved by :meth:`MapData.save` (``path``: the directory or the ``.npz``)."""
    p = Path(path)
    if p.is_dir():
        p = p / MAP_FILE
    z = read_npz(p)
    needed = {"body_angle", "hip_angle", "success", "t_fall", "cause"}
    missing = needed - set(z)
    if missing:
        raise ValueError(f"{p}: not a map file; missing arrays {sorted(missing)}")
    try:
        config = json.loads(str(z["config"][()])) if "config" in z else {}
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: malformed 'config' ({exc})") from None
    for name in sorted(needed | ({"success_b", "t_fall_b", "cause_b"} & set(z))):
        kind = z[name].dtype.kind
        if kind not in "biuf":
            raise ValueError(f"{p}: array {name!r} has dtype {z[name].dtype}; expected numbers")
    try:
        return MapData(
            body_angle=z["body_angle"],
            hip_angle=z["hip_angle"],
            success=z["success"].astype(np.bool_),
            t_fall=z["t_fall"],
            cause=z["cause"],
            config=config,
            success_b=z["success_b"].astype(np.bool_) if "success_b" in z else None,
            t_fall_b=z.get("t_fall_b"),
            cause_b=z.get("cause_b"),
            criteria_success={
                c: z[f"success_{c}"].astype(np.bool_) for c in CRITERIA if f"success_{c}" in z
            }
            or None,
        )
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def _one_map(
    controller: Controller,
    phi: np.ndarray,
    alpha: np.ndarray,
    *,
    model: ModelParams,
    dt: float,
    horizon: float,
    threads: int,
    progress: ProgressCallback | None,
    simulator: Simulator | None = None,
    criterion: str = "com",
    numerics: dict[str, Any] | None = None,
    world: World | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    # Rows follow phi and columns follow phi - theta, so arrays index as [i_body, j_hip].
    states = drop_states(phi[:, None], alpha[None, :], model).reshape(-1, 12)
    ev = evaluate_controller(
        controller,
        states,
        model=model,
        world=world,
        dt=dt,
        horizons=(horizon,),
        threads=threads,
        progress=progress,
        simulator=simulator,
        criterion=criterion,
        **(numerics or {}),
    )
    shape = (phi.size, alpha.size)
    t_fail = np.minimum(ev.failure_time(criterion), ev.horizon)
    by = {c: ev.success_for(c).reshape(shape) for c in ev.criteria}
    return ev.success[0].reshape(shape), t_fail.reshape(shape), ev.cause.reshape(shape), by


def compute_map(
    controller: Controller,
    *,
    grid: tuple[int, int] = DEFAULT_GRID,
    model: ModelParams | None = None,
    world: World | None = None,
    dt: float = 1e-4,
    horizon: float = 5.0,
    compare: Controller | None = None,
    threads: int = 0,
    progress: ProgressCallback | None = None,
    labels: tuple[str | None, str | None] = (None, None),
    simulator: Simulator | None = None,
    criterion: str = "com",
    integrator: str = "rk4",
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float | None = None,
) -> MapData:
    """Simulate every cell centre of the grid under ``controller`` (and ``compare``).

    Parameters
    ----------
    controller : controller A (gray in the paper's Figure 3 when it is the learned one).
    grid : ``(n_body, n_hip)`` cells over phi in [-pi, pi] and phi - theta in
        [-pi/2 + 0.25, pi/2 - 0.25].
    model, dt, horizon : plant, RK4 step [s] and T [s].
    world : terrain and pushes (model.md §11; default flat ground, no pushes).
    compare : controller B, on the same cells.
    threads : 0 uses every core.
    progress : called with the number of cells finished (``n_body * n_hip`` per controller).
    labels : names to show for A and B (default: the controllers' names).
    simulator : where the simulations run (default :func:`hopper.integrate.simulate`; a Dask
        backend's ``simulate`` gives the same bits).
    criterion : success criterion of ``success`` and ``t_fall`` (metric.md §2); A's success
        under all three is kept in ``criteria_success``.
    integrator, rtol, atol, max_step : as :func:`hopper.integrate.simulate`.

    Returns
    -------
    :class:`MapData` with ``config`` filled in.
    """
    model = model if model is not None else ModelParams()
    n_body, n_hip = grid
    phi, alpha = grid_angles(n_body, n_hip)
    opts = {
        "model": model,
        "world": world,
        "dt": dt,
        "horizon": horizon,
        "threads": threads,
        "progress": progress,
        "simulator": simulator,
        "criterion": criterion,
        "numerics": {
            k: v
            for k, v in (("integrator", integrator), ("rtol", rtol), ("atol", atol),
                         ("max_step", max_step))
            if v is not None
        },
    }  # fmt: skip
    s_a, t_a, c_a, by_a = _one_map(controller, phi, alpha, **opts)  # type: ignore[arg-type]
    s_b = t_b = c_b = None
    if compare is not None:
        s_b, t_b, c_b, _ = _one_map(compare, phi, alpha, **opts)  # type: ignore[arg-type]

    def _desc(c: Controller, label: str | None) -> dict[str, Any]:
        d = c.to_dict()
        d["label"] = label or d.get("name")
        return d

    config: dict[str, Any] = {
        "kind": "hopper-map-1",
        "controller": _desc(controller, labels[0]),
        "compare": None if compare is None else _desc(compare, labels[1]),
        "model": model.to_dict(),
        "world": (world or FLAT).to_dict(),
        "dt": float(dt),
        "numerics": numerics_config(integrator, dt, rtol, atol, max_step)[0],
        "horizon": float(horizon),
        "criterion": criterion,
        "fraction_by_criterion": {c: float(np.mean(v)) for c, v in by_a.items()},
        "grid": [int(n_body), int(n_hip)],
        "body_angle_range": list(BODY_ANGLE_RANGE),
        "hip_angle_range": list(HIP_ANGLE_RANGE),
        "cell_centred": True,
        "fraction": float(np.mean(s_a)),
        "fraction_b": None if s_b is None else float(np.mean(s_b)),
    }
    return MapData(
        body_angle=phi,
        hip_angle=alpha,
        success=s_a,
        t_fall=t_a,
        cause=c_a,
        config=config,
        success_b=s_b,
        t_fall_b=t_b,
        cause_b=c_b,
        criteria_success=by_a,
    )


def boundary_cells(success: np.ndarray) -> np.ndarray:
    """Cells with a neighbour (8-neighbourhood, periodic in phi) of the other outcome.

    ``success`` (n_body, n_hip) bool -> (n_body, n_hip) bool.  Numerical noise can flip only
    cells next to the edge of the region; a test of a symmetry or of a refinement allows those.
    """
    s = np.asarray(success, dtype=np.bool_)
    out = np.zeros_like(s)
    padded = np.pad(s, ((0, 0), (1, 1)), mode="edge")  # phi - theta is not periodic
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == dj == 0:
                continue
            shifted = np.roll(padded, di, axis=0)[:, 1 + dj : 1 + dj + s.shape[1]]
            out |= shifted != s
    return out
