"""The environment's start curriculum: a share of the drops near upside down."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from hopper.gym import HopperEnvConfig, RaibertHopperEnv
from hopper.gym.env import draw_episode
from hopper.initial_conditions import HIP_ANGLE_RANGE, sample_angles
from hopper.params import ModelParams
from hopper.rl.ppo import PPOSettings, _env_config


def _angles(config: HopperEnvConfig, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = [draw_episode(config, None, rng, ModelParams())[1:3] for _ in range(n)]
    return np.array(out)


def test_no_curriculum_draws_the_papers_distribution_unchanged() -> None:
    # hard_starts = 0 consumes the generator as before: the same angles as sample_angles.
    got = _angles(HopperEnvConfig(), 50, seed=4)
    rng = np.random.default_rng(4)
    want = np.array([[float(a[0]) for a in sample_angles(1, rng)] for _ in range(50)])
    np.testing.assert_array_equal(got, want)


def test_every_curriculum_start_lies_beyond_the_angle() -> None:
    got = _angles(HopperEnvConfig(hard_starts=1.0, hard_start_angle=2.0), 400, seed=1)
    phi, alpha = got[:, 0], got[:, 1]
    assert np.all(np.abs(phi) >= 2.0) and np.all(np.abs(phi) <= math.pi)
    assert np.all((alpha >= HIP_ANGLE_RANGE[0]) & (alpha <= HIP_ANGLE_RANGE[1]))
    assert 150 < np.count_nonzero(phi > 0) < 250  # both signs, about equally


def test_a_share_of_the_starts_follows_the_curriculum() -> None:
    got = _angles(HopperEnvConfig(hard_starts=0.5, hard_start_angle=2.5), 2000, seed=2)
    beyond = np.abs(got[:, 0]) >= 2.5
    # Expected share: 0.5 + 0.5 (pi - 2.5) / pi ~ 0.60; binomial sd at n = 2000 ~ 0.011.
    expected = 0.5 + 0.5 * (math.pi - 2.5) / math.pi
    assert abs(beyond.mean() - expected) < 0.04


def test_pinned_starts_ignore_the_curriculum_and_settings_are_checked() -> None:
    env = RaibertHopperEnv(config=HopperEnvConfig(hard_starts=1.0))
    _, info = env.reset(seed=0, options={"body_angle": 0.1, "hip_angle": 0.0})
    assert info["body_angle"] == 0.1
    with pytest.raises(ValueError, match=r"hard_starts=1\.5 must be a share"):
        HopperEnvConfig(hard_starts=1.5)
    with pytest.raises(ValueError, match=r"hard_start_angle=4\.0"):
        HopperEnvConfig(hard_start_angle=4.0)
    cfg = _env_config(PPOSettings(hard_starts=0.3, hard_start_angle=1.8))
    assert (cfg.hard_starts, cfg.hard_start_angle) == (0.3, 1.8)
    assert cfg.to_dict()["hard_starts"] == 0.3
