"""One drop: simulate it from a body and hip angle, record it, save its data and pictures.

The start is the paper's drop (§5.3, ``spec/model.md`` §7): the robot at rest with its COM at
2 m, body angle ``phi`` and hip angle ``phi - theta``.  The run is recorded every
:data:`hopper.integrate.RECORD_PERIOD` (1 ms) of simulated time, fine enough for strobes at 0.1 s
and animations at 30 frames per second, and 5,001 samples for the default 5 s horizon.

What ``hopper simulate`` and ``hopper strobe`` run: :func:`simulate_drop` gives a :class:`Drop`,
:func:`write_drop` writes ``trajectory.npz`` and ``config.json``, :func:`draw_drop` the strobe
picture and the animation.  Nothing prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ros import integrator_key, numerics_config
from hopper.controllers import Controller
from hopper.initial_conditions import drop_states
from hopper.integrate import (
    CAUSE_COM_BELOW_GROUND,
    CAUSE_NAMES,
    RewardParams,
    SimulationResult,
    record_every_for,
    simulate,
)
from hopper.io import file_sha256, provenance, report_path, write_json, write_npz
from hopper.params import ModelParams
from hopper.world import FLAT, World


@dataclass(frozen=True)
class DropSettings:
    """What one drop is: controller, start, numerics, plant and world."""

    #: The controller's name (a shipped weight file's name, or ``Controller.name``).
    controller_name: str
    #: Its weights file, if it has one.
    weights: str | None
    body_angle: float  # phi [rad]
    hip_angle: float  # phi - theta [rad]
    horizon: float  # [s]
    dt: float  # RK4 step [s] (adaptive: the grid of the recorded samples)
    preset: str
    #: ``integrator``, ``rtol``, ``atol``, ``max_step`` for :func:`hopper.integrate.simulate`.
    integrator: tuple[tuple[str, Any], ...] = (("integrator", "rk4"),)
    #: Terrain and pushes (model.md §11).
    world: World = FLAT
    #: The changes of the preset's parameters, in the order given.
    plant_changes: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class Pictures:
    """The pictures of a drop to draw (none when both paths are None)."""

    interval: float = 0.1  # time between robots drawn in the strobe [s]
    strobe: Path | None = None  # .png, .pdf or .svg
    animate: Path | None = None  # .gif
    fps: int = 30  # frames per second of the animation
    speed: float = 1.0  # simulated seconds per second of playback


@dataclass(frozen=True, eq=False)
class Drop:
    """One simulated drop with everything needed to report, save and draw it."""

    options: DropSettings
    model: ModelParams
    controller: Controller
    reward: RewardParams
    x0: np.ndarray
    record_every: int
    result: SimulationResult

    @property
    def times(self) -> np.ndarray:
        """(K,) recorded sample times [s]."""
        assert self.result.times is not None
        return self.result.times

    @property
    def states(self) -> np.ndarray:
        """(K, 12) recorded states, NaN after the fall."""
        assert self.result.trajectory is not None
        return self.result.trajectory

    def summary(self) -> dict[str, Any]:
        """Scalar outcome and the settings that produced it (the ``--json`` object)."""
        r = self.result
        o = self.options
        out = {
            "t_fall": float(r.t_fall),
            "fell": bool(r.fell),
            "cause": CAUSE_NAMES[int(r.cause)],
            "reward_shaped": float(r.reward_shaped),
            "reward_plain": float(r.reward_plain),
            "min_body_height": float(r.min_body_height),
            "body_clear": bool(r.min_body_height > 0),
            "controller": o.controller_name,
            "weights": None if o.weights is None else report_path(o.weights),
            "body_angle": o.body_angle,
            "hip_angle": o.hip_angle,
            "dt": o.dt,
            "integrator": dict(o.integrator).get("integrator", "rk4"),
            "horizon": float(r.horizon),
            "preset": o.preset,
            "plant_changes": dict(o.plant_changes),
            "world": o.world.to_dict(),
            "record_every": self.record_every,
        }
        # The adaptive settings given (as every command's configuration records them).
        out.update(integrator_key(dict(o.integrator)))
        return out

    def numerics(self) -> dict[str, Any]:
        """The integrator and its settings."""
        kw = dict(self.options.integrator)
        if kw.get("integrator", "rk4") == "rk4":
            return {"integrator": "rk4", "dt": self.options.dt}
        return numerics_config(
            "adaptive", self.options.dt, kw.get("rtol"), kw.get("atol"), kw.get("max_step")
        )[0]

    def config(self) -> dict[str, Any]:
        """The resolved configuration: enough to rerun exactly, with provenance."""
        controller = self.controller.to_dict()
        if self.options.weights is not None:
            controller["weights_file"] = report_path(self.options.weights)
            controller["weights_sha256"] = file_sha256(self.options.weights)
        return {
            "format": "hopper-simulate-1",
            "controller": controller,
            "preset": self.options.preset,
            "plant_changes": dict(self.options.plant_changes),
            "model": self.model.to_dict(),
            "world": self.options.world.to_dict(),
            "dt": self.options.dt,
            "numerics": self.numerics(),
            "horizon": float(self.result.horizon),
            "record_every": self.record_every,
            "start": {
                "body_angle": self.options.body_angle,
                "hip_angle": self.options.hip_angle,
                "state": self.x0,
            },
            "reward": self.reward.to_dict(),
            "result": {k: v for k, v in self.summary().items() if k not in _SETTINGS},
            "provenance": provenance(),
        }

    def plot_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times (K',), states (K', 12))``: the finite samples, then the pose at the fall.

        The fall rarely coincides with a recorded sample, so the state just past ``t_fall``
        (``final_state``) is appended for the picture; a non-finite run ends at its last finite
        sample.
        """
        t, x = self.times, self.states
        finite = np.all(np.isfinite(x), axis=1)
        t, x = t[finite], x[finite]
        r = self.result
        if r.fell and int(r.cause) == CAUSE_COM_BELOW_GROUND and float(r.t_fall) > t[-1]:
            t = np.append(t, float(r.t_fall))
            x = np.vstack([x, r.final_state[None, :]])
        return t, x

    def title(self) -> str:
        from hopper.viz.strobe import describe_run

        name = self.options.controller_name
        if self.options.weights is not None:
            name = f"{name} ({Path(self.options.weights).name})"
        return describe_run(
            name,
            self.options.body_angle,
            self.options.hip_angle,
            float(self.result.t_fall),
            bool(self.result.fell),
        )


#: Summary keys that are settings rather than results (kept out of ``config["result"]``).
_SETTINGS = frozenset(
    {
        "controller",
        "weights",
        "body_angle",
        "hip_angle",
        "dt",
        "integrator",
        "adaptive",
        "horizon",
        "preset",
        "plant_changes",
        "world",
        "record_every",
    }
)


def simulate_drop(settings: DropSettings, model: ModelParams, controller: Controller) -> Drop:
    """Build the drop state and simulate it, recording every ~1 ms."""
    x0 = drop_states(settings.body_angle, settings.hip_angle, model)
    reward = RewardParams()
    every = record_every_for(settings.dt)
    result = simulate(
        x0,
        controller,
        model=model,
        world=None if settings.world.nominal else settings.world,
        dt=settings.dt,
        horizon=settings.horizon,
        reward=reward,
        record_every=every,
        **dict(settings.integrator),
    )
    return Drop(settings, model, controller, reward, x0, every, result)


def write_drop(run: Drop, out_dir: Path) -> list[Path]:
    """``trajectory.npz`` (recorded samples and scalar results) and ``config.json`` in ``out_dir``.

    ``trajectory.npz`` holds ``times`` (K,) [s], ``states`` (K, 12) (NaN after the fall),
    ``x0`` (12,), ``final_state`` (12,), and the scalars ``t_fall``, ``fell``, ``cause`` (int,
    index into ``cause_names``), ``reward_shaped``, ``reward_plain``, ``min_body_height``,
    ``dt``, ``horizon``, ``record_every``, ``body_angle``, ``hip_angle``.
    """
    r = run.result
    npz = write_npz(
        out_dir / "trajectory.npz",
        times=run.times,
        states=run.states,
        x0=run.x0,
        final_state=r.final_state,
        t_fall=np.array(r.t_fall),
        fell=np.array(r.fell),
        cause=np.array(r.cause),
        cause_names=np.array(CAUSE_NAMES),
        reward_shaped=np.array(r.reward_shaped),
        reward_plain=np.array(r.reward_plain),
        min_body_height=np.array(r.min_body_height),
        dt=np.array(run.options.dt),
        horizon=np.array(r.horizon),
        record_every=np.array(run.record_every),
        body_angle=np.array(run.options.body_angle),
        hip_angle=np.array(run.options.hip_angle),
    )
    cfg = write_json(out_dir / "config.json", run.config())
    return [npz, cfg]


def draw_drop(run: Drop, o: Pictures) -> list[Path]:
    """The strobe and/or animation ``o`` asks for (:mod:`hopper.viz.strobe`); the paths written."""
    from hopper.viz.strobe import plot_strobe, save_animation, save_figure

    written: list[Path] = []
    if o.strobe is None and o.animate is None:
        return written
    times, states = run.plot_arrays()
    if o.strobe is not None:
        fig = plot_strobe(
            times,
            states,
            run.model,
            interval=o.interval,
            title=run.title(),
            world=run.options.world,
        )
        written.append(save_figure(fig, o.strobe))
    if o.animate is not None:
        written.append(
            save_animation(
                times,
                states,
                run.model,
                o.animate,
                fps=o.fps,
                speed=o.speed,
                title=run.title(),
                world=run.options.world,
            )
        )
    return written
