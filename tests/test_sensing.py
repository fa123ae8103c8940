"""Observation noise and actuation delay of a sampled controller (issue 15, optional part).

The generator is checked against a plain transcription of its documented formula; the kernels
against reference loops that hold, one control period at a time, the controls computed by hand
from the generator's noisy states (and from the previous samples, for a delay); the nominal
world, zero noise and zero delay keep today's bits; a start gets the same noise in any batch
layout and on any thread count; controllers that are not sampled are refused.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from hopper.adaptive import AdaptiveSettings
from hopper.cli import main
from hopper.controllers import HeldControls, MlpController, RaibertController, controls
from hopper.evalset import frozen_starts
from hopper.gym.env import HopperBatch, HopperEnvConfig
from hopper.integrate import simulate
from hopper.named import controller_by_name
from hopper.params import N_PARAMS, N_SENSING, P_TERRAIN_OFFSET, ModelParams
from hopper.sensing import noisy_states, observation_normal, sensing_offset
from hopper.state import R_DOT, X_FT_DOT
from hopper.world import (
    FLAT,
    Push,
    SensorNoise,
    StepTerrain,
    World,
    ground_heights,
    pack,
    parse_obs_noise,
)
from test_bad_input import _fails

P = ModelParams()
DT = 5e-4
# One held network (not a gated pair, as the shipped learned and robust are): at the adaptive
# kernel's accuracy a switch between two networks can turn a rounding difference into another
# control.  The inner network of the shipped robust pair.
_PAIR = controller_by_name("robust", None)
LEARNED = MlpController(_PAIR.spec.networks(_PAIR.weights[0])[0], spec=_PAIR.spec.single())
PERIOD = LEARNED.control_period  # 0.01 s
X = np.ascontiguousarray(frozen_starts().first(6).states)
NOISE = SensorNoise(scale=1.0, seed=11)
TERRAIN = StepTerrain(height=0.05, width=0.5, seed=1)


def _fields(res):  # type: ignore[no-untyped-def]
    return (res.t_fall, res.fell, res.cause, res.reward_shaped, res.min_body_height,
            res.final_state, res.t_clear, res.t_upright)  # fmt: skip


def _same_bits(a, b) -> bool:  # type: ignore[no-untyped-def]
    return all(np.array_equal(u, v) for u, v in zip(_fields(a), _fields(b), strict=True))


# --------------------------------------------------------------------------- the generator

_MASK = 2**64 - 1
_G = 0x9E3779B97F4A7C15


def _mix_ref(z: int) -> int:
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _normal_ref(seed: int, x0: np.ndarray, k: int, j: int) -> float:
    """hopper.sensing's documented formula, transcribed with Python integers."""
    h = _mix_ref((seed + _G) & _MASK)
    for w in np.asarray(x0, dtype=np.float64).view(np.uint64):
        h = _mix_ref(((h ^ int(w)) + _G) & _MASK)
    c = 12 * k + j
    z1 = _mix_ref((h + (2 * c + 1) * _G) & _MASK)
    z2 = _mix_ref((h + (2 * c + 2) * _G) & _MASK)
    u1 = ((z1 >> 11) + 1) * 2.0**-53
    u2 = (z2 >> 11) * 2.0**-53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def test_generator_is_the_documented_formula() -> None:
    for seed, b, k, j in [(0, 0, 0, 0), (11, 3, 7, 5), (2**53 - 1, 5, 1999, 11), (20023, 1, 42, 2)]:
        got = observation_normal(float(seed), X[b], k, j)
        assert got == _normal_ref(seed, X[b], k, j)


def test_generator_depends_on_every_input_and_is_standard_normal() -> None:
    base = observation_normal(11.0, X[0], 3, 4)
    assert observation_normal(12.0, X[0], 3, 4) != base
    assert observation_normal(11.0, X[1], 3, 4) != base
    assert observation_normal(11.0, X[0], 4, 4) != base
    assert observation_normal(11.0, X[0], 3, 5) != base
    x = X[0].copy()
    x[6] = -0.0  # the bits of the start, not its value
    assert observation_normal(11.0, x, 3, 4) != base
    draws = np.array([observation_normal(11.0, X[0], k, j) for k in range(2000) for j in range(12)])
    assert abs(draws.mean()) < 0.03 and abs(draws.std() - 1.0) < 0.03
    assert abs(np.mean(draws[:-1] * draws[1:])) < 0.03  # consecutive draws uncorrelated
    assert np.mean(np.abs(draws) > 1.96) == pytest.approx(0.05, abs=0.006)


# --------------------------------------------------------------------------- packing


def test_nominal_and_sensing_free_worlds_pack_as_before() -> None:
    np.testing.assert_array_equal(pack(P, FLAT), P.to_array())
    assert FLAT.nominal and World(delay=0.0).nominal
    assert not World(sensor_noise=SensorNoise(0.0)).nominal and not World(delay=0.01).nominal
    pushes = (Push(1.0, 0.5), Push(2.0, -0.5))
    plain = pack(P, World(terrain=TERRAIN, pushes=pushes))
    assert plain[P_TERRAIN_OFFSET] == N_PARAMS + 4 and sensing_offset(plain) == -1
    assert "sensor_noise" not in World(terrain=TERRAIN).to_dict()
    for w in (World(pushes=pushes), World(terrain=TERRAIN), FLAT):
        assert sensing_offset(pack(P, w)) == -1
    sensed = pack(P, World(terrain=TERRAIN, pushes=pushes, sensor_noise=NOISE, delay=0.02))
    assert sensing_offset(sensed) == N_PARAMS + 4
    assert sensed[P_TERRAIN_OFFSET] == N_PARAMS + 4 + N_SENSING
    head = N_PARAMS + 4  # the plant and the two pushes: the same but for the cells' offset
    np.testing.assert_array_equal(
        np.delete(sensed[:head], P_TERRAIN_OFFSET), np.delete(plain[:head], P_TERRAIN_OFFSET)
    )
    np.testing.assert_array_equal(sensed[head + N_SENSING :], plain[head:])
    x = np.linspace(-3.0, 3.0, 601)
    np.testing.assert_array_equal(ground_heights(x, sensed), ground_heights(x, plain))
    d = World(sensor_noise=NOISE, delay=0.02).to_dict()
    assert d["sensor_noise"]["seed"] == 11 and d["delay"] == 0.02


# --------------------------------------------------------------------------- today's bits


@pytest.mark.parametrize("integrator", ["rk4", "adaptive"])
def test_zero_noise_and_zero_delay_give_todays_bits(integrator: str) -> None:
    kw = {"dt": DT, "horizon": 1.0, "integrator": integrator}
    ref = simulate(X, LEARNED, **kw)
    zero = World(sensor_noise=SensorNoise(scale=0.0, seed=5), delay=0.0)
    assert _same_bits(simulate(X, LEARNED, world=zero, **kw), ref)
    assert _same_bits(simulate(X, LEARNED, world=World(delay=0.0), **kw), ref)
    # The same on terrain with a push: the block between the pushes and the cells is read.
    rough = World(terrain=TERRAIN, pushes=(Push(0.5, 0.5),))
    ref_rough = simulate(X, LEARNED, world=rough, **kw)
    zero_rough = World(terrain=TERRAIN, pushes=(Push(0.5, 0.5),), sensor_noise=SensorNoise(0.0))
    assert _same_bits(simulate(X, LEARNED, world=zero_rough, **kw), ref_rough)
    # ... and the path is live: real noise changes the outcome.
    noisy = simulate(X, LEARNED, world=World(sensor_noise=NOISE), **kw)
    assert not np.array_equal(noisy.final_state, ref.final_state)


# --------------------------------------------------------------------------- reference loops


def _normals(noise: SensorNoise, X0: np.ndarray, k: int) -> np.ndarray:
    out = np.empty(X0.shape)
    for b in range(X0.shape[0]):
        for j in range(12):
            out[b, j] = observation_normal(float(noise.seed), X0[b], k, j)
    return out


def _by_hand(world: World, n_periods: int, integrator: str = "rk4") -> np.ndarray:
    """The final states after holding, for each period, the controls of a hand-made schedule:
    computed from the generator's noisy state, applied ``delay / period`` samples later."""
    d = round(world.delay / PERIOD)
    x = X.copy()
    computed = []
    for k in range(n_periods):
        seen = x
        if world.sensor_noise is not None:
            seen = x + world.sensor_noise.deviations() * _normals(world.sensor_noise, X, k)
        computed.append(controls(LEARNED, seen, P.to_array()))
        r = simulate(x, HeldControls(computed[max(k - d, 0)]), dt=DT, horizon=PERIOD,
                     weight_index=np.arange(len(x)), integrator=integrator)  # fmt: skip
        assert not r.fell.any()
        x = r.final_state
    return x


@pytest.mark.parametrize(
    "world",
    [World(sensor_noise=NOISE), World(delay=PERIOD), World(delay=3 * PERIOD),
     World(sensor_noise=SensorNoise(2.0, seed=3), delay=2 * PERIOD)],
    ids=["noise", "delay-1", "delay-3", "noise-and-delay-2"],
)  # fmt: skip
def test_rk4_kernel_is_the_hand_made_schedule_bit_for_bit(world: World) -> None:
    n = 40
    res = simulate(X, LEARNED, world=world, dt=DT, horizon=n * PERIOD)
    np.testing.assert_array_equal(res.final_state, _by_hand(world, n))
    # The schedule matters: without the noise and delay the run is another.
    other = simulate(X, LEARNED, dt=DT, horizon=n * PERIOD)
    assert np.abs(other.final_state - res.final_state).max() > 1e-6


def test_adaptive_kernel_draws_the_same_noise_and_delay() -> None:
    """The event-locating kernel is compared with the schedule stepped by itself, period by
    period, to its own accuracy (over 0.1 s: later a contact located a little differently in
    the two runs can part them); another seed is far off that in every start."""
    n = 10
    world = World(sensor_noise=NOISE, delay=PERIOD)
    res = simulate(X, LEARNED, world=world, dt=DT, horizon=n * PERIOD, integrator="adaptive")
    ref = _by_hand(world, n, integrator="adaptive")
    # In units of each state's absolute tolerance (the rates' is rate_scale times atol).
    tol = AdaptiveSettings()
    scale = np.full(12, tol.atol)
    scale[X_FT_DOT : R_DOT + 1] *= tol.rate_scale
    close = (np.abs(res.final_state - ref) / scale).max()
    other_seed = World(sensor_noise=SensorNoise(1.0, seed=12), delay=PERIOD)
    far = simulate(X, LEARNED, world=other_seed, dt=DT, horizon=n * PERIOD, integrator="adaptive")
    assert close < 1e3
    assert (np.abs(far.final_state - ref) / scale).max(axis=1).min() > 1e4 * close


def test_env_observations_carry_the_same_noise_and_delay() -> None:
    """A policy stepped in the environment sees the noise and delay the kernel applies: the
    environment run equals the simulator's (to rounding of the action mapping)."""
    world = World(sensor_noise=NOISE, delay=2 * PERIOD)
    cfg = HopperEnvConfig(control_dt=PERIOD, sim_dt=DT, horizon=1.0, world=world, integrator="rk4")
    batch = HopperBatch(cfg, len(X))
    batch.set_starts(None, X)
    x12 = np.zeros((len(X), 12))
    for _ in range(30):
        x12[:, 1:10] = batch.observe()
        batch.step(cfg.action_from_controls(controls(LEARNED, x12, P.to_array())))
    res = simulate(X, LEARNED, world=world, dt=DT, horizon=30 * PERIOD)
    assert np.abs(batch.states - res.final_state).max() < 1e-8
    nominal = simulate(X, LEARNED, dt=DT, horizon=30 * PERIOD)
    assert np.abs(batch.states - nominal.final_state).max() > 1e-4
    with pytest.raises(ValueError, match="whole number of control_dt"):
        HopperEnvConfig(control_dt=PERIOD, sim_dt=DT, world=World(delay=0.015))


def test_noisy_states_is_the_kernels_noise() -> None:
    got = noisy_states(X, X, np.full(len(X), 7), NOISE.seed, NOISE.deviations())
    np.testing.assert_array_equal(got, X + NOISE.deviations() * _normals(NOISE, X, 7))


# --------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("integrator", ["rk4", "adaptive"])
def test_batch_layout_and_threads_do_not_change_the_noise(integrator: str) -> None:
    world = World(sensor_noise=SensorNoise(2.0, seed=4), delay=PERIOD)
    kw = {"world": world, "dt": DT, "horizon": 0.6, "integrator": integrator}
    one = simulate(X, LEARNED, threads=1, **kw)
    two = simulate(X, LEARNED, threads=2, **kw)
    order = np.array([4, 1, 5, 0, 3, 2])
    shuffled = simulate(X[order], LEARNED, threads=2, **kw)
    assert _same_bits(one, two)
    np.testing.assert_array_equal(shuffled.final_state, one.final_state[order])
    for b in (0, 3):
        single = simulate(X[b], LEARNED, **kw)
        np.testing.assert_array_equal(single.final_state, one.final_state[b])


# --------------------------------------------------------------------------- refusals


def test_controllers_that_are_not_sampled_are_refused() -> None:
    for c in (RaibertController(), controller_by_name("paper-learned", None)):
        for w in (World(sensor_noise=NOISE), World(delay=0.01)):
            with pytest.raises(ValueError, match=r"needs a sampled controller"):
                simulate(X[0], c, world=w, dt=DT, horizon=0.1)
        with pytest.raises(ValueError, match=r"needs a sampled controller"):
            simulate(X[0], c, packed=pack(P, World(delay=0.01)), dt=DT, horizon=0.1)
    with pytest.raises(ValueError, match="whole number of the controller's control period"):
        simulate(X[0], LEARNED, world=World(delay=0.015), dt=DT, horizon=0.1)
    # A sampled Raibert controller may have them.
    simulate(X[0], RaibertController(control_period=0.01), world=World(delay=0.01), dt=DT,
             horizon=0.1)  # fmt: skip


def test_parsing_and_validation() -> None:
    assert parse_obs_noise("2") == SensorNoise(2.0, seed=0)
    assert parse_obs_noise("0.5,seed=7") == SensorNoise(0.5, seed=7)
    bad_texts = [("x", "not a number"), ("1,seed=x", "not an integer"),
                 ("1,sed=3", "SCALE[,seed=S]"), ("-1", ">= 0"), ("1,seed=-2", "2**53")]  # fmt: skip
    for bad, text in bad_texts:
        with pytest.raises(ValueError, match=re.escape(text)):
            parse_obs_noise(bad)
    with pytest.raises(ValueError, match="delay"):
        World(delay=-0.01)


# --------------------------------------------------------------------------- command line

DROP = ["--body-angle", "0.3", "--hip-angle", "-0.6", "--horizon", "0.5", "--dt", "5e-4"]


def test_cli_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    line = _fails(capsys, ["simulate", "--controller", "raibert", *DROP, "--obs-noise", "1"],
                  "--obs-noise", "needs a sampled controller")  # fmt: skip
    assert line == (
        "hopper simulate: error: --obs-noise 1: needs a sampled controller (control_period > 0)"
        "; raibert evaluates at every stage"
    )
    _fails(capsys, ["evaluate", "--controller", "paper-learned", "--n", "2", "--delay", "0.01"],
           "--delay", "needs a sampled controller")  # fmt: skip
    _fails(capsys, ["simulate", "--controller", "learned", *DROP, "--delay", "0.015"],
           "--delay", "must be a whole number of learned's control period 0.01 s")  # fmt: skip
    _fails(capsys, ["simulate", "--controller", "learned", *DROP, "--obs-noise", "a"],
           "--obs-noise", "not a number")  # fmt: skip
    _fails(capsys, ["simulate", "--controller", "learned", *DROP, "--delay", "-1"],
           "--delay", "must be >= 0")  # fmt: skip
    ceiling = ["ceiling", "--controller", "learned", "--obs-noise", "1", "--out", str(tmp_path)]
    _fails(capsys, ceiling, "--obs-noise", "not supported by hopper ceiling")
    _fails(capsys, ["train", "--delay", "0.01", "--out", str(tmp_path / "t")], "--delay",
           "not supported")  # fmt: skip


def test_cli_records_the_sensing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    argv = ["simulate", "--controller", "learned", *DROP, "--obs-noise", "2,seed=9", "--delay",
            "0.02", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert "obs-noise x2 (seed 9), delay 20 ms" in capsys.readouterr().out
    world = json.loads((out / "config.json").read_text())["world"]
    assert world["sensor_noise"] == {"scale": 2.0, "seed": 9, "std": list(SensorNoise().std)}
    assert world["delay"] == 0.02
