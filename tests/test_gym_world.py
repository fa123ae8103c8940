"""The environment over terrain, with pushes and with a new plant per episode (domain
randomisation): the same kernel, the same bits as a direct simulation, reproducible draws."""

from __future__ import annotations

import numpy as np
import pytest

from hopper.controllers import ZeroController
from hopper.gym import HopperEnvConfig, RaibertHopperEnv
from hopper.gym.env import HopperBatch
from hopper.gym.randomize import SUITE_PARAMS, Randomization
from hopper.gym.vector import RaibertHopperVectorEnv
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.state import com_position
from hopper.world import Push, StepTerrain, World, ground_heights, pack

TERRAIN = StepTerrain(height=0.08, width=0.5, seed=3)


@pytest.mark.parametrize(
    "world",
    [
        World(terrain=TERRAIN),
        World(pushes=(Push(0.05, 0.8),)),
        World(terrain=TERRAIN, pushes=(Push(0.02, -0.5), Push(0.06, 1.0))),
    ],
)
def test_batch_steps_give_the_bits_of_one_simulation(world: World) -> None:
    """Ten control steps of zero action in the environment = one 0.1 s run of the kernel with
    the same world (the pushes fall on control steps, which are RK4 step boundaries)."""
    model = ModelParams()
    cfg = HopperEnvConfig(control_dt=0.01, sim_dt=5e-4, horizon=1.0, world=world, integrator="rk4")
    x0 = drop_states(np.array([0.2, -0.4]), np.array([0.1, 0.3]), model)
    x0[:, 0] += 0.75  # over a raised cell
    x0[:, 11] += 0.75
    batch = HopperBatch(cfg, 2)
    batch.set_starts(None, x0)
    zero = cfg.action_from_controls(np.zeros((2, 2)))
    for _ in range(10):
        batch.step(zero)
    direct = simulate(x0, ZeroController(), model=model, world=world, dt=5e-4, horizon=0.1)
    np.testing.assert_array_equal(batch.states, direct.final_state)


def test_pushes_must_fall_on_control_steps() -> None:
    with pytest.raises(ValueError, match=r"push at 0\.015 s"):
        HopperEnvConfig(control_dt=0.01, sim_dt=5e-4, world=World(pushes=(Push(0.015, 1.0),)))


def test_randomised_episodes_are_reproducible_and_their_own() -> None:
    rnd = Randomization(plant_fraction=0.2, terrain_probability=0.5, push_probability=0.5)
    cfg = HopperEnvConfig(control_dt=0.01, sim_dt=5e-4, horizon=2.0, randomize=rnd)
    a = RaibertHopperVectorEnv(6, config=cfg)
    b = RaibertHopperVectorEnv(6, config=cfg)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    np.testing.assert_array_equal(oa, ob)
    rows_a = np.stack([a.batch.plant(i) for i in range(6)])
    rows_b = np.stack([b.batch.plant(i) for i in range(6)])
    np.testing.assert_array_equal(rows_a, rows_b)
    base = ModelParams()
    names = list(SUITE_PARAMS)
    for i in range(6):
        row = a.batch.plant(i)
        # Each scaled parameter is within +-20% of the nominal one, and rows differ.
        nominal = base.to_array()
        ratio = (
            row[: nominal.size][[0, 1, 2, 3, 7, 11, 10, 9]] / nominal[[0, 1, 2, 3, 7, 11, 10, 9]]
        )
        assert np.all(np.abs(ratio - 1.0) <= 0.2 + 1e-12), (names, ratio)
        assert not np.allclose(ratio, 1.0)
        # The drop is computed for the row's own plant: the COM at rest at (0, 2).
        m = base.replace(M=row[0], m=row[1], J=row[2], J1=row[3])
        assert com_position(a.batch.states[i], m.to_array()) == pytest.approx((0.0, 2.0), abs=1e-12)
    assert not np.array_equal(rows_a[0], rows_a[1])
    # Some episodes got terrain and some a push, with one draw per episode.
    terrain_rows = [i for i in range(6) if a.batch.plant(i)[17] != 0.0]
    assert 0 < len(terrain_rows) < 6
    for i in terrain_rows:
        h = ground_heights(np.linspace(-3, 3, 200), a.batch.plant(i))
        assert 0 < np.abs(h).max() <= 0.08
    pushed = a.batch._push_step[:, 0] >= 0
    assert 0 < pushed.sum() < 6
    assert np.all((a.batch._push_step[pushed, 0] >= 100) & (a.batch._push_step[pushed, 0] <= 400))


def test_a_randomised_row_steps_its_own_plant() -> None:
    """The row's packed plant is what the kernel integrates: stepping it in the environment
    equals a direct simulation with that plant and terrain."""
    rnd = Randomization(plant_fraction=0.2, terrain_probability=1.0)
    cfg = HopperEnvConfig(
        control_dt=0.01, sim_dt=5e-4, horizon=2.0, randomize=rnd, integrator="rk4"
    )
    env = RaibertHopperEnv(config=cfg)
    env.reset(seed=4)
    row = env._batch.plant(0)
    x0 = env.state
    for _ in range(30):
        env.step(np.zeros(2, dtype=np.float32))
    direct = simulate(x0, ZeroController(), packed=row, dt=5e-4, horizon=0.3)
    np.testing.assert_array_equal(env.state, direct.final_state)
    # The nominal plant would have moved differently.
    other = simulate(x0, ZeroController(), packed=pack(ModelParams()), dt=5e-4, horizon=0.3)
    assert not np.array_equal(other.final_state, direct.final_state)


def test_bad_randomisation_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="plant_fraction"):
        Randomization(plant_fraction=1.5)
    with pytest.raises(ValueError, match="plant_names"):
        Randomization(plant_names=("Q",))
    with pytest.raises(ValueError, match="push_window"):
        Randomization(push_window=(3.0, 1.0))
