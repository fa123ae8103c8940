"""Physics of the simulator against spec/model.md and against physics itself.

* §10 reference values (literature values of the specification);
* conservation of energy without damping, Newton-Euler balance of momentum and power balance
  at single states (independent of how ``D`` and ``f`` are written);
* the standing equilibrium of §4;
* mirror symmetry of the plant and of the Raibert controller;
* fourth-order convergence of RK4 on a smooth segment, agreement with an adaptive high-order
  integrator (SciPy's DOP853) through touchdown and lift-off;
* agreement with an independent, literal transcription of model.md (tests/reference_model.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import reference_model as ref
from hopper.controllers import (
    NetworkController,
    NetworkSpec,
    RaibertController,
    RaibertGains,
    ZeroController,
    controls,
)
from hopper.dynamics import leg_force, vector_field
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.params import ModelParams, preset
from hopper.state import com_position, mirror

# ----------------------------------------------------------------------------- helpers


def random_params(rng: np.random.Generator, **fixed: object) -> ModelParams:
    """Plant parameters drawn around the defaults.

    The defaults have M = J = 10 and m = J1 = 1, and the Raibert gains k_fp = k_att,
    b_fp = b_att: a swapped coefficient would be invisible at the defaults.
    """
    values: dict[str, object] = {
        "M": rng.uniform(5, 15),
        "m": rng.uniform(0.5, 2),
        "J": rng.uniform(4, 16),
        "J1": rng.uniform(0.3, 2),
        "r1": rng.uniform(0.3, 0.7),
        "r2": rng.uniform(0.2, 0.6),
        "r_s0": rng.uniform(0.8, 1.2),
        "K_L": rng.uniform(500, 2000),
        "K_L2": rng.uniform(5e4, 2e5),
        "B_L2": rng.uniform(50, 2000),
        "K_G": rng.uniform(5e3, 2e4),
        "B_G": rng.uniform(50, 500),
        "g": rng.uniform(9.0, 10.5),
        "a_min": rng.uniform(-0.05, 0.0),
        "a_max": rng.uniform(0.05, 0.15),
    }
    values.update(fixed)
    return ModelParams(**values)  # type: ignore[arg-type]


def random_states(rng: np.random.Generator, n: int, params: ModelParams, kind: str) -> np.ndarray:
    """``n`` random states (n, 12) of one kind.

    ``flight``: foot above the ground; ``stance``: foot below it (ground force acting);
    ``stop``: stance or flight with the series stop engaged (``r > r_s0 + a``); ``spring``: any
    contact state with the leg shorter than ``r_s0`` (so also below the fixed stop).
    Angles span more than one turn; velocities are those of hard landings.
    """
    x = np.zeros((n, 12))
    x[:, 0] = rng.uniform(-1, 1, n)
    x[:, 2] = rng.uniform(-4, 4, n)
    x[:, 3] = rng.uniform(-4, 4, n)
    x[:, 10] = rng.uniform(params.a_min, params.a_max, n)
    if kind == "stop":
        x[:, 4] = params.r_s0 + x[:, 10] + rng.uniform(1e-4, 0.05, n)
    elif kind == "spring":
        x[:, 4] = rng.uniform(0.4, params.r_s0 - 1e-4, n)
    else:
        x[:, 4] = rng.uniform(0.4, params.r_s0 + x[:, 10] - 1e-4, n)
    x[:, 5:7] = rng.normal(0, 2, (n, 2))
    x[:, 7:9] = rng.normal(0, 5, (n, 2))
    x[:, 9] = rng.normal(0, 2, n)
    if kind == "flight":
        x[:, 1] = rng.uniform(0.05, 2.0, n)
    elif kind in ("stop", "spring"):
        x[:, 1] = np.where(rng.random(n) < 0.5, rng.uniform(-0.05, -1e-6, n), 0.3)
    else:
        x[:, 1] = rng.uniform(-0.05, -1e-6, n)
    x[:, 11] = x[:, 0] + rng.normal(0, 0.05, n)
    return x


def random_controls(rng: np.random.Generator, n: int) -> np.ndarray:
    """Hip torques [N m] and actuator velocities [m/s], (n, 2)."""
    return np.column_stack([rng.normal(0, 200, n), rng.normal(0, 0.3, n)])


def cross(a: np.ndarray, b: np.ndarray) -> float:
    """z component of a x b for planar vectors (counter-clockwise positive)."""
    return float(a[0] * b[1] - a[1] * b[0])


def leg_potential(x: np.ndarray, params: ModelParams) -> float:
    """Potential of the series leg spring and stop with ``a`` constant (model.md §3) [J]."""
    d = params.r_s0 - x[4] + x[10]
    return 0.5 * params.K_L * d * d if d > 0 else 0.5 * params.K_L2 * d * d


def ground_potential(x: np.ndarray, params: ModelParams) -> float:
    """Potential of Tedrake's vertical ground spring (model.md §3) [J]; valid when B_G = 0."""
    return 0.5 * params.K_G * x[1] ** 2 if x[1] < 0 else 0.0


def total_energy(x: np.ndarray, params: ModelParams) -> float:
    return (
        ref.kinetic_energy(x, params)
        + ref.gravity_energy(x, params)
        + leg_potential(x, params)
        + ground_potential(x, params)
    )


# ------------------------------------------------------------ 1. reference values (§10)

COM_GAINS = RaibertGains(xdot_source="com")

# model.md §10: (preset, controller, phi, phi - theta, t_f, shaped reward).
REFERENCE_ROWS = [
    ("tedrake", "raibert", 0.00, 0.00, 5.0000, 4.8953),
    ("tedrake", "raibert", 0.30, -0.60, 5.0000, 4.0983),
    ("tedrake", "raibert", 0.50, 0.30, 1.3906, 1.0868),
    ("tedrake", "none", 0.20, 0.10, 1.4977, 1.1596),
    ("tedrake", "none", 1.00, 0.50, 0.7306, 0.5908),
    ("raibert1984", "raibert", 0.00, 0.00, 5.0000, 4.8992),
    ("raibert1984", "raibert", 0.50, 0.30, 2.1743, 1.2099),
    ("raibert1984", "none", 0.20, 0.10, 1.5847, 1.2336),
]


@pytest.mark.parametrize(("preset_name", "name", "phi", "alpha", "t_f", "shaped"), REFERENCE_ROWS)
def test_reference_values(
    preset_name: str, name: str, phi: float, alpha: float, t_f: float, shaped: float
) -> None:
    model = preset(preset_name)
    if name == "none":
        controller = ZeroController()
    else:
        # The raibert1984 rows of §10 use the whole-robot COM velocity in foot placement.
        gains = COM_GAINS if preset_name == "raibert1984" else RaibertGains()
        controller = RaibertController(gains=gains)
    res = simulate(drop_states(phi, alpha, model), controller, model=model, dt=1e-4, horizon=5.0)
    assert res.t_fall == pytest.approx(t_f, abs=1e-3)
    assert res.reward_shaped == pytest.approx(shaped, abs=1e-3)
    assert bool(res.fell) == (t_f < 5.0)


# -------------------------------------------------------------------- 2. energy (§9)


def test_energy_conserved_vertical_drop() -> None:
    """No damping, no actuation, vertical drop from COM 2.0 m: E stays at 215.6 J (§9)."""
    model = ModelParams(B_L2=0.0, B_G=0.0)
    res = simulate(
        drop_states(0.0, 0.0, model),
        ZeroController(),
        model=model,
        dt=1e-4,
        horizon=5.0,
        record_every=5,
    )
    assert not res.fell
    traj = res.trajectory
    assert traj is not None
    energy = np.array([total_energy(x, model) for x in traj])
    # E0 = (M + m) g y_com = 11 * 9.8 * 2.0 at rest with every spring relaxed.
    assert energy[0] == pytest.approx(215.6, abs=1e-9)
    assert np.max(np.abs(energy - energy[0])) < 5e-3
    # The run exchanges energy with every store: ground contact, spring and stop.
    d = model.r_s0 - traj[:, 4] + traj[:, 10]
    assert traj[:, 1].min() < -0.05
    assert d.max() > 0.3
    assert d.min() < -1e-3


def test_energy_drift_converges_tilted_drop() -> None:
    """A tilted undamped drop exercises every angle-dependent term of D and f.

    Energy must be conserved up to the integrator's error, which shrinks with dt (measured
    0.021 J at dt = 1e-4 and 0.0045 J at 5e-5 over 1.7 s, up to just before the fall).
    """
    model = ModelParams(B_L2=0.0, B_G=0.0)
    x0 = drop_states(0.2, 0.1, model)
    drifts = []
    for dt in (1e-4, 5e-5):
        res = simulate(
            x0,
            ZeroController(),
            model=model,
            dt=dt,
            horizon=1.7,
            record_every=round(1e-3 / dt),
        )
        assert not res.fell
        assert res.trajectory is not None
        assert np.ptp(res.trajectory[:, 3]) > 0.5  # the body really rotates
        energy = np.array([total_energy(x, model) for x in res.trajectory])
        drifts.append(np.max(np.abs(energy - energy[0])))
    assert drifts[0] < 0.05
    assert drifts[1] < 1e-2
    assert drifts[1] < drifts[0] / 2


# ------------------------------------------ 3. momentum and power balance at single states


def _balance_residuals(x: np.ndarray, u: np.ndarray, xdot: np.ndarray, params: ModelParams):  # type: ignore[no-untyped-def]
    """Residuals of Newton, Euler (about the COM) and the power balance at one state.

    Uses only kinematics (model.md §1) and the external forces (§3), not D or f:
    ``(M+m) a_com = F + (M+m) g``, ``dL_com/dt = (p_foot - p_com) x F``,
    ``d(T + V_g)/dt = F_x x_ft_dot + F_y y_ft_dot + F_K r_dot + tau (phi_dot - theta_dot)``.
    Returns ``(newton (2,), euler, power, scale)`` with ``scale`` the size of the terms.
    """
    M, m = params.M, params.m
    k = ref.body_kinematics(x, params, xdot)
    mt = M + m
    p_com = (m * k["p_leg"] + M * k["p_body"]) / mt
    a_com = (m * k["a_leg"] + M * k["a_body"]) / mt
    F = np.array(ref.ground_force(x[0], x[1], x[5], x[6], x[11], params))
    newton = mt * a_com - F - np.array([0.0, -mt * params.g])
    # Angular momentum about the COM; with angles measured clockwise from vertical
    # (e = (sin, cos)), a body turning at theta_dot has angular velocity -theta_dot.
    dL = (
        m * cross(k["p_leg"] - p_com, k["a_leg"])
        + M * cross(k["p_body"] - p_com, k["a_body"])
        - params.J1 * k["al_leg"]
        - params.J * k["al_body"]
    )
    euler = dL - cross(np.array([x[0], x[1]]) - p_com, F)
    dT = (
        m * k["v_leg"] @ k["a_leg"]
        + params.J1 * k["w_leg"] * k["al_leg"]
        + M * k["v_body"] @ k["a_body"]
        + params.J * k["w_body"] * k["al_body"]
    )
    dVg = params.g * (m * k["v_leg"][1] + M * k["v_body"][1])
    F_K = ref.leg_force(x[4], x[9], x[10], params)
    power_in = F[0] * x[5] + F[1] * x[6] + F_K * x[9] + u[0] * (x[8] - x[7])
    power = dT + dVg - power_in
    scale = max(1.0, float(np.max(np.abs(xdot[5:10]))) * mt, abs(power_in))
    return newton, euler, power, scale


@pytest.mark.parametrize("law", ["tedrake", "anchored"])
def test_flight_com_falls_freely_and_angular_momentum_is_constant(law: str) -> None:
    """In flight only gravity is external: a_com = (0, -g), dL_com/dt = 0 (§2)."""
    rng = np.random.default_rng(11)
    for _ in range(4):
        params = random_params(rng, ground_law=law)
        X = random_states(rng, 60, params, "flight")
        U = random_controls(rng, 60)
        V = vector_field(X, U, params.to_array())
        for x, u, v in zip(X, U, V, strict=True):
            k = ref.body_kinematics(x, params, v)
            mt = params.M + params.m
            a_com = (params.m * k["a_leg"] + params.M * k["a_body"]) / mt
            scale = max(1.0, float(np.max(np.abs(v[5:10]))))
            np.testing.assert_allclose(a_com, [0.0, -params.g], rtol=0, atol=1e-11 * scale)
            newton, euler, power, sc = _balance_residuals(x, u, v, params)
            # All terms are O(scale); rounding leaves ~1e-13 relative.
            assert np.max(np.abs(newton)) < 1e-9 * sc
            assert abs(euler) < 1e-9 * sc
            assert abs(power) < 1e-9 * sc


@pytest.mark.parametrize("law", ["tedrake", "anchored"])
@pytest.mark.parametrize("kind", ["stance", "stop"])
def test_contact_momentum_and_power_balance(law: str, kind: str) -> None:
    """With the ground and the stop acting, Newton-Euler and the power balance still hold."""
    rng = np.random.default_rng(12)
    for _ in range(4):
        params = random_params(rng, ground_law=law)
        X = random_states(rng, 60, params, kind)
        U = random_controls(rng, 60)
        V = vector_field(X, U, params.to_array())
        for x, u, v in zip(X, U, V, strict=True):
            newton, euler, power, sc = _balance_residuals(x, u, v, params)
            assert np.max(np.abs(newton)) < 1e-9 * sc
            assert abs(euler) < 1e-9 * sc
            assert abs(power) < 1e-9 * sc


# ----------------------------------------------------------------------- 4. statics (§4)


@pytest.mark.parametrize("preset_name", ["tedrake", "raibert1984"])
def test_standing_equilibrium(preset_name: str) -> None:
    """Upright at rest: leg compression M g/K_L = 0.098 m, foot sink (M+m) g/K_G = 0.0108 m,
    COM at 1.218 m (§4)."""
    model = preset(preset_name)
    p = model.to_array()

    def state(y_ft: float, r: float) -> np.ndarray:
        x = np.zeros(12)
        x[1], x[4] = y_ft, r
        return x

    def residual(z: np.ndarray) -> np.ndarray:
        return vector_field(state(z[0], z[1]), np.zeros(2), p)[[6, 9]]

    y_ft, r = fsolve(residual, [-0.005, 0.95])
    x_eq = state(y_ft, r)
    assert np.max(np.abs(vector_field(x_eq, np.zeros(2), p))) < 1e-8
    compression = model.r_s0 - r
    sink = -y_ft
    assert compression == pytest.approx(model.M * model.g / model.K_L, abs=1e-9)
    assert sink == pytest.approx(model.total_mass * model.g / model.K_G, abs=1e-9)
    assert compression == pytest.approx(0.098, abs=1e-3)
    assert sink == pytest.approx(0.0108, abs=1e-4)
    assert com_position(x_eq, p)[1] == pytest.approx(1.218, abs=1e-3)
    # The integrator keeps the equilibrium (the ground spring is active throughout).
    res = simulate(x_eq, ZeroController(), model=model, dt=1e-4, horizon=1.0)
    assert not res.fell
    np.testing.assert_allclose(res.final_state, x_eq, rtol=0, atol=1e-9)


# -------------------------------------------------------------------- 5. mirror symmetry


@pytest.mark.parametrize("preset_name", ["tedrake", "raibert1984"])
@pytest.mark.parametrize("kind", ["flight", "stance", "stop"])
def test_vector_field_mirror_symmetry(preset_name: str, kind: str) -> None:
    """F(mirror(x), (-u0, u1)) = mirror(F(x, (u0, u1))); x_td mirrors with x_ft."""
    rng = np.random.default_rng(5)
    model = preset(preset_name)
    p = model.to_array()
    X = random_states(rng, 300, model, kind)
    U = random_controls(rng, 300)
    V = vector_field(X, U, p)
    Vm = vector_field(mirror(X), U * np.array([-1.0, 1.0]), p)
    scale = np.maximum(1.0, np.max(np.abs(V), axis=1, keepdims=True))
    assert np.all(np.abs(Vm - mirror(V)) <= 1e-12 * scale)


@pytest.mark.parametrize("xdot_source", ["body", "com"])
@pytest.mark.parametrize("kind", ["flight", "stance", "stop"])
def test_raibert_controller_mirror_symmetry(xdot_source: str, kind: str) -> None:
    """The Raibert controller is odd in the hip torque and even in u1 under mirroring."""
    rng = np.random.default_rng(6)
    model = ModelParams()
    p = model.to_array()
    X = random_states(rng, 300, model, kind)  # no state lies on a phase boundary
    c = RaibertController(gains=RaibertGains(xdot_source=xdot_source))
    u = controls(c, X, p)
    um = controls(c, mirror(X), p)
    assert np.any(u[:, 0] != 0.0)
    np.testing.assert_allclose(um[:, 0], -u[:, 0], rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(um[:, 1], u[:, 1])


def test_closed_loop_trajectory_mirror_symmetry() -> None:
    """A mirrored drop gives the mirrored run, through contact and the stop."""
    c = RaibertController()
    x0 = drop_states(0.3, -0.6)
    a = simulate(x0, c, horizon=1.5)
    b = simulate(mirror(x0), c, horizon=1.5)
    np.testing.assert_allclose(b.final_state, mirror(a.final_state), rtol=0, atol=1e-9)
    assert b.reward_shaped == pytest.approx(a.reward_shaped, abs=1e-12)


# --------------------------------------------------------------- 6. RK4 convergence order


def _smooth_flight_start() -> np.ndarray:
    """High in the air, leg compressed (d = 0.15 m) with the actuator mid-stroke.

    Over 0.04 s the leg extends to d ~ 0.03 m and the actuator retracts from 0.05 to 0.042 m,
    so no switching surface (ground, stop, actuator limit, controller phase) is crossed.
    """
    x = np.zeros(12)
    x[[1, 2, 3, 4, 5, 6, 7, 8, 10]] = [3.0, 0.1, -0.05, 0.9, 0.5, 1.0, 0.5, -0.3, 0.05]
    return x


@pytest.mark.parametrize("which", ["raibert", "network"])
def test_rk4_fourth_order_on_smooth_flight(which: str) -> None:
    model = ModelParams()
    if which == "raibert":
        c = RaibertController()
    else:
        w = np.random.default_rng(0).normal(0.0, 0.3, NetworkSpec().n_params)
        c = NetworkController(w)
    x0 = _smooth_flight_start()
    horizon = 0.04
    fine = simulate(x0, c, model=model, dt=1e-5, horizon=horizon, record_every=1)
    traj = fine.trajectory
    assert traj is not None
    d = model.r_s0 - traj[:, 4] + traj[:, 10]
    assert traj[:, 1].min() > 1.0  # no ground contact
    assert d.min() > 0.01  # the stop never engages
    assert model.a_min < traj[:, 10].min() and traj[:, 10].max() < model.a_max
    dts = np.array([2e-3, 1e-3, 5e-4, 2.5e-4])
    errors = np.array(
        [
            np.max(
                np.abs(
                    simulate(x0, c, model=model, dt=dt, horizon=horizon).final_state
                    - fine.final_state
                )
            )
            for dt in dts
        ]
    )
    orders = np.log2(errors[:-1] / errors[1:])
    # The dt = 1e-5 reference carries an error ~(2.5e-4/1e-5)^-4 ~ 3e-6 of the smallest one.
    assert np.all((orders > 3.5) & (orders < 4.5)), (errors, orders)


# ---------------------------------------------- 7. agreement with an adaptive integrator


def _rhs(controller, p: np.ndarray):  # type: ignore[no-untyped-def]
    modes = np.zeros(1, dtype=np.int64)

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        X = x[None, :]
        return vector_field(X, controls(controller, X, p, modes=modes), p)[0]

    return f


def test_rk4_agrees_with_dop853_through_touchdown_and_liftoff() -> None:
    """Raibert controller from two drops over 0.9 s: flight, touchdown (~0.38 s), stance,
    lift-off (~0.74 s), flight.

    Tolerances.  The right-hand side jumps on switching surfaces that fixed-step RK4 does not
    locate: the ground force at touchdown (B_G y_ft_dot), the stop's damper at d = 0 (which the
    tilted drop crosses repeatedly in flight) and the controller's phase changes (§5).  Each
    crossing leaves a local error O(jump * dt), so near switches RK4 is first-order: measured
    2.5e-4 m (rad) in q and 3.4e-5 m in the COM at dt = 1e-4.  The bound C dt with C = 5 m/s
    (q) and 2 m/s (COM) allows for that.  Before the first touchdown of the vertical drop
    nothing switches and the two agree to 3e-13 (bound 1e-9); the order of RK4 itself is
    checked on a smooth segment by test_rk4_fourth_order_on_smooth_flight.
    """
    model = ModelParams()
    p = model.to_array()
    c = RaibertController()
    horizon, dt = 0.9, 1e-4
    for phi, alpha in ((0.0, 0.0), (0.3, -0.2)):
        x0 = drop_states(phi, alpha, model)
        sol = solve_ivp(
            _rhs(c, p),
            (0.0, horizon),
            x0,
            method="DOP853",
            rtol=1e-11,
            atol=1e-12,
            max_step=1e-3,
            dense_output=True,
        )
        assert sol.success
        res = simulate(x0, c, model=model, dt=dt, horizon=horizon, record_every=50)
        assert not res.fell
        assert res.trajectory is not None and res.times is not None
        exact = sol.sol(res.times).T
        y_ft = sol.sol(np.linspace(0.0, horizon, 4001))[1]
        assert y_ft.min() < -0.01 and y_ft[-1] > 0.05  # stance, then flight again
        err_q = np.max(np.abs(res.trajectory[:, :5] - exact[:, :5]))
        err_com = max(
            abs(com_position(a, p)[k] - com_position(b, p)[k])
            for a, b in zip(res.trajectory, exact, strict=True)
            for k in (0, 1)
        )
        assert err_q < 5.0 * dt
        assert err_com < 2.0 * dt
        if phi == 0.0:
            first_flight = res.times < 0.37
            assert np.max(np.abs(res.trajectory[first_flight] - exact[first_flight])) < 1e-9
        if phi != 0.0:
            # The adaptive solution is itself converged: a looser tolerance agrees.
            loose = solve_ivp(
                _rhs(c, p),
                (0.0, horizon),
                x0,
                method="DOP853",
                rtol=1e-10,
                atol=1e-11,
                max_step=1e-3,
            )
            assert np.max(np.abs(loose.y[:5, -1] - sol.y[:5, -1])) < 1e-7


# --------------------------------------------- 8. literal transcription of model.md (§2-§5)


def _compare_with_reference(params: ModelParams, X: np.ndarray, U: np.ndarray) -> None:
    """Compiled vector field vs the reference model, state by state.

    Both solve the same symmetric positive definite 5x5 system D q_ddot = f (Cholesky in the
    simulator, pivoted LU here).  The two answers differ by about cond(D) eps |q_ddot|; cond(D)
    is checked below to be < 1e4, so 1e-10 relative to the largest acceleration leaves a wide
    margin, while any wrong coefficient or sign shows at 1e-3 or more.
    """
    V = vector_field(X, U, params.to_array())
    for x, u, v in zip(X, U, V, strict=True):
        expected = ref.derivative(x, u[0], u[1], params)
        assert np.linalg.cond(ref.mass_matrix(x[:5], params)) < 1e4
        scale = max(1.0, float(np.max(np.abs(expected))))
        assert np.max(np.abs(v - expected)) <= 1e-10 * scale, (x, u, v, expected)


@pytest.mark.parametrize("law", ["tedrake", "anchored"])
@pytest.mark.parametrize("kind", ["flight", "stance", "stop"])
def test_vector_field_matches_transcription(law: str, kind: str) -> None:
    rng = np.random.default_rng([41, ("tedrake", "anchored").index(law), len(kind)])
    for params in [ModelParams(ground_law=law)] + [
        random_params(rng, ground_law=law) for _ in range(4)
    ]:
        X = random_states(rng, 40, params, kind)
        _compare_with_reference(params, X, random_controls(rng, 40))


@pytest.mark.parametrize("preset_name", ["tedrake", "raibert1984"])
def test_vector_field_matches_transcription_presets(preset_name: str) -> None:
    rng = np.random.default_rng(21)
    model = preset(preset_name)
    X = np.vstack([random_states(rng, 40, model, k) for k in ("flight", "stance", "stop")])
    _compare_with_reference(model, X, random_controls(rng, X.shape[0]))


def test_tedrake_ground_never_pulls() -> None:
    """States leaving the ground fast enough that -K_G y - B_G y_dot < 0: F_y clipped to 0."""
    rng = np.random.default_rng(22)
    model = ModelParams()
    X = random_states(rng, 100, model, "stance")
    X[:, 6] = rng.uniform(3.0, 6.0, 100)  # B_G y_dot >> K_G |y|
    assert np.all(-model.K_G * X[:, 1] - model.B_G * X[:, 6] < 0)
    _compare_with_reference(model, X, random_controls(rng, 100))


def test_actuator_limits_and_anchor_transcription() -> None:
    """a_dot = 0 at a limit when pushing outward, u1 otherwise; x_td follows the foot in flight."""
    rng = np.random.default_rng(23)
    model = random_params(rng, ground_law="anchored")
    rows, us = [], []
    for kind in ("flight", "stance"):
        X = random_states(rng, 8, model, kind)
        for a in (model.a_min, model.a_max):
            for u1 in (-0.3, 0.3):
                Y = X.copy()
                Y[:, 10] = a
                rows.append(Y)
                us.append(np.column_stack([rng.normal(0, 100, 8), np.full(8, u1)]))
    X, U = np.vstack(rows), np.vstack(us)
    _compare_with_reference(model, X, U)
    V = vector_field(X, U, model.to_array())
    outward = ((X[:, 10] == model.a_max) & (U[:, 1] > 0)) | (
        (X[:, 10] == model.a_min) & (U[:, 1] < 0)
    )
    assert np.all(V[outward, 10] == 0.0)
    assert np.all(V[~outward, 10] == U[~outward, 1])
    flight = X[:, 1] >= 0
    assert np.all(V[flight, 11] == X[flight, 5]) and np.all(V[~flight, 11] == 0.0)


def test_fixed_stop_spring_side_matches_transcription() -> None:
    """Fixed stop, leg shorter than r_s0: the spring preloaded by the actuator (§3)."""
    rng = np.random.default_rng(24)
    for law in ("tedrake", "anchored"):
        for _ in range(3):
            params = random_params(rng, ground_law=law, leg_arrangement="fixed-stop")
            X = random_states(rng, 40, params, "spring")
            _compare_with_reference(params, X, random_controls(rng, 40))


def test_fixed_stop_engaged_has_stop_stiffness_and_damping() -> None:
    """Past r = r_s0 the fixed stop acts with K_L2 and B_L2 (§3-§4); its offset is not in the
    spec, so only the slopes are checked."""
    model = ModelParams(leg_arrangement="fixed-stop")
    p = model.to_array()
    for a in (0.0, 0.04, 0.1):
        r0 = model.r_s0 + 0.01
        f0 = leg_force(r0, 0.0, a, p)
        assert leg_force(r0 + 0.01, 0.0, a, p) - f0 == pytest.approx(-model.K_L2 * 0.01, rel=1e-9)
        assert leg_force(r0, 0.5, a, p) - f0 == pytest.approx(-model.B_L2 * 0.5, rel=1e-9)


def _raibert_states(rng: np.random.Generator, n: int, model: ModelParams) -> np.ndarray:
    """States in every phase of §5, some with the asin argument beyond [-1, 1]."""
    X = np.vstack([random_states(rng, n, model, k) for k in ("flight", "stance", "stop")])
    fast = rng.random(X.shape[0]) < 0.2
    X[fast, 5] = rng.normal(0, 30, fast.sum())  # clipped foot-placement angle
    # OTHER: foot on the ground, leg extending, longer than r_s0.
    X[: n // 2, 1] = -0.01
    X[: n // 2, 4] = model.r_s0 + rng.uniform(1e-4, 0.05, n // 2)
    X[: n // 2, 9] = np.abs(X[: n // 2, 9]) + 1e-3
    return X


@pytest.mark.parametrize("preset_name", ["tedrake", "raibert1984"])
@pytest.mark.parametrize("xdot_source", ["body", "com"])
def test_raibert_controller_matches_transcription(preset_name: str, xdot_source: str) -> None:
    rng = np.random.default_rng(31)
    models = [preset(preset_name), random_params(rng, ground_law=preset(preset_name).ground_law)]
    for model in models:
        g = {
            "k_fp": rng.uniform(50, 300),
            "b_fp": rng.uniform(5, 30),
            "k_att": rng.uniform(50, 300),
            "b_att": rng.uniform(5, 30),
            "k_xdot": rng.uniform(0.0, 0.05),
            "T_s": rng.uniform(0.2, 0.6),
            "xdot_d": rng.uniform(-0.5, 0.5),
            "v_thrust": rng.uniform(0.05, 0.5),
            "v_retract": -rng.uniform(0.05, 0.5),
        }
        for gains, ref_gains in (
            (RaibertGains(xdot_source=xdot_source), ref.ReferenceGains(xdot_source=xdot_source)),
            (
                RaibertGains(xdot_source=xdot_source, **g),
                ref.ReferenceGains(xdot_source=xdot_source, **g),
            ),
        ):
            X = _raibert_states(rng, 60, model)
            got = controls(RaibertController(gains=gains), X, model.to_array())
            expected = np.array([ref.raibert_controls(x, model, ref_gains) for x in X])
            phases = {ref.raibert_phase(x, model) for x in X}
            assert phases == {ref.FLIGHT, ref.COMPRESSION, ref.THRUST, ref.OTHER}
            # Torques reach ~1e3 N m; 1e-12 relative is a few ulps of the wrapped angles.
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_raibert_default_gains_are_the_spec_values() -> None:
    g, r = RaibertGains(), ref.ReferenceGains()
    for name in ("k_fp", "b_fp", "k_att", "b_att", "k_xdot", "T_s", "xdot_d", "v_thrust"):
        assert getattr(g, name) == getattr(r, name), name
    assert g.v_retract == r.v_retract
    assert g.xdot_source == "body"
    assert g.torque_limit is None  # §5: no torque limit for this controller
    assert math.isinf(g.to_array()[10])
