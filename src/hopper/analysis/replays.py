"""Pre-recorded drops of a thinned map grid, decimated for animation (``hopper view``).

A map (:mod:`hopper.analysis.maps`) keeps only each cell's outcome; to show a cell's drop the
interactive page needs its trajectory.  :func:`record_drops` simulates the centres of every
``every``-th cell along both axes (30 x 15 drops for a 180 x 90 map with ``every = 6``) under
one controller, with the map's plant, step and horizon, and keeps the drawn coordinates
``(x_ft, y_ft, theta, phi, r)`` at ``fps`` frames per second until the fall (the state just past
the fall is the last frame).

Saved layout (``FILE.npz``, :meth:`Replays.save`):

* ``cell_i`` (K,), ``cell_j`` (K,) int: the map cells ``[i_body, j_hip]`` recorded;
* ``body_angle`` (K,), ``hip_angle`` (K,): their starts phi, phi - theta [rad];
* ``frames`` (K, F, 5): ``x_ft`` [m], ``y_ft`` [m], ``theta`` [rad], ``phi`` [rad], ``r`` [m],
  NaN after each drop's last frame; ``n_frames`` (K,) int;
* ``t_fall`` (K,) [s], ``fell`` (K,) bool;
* ``config``: 0-d unicode JSON (controller, model, dt, horizon, fps, every, grid, integrator).

Nothing here writes unless :meth:`Replays.save` is called.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ros import Simulator, integrator_record, json_ready
from hopper.controllers import Controller
from hopper.initial_conditions import drop_states
from hopper.integrate import horizon_steps, simulate
from hopper.io import read_npz, to_json, write_npz
from hopper.params import ModelParams
from hopper.state import PHI, THETA, X_FT, Y_FT, R

#: State components kept per frame, in order.
FRAME_COMPONENTS = (X_FT, Y_FT, THETA, PHI, R)
FRAME_NAMES = ("x_ft", "y_ft", "theta", "phi", "r")
DEFAULT_EVERY = 6
DEFAULT_FPS = 25.0


def thinned_cells(n_body: int, n_hip: int, every: int) -> tuple[np.ndarray, np.ndarray]:
    """Cells ``(i, j)`` (each (K,), int) of every ``every``-th row and column, centred."""
    if not (isinstance(every, int | np.integer) and every >= 1):
        raise ValueError(f"every={every!r} must be a positive integer")
    i = np.arange(min(every // 2, n_body - 1), n_body, every)
    j = np.arange(min(every // 2, n_hip - 1), n_hip, every)
    ii, jj = np.meshgrid(i, j, indexing="ij")
    return ii.ravel(), jj.ravel()


def frame_step(fps: float, dt: float) -> int:
    """Integrator steps between frames at ``fps`` frames per second (``ValueError`` if none)."""
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps={fps!r} must be a positive number of frames per second")
    k = int(round(1.0 / (fps * dt)))
    if k < 1:
        raise ValueError(f"fps={fps!r} is faster than one frame per step of dt={dt!r}")
    return k


@dataclass(frozen=True, eq=False)
class Replays:
    """Decimated drops of ``K`` map cells under one controller (layout in the module doc)."""

    cell_i: np.ndarray
    cell_j: np.ndarray
    body_angle: np.ndarray
    hip_angle: np.ndarray
    frames: np.ndarray
    n_frames: np.ndarray
    t_fall: np.ndarray
    fell: np.ndarray
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.cell_i.shape[0])

    @property
    def frame_interval(self) -> float:
        """Simulated time between frames [s]."""
        return float(self.config["frame_interval"])

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``path`` (``.npz``); returns it."""
        return write_npz(
            Path(path),
            cell_i=self.cell_i,
            cell_j=self.cell_j,
            body_angle=self.body_angle,
            hip_angle=self.hip_angle,
            frames=self.frames,
            n_frames=self.n_frames,
            t_fall=self.t_fall,
            fell=self.fell,
            config=np.array(to_json(json_ready(self.config), indent=None)),
        )


def load_replays(path: str | os.PathLike[str]) -> Replays:
    """Read a file written by :meth:`Replays.save` (``ValueError`` naming it if malformed)."""
    p = Path(path)
    z = read_npz(p)
    needed = {"cell_i", "cell_j", "body_angle", "hip_angle", "frames", "n_frames", "t_fall"}
    missing = needed - set(z)
    if missing:
        raise ValueError(f"{p}: not a replay file; missing arrays {sorted(missing)}")
    try:
        config = json.loads(str(z["config"][()])) if "config" in z else {}
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: malformed 'config' ({exc})") from None
    return Replays(
        cell_i=z["cell_i"].astype(np.int64),
        cell_j=z["cell_j"].astype(np.int64),
        body_angle=z["body_angle"],
        hip_angle=z["hip_angle"],
        frames=z["frames"],
        n_frames=z["n_frames"].astype(np.int64),
        t_fall=z["t_fall"],
        fell=z["fell"].astype(np.bool_) if "fell" in z else z["t_fall"] < config["horizon"],
        config=config,
    )


def record_drops(
    controller: Controller,
    body_angle: np.ndarray,
    hip_angle: np.ndarray,
    *,
    model: ModelParams | None = None,
    dt: float = 1e-4,
    horizon: float = 5.0,
    fps: float = DEFAULT_FPS,
    cells: tuple[np.ndarray, np.ndarray] | None = None,
    threads: int = 0,
    simulator: Simulator | None = None,
    config: dict[str, Any] | None = None,
    integrator: Mapping[str, Any] | None = None,
) -> Replays:
    """Simulate drops from ``(body_angle, hip_angle)`` (each (K,) [rad]) and keep frames.

    ``cells`` are the map indices ``(i, j)`` of the starts (default ``0 .. K-1`` and 0);
    ``config`` is added to the saved configuration (e.g. the controller's description).
    The frame interval is the nearest whole number of steps of ``dt`` to ``1 / fps``.
    ``integrator``: the keywords ``integrator``, ``rtol``, ``atol``, ``max_step`` of
    :func:`hopper.integrate.simulate` (default RK4; ``adaptive``: ``dt`` is the frames' grid),
    recorded in the configuration (:func:`hopper.analysis.ros.integrator_record`).
    """
    model = model if model is not None else ModelParams()
    phi = np.asarray(body_angle, dtype=np.float64).ravel()
    alpha = np.asarray(hip_angle, dtype=np.float64).ravel()
    if phi.shape != alpha.shape:
        raise ValueError(f"body_angle {phi.shape} and hip_angle {alpha.shape} must match")
    n_steps = horizon_steps(horizon, dt)
    every = frame_step(fps, dt)
    x0 = drop_states(phi, alpha, model)
    run = simulator if simulator is not None else simulate
    res = run(
        x0, controller, model=model, dt=dt, horizon=horizon, record_every=every, threads=threads,
        **dict(integrator or {}),
    )  # fmt: skip
    assert res.trajectory is not None
    traj = res.trajectory[:, :, list(FRAME_COMPONENTS)]
    K, F = traj.shape[:2]
    n_frames = np.all(np.isfinite(traj), axis=2).sum(axis=1).astype(np.int64)
    # The state just past the fall closes each fallen drop, so it ends on the ground.
    frames = np.full((K, F + 1, len(FRAME_COMPONENTS)), np.nan)
    frames[:, :F] = traj
    last = res.final_state[:, list(FRAME_COMPONENTS)]
    for k in np.flatnonzero(res.fell):
        if np.all(np.isfinite(last[k])) and n_frames[k] < F + 1:
            frames[k, n_frames[k]] = last[k]
            n_frames[k] += 1
    frames = frames[:, : max(1, int(n_frames.max(initial=1)))]
    if cells is None:
        cells = (np.arange(K), np.zeros(K, dtype=np.int64))
    cfg: dict[str, Any] = {
        "kind": "hopper-replays-1",
        "controller": controller.to_dict(),
        "model": model.to_dict(),
        "dt": float(dt),
        "horizon": float(n_steps * dt),
        "fps": float(fps),
        "frame_interval": every * float(dt),
        "frame_components": list(FRAME_NAMES),
        **integrator_record(integrator),
    }
    cfg.update(config or {})
    return Replays(
        cell_i=np.asarray(cells[0], dtype=np.int64),
        cell_j=np.asarray(cells[1], dtype=np.int64),
        body_angle=phi,
        hip_angle=alpha,
        frames=frames,
        n_frames=n_frames,
        t_fall=np.asarray(res.t_fall, dtype=np.float64),
        fell=np.asarray(res.fell, dtype=np.bool_),
        config=cfg,
    )
