"""Remark 2 / E8 through the public API: an unknown load mass is a real model mismatch.

``gym.make(id, load_mass=...)`` changes the true mass only; what the controller and the action
box assume (``nominal_params``) stays ``params`` (Section VII's m̂ = 0.145 kg), so the README's
"unknown load" example sags exactly as E8's analytic steady state predicts.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import slungload_gym
from slungload_baselines.reference import ReferencePolicy
from slungload_baselines.reproduce import unknown_mass_steady_state
from slungload_gym import SlungLoadParams, SlungLoadVectorEnv
from slungload_gym.dynamics import hover_state

HOVER_ID = next(iter(slungload_gym.ENV_IDS))
TARGET = (0.0, 0.0, 0.5)


@pytest.mark.parametrize("load_mass", [0.25, (0.05, 0.40), (0.2, 0.3)])
def test_nominal_params_ignore_the_true_mass_draw(load_mass):
    env = gym.make(HOVER_ID, load_mass=load_mass)
    venv = SlungLoadVectorEnv(4, load_mass=load_mass)
    assert env.unwrapped.nominal_params == venv.nominal_params == SlungLoadParams()
    # ... and so does the action box: the same action gives the same force as without a load_mass.
    plain = gym.make(HOVER_ID)
    a = np.array([0.3, -0.7, 0.1])
    np.testing.assert_array_equal(env.unwrapped.force_from_action(a), plain.unwrapped.force_from_action(a))
    # An explicit nominal model still wins.
    custom = gym.make(HOVER_ID, load_mass=load_mass, nominal_params=SlungLoadParams(load_mass=0.3))
    assert custom.unwrapped.nominal_params.load_mass == 0.3


def test_readme_unknown_mass_example_sags_as_e8_predicts():
    """m = 0.25 kg against m̂ = 0.145 kg is beyond the integral's authority (E8): the load settles
    below the target where the saturated position term makes up the difference."""
    true_mass = 0.25
    env = gym.make(HOVER_ID, load_mass=true_mass, max_episode_steps=6000)
    policy = ReferencePolicy.from_env(env)
    assert policy.controller.load_mass == pytest.approx(0.145)
    obs, info = env.reset(seed=0, options={"state": hover_state(TARGET), "target": TARGET})
    assert info["load_mass"] == true_mass
    xi, start = None, True
    errors = []
    for _ in range(6000):  # 120 s
        action, xi = policy.predict(obs, state=xi, episode_start=start)
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated
        errors.append(obs[2])
    theory = unknown_mass_steady_state(true_mass, 0.145)
    assert not theory["within_authority"] and theory["height_error"] < -0.1
    assert np.mean(errors[-500:]) == pytest.approx(theory["height_error"], abs=0.01)
    assert xi > 10.0  # no anti-windup in (15): ξ keeps growing
