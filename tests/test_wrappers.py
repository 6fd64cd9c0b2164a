"""Residual wrapper: zero residual = the reference controller, bounds, single vs vector agreement."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import slungload_gym  # noqa: F401  (registers the ids)
from slungload_baselines.reference import ReferencePolicy
from slungload_gym.control import PaperController, PaperGains
from slungload_gym.dynamics import SlungLoadParams
from slungload_gym.wrappers import (AUGMENTED_FEATURES, ResidualPaperControlVectorWrapper,
                                    ResidualPaperControlWrapper)

HOVER = "slungload_gym/SlungLoad-v1"
CASES = [
    ({}, "instant thrust"),
    ({"attitude_gain": 2.5}, "attitude lag"),
    ({"load_mass": (0.05, 0.40), "nominal_params": SlungLoadParams()}, "unknown mass"),
]


def _reference_rollout(kwargs, seed, steps):
    env = gym.make(HOVER, **kwargs)
    policy = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=seed)
    state, start, trajectory, rewards = None, True, [obs], []
    for _ in range(steps):
        action, state = policy.predict(obs, state=state, episode_start=start)
        start = False
        obs, reward, terminated, truncated, _ = env.step(action)
        trajectory.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(trajectory), np.array(rewards), env.unwrapped.state


@pytest.mark.parametrize("kwargs,name", CASES, ids=[c[1] for c in CASES])
def test_zero_residual_reproduces_reference_policy(kwargs, name):
    steps = 300
    ref_obs, ref_rewards, ref_state = _reference_rollout(kwargs, 3, steps)
    env = ResidualPaperControlWrapper(gym.make(HOVER, **kwargs), residual_bound=2.0)
    obs, _ = env.reset(seed=3)
    base_dim = ref_obs.shape[1]
    assert obs.shape == (base_dim + AUGMENTED_FEATURES,)
    got_obs, got_rewards = [obs[:base_dim]], []
    for _ in range(len(ref_rewards)):
        obs, reward, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        got_obs.append(obs[:base_dim])
        got_rewards.append(reward)
    np.testing.assert_array_equal(np.array(got_obs), ref_obs)
    np.testing.assert_array_equal(np.array(got_rewards), ref_rewards)
    np.testing.assert_array_equal(env.unwrapped.state, ref_state)


def test_augmented_features_are_the_reference_force_and_scaled_integral():
    env = ResidualPaperControlWrapper(gym.make(HOVER), residual_bound=1.0)
    base = env.unwrapped
    controller = PaperController(PaperGains(), base.nominal_params)
    obs, _ = env.reset(seed=5)
    xi = 0.0
    gains = PaperGains()
    for _ in range(50):
        o = obs[:12].astype(np.float64)
        # independent: the controller on the observation parts, ξ integrated by hand (Euler, E6)
        u = controller.force(o[0:3], o[3:6], o[6:9], o[9:12], xi)
        np.testing.assert_allclose(obs[12:15], np.clip(base.action_from_force(u), -1, 1), atol=1e-6)
        assert obs[15] == pytest.approx(np.clip(gains.ki_z * xi / gains.sigma_i_z, -10, 10), abs=1e-6)
        obs, *_ = env.step(np.full(3, 0.3, np.float32))
        xi += base.dt * (-o[2])
    assert env.integral == pytest.approx(xi, rel=1e-12, abs=1e-15)
    assert env.observation_space.contains(obs)


def test_residual_bound_respected_and_exact_at_the_corners():
    bound = np.array([0.5, 1.0, 2.0])
    env = ResidualPaperControlWrapper(gym.make(HOVER), residual_bound=bound)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(100):
        action = rng.uniform(-3, 3, 3).astype(np.float32) if k % 2 else np.sign(rng.normal(size=3)).astype(np.float32)
        _, _, terminated, truncated, info = env.step(action)
        correction = info["applied_force"] - info["reference_force"]
        assert np.all(np.abs(correction) <= bound + 1e-12)
        np.testing.assert_allclose(correction, bound * np.clip(action, -1, 1), atol=1e-12)
        if terminated or truncated:
            env.reset()


def test_wrapper_sends_reference_plus_residual_to_the_base_env():
    sent = []

    class Spy(gym.Wrapper):
        def step(self, action):
            sent.append(np.array(action, dtype=np.float64))
            return self.env.step(action)

    env = ResidualPaperControlWrapper(Spy(gym.make(HOVER)), residual_bound=1.5)
    base = env.unwrapped
    env.reset(seed=1)
    for action in ([1, -1, 0.5], [0, 0, 0], [-0.2, 0.9, -1]):
        _, _, _, _, info = env.step(np.array(action, np.float32))
        expected = info["reference_force"] + 1.5 * np.array(action)
        np.testing.assert_allclose(base.force_from_action(sent[-1]), expected, rtol=1e-6, atol=1e-5)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="residual_bound"):
        ResidualPaperControlWrapper(gym.make(HOVER), residual_bound=-1.0)
    with pytest.raises(ValueError, match="residual_bound"):
        ResidualPaperControlWrapper(gym.make(HOVER), residual_bound=[1.0, np.nan, 1.0])
    env = ResidualPaperControlWrapper(gym.make(HOVER))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, np.float32))


def test_vector_wrapper_matches_single_wrappers_including_autoreset():
    num_envs, horizon, kwargs = 4, 40, {"attitude_gain": 3.0}
    singles = [ResidualPaperControlWrapper(gym.make(HOVER, max_episode_steps=horizon, **kwargs), residual_bound=2.0)
               for _ in range(num_envs)]
    first = [env.reset(seed=10 + i)[0] for i, env in enumerate(singles)]
    states = np.array([env.unwrapped.state for env in singles])
    vec = ResidualPaperControlVectorWrapper(
        gym.make_vec(HOVER, num_envs=num_envs, vectorization_mode="vector_entry_point",
                     max_episode_steps=horizon, autoreset_mode="same_step", **kwargs), residual_bound=2.0)
    obs, _ = vec.reset(seed=0, options={"state": states})
    np.testing.assert_allclose(obs, np.array(first), atol=1e-6)
    rng = np.random.default_rng(1)
    for t in range(horizon):
        actions = rng.uniform(-1, 1, (num_envs, 3)).astype(np.float32)
        obs, rewards, terminated, truncated, info = vec.step(actions)
        for i, env in enumerate(singles):
            o, r, term, trunc, single_info = env.step(actions[i])
            assert bool(terminated[i]) == term and bool(truncated[i]) == trunc
            assert rewards[i] == pytest.approx(r, rel=1e-9, abs=1e-12)
            np.testing.assert_allclose(info["applied_force"][i], single_info["applied_force"], rtol=1e-10, atol=1e-10)
            if term or trunc:
                # the finished episode's final obs is augmented like the single env's last obs ...
                np.testing.assert_allclose(np.asarray(info["final_obs"][i]), o, rtol=1e-6, atol=1e-6)
                # ... and the new episode starts with ξ = 0
                assert vec.integral[i] == 0.0
                fresh = vec._core.features(obs[i, :-AUGMENTED_FEATURES].astype(np.float64), 0.0)
                np.testing.assert_allclose(obs[i, -AUGMENTED_FEATURES:], fresh, atol=1e-7)
            else:
                np.testing.assert_allclose(obs[i], o, rtol=1e-6, atol=1e-6)
                assert vec.integral[i] == pytest.approx(env.integral, rel=1e-12, abs=1e-15)
        if np.any(terminated | truncated):
            break
    assert t == horizon - 1 or np.any(terminated)
    assert vec.single_observation_space.shape == singles[0].observation_space.shape
