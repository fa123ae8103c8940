"""Terrain, pushes and plant changes (model.md §11), checked against a literal transcription,
scipy's solve_ivp, invariants (momentum, a vertical shift of the ground) and bit identity with
the nominal world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import reference_model as ref
from hopper.controllers import RaibertController, ZeroController
from hopper.controllers.raibert import FLIGHT, autonomous_phase
from hopper.dynamics import vector_field
from hopper.initial_conditions import drop_states, sample_starts
from hopper.integrate import CAUSE_COM_BELOW_GROUND, simulate
from hopper.params import P_TERRAIN_OFFSET, ModelParams
from hopper.state import com_position, com_velocity
from hopper.world import (
    FLAT,
    N_CELLS,
    Push,
    StepTerrain,
    World,
    changed_plant,
    ground_heights,
    pack,
    parse_param,
    parse_push,
    parse_terrain,
)

TERRAIN = StepTerrain(height=0.08, width=0.5, seed=3)


def _fields(res):  # type: ignore[no-untyped-def]
    return (res.t_fall, res.fell, res.cause, res.reward_shaped, res.min_body_height,
            res.final_state, res.t_clear, res.t_upright)  # fmt: skip


def _assert_same_bits(a, b) -> None:  # type: ignore[no-untyped-def]
    for u, v in zip(_fields(a), _fields(b), strict=True):
        np.testing.assert_array_equal(u, v)


def test_ground_height_matches_the_transcription() -> None:
    """h(x) of the kernel equals model.md §11 read literally, on cells, ramps and beyond."""
    h_ref = ref.step_terrain(TERRAIN.height, TERRAIN.width, TERRAIN.seed, TERRAIN.edge)
    packed = pack(ModelParams(), World(terrain=TERRAIN))
    rng = np.random.default_rng(0)
    boundaries = np.arange(-40, 41) * TERRAIN.width
    x = np.concatenate(
        [
            rng.uniform(-20.0, 20.0, 2000),
            boundaries + rng.uniform(-0.011, 0.011, boundaries.size),  # on and next to ramps
            [-5000.2, -4999.9, 4999.9, 5000.3, 1e6, -1e6],  # the ends of the cell range
        ]
    )
    got = ground_heights(x, packed)
    want = np.array([h_ref(float(v)) for v in x])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)  # ramps: slope 2H/E = 8
    assert np.abs(got).max() <= TERRAIN.height
    assert np.all(ground_heights(np.linspace(-0.49, 0.49, 50), packed) == 0.0)  # h_-1 = h_0 = 0


def test_ground_is_continuous_across_every_boundary() -> None:
    packed = pack(ModelParams(), World(terrain=TERRAIN))
    b = np.arange(-30, 31) * TERRAIN.width
    eps = 1e-9
    jump = np.abs(ground_heights(b + eps, packed) - ground_heights(b - eps, packed))
    # The ramp's slope is at most 2 H / E = 8, so over 2 eps the height moves < 2e-8.
    assert jump.max() < 2e-8
    # And it ramps over exactly E: the cell heights hold beyond E/2 from the boundary.
    cells = TERRAIN.cell_heights()
    k = np.arange(-30, 30)
    mid = ground_heights((k + 0.5) * TERRAIN.width, packed)
    np.testing.assert_array_equal(mid, cells[k + 10000])


def test_cell_heights_follow_the_stated_generator() -> None:
    u = np.random.default_rng(7).random(N_CELLS)
    h = StepTerrain(height=0.05, width=0.5, seed=7).cell_heights()
    expect = 0.05 * (2 * u - 1)
    expect[9999] = expect[10000] = 0.0
    np.testing.assert_array_equal(h, expect)


def test_vector_field_over_terrain_matches_the_transcription() -> None:
    """Foot above, on and inside the ground of a raised cell and of a ramp."""
    model = ModelParams()
    world = World(terrain=TERRAIN)
    h_ref = ref.step_terrain(TERRAIN.height, TERRAIN.width, TERRAIN.seed, TERRAIN.edge)
    packed = pack(model, world)
    rng = np.random.default_rng(1)
    X = []
    for x_ft in (0.75, 1.0, 1.004, -0.26, 2.75):
        h = h_ref(x_ft)
        for depth in (0.01, -0.002, -0.01):
            x = drop_states(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), model)
            x[0], x[1] = x_ft, h + depth
            x[5:10] = rng.normal(0.0, 0.5, 5)
            x[11] = x_ft + 0.01
            X.append(x)
    Xa = np.array(X)
    U = rng.uniform(-5.0, 5.0, (Xa.shape[0], 2))
    V = vector_field(Xa, U, packed)
    for x, u, v in zip(Xa, U, V, strict=True):
        want = ref.derivative(x, u[0], u[1], model, ground=h_ref)
        scale = max(1.0, float(np.max(np.abs(want))))
        assert np.max(np.abs(v - want)) <= 1e-10 * scale


def test_nominal_world_keeps_the_bits() -> None:
    model = ModelParams()
    np.testing.assert_array_equal(pack(model, FLAT), model.to_array())
    _, _, X0 = sample_starts(12, np.random.default_rng(2), model)
    c = RaibertController()
    a = simulate(X0, c, model=model, dt=5e-4, horizon=2.0)
    b = simulate(X0, c, model=model, world=World(), dt=5e-4, horizon=2.0)
    _assert_same_bits(a, b)


@pytest.mark.parametrize("integrator", ["rk4", "adaptive"])
def test_level_steps_of_zero_height_keep_the_bits(integrator: str) -> None:
    """The terrain path with h = 0 everywhere gives the flat ground's numbers exactly."""
    model = ModelParams()
    _, _, X0 = sample_starts(8, np.random.default_rng(3), model)
    c = RaibertController()
    zero = World(terrain=StepTerrain(height=0.0, width=0.5, seed=1))
    a = simulate(X0, c, model=model, dt=5e-4, horizon=1.5, integrator=integrator)
    b = simulate(X0, c, model=model, world=zero, dt=5e-4, horizon=1.5, integrator=integrator)
    _assert_same_bits(a, b)


def test_raised_level_ground_is_a_vertical_shift() -> None:
    """Ground at height c everywhere and every start raised by c: the same motion, shifted."""
    model = ModelParams()
    c_h = 0.05
    packed = pack(model, World(terrain=StepTerrain(height=0.0, width=0.5, seed=1)))
    off = int(packed[P_TERRAIN_OFFSET])
    packed[off : off + N_CELLS] = c_h
    X0 = drop_states(np.array([0.0, 0.2, -0.3]), np.array([0.0, -0.1, 0.25]), model)
    lifted = X0.copy()
    lifted[:, 1] += c_h
    ctrl = RaibertController()
    a = simulate(X0, ctrl, model=model, dt=2e-4, horizon=1.2, record_every=50)
    b = simulate(lifted, ctrl, packed=packed, dt=2e-4, horizon=1.2, record_every=50)
    assert a.trajectory is not None and b.trajectory is not None
    shifted = b.trajectory.copy()
    shifted[..., 1] -= c_h
    np.testing.assert_allclose(shifted, a.trajectory, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(a.fell, b.fell)
    np.testing.assert_allclose(b.min_body_height, a.min_body_height, atol=1e-8)


def test_com_fall_is_measured_above_the_local_ground() -> None:
    """A COM 3 cm above y = 0 but under a 5 cm ground has fallen at t = 0."""
    model = ModelParams()
    packed = pack(model, World(terrain=StepTerrain(height=0.0, width=0.5, seed=1)))
    off = int(packed[P_TERRAIN_OFFSET])
    packed[off : off + N_CELLS] = 0.05
    x0 = drop_states(0.0, 0.0, model, com_height=0.03)
    res = simulate(x0, ZeroController(), packed=packed, dt=1e-3, horizon=0.1)
    assert res.fell and res.t_fall == 0.0 and res.cause == CAUSE_COM_BELOW_GROUND
    flat = simulate(x0, ZeroController(), model=model, dt=1e-3, horizon=0.1)
    assert not (flat.fell and flat.t_fall == 0.0)


def test_raibert_flight_test_reads_the_local_ground() -> None:
    model = ModelParams()
    packed = pack(model, World(terrain=TERRAIN))
    x = drop_states(0.0, 0.0, model)
    h = float(ground_heights(0.75, packed))
    assert h > 0.01  # cell 1 of seed 3 is raised
    x[0] = 0.75
    x[1] = 0.5 * h  # above y = 0, below the ground under the foot
    assert autonomous_phase(x, model.to_array()) == FLIGHT
    assert autonomous_phase(x, packed) != FLIGHT


def _reference_rhs(model: ModelParams, ground):  # type: ignore[no-untyped-def]
    def f(_t: float, x: np.ndarray) -> np.ndarray:
        return ref.derivative(x, 0.0, 0.0, model, ground=ground)

    return f


@pytest.mark.parametrize("x_shift", [0.75, 1.0])
def test_rk4_landing_on_a_step_agrees_with_solve_ivp(x_shift: float) -> None:
    """A passive drop landing on a raised cell (0.75 m) and on a ramp (1.0 m): the kernel's
    RK4 against DOP853 at tight tolerance on the literal transcription.  Near the touchdown the
    fixed step is first order (the ground force switches on), hence the C dt bound used for the
    flat-ground case in test_physics."""
    model = ModelParams()
    world = World(terrain=TERRAIN)
    h_ref = ref.step_terrain(TERRAIN.height, TERRAIN.width, TERRAIN.seed, TERRAIN.edge)
    x0 = drop_states(0.1, -0.1, model, com_height=1.3)
    x0[0] += x_shift
    x0[11] += x_shift
    horizon, dt = 0.6, 1e-4
    sol = solve_ivp(
        _reference_rhs(model, h_ref), (0.0, horizon), x0, method="DOP853", rtol=1e-11,
        atol=1e-12, max_step=1e-3, dense_output=True,
    )  # fmt: skip
    assert sol.success
    res = simulate(x0, ZeroController(), model=model, world=world, dt=dt, horizon=horizon,
                   record_every=50)  # fmt: skip
    assert res.trajectory is not None and res.times is not None
    exact = sol.sol(res.times).T
    gap = exact[:, 1] - np.array([h_ref(v) for v in exact[:, 0]])
    assert gap.min() < -0.005  # it did land
    touch = int(np.argmax(gap < 0.0))
    assert h_ref(float(exact[touch, 0])) != 0.0  # on the raised cell, or on the ramp
    assert np.max(np.abs(res.trajectory[:, :5] - exact[:, :5])) < 5.0 * dt


@pytest.mark.parametrize("integrator", ["rk4", "adaptive"])
def test_a_push_adds_dv_to_the_com_in_flight(integrator: str) -> None:
    """In flight no horizontal force acts: the COM's horizontal velocity is 0 before the push
    and exactly dv after it, and its position grows as dv (t - T)."""
    model = ModelParams()
    p = model.to_array()
    x0 = drop_states(0.3, -0.2, model)  # touchdown after about 0.5 s
    T, dv, horizon = 0.1, 0.7, 0.3
    world = World(pushes=(Push(time=T, dv=dv),))
    res = simulate(x0, ZeroController(), model=model, world=world, dt=1e-4, horizon=horizon,
                   record_every=100, integrator=integrator)  # fmt: skip
    assert res.trajectory is not None and res.times is not None
    vx = np.array([com_velocity(x, p)[0] for x in res.trajectory])
    xc = np.array([com_position(x, p)[0] for x in res.trajectory])
    before = res.times <= T + 1e-12  # the sample at T is taken just before the push
    np.testing.assert_allclose(vx[before], 0.0, atol=1e-9)
    np.testing.assert_allclose(vx[~before], dv, atol=1e-9)
    np.testing.assert_allclose(xc[~before], dv * (res.times[~before] - T), atol=1e-9)


def test_a_push_between_steps_acts_at_the_next_step_boundary() -> None:
    model = ModelParams()
    p = model.to_array()
    x0 = drop_states(0.0, 0.0, model)
    late = simulate(x0, ZeroController(), model=model, world=World(pushes=(Push(0.10005, 1.0),)),
                    dt=1e-4, horizon=0.2)  # fmt: skip
    exact = simulate(x0, ZeroController(), model=model, world=World(pushes=(Push(0.1001, 1.0),)),
                     dt=1e-4, horizon=0.2)  # fmt: skip
    np.testing.assert_array_equal(late.final_state, exact.final_state)
    assert com_position(late.final_state, p)[0] == pytest.approx(0.0999, abs=1e-9)


def test_pushes_outside_the_run_change_nothing() -> None:
    model = ModelParams()
    _, _, X0 = sample_starts(5, np.random.default_rng(4), model)
    c = RaibertController()
    a = simulate(X0, c, model=model, dt=5e-4, horizon=1.0)
    b = simulate(X0, c, model=model, world=World(pushes=(Push(3.0, 1.0),)), dt=5e-4, horizon=1.0)
    _assert_same_bits(a, b)


def test_each_trajectory_may_have_its_own_plant() -> None:
    """A batch over three plants gives the bits of three separate batches, on any threads."""
    base = ModelParams()
    plants = [base, base.replace(M=12.0), base.replace(K_G=8e3, B_G=240.0)]
    phi, alpha, _ = sample_starts(6, np.random.default_rng(5), base)
    index = np.array([0, 1, 2, 0, 1, 2])
    X0 = np.stack([drop_states(phi[i], alpha[i], plants[index[i]]) for i in range(6)])
    c = RaibertController()
    for threads in (1, 2):
        both = simulate(X0, c, model=plants, plant_index=index, dt=5e-4, horizon=1.5,
                        threads=threads)  # fmt: skip
        for k, plant in enumerate(plants):
            rows = np.flatnonzero(index == k)
            alone = simulate(X0[rows], c, model=plant, dt=5e-4, horizon=1.5)
            np.testing.assert_array_equal(both.t_fall[rows], alone.t_fall)
            np.testing.assert_array_equal(both.final_state[rows], alone.final_state)
            np.testing.assert_array_equal(both.reward_shaped[rows], alone.reward_shaped)
    # And the plants do differ.
    assert not np.array_equal(both.final_state[0], both.final_state[1])


def test_a_changed_plant_drops_from_rest_at_the_stated_point() -> None:
    model = changed_plant(ModelParams(), [("M", 12.0), ("r2", 0.45)])
    x = drop_states(0.7, -0.4, model)
    assert com_position(x, model.to_array()) == pytest.approx((0.0, 2.0), abs=1e-12)
    assert np.all(x[5:10] == 0.0)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("bumps:height=1", "allowed 'flat'"),
        ("steps:height=0.05,width=0.5", "missing seed"),
        ("steps:height=0.05,width=0.5,seed=x", "not an integer"),
        ("steps:height=nan,width=0.5,seed=1", "finite"),
        ("steps:height=-0.1,width=0.5,seed=1", ">= 0"),
        ("steps:height=0.1,width=0.01,seed=1", "at most the width"),
        ("steps:height=0.1,width=0.5,seed=1,color=3", "is not one of"),
    ],
)
def test_bad_terrain_is_refused_by_name(text: str, needle: str) -> None:
    with pytest.raises(ValueError, match="--terrain") as exc:
        parse_terrain(text)
    assert needle in str(exc.value)


def test_parsers() -> None:
    assert parse_terrain("flat") is None
    t = parse_terrain("steps:height=0.05,width=0.5,seed=2")
    assert t == StepTerrain(0.05, 0.5, 2) and parse_terrain(t.spec()) == t
    assert parse_push("1.5:-0.5") == Push(1.5, -0.5)
    assert parse_param("K_G=8000") == ("K_G", 8000.0)
    for bad in ("1.5", "x:1", "1:inf", "-1:0.5"):
        with pytest.raises(ValueError, match="--push"):
            parse_push(bad)
    for bad in ("Q=1", "M", "M=nan", "ground_law=1"):
        with pytest.raises(ValueError, match="--param"):
            parse_param(bad)
    for bad in (("M", 0.0), ("K_G", -1.0), ("g", -9.8)):
        with pytest.raises(ValueError, match="--param"):
            changed_plant(ModelParams(), [bad])
    w = World(pushes=(Push(2.0, 1.0), Push(1.0, -1.0)))
    assert [q.time for q in w.pushes] == [1.0, 2.0]
    assert World().nominal and not w.nominal
    assert math.isclose(w.to_dict()["pushes"][0]["dv"], -1.0)
