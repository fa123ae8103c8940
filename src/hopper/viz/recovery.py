"""Pictures of one hard recovery (Figure 2): a strobe and an animation from recorded arrays.

:func:`recorded_arrays` turns a recorded :func:`hopper.integrate.simulate` run into the
``(times, states)`` that :func:`save_recovery` draws; ``hopper reproduce`` stores them between
the two (``strobe/<label>.npz``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from hopper.params import ModelParams

__all__ = ["recorded_arrays", "save_recovery"]


def recorded_arrays(res: Any) -> tuple[np.ndarray, np.ndarray]:
    """The finite samples of one recorded run, then the state just past the fall (if any).

    Returns ``times`` (n,) [s] and ``states`` (n, N_STATE) of the first start of ``res``.
    """
    from hopper.integrate import CAUSE_COM_BELOW_GROUND

    assert res.trajectory is not None and res.times is not None
    x = res.trajectory[0]
    t = res.times
    finite = np.all(np.isfinite(x), axis=1)
    t, x = t[finite], x[finite]
    if bool(res.fell[0]) and int(res.cause[0]) == CAUSE_COM_BELOW_GROUND:
        if float(res.t_fall[0]) > t[-1]:
            t = np.append(t, float(res.t_fall[0]))
            x = np.vstack([x, res.final_state[0][None, :]])
    return t, x


def save_recovery(
    z: dict[str, np.ndarray],
    label: str,
    model: ModelParams,
    png: str | os.PathLike[str],
    *,
    strobe_duration: float,
    strobe_interval: float,
    gif: str | os.PathLike[str] | None = None,
    animation_duration: float = 0.0,
    fps: int = 20,
) -> Path:
    """The strobe of the first ``strobe_duration`` s (PNG) and, with ``gif``, an animation.

    ``z`` holds ``times`` [s], ``states``, ``t_fall`` [s], ``fell``, ``body_angle`` and
    ``hip_angle`` [rad] (the arrays of ``strobe/<label>.npz``); ``strobe_interval`` [s] is the
    time between robots; the animation runs in real time for ``animation_duration`` s.
    """
    from hopper.viz.strobe import plot_strobe, save_animation, save_figure

    t, x = z["times"], z["states"]
    keep = t <= strobe_duration + 1e-9
    outcome = (
        f"falls at {float(z['t_fall']):.2f} s"
        if bool(z["fell"])
        else f"no fall in the {float(t[-1]):g} s simulated"
    )
    title = (
        f"{label}: φ = {float(z['body_angle']):.3f} rad, φ − θ = "
        f"{float(z['hip_angle']):.3f} rad, first {strobe_duration:g} s ({outcome})"
    )
    fig = plot_strobe(t[keep], x[keep], model, interval=strobe_interval, title=title)
    path = save_figure(fig, png)
    if gif is not None:
        keep_a = t <= animation_duration + 1e-9
        save_animation(
            t[keep_a], x[keep_a], model, gif, fps=fps, speed=1.0, title=title.split(", first")[0],
        )  # fmt: skip
    return path
