"""Fuzzed invariants of the team env, as for the single env: random teams, options and actions;
every observation inside its space, reward and info finite, every cable at its length and
tangent while the episode runs, the terminations' codes the ones the state shows."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import slungload_gym  # noqa: F401

CODES = slungload_gym.TERMINATION_CODES


def random_options(rng):
    n = int(rng.integers(1, 5))
    options = dict(num_quads=n, quad_masses=tuple(rng.uniform(0.5, 3.0, size=n)),
                   cable_lengths=tuple(rng.uniform(0.3, 2.0, size=n)), load_mass=float(rng.uniform(0.05, 1.5)),
                   task=str(rng.choice(["hover", "square", "circle", "velocity"])),
                   wind_force=tuple(rng.normal(size=3) * 0.3), quad_wind_force=tuple(rng.normal(size=3) * 0.3))
    if rng.random() < 0.5:
        options["attitude_gain"] = (2.0, 12.0)
    if rng.random() < 0.3:
        options["observation_dtype"] = np.float64
    return options


@pytest.mark.parametrize("seed", range(12))
def test_fuzzed_invariants(seed):
    rng = np.random.default_rng(seed)
    options = random_options(rng)
    env = gym.make("slungload_gym/SlungLoadTeam-v0", **options).unwrapped
    n, lengths = options["num_quads"], np.array(options["cable_lengths"])
    obs, info = env.reset(seed=seed)
    for _ in range(150):
        action = np.clip(rng.normal(scale=0.5, size=(n, 3)), -1.0, 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert math.isfinite(reward) and 0.0 <= reward <= 1.0
        for key, value in info.items():
            assert np.all(np.isfinite(value)), key
        x = env.state
        d = x[6:6 + 3 * n].reshape(n, 3) - x[0:3]
        w = x[6 + 3 * n:6 + 6 * n].reshape(n, 3) - x[3:6]
        assert np.max(np.abs(np.linalg.norm(d, axis=1) - lengths)) <= 1e-12 * max(1.0, np.max(np.abs(x)))
        assert np.max(np.abs(np.sum(d * w, axis=1))) <= 1e-10 * max(1.0, np.max(np.abs(x)) ** 2)
        code = int(info["termination"])
        nz = d[:, 2] / lengths
        if code == CODES["slack_cable"]:
            assert np.min(info["tension"]) <= 0.0
        elif code == CODES["cable_angle"]:
            assert np.min(nz) < math.cos(env.config.termination.max_cable_angle)
        elif code == 0:
            assert np.all(info["tension"] > 0.0) and np.min(nz) >= math.cos(env.config.termination.max_cable_angle)
        if terminated:
            obs, info = env.reset()
