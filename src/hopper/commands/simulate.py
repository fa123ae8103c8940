"""``hopper simulate``: one drop from a given body and hip angle, its outcome, data and pictures.

The start is the paper's drop (§5.3, ``spec/model.md`` §7): the robot at rest with its COM at
2 m, body angle ``phi`` (``--body-angle``) and hip angle ``phi - theta`` (``--hip-angle``).  The
run is recorded every :data:`RECORD_PERIOD` (1 ms) of simulated time, fine enough for strobes at
0.1 s and animations at 30 frames per second, and 5,001 samples for the default 5 s horizon.

The helpers here (:func:`add_run_options`, :func:`run_from_args`, :func:`write_pictures`) are
shared with ``hopper strobe``, which is the same run focused on its picture.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper.commands.common import (
    CLIError,
    add_controller_options,
    add_model_options,
    check_horizon,
    check_output_dir,
    check_output_file,
    model_from_args,
    param_changes_from_args,
    positive_float,
    resolve_controller,
    warn,
    world_from_args,
)
from hopper.commands.evaluate import add_integrator_options, integrator_options
from hopper.controllers import Controller
from hopper.initial_conditions import BODY_ANGLE_RANGE, HIP_ANGLE_RANGE, drop_states
from hopper.integrate import (
    CAUSE_COM_BELOW_GROUND,
    CAUSE_NAMES,
    RewardParams,
    SimulationResult,
    horizon_steps,
    record_every_for,
    simulate,
)
from hopper.io import file_sha256, provenance, report_path, to_json, write_json, write_npz
from hopper.params import ModelParams
from hopper.world import FLAT, World

#: Picture formats accepted by ``--strobe`` (matplotlib's Agg canvas).
STROBE_FORMATS = (".png", ".pdf", ".svg")


# --------------------------------------------------------------------------- options


def add_run_options(p: argparse.ArgumentParser) -> None:
    """Options of one run and its pictures, shared by ``simulate`` and ``strobe``."""
    add_controller_options(p)
    p.add_argument(
        "--body-angle", type=float, required=True, metavar="PHI",
        help="body angle phi from vertical [rad]; the paper draws it from [-pi, pi]",
    )  # fmt: skip
    p.add_argument(
        "--hip-angle", type=float, required=True, metavar="ALPHA",
        help="hip angle phi - theta [rad]; the paper draws it from [-pi/2 + 0.25, pi/2 - 0.25]",
    )  # fmt: skip
    p.add_argument("--horizon", type=float, default=5.0, help="simulated time T [s] (default: 5)")
    p.add_argument(
        "--dt", type=float, default=1e-4, help="RK4 step [s]; T must be a multiple (default: 1e-4)"
    )
    add_integrator_options(p)
    add_model_options(p)
    p.add_argument(
        "--interval", type=float, default=0.1,
        help="time between robots drawn in the strobe [s] (default: 0.1)",
    )  # fmt: skip
    p.add_argument("--animate", default=None, metavar="FILE.gif", help="also write an animated GIF")
    p.add_argument("--fps", type=int, default=30, help="frames per second of the GIF (default: 30)")
    p.add_argument(
        "--speed", type=float, default=1.0,
        help="simulated seconds per second of GIF playback (default: 1, real time)",
    )  # fmt: skip


@dataclass(frozen=True)
class RunOptions:
    """Checked options of one run."""

    controller_name: str
    weights: str | None
    body_angle: float
    hip_angle: float
    horizon: float
    dt: float
    preset: str
    interval: float
    strobe: Path | None
    animate: Path | None
    fps: int
    speed: float
    #: ``integrator``, ``rtol``, ``atol``, ``max_step`` for :func:`hopper.integrate.simulate`.
    integrator: tuple[tuple[str, Any], ...] = (("integrator", "rk4"),)
    #: Terrain and pushes (``--terrain``, ``--push``; model.md §11).
    world: World = FLAT
    #: The ``--param`` changes of the preset, in the order given.
    plant_changes: tuple[tuple[str, float], ...] = ()


def check_options(args: argparse.Namespace) -> tuple[RunOptions, ModelParams, Controller]:
    """Check every option before anything is simulated or written (errors: :class:`CLIError`)."""
    dt = positive_float("--dt", args.dt)
    horizon = positive_float("--horizon", args.horizon)
    try:
        horizon_steps(horizon, dt)
    except ValueError:
        raise CLIError(
            "--horizon", horizon, f"must be a whole number of --dt {dt:g} s steps"
        ) from None
    # Bounds the recording too: at most MAX_HORIZON / RECORD_PERIOD samples (or MAX_STEPS).
    check_horizon("--horizon", horizon, dt)
    for option, value in (("--body-angle", args.body_angle), ("--hip-angle", args.hip_angle)):
        if not math.isfinite(value):
            raise CLIError(option, value, "must be a finite angle in radians")
    interval = positive_float("--interval", args.interval)
    if args.fps < 1:
        raise CLIError("--fps", args.fps, "must be a positive whole number of frames per second")
    fps = int(args.fps)
    speed = positive_float("--speed", args.speed)
    strobe = Path(args.strobe) if getattr(args, "strobe", None) else None
    strobe_option = getattr(args, "strobe_option", "--strobe")
    if strobe is not None and strobe.suffix.lower() not in STROBE_FORMATS:
        raise CLIError(strobe_option, strobe, f"the file must end in one of {STROBE_FORMATS}")
    if strobe is not None:
        check_output_file(strobe_option, strobe)
    animate = Path(args.animate) if args.animate else None
    if animate is not None and animate.suffix.lower() != ".gif":
        raise CLIError("--animate", animate, "the file must end in .gif")
    if animate is not None:
        check_output_file("--animate", animate)
    if animate is not None:
        from hopper.viz.strobe import MAX_FRAMES

        frames = math.floor(horizon * fps / speed + 1e-9) + 1
        if frames > MAX_FRAMES:
            raise CLIError(
                "--speed", speed, f"--horizon {horizon:g} s at --fps {fps} and --speed {speed:g} "
                f"needs {frames} frames; at most {MAX_FRAMES} (raise --speed or lower --fps)",
            )  # fmt: skip
    model = model_from_args(args)
    world = world_from_args(args)
    controller = resolve_controller(args.controller, args.weights)
    # Starts outside the paper's distribution are allowed (warned once everything else is valid).
    lo, hi = HIP_ANGLE_RANGE
    if not lo <= args.hip_angle <= hi:
        warn(
            f"--hip-angle {args.hip_angle:g} lies outside the paper's range "
            f"[{lo:.4f}, {hi:.4f}] rad (pi/2 - 0.25, paper §5.3); simulating anyway"
        )
    lo, hi = BODY_ANGLE_RANGE
    if not lo <= args.body_angle <= hi:
        warn(
            f"--body-angle {args.body_angle:g} lies outside [-pi, pi] rad (paper §5.3); "
            "simulating anyway"
        )
    from hopper.weights import SHIPPED_WEIGHTS

    if args.controller in SHIPPED_WEIGHTS:
        from hopper.weights import shipped_weights_path

        weights_file: str | None = str(shipped_weights_path(args.controller))
    else:
        weights_file = args.weights if controller.name in ("network", "mlp") else None
    options = RunOptions(
        controller_name=args.controller if args.controller in SHIPPED_WEIGHTS else controller.name,
        weights=weights_file,
        body_angle=float(args.body_angle),
        hip_angle=float(args.hip_angle),
        horizon=horizon,
        dt=dt,
        preset=args.preset,
        interval=interval,
        strobe=strobe,
        animate=animate,
        fps=fps,
        speed=speed,
        integrator=tuple(integrator_options(args).items()),
        world=world,
        plant_changes=tuple(param_changes_from_args(args)),
    )
    return options, model, controller


# --------------------------------------------------------------------------- the run


@dataclass(frozen=True, eq=False)
class Run:
    """One simulated drop with everything needed to report, save and draw it."""

    options: RunOptions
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
        return {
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

    def numerics(self) -> dict[str, Any]:
        """The integrator and its settings."""
        kw = dict(self.options.integrator)
        if kw.get("integrator", "rk4") == "rk4":
            return {"integrator": "rk4", "dt": self.options.dt}
        from hopper.analysis.ros import numerics_config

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
        "horizon",
        "preset",
        "plant_changes",
        "world",
        "record_every",
    }
)


def run_from_args(args: argparse.Namespace) -> Run:
    """Check the options, build the drop state and simulate it, recording every ~1 ms."""
    options, model, controller = check_options(args)
    x0 = drop_states(options.body_angle, options.hip_angle, model)
    reward = RewardParams()
    every = record_every_for(options.dt)
    result = simulate(
        x0,
        controller,
        model=model,
        world=None if options.world.nominal else options.world,
        dt=options.dt,
        horizon=options.horizon,
        reward=reward,
        record_every=every,
        **dict(options.integrator),
    )
    return Run(options, model, controller, reward, x0, every, result)


# --------------------------------------------------------------------------- outputs


def write_data(run: Run, out_dir: Path) -> list[Path]:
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


def write_pictures(run: Run) -> list[Path]:
    """The strobe and/or animation the options asked for."""
    from hopper.viz.strobe import plot_strobe, save_animation, save_figure

    o = run.options
    written: list[Path] = []
    if o.strobe is None and o.animate is None:
        return written
    times, states = run.plot_arrays()
    if o.strobe is not None:
        fig = plot_strobe(
            times, states, run.model, interval=o.interval, title=run.title(), world=o.world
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
                world=o.world,
            )
        )
    return written


def format_summary(run: Run) -> str:
    """A few lines for people: the start, the outcome, the rewards."""
    s = run.summary()
    lines = [
        f"{s['controller']} from phi = {s['body_angle']:g} rad, phi - theta = "
        f"{s['hip_angle']:g} rad (preset {s['preset']}, dt {s['dt']:g} s, "
        f"horizon {s['horizon']:g} s)",
    ]
    o = run.options
    if o.plant_changes or not o.world.nominal:
        changes = ", ".join(f"{k} = {v:g}" for k, v in dict(o.plant_changes).items())
        pushes = ", ".join(f"{q.dv:+g} m/s at {q.time:g} s" for q in o.world.pushes)
        parts = [
            f"plant changed: {changes}" if changes else "",
            f"terrain {o.world.terrain_spec()}",
        ]
        parts.append(f"pushes {pushes}" if pushes else "")
        lines.append("  " + "; ".join(x for x in parts if x))
    if s["fell"]:
        lines.append(f"  fell at t_fall = {s['t_fall']:.4f} s (cause: {s['cause']})")
    else:
        lines.append(f"  did not fall: t_fall = horizon = {s['t_fall']:g} s")
    clear = "yes" if s["body_clear"] else "no"
    lines.append(f"  body clear: {clear} (lowest hip/body-COM height {s['min_body_height']:.3f} m)")
    lines.append(f"  reward: shaped {s['reward_shaped']:.4f} s, plain {s['reward_plain']:.4f} s")
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    out_dir = check_output_dir("--out", args.out, command="simulate") if args.out else None
    run = run_from_args(args)
    written: list[Path] = []
    if out_dir is not None:
        written += write_data(run, out_dir)
    written += write_pictures(run)
    if args.json:
        obj = run.summary()
        obj["outputs"] = [str(p) for p in written]
        print(to_json(obj, indent=None))
    else:
        print(format_summary(run))
        for path in written:
            print(f"wrote {path}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate one drop and report when (and why) it fell",
        description="Simulate one drop of the hopper from a body and hip angle (paper §5.3) "
        "under a controller; report t_fall, the cause and the rewards, and optionally save "
        "the trajectory, a strobe picture and an animation.",
    )
    add_run_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--out", default=None, metavar="DIR",
        help="write DIR/trajectory.npz and DIR/config.json",
    )  # fmt: skip
    p.add_argument(
        "--strobe", default=None, metavar="FILE.png",
        help="write a strobe picture (the paper's Figure 2)",
    )  # fmt: skip
    p.set_defaults(func=_run)
