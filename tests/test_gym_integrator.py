"""The environment under either integrator: the event-locating ``adaptive`` one (the default),
checked against RK4 at a step a hundred times finer, and ``rk4`` (its bits unchanged)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from hopper.adaptive import AdaptiveSettings
from hopper.controllers import HeldControls, ZeroController
from hopper.gym import HopperEnvConfig, RaibertHopperEnv
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.rl.ppo import PPOSettings, _env_config

# RK4 at this step is the reference: its error is far below both integrators' (fourth order).
REFERENCE_DT = 1e-6


def _episode(env: RaibertHopperEnv, action: np.ndarray, steps: int) -> tuple[float, dict]:
    total, info = 0.0, {}
    for _ in range(steps):
        _, r, term, trunc, info = env.step(action)
        total += r
        if term or trunc:
            break
    return total, info


def test_default_is_adaptive_and_is_recorded() -> None:
    cfg = HopperEnvConfig()
    assert cfg.integrator == "adaptive" and cfg.adaptive_settings == AdaptiveSettings()
    a = cfg.to_dict()
    assert a["integrator"] == "adaptive"
    assert a["adaptive"] == AdaptiveSettings().to_dict()
    assert RaibertHopperEnv().config.integrator == "adaptive"
    d = HopperEnvConfig(integrator="rk4").to_dict()
    assert d["integrator"] == "rk4" and d["adaptive"] is None


def test_bad_integrator_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="integrator='euler'; allowed: rk4, adaptive"):
        HopperEnvConfig(integrator="euler")
    with pytest.raises(ValueError, match="apply to integrator='adaptive' only"):
        HopperEnvConfig(integrator="rk4", adaptive=AdaptiveSettings())
    with pytest.raises(TypeError, match="AdaptiveSettings"):
        HopperEnvConfig(integrator="adaptive", adaptive={"rtol": 1e-6})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="integrator='midpoint'"):
        PPOSettings(integrator="midpoint")
    with pytest.raises(ValueError, match="rtol"):
        PPOSettings(integrator="adaptive", rtol=-1.0)


def test_ppo_settings_reach_the_environment() -> None:
    cfg = _env_config(PPOSettings(integrator="adaptive", rtol=1e-8, atol=1e-10))
    assert cfg.integrator == "adaptive"
    assert cfg.adaptive_settings == AdaptiveSettings(rtol=1e-8, atol=1e-10)
    assert _env_config(PPOSettings()).integrator == "adaptive"  # the default
    assert _env_config(PPOSettings(integrator="rk4")).adaptive_settings is None


def test_adaptive_episode_of_a_fall_matches_a_fine_reference() -> None:
    # Zero controls from a tilted drop: touchdown, stance and the fall; the fall time and the
    # shaped reward (paper §3) of the adaptive episode agree with RK4 at dt = 1e-6 s.
    env = RaibertHopperEnv(control_dt=0.01, integrator="adaptive")
    zero = env.config.action_from_controls(np.zeros(2)).astype(np.float32)
    env.reset(options={"body_angle": 0.3, "hip_angle": -0.6})
    total, info = _episode(env, zero, 500)
    ref = simulate(drop_states(0.3, -0.6), ZeroController(), dt=REFERENCE_DT, horizon=5.0)
    assert bool(ref.fell) and math.isfinite(info["t_fall"])
    assert abs(info["t_fall"] - float(ref.t_fall)) < 1e-5
    assert abs(total - float(ref.reward_shaped)) < 1e-5


def test_adaptive_held_actions_are_more_accurate_than_rk4_at_its_step() -> None:
    # A constant action held over 100 control steps of 10 ms (flight, touchdown, the stop,
    # stance): the adaptive environment's final state is at least twice as close to a tight
    # reference as the RK4 environment's at sim_dt = 1e-4 s.  The reference is the same held
    # control in one adaptive call at rtol 1e-12 (no control-step restarts), cross-checked
    # against RK4 at dt = 1e-6 s (whose events cost it first-order errors of about 1e-5).
    action = np.array([0.2, -0.3], dtype=np.float32)
    finals = {}
    for integrator in ("rk4", "adaptive"):
        env = RaibertHopperEnv(control_dt=0.01, integrator=integrator)
        env.reset(options={"body_angle": 0.05, "hip_angle": 0.02})
        _, info = _episode(env, action, 100)
        assert not math.isfinite(info["t_fall"])
        finals[integrator] = env.state.copy()
    u = env.config.controls_from_action(action)
    x0, held, row = drop_states(0.05, 0.02)[None], HeldControls(u[None]), np.array([0])
    ref = simulate(x0, held, horizon=1.0, weight_index=row, integrator="adaptive",
                   adaptive=AdaptiveSettings(rtol=1e-12, atol=1e-14))  # fmt: skip
    fine = simulate(x0, held, dt=REFERENCE_DT, horizon=1.0, weight_index=row)
    assert float(np.max(np.abs(fine.final_state - ref.final_state))) < 1e-4
    err = {k: float(np.max(np.abs(v - ref.final_state[0]))) for k, v in finals.items()}
    assert err["adaptive"] < 1e-3
    assert err["adaptive"] <= 0.5 * err["rk4"]


def test_rk4_environment_keeps_its_bits() -> None:
    # RK4 passes nothing new to the simulator: a held action gives HeldControls' bits.
    env = RaibertHopperEnv(control_dt=2e-3, integrator="rk4")
    action = np.array([0.1, -0.4], dtype=np.float32)
    env.reset(options={"body_angle": 0.05, "hip_angle": 0.02})
    for _ in range(50):
        env.step(action)
    u = env.config.controls_from_action(action)
    ref = simulate(drop_states(0.05, 0.02)[None], HeldControls(u[None]), horizon=0.1,
                   weight_index=np.array([0]))  # fmt: skip
    np.testing.assert_array_equal(env.state, ref.final_state[0])
