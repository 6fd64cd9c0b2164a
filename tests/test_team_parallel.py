"""The PettingZoo ParallelEnv of the team lift: the API test, and the agents' view of the team
env (each agent's observation is its slice, the reward is shared, the step is the team's)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

import gymnasium as gym  # noqa: E402
from pettingzoo.test import parallel_api_test  # noqa: E402

import slungload_gym.team as team  # noqa: E402

UNEQUAL = dict(num_quads=3, quad_masses=(1.0, 1.4, 1.8), cable_lengths=(0.7, 0.9, 1.2), load_mass=0.6)


@pytest.mark.parametrize("options", [UNEQUAL, dict(num_quads=2, attitude_gain=5.0), dict(num_quads=1)])
def test_parallel_api(options):
    parallel_api_test(team.parallel_env(max_episode_steps=60, **options), num_cycles=200)


def test_agents_see_their_slice_and_share_the_reward():
    env = team.parallel_env(**UNEQUAL)
    ref = gym.make("slungload_gym/SlungLoadTeam-v0", **UNEQUAL).unwrapped
    obs, infos = env.reset(seed=4)
    team_obs, _ = ref.reset(seed=4)
    f = ref.formation
    for i, agent in enumerate(env.possible_agents):
        assert np.array_equal(obs[agent], np.concatenate([team_obs[0:6], team_obs[6 + 6 * i:12 + 6 * i],
                                                          f[i].astype(np.float32)]))
    rng = np.random.default_rng(0)
    for _ in range(20):
        joint = rng.uniform(-0.2, 0.2, size=(3, 3)).astype(np.float32)
        obs, rewards, terms, truncs, infos = env.step({a: joint[i] for i, a in enumerate(env.agents)})
        team_obs, reward, term, _, info = ref.step(joint)
        assert np.array_equal(env.state(), team_obs) and np.array_equal(env.team.state, ref.state)
        assert all(r == reward for r in rewards.values()) and all(t == term for t in terms.values())
        assert infos["quad_2"]["agent_tension"] == info["tension"][2]
        if term:
            break


def test_missing_agent_action_is_named():
    env = team.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="quad_2"):
        env.step({"quad_0": np.zeros(3), "quad_1": np.zeros(3)})
