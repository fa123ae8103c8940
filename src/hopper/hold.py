"""Sample-and-hold stepping: hold each row's controls for one period and integrate the plant.

One control period of ``k`` independent hoppers is one call of :func:`hopper.integrate.simulate`
with :class:`hopper.controllers.HeldControls` (the controls are constant over the period, a
zero-order hold, exact in the RK4 kernel), each row weighing its own control pair.  The
Gymnasium batch (:class:`hopper.gym.env.HopperBatch`, one call per control step) and the
ceiling study's open-loop schedules (:func:`hopper.analysis.ceiling_rollout.rollout`, one call
per hold segment) both step through :func:`hold_step`, so the two share the physics, the fall
test and the shaped reward (paper §3) with every other part of the project.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hopper.controllers import HeldControls
from hopper.integrate import SimulationResult, simulate

__all__ = ["hold_step"]


def hold_step(
    states: np.ndarray,
    controls: np.ndarray,
    *,
    period: float,
    dt: float,
    threads: int = 1,
    **options: Any,
) -> SimulationResult:
    """Hold ``controls`` for ``period`` from ``states``; one simulation of every row.

    Parameters
    ----------
    states : (k, 12) states at the start of the period.
    controls : (k, 2) controls [N m, m/s] of each row, held over the period.
    period : length of the hold [s]; a whole number of ``dt``.
    dt : RK4 step [s].
    threads : threads of the simulator (bit-identical for any value).
    **options : the other keywords of :func:`hopper.integrate.simulate` (``model`` or
        ``packed``/``plant_index``, ``world``, ``reward``, ``record_every``,
        ``upright_horizons``, ``success``, ``stop_on``).

    Returns
    -------
    The :class:`hopper.integrate.SimulationResult` of the period; its times count from the
    period's start.
    """
    k = np.shape(states)[0]
    return simulate(
        states,
        HeldControls(controls),
        dt=dt,
        horizon=period,
        weight_index=np.arange(k, dtype=np.int64),
        threads=threads,
        **options,
    )
