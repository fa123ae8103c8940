"""Properties of the batched simulation kernel (``hopper.integrate.simulate``).

Bit-for-bit reproducibility (batch = loop of singles, any thread count), isolation of diverging
trajectories, the fall test and rewards of spec/model.md §8 recomputed from recorded
trajectories, actuator limits (§1), argument checks, and the pure-Python (no-JIT) kernel.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import reference_model as ref
from hopper.controllers import (
    Controller,
    NetworkController,
    NetworkSpec,
    RaibertController,
    ZeroController,
    make_controller,
)
from hopper.initial_conditions import drop_states, sample_starts
from hopper.integrate import (
    CAUSE_COM_BELOW_GROUND,
    CAUSE_NONE,
    CAUSE_NONFINITE,
    SimulationResult,
    simulate,
)
from hopper.params import ModelParams
from hopper.state import com_position

RESULT_ARRAYS = (
    "t_fall",
    "fell",
    "cause",
    "reward_plain",
    "reward_shaped",
    "min_body_height",
    "final_state",
    "final_mode",
)


def assert_same_bits(a: SimulationResult, b: SimulationResult, rows: np.ndarray | None = None):  # type: ignore[no-untyped-def]
    """Every per-trajectory array of ``a`` (optionally its ``rows``) equals ``b`` bit for bit."""
    for name in RESULT_ARRAYS + ("trajectory",):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
            continue
        if rows is not None:
            x = x[rows]
        # array_equal with equal_nan: NaN padding after a fall counts as equal.
        assert x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=np.issubdtype(x.dtype, np.floating)), name


def starts(n: int, seed: int) -> np.ndarray:
    """Drops of the paper's distribution plus low drops that land almost at once."""
    rng = np.random.default_rng(seed)
    _, _, X = sample_starts(n, rng)
    low = drop_states(rng.uniform(-0.4, 0.4, 3), rng.uniform(-0.4, 0.4, 3), com_height=1.35)
    return np.vstack([X, low])


def population(seed: int, size: int, scale: float = 0.5) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, scale, (size, NetworkSpec().n_params))


# ----------------------------------------------------------------- reproducibility


@pytest.mark.parametrize("name", ["none", "raibert", "raibert-sm"])
def test_batch_equals_loop_of_singles(name: str) -> None:
    X = starts(9, 1)
    c = make_controller(name)
    batch = simulate(X, c, horizon=1.0, record_every=100)
    for i in range(X.shape[0]):
        single = simulate(X[i], c, horizon=1.0, record_every=100)
        for field in RESULT_ARRAYS:
            assert np.array_equal(getattr(batch, field)[i], getattr(single, field)), (i, field)
        assert batch.trajectory is not None and single.trajectory is not None
        assert np.array_equal(batch.trajectory[i], single.trajectory, equal_nan=True)
    assert batch.fell.any() and not batch.fell.all()  # both outcomes are exercised


def test_population_batch_equals_single_networks() -> None:
    """Row b uses population row weight_index[b]; the same as a one-network run."""
    X = starts(9, 2)
    W = population(3, 4)
    widx = np.random.default_rng(4).integers(0, 4, X.shape[0])
    batch = simulate(X, NetworkController(W), horizon=0.5, weight_index=widx)
    for i in range(X.shape[0]):
        single = simulate(X[i], NetworkController(W[widx[i]]), horizon=0.5)
        for field in RESULT_ARRAYS:
            assert np.array_equal(getattr(batch, field)[i], getattr(single, field)), (i, field)
    # Distinct rows really give distinct results (the index is not ignored).
    other = simulate(X, NetworkController(W), horizon=0.5, weight_index=(widx + 1) % 4)
    assert not np.array_equal(other.final_state, batch.final_state)


@pytest.mark.parametrize("name", ["raibert", "raibert-sm", "network"])
def test_threads_are_bit_identical(name: str) -> None:
    X = starts(13, 5)
    widx = None
    c: Controller
    if name == "network":
        c = NetworkController(population(6, 3))
        widx = np.arange(X.shape[0]) % 3
    else:
        c = make_controller(name)
    serial = simulate(X, c, horizon=0.6, weight_index=widx, threads=1, record_every=200)
    for threads in (2, 0):
        threaded = simulate(X, c, horizon=0.6, weight_index=widx, threads=threads, record_every=200)
        assert_same_bits(threaded, serial)


# ------------------------------------------------------------ non-finite isolation (§8)


def _poisoned() -> tuple[np.ndarray, np.ndarray]:
    """Initial states that cannot be integrated: a NaN rate, and a rate that overflows."""
    x_nan = drop_states(0.1, 0.2)
    x_nan[7] = np.nan
    x_inf = drop_states(0.1, 0.2)
    x_inf[9] = 1e200  # r_dot^2 overflows in the first stage
    return x_nan, x_inf


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("name", ["raibert", "network"])
def test_nonfinite_rows_fall_and_do_not_disturb_neighbours(name: str, threads: int) -> None:
    X = starts(6, 7)
    x_nan, x_inf = _poisoned()
    poisoned = np.vstack([X[:3], x_nan, X[3:6], x_inf, X[6:]])
    bad = np.array([3, 7])
    good = np.setdiff1d(np.arange(poisoned.shape[0]), bad)
    c: Controller = (
        NetworkController(population(8, 1)) if name == "network" else RaibertController()
    )
    dt = 1e-4
    res = simulate(poisoned, c, horizon=0.5, dt=dt, threads=threads, record_every=250)
    clean = simulate(X, c, horizon=0.5, dt=dt, threads=threads, record_every=250)
    assert np.all(res.cause[bad] == CAUSE_NONFINITE)
    assert np.all(res.fell[bad])
    assert np.all(res.t_fall[bad] == dt)  # the very first step is not finite
    assert np.all(res.reward_plain[bad] == dt)
    assert np.all(np.isfinite(res.reward_shaped[bad]))
    assert np.all(res.cause[good] != CAUSE_NONFINITE)
    assert_same_bits(res, clean, rows=good)


# ------------------------------------------------------------------ fall test and rewards


def _integrand(x: np.ndarray, model: ModelParams) -> float:
    """Shaped-reward integrand of model.md §8 with its defaults (gamma 0.05, 2.0 m, 0 m/s)."""
    y_com = com_position(x, model.to_array())[1]
    vx = ref.com_velocity(x, model)[0]
    phi_w = ref.wrap(x[3])
    return max(1.0 - 0.05 * (phi_w**2 + (y_com - 2.0) ** 2 + vx**2), 0.0)


@pytest.mark.parametrize("name", ["none", "raibert", "network"])
def test_rewards_and_fall_times_from_trajectories(name: str) -> None:
    """t_f, plain and shaped reward, body clearance, recomputed from every recorded step."""
    model = ModelParams()
    p = model.to_array()
    # Random drops mostly fall; the vertical drop and (0.3, -0.6) survive under Raibert (§10).
    X = np.vstack([starts(5, 9), drop_states(np.array([0.0, 0.3]), np.array([0.0, -0.6]))])
    c: Controller = (
        NetworkController(population(10, 1)) if name == "network" else make_controller(name)
    )
    dt, horizon = 1e-4, 1.5
    res = simulate(X, c, model=model, dt=dt, horizon=horizon, record_every=1)
    assert res.trajectory is not None and res.times is not None
    np.testing.assert_array_equal(res.reward_plain, np.minimum(res.t_fall, horizon))
    assert np.all(res.reward_shaped >= 0.0)
    assert np.all(res.reward_shaped <= res.reward_plain)
    np.testing.assert_array_equal(res.fell, res.cause != CAUSE_NONE)
    np.testing.assert_array_equal(res.fell, res.t_fall < horizon)
    assert res.fell.any()
    if name != "network":
        assert not res.fell.all()
    for b in range(X.shape[0]):
        traj = res.trajectory[b]
        rows = np.isfinite(traj[:, 0])
        k = int(np.nonzero(rows)[0][-1])  # last recorded step
        assert np.all(rows[: k + 1]) and not np.any(rows[k + 1 :])
        y = np.array([com_position(x, p)[1] for x in traj[: k + 1]])
        assert np.all(y > 0.0)
        g = np.array([_integrand(x, model) for x in traj[: k + 1]])
        trapezoid = float(np.sum(0.5 * (g[1:] + g[:-1])) * dt)
        clearance = [
            min(
                x[1] + x[4] * math.cos(x[2]),
                x[1] + x[4] * math.cos(x[2]) + model.r2 * math.cos(x[3]),
            )
            for x in traj[: k + 1]
        ]
        if not res.fell[b]:
            assert k == len(res.times) - 1
            assert res.t_fall[b] == horizon
            assert res.reward_shaped[b] == pytest.approx(trapezoid, rel=1e-9)
            assert res.min_body_height[b] == pytest.approx(min(clearance), abs=1e-12)
            np.testing.assert_array_equal(res.final_state[b], traj[k])
            continue
        assert res.cause[b] == CAUSE_COM_BELOW_GROUND
        # The fall happens within the step after the last recorded state, at the zero of the
        # linear interpolant of y_com between the two step ends (§8).
        y_next = com_position(res.final_state[b], p)[1]
        assert y_next <= 0.0
        t_k = res.times[k]
        assert t_k < res.t_fall[b] <= t_k + dt
        assert res.t_fall[b] == pytest.approx(t_k + dt * y[-1] / (y[-1] - y_next), abs=1e-12)
        # Shaped reward: the recorded steps plus part of one step whose integrand is <= 1.
        assert trapezoid <= res.reward_shaped[b] + 1e-12
        assert res.reward_shaped[b] <= trapezoid + dt
        assert res.min_body_height[b] <= min(clearance)


def test_com_below_ground_falls_at_start() -> None:
    x = np.tile(drop_states(0.2, 0.1), (3, 1))
    x[:, 1] = [-1.4, -2.0, -5.0]  # COM at or below the ground
    assert all(com_position(s, ModelParams().to_array())[1] <= 0 for s in x)
    res = simulate(x, RaibertController(), horizon=0.5)
    np.testing.assert_array_equal(res.t_fall, 0.0)
    np.testing.assert_array_equal(res.cause, CAUSE_COM_BELOW_GROUND)
    np.testing.assert_array_equal(res.reward_plain, 0.0)
    np.testing.assert_array_equal(res.reward_shaped, 0.0)
    assert np.all(res.fell)


@pytest.mark.parametrize(("horizon", "dt"), [(1.5e-4, 1e-4), (1.00005, 1e-4), (0.3, 0.07)])
def test_horizon_must_be_whole_number_of_steps(horizon: float, dt: float) -> None:
    with pytest.raises(ValueError, match="horizon"):
        simulate(drop_states(0.0, 0.0), RaibertController(), dt=dt, horizon=horizon)


@pytest.mark.parametrize("dt", [0.0, -1e-4, math.nan])
def test_bad_step_raises(dt: float) -> None:
    with pytest.raises(ValueError, match="dt"):
        simulate(drop_states(0.0, 0.0), RaibertController(), dt=dt, horizon=1.0)


# --------------------------------------------------------------------- actuator (§1)


@pytest.mark.parametrize(
    "model", [ModelParams(), ModelParams(a_min=-0.03, a_max=0.06)], ids=["default", "custom"]
)
def test_actuator_stays_within_its_stroke(model: ModelParams) -> None:
    """Controllers that push u1 hard both ways; a never leaves [a_min, a_max] and reaches both."""
    W = population(12, 2, scale=0.1)
    # The last weight is the bias of the u1 output unit (network.py layout): drive u1 close to
    # +0.5 m/s in row 0 and -0.5 m/s in row 1.
    W[0, -1], W[1, -1] = 8.0, -8.0
    X = starts(4, 13)
    a_all = []
    for c, widx in (
        (RaibertController(), None),
        (NetworkController(W), np.arange(X.shape[0]) % 2),
    ):
        res = simulate(X, c, model=model, horizon=1.0, record_every=1, weight_index=widx)
        assert res.trajectory is not None
        a = res.trajectory[..., 10]
        a = a[np.isfinite(a)]
        assert np.all(a >= model.a_min) and np.all(a <= model.a_max)
        assert np.all(
            (res.final_state[:, 10] >= model.a_min) & (res.final_state[:, 10] <= model.a_max)
        )
        a_all.append(a)
    a = np.concatenate(a_all)
    assert a.min() == model.a_min and a.max() == model.a_max


# ---------------------------------------------------------- state machine vs autonomous


def test_state_machine_and_autonomous_raibert_both_hop_from_vertical_drop() -> None:
    """Both forms of the controller keep hopping for 5 s from the vertical drop (§5), upright."""
    x0 = drop_states(0.0, 0.0)
    for c in (RaibertController(), RaibertController(state_machine=True)):
        res = simulate(x0, c, horizon=5.0, record_every=100)
        assert not res.fell and res.cause == CAUSE_NONE and res.t_fall == 5.0
        traj = res.trajectory
        assert traj is not None
        # Symmetry keeps the hop exactly vertical: no torque is ever applied.
        assert np.all(traj[:, [0, 2, 3, 5, 7, 8]] == 0.0)
        landings = np.sum((traj[:-1, 1] > 0) & (traj[1:, 1] <= 0))
        assert landings >= 4  # it hops, it does not just stand


# ------------------------------------------------------------ the kernel without numba


_NO_JIT_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import hopper.dynamics, hopper.integrate
    from hopper.controllers import NetworkController, NetworkSpec, RaibertController
    from hopper.initial_conditions import drop_states
    args = json.loads(sys.argv[1])
    X = np.array(args["x0"])
    W = np.array(args["weights"])
    out = {"plain_python": not hasattr(hopper.integrate._simulate_one, "py_func")
           and not hasattr(hopper.dynamics.state_derivative, "py_func")}
    for name, c in (("raibert", RaibertController()),
                    ("raibert-sm", RaibertController(state_machine=True)),
                    ("network", NetworkController(W))):
        r = hopper.integrate.simulate(X, c, horizon=args["horizon"], dt=args["dt"])
        out[name] = {k: getattr(r, k).tolist() for k in
                     ("final_state", "t_fall", "reward_shaped", "min_body_height")}
    print(json.dumps(out))
    """
)


def test_kernel_runs_without_jit() -> None:
    """NUMBA_DISABLE_JIT=1 runs the same kernel as plain Python and gives the same numbers.

    libm may differ from LLVM's intrinsics in the last bit, so the comparison is to 1e-12
    relative, not bitwise.
    """
    # Low drops land within the horizon, so flight, touchdown and stance are all exercised.
    X = drop_states(np.array([0.0, 0.3, -0.2]), np.array([0.0, -0.4, 0.3]), com_height=1.33)
    W = population(14, 1)[0]
    horizon, dt = 0.05, 1e-4
    args = {"x0": X.tolist(), "weights": W.tolist(), "horizon": horizon, "dt": dt}
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run(
        [sys.executable, "-c", _NO_JIT_SCRIPT, json.dumps(args)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["plain_python"] is True
    for name, c in (
        ("raibert", RaibertController()),
        ("raibert-sm", RaibertController(state_machine=True)),
        ("network", NetworkController(W)),
    ):
        r = simulate(X, c, horizon=horizon, dt=dt)
        assert np.any(r.final_state[:, 1] < 0.0), name  # some feet are on the ground
        for k, v in out[name].items():
            np.testing.assert_allclose(
                np.array(v), getattr(r, k), rtol=1e-12, atol=1e-12, err_msg=name
            )


def test_zero_controller_is_zero_everywhere() -> None:
    """The ``none`` controller applies no torque and no actuator motion (a stays 0)."""
    X = starts(3, 15)
    res = simulate(X, ZeroController(), horizon=1.0, record_every=10)
    assert res.trajectory is not None
    a = res.trajectory[..., 10]
    assert np.all(a[np.isfinite(a)] == 0.0)
