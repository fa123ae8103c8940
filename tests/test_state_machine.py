"""Raibert's state machine (``raibert-sm``) from asymmetric drops, against the autonomous phases.

The modes are replayed from the trajectory the kernel recorded at every step, with the event rules
written again here from model.md §5 and Raibert (1984): FLIGHT until touchdown (y_ft <= 0),
COMPRESSION until the bottom (r_dot >= 0), THRUST until full extension (r >= r_s0), then OTHER;
any stance mode returns to FLIGHT at lift-off (y_ft > 0).  The kernel's final mode must equal
the replay's at every horizon, and the replay must differ from the autonomous phase (paper §5.1)
where the two definitions differ: the autonomous form reads COMPRESSION again whenever r_dot < 0
in stance, the state machine does not go back.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import reference_model as ref
from hopper.controllers import RaibertController
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.params import ModelParams

FLIGHT, COMPRESSION, THRUST, OTHER = 0, 1, 2, 3
DT = 5e-4
P = ModelParams()


def _replay(traj: np.ndarray) -> list[int]:
    """Modes after each recorded step (index 0: the start), from model.md §5's events."""
    mode = ref.raibert_phase(traj[0], P)
    modes = [mode]
    for x in traj[1:]:
        if not np.all(np.isfinite(x)):
            break
        if x[ref.Y_FT] > 0:
            mode = FLIGHT
        elif mode == FLIGHT:
            mode = COMPRESSION
        elif mode == COMPRESSION and x[ref.R_DOT] >= 0:
            mode = THRUST
        elif mode == THRUST and x[ref.R] >= P.r_s0:
            mode = OTHER
        modes.append(mode)
    return modes


@pytest.mark.parametrize(("phi", "alpha"), [(0.3, -0.6), (-0.25, 0.4), (0.15, 0.9)])
def test_state_machine_modes_follow_the_events(phi: float, alpha: float) -> None:
    sm = RaibertController(state_machine=True)
    x0 = drop_states(phi, alpha)
    full = simulate(x0, sm, dt=DT, horizon=3.0, record_every=1)
    assert full.trajectory is not None
    modes = _replay(full.trajectory)
    # The stance modes are visited, and only the transitions of the machine occur.
    assert {FLIGHT, COMPRESSION, THRUST} <= set(modes)
    allowed = {(FLIGHT, COMPRESSION), (COMPRESSION, THRUST), (THRUST, OTHER)}
    allowed |= {(m, FLIGHT) for m in (COMPRESSION, THRUST, OTHER)}
    steps = {(a, b) for a, b in itertools.pairwise(modes) if a != b}
    assert steps <= allowed and (FLIGHT, COMPRESSION) in steps and (COMPRESSION, THRUST) in steps
    # The kernel's mode at the end of shorter runs is the replay's at that step.
    n_steps = len(modes) - 1
    for k in np.linspace(1, n_steps, 25).astype(int):
        r = simulate(x0, sm, dt=DT, horizon=k * DT)
        assert int(r.final_mode) == modes[k], k
    # Where the two forms differ, the autonomous phase is what the state reads, the machine is not.
    auto = [ref.raibert_phase(x, P) for x in full.trajectory[: len(modes)]]
    differ = [i for i, (a, m) in enumerate(zip(auto, modes, strict=True)) if a != m]
    assert differ, "the state machine never differed from the autonomous phases"
    assert all(modes[i] != FLIGHT for i in differ)  # flight is read the same way by both
