"""Residual PPO on the centralised team env (issue 22, Baselines; train/team_ppo.py): a zero
residual is the reference team law, the wrapper's ξ and autoreset follow the reference's, bad
inputs are refused by name, a short run trains, saves and loads, and the shipped checkpoints
reproduce their documented episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from slungload_baselines.evaluate import load_policy  # noqa: E402
from slungload_baselines.suite import TEAM_SUITE  # noqa: E402
from slungload_baselines.team_suite import TeamReferencePolicy, evaluate_team_scenario  # noqa: E402
from slungload_train.team_ppo import TeamResidual, TeamResidualVectorWrapper  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_zero_residual_is_the_reference_team_law_and_the_bound_scales_the_force():
    env = TEAM_SUITE["team-hover"].make_env()
    obs = np.stack([env.reset(seed=s)[0] for s in (800_000, 800_001, 800_002)]).astype(np.float64)
    xi = np.array([0.0, 0.3, -0.2])
    want, want_xi = TeamReferencePolicy.from_env(env).predict(obs, state=xi)
    residual = TeamResidual(env, residual_bound=1.5)
    np.testing.assert_array_equal(residual.env_action(obs, xi, np.zeros((3, 9))), want)
    np.testing.assert_array_equal(residual.advance(obs, xi), want_xi)
    # a residual of +1 on quadrotor 1's z component adds 1.5 N to that force alone
    push = np.zeros((3, 9))
    push[:, 5] = 1.0
    base = env.unwrapped
    delta = base.force_from_action(residual.env_action(obs, xi, push)) - base.force_from_action(want)
    expected = np.zeros((3, 3, 3))
    expected[:, 1, 2] = 1.5
    np.testing.assert_allclose(delta, expected, atol=1e-5)  # float32 actions
    features = residual.observe(obs, xi)
    assert features.shape == (3, 24 + 9 + 1) and residual.agent_observation_space.contains(features[0])
    np.testing.assert_allclose(features[:, 24:33], np.clip(want.reshape(3, 9), -1, 1), atol=1e-7)
    gains = residual.controller.gains
    np.testing.assert_allclose(features[:, 33], gains.ki_z / gains.sigma_i_z * xi, rtol=1e-6)
    env.close()


def test_wrapper_with_zero_residual_flies_the_reference_through_an_autoreset():
    """Zero actions through the wrapper = the reference on the bare vector env, step for step,
    across the episode boundary (ξ restarts at 0; final_obs rows carry the finished episode's ξ)."""
    n, steps = 3, 12
    scenario = TEAM_SUITE["team-hover"]
    wrapped = TeamResidualVectorWrapper(scenario.make_vec_env(n, autoreset_mode="same_step", max_episode_steps=5))
    bare = scenario.make_vec_env(n, autoreset_mode="same_step", max_episode_steps=5)
    reference = TeamReferencePolicy.from_env(bare.unwrapped)
    agent_obs, _ = wrapped.reset(seed=7)
    obs, _ = bare.reset(seed=7)
    xi, start = None, np.ones(n, dtype=bool)
    for t in range(steps):
        np.testing.assert_array_equal(agent_obs[:, :24], obs.astype(np.float32))
        action, xi = reference.predict(obs, state=xi, episode_start=start)
        agent_obs, reward_w, term_w, trunc_w, info_w = wrapped.step(np.zeros((n, 9), np.float32))
        obs, reward, term, trunc, info = bare.step(action)
        np.testing.assert_array_equal(reward_w, reward)
        np.testing.assert_array_equal(term_w | trunc_w, term | trunc)
        start = term | trunc
        if start.any():
            assert t in (4, 9) and start.all()
            final = np.stack(list(info_w["final_obs"]))
            np.testing.assert_array_equal(final[:, :24], np.stack(list(info["final_obs"])).astype(np.float32))
            np.testing.assert_allclose(final[:, 33], wrapped.residual.xi_scale * xi, rtol=1e-6)
            np.testing.assert_array_equal(wrapped.xi, 0.0)
    wrapped.close()
    bare.close()


def test_bad_residual_inputs_are_refused_by_name():
    env = TEAM_SUITE["team-hover"].make_env()
    with pytest.raises(ValueError, match="residual_bound"):
        TeamResidual(env, residual_bound=-1.0)
    with pytest.raises(ValueError, match="residual_bound"):
        TeamResidual(env, residual_bound=float("nan"))
    residual = TeamResidual(env)
    obs = env.reset(seed=0)[0][None].astype(np.float64)
    with pytest.raises(ValueError, match="residual"):
        residual.env_action(obs, np.zeros(1), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="residual"):
        residual.env_action(obs, np.zeros(1), np.full((1, 9), np.nan))
    with pytest.raises(ValueError, match="SAME_STEP"):
        TeamResidualVectorWrapper(TEAM_SUITE["team-hover"].make_vec_env(2, autoreset_mode="next_step"))
    env.close()


def test_a_short_run_trains_saves_and_loads_as_a_team_policy(tmp_path):
    import torch

    from slungload_train.ship import shipped_checkpoints
    from slungload_train.team_ppo import HYPERPARAMS, save_team_ppo_policy, train_team_ppo

    hp = {**HYPERPARAMS, "n_steps": 16, "batch_size": 16, "n_epochs": 1}
    model, record = train_team_ppo("team-hover", 3, timesteps=32, n_envs=2, hyperparams=hp, log=lambda *_: None)
    assert record["timesteps"] == 32 and record["seed"] == 3
    again, _ = train_team_ppo("team-hover", 3, timesteps=32, n_envs=2, hyperparams=hp, log=lambda *_: None)
    for (name, a), (_, b) in zip(model.policy.state_dict().items(), again.policy.state_dict().items()):
        assert torch.equal(a, b), name  # same seed, same training, bit for bit
    init, _ = train_team_ppo("team-hover", 3, timesteps=16, n_envs=1, hyperparams={**hp, "n_steps": 16},
                             log=lambda *_: None)
    assert not torch.equal(init.policy.action_net.weight, model.policy.action_net.weight)  # a different run differs
    path = save_team_ppo_policy(model, record, tmp_path)
    assert path.name == "team-ppo-residual_team-hover_s3.zip"
    assert shipped_checkpoints(tmp_path) == []  # not a single-quadrotor checkpoint for the suite tables
    policy = load_policy(str(path))
    assert policy.label == "team-ppo-residual_team-hover_s3" and policy.meta["algo"] == "team-ppo"
    env = TEAM_SUITE["team-hover"].make_env()
    obs = np.stack([env.reset(seed=s)[0] for s in (10_000, 10_001)])
    xi = np.array([0.1, -0.1])
    agent_obs = policy.model.residual.observe(obs.astype(np.float64), xi)
    residual, _ = model.predict(agent_obs, deterministic=True)  # SB3's float32 mean
    np.testing.assert_allclose(policy.model.residual_action(agent_obs), residual, rtol=0, atol=1e-6)
    assert np.max(np.abs(residual)) > 1e-4  # a residual that is not zero was compared
    action, xi_next = policy.model.predict(obs, state=xi)
    np.testing.assert_array_equal(action, policy.model.residual.env_action(obs, xi, policy.model.residual_action(agent_obs)))
    np.testing.assert_array_equal(xi_next, xi - env.unwrapped.config.dt * obs[:, 2].astype(np.float64))
    env.close()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shipped_checkpoint_reproduces_its_documented_episodes(seed):
    """Three held-out team-hover episodes of a shipped checkpoint, re-run, equal the stored ones
    (1e-9) that docs/results.md's team rows summarise (tests/test_team_baselines.py checks the
    block against the stored JSON)."""
    from slungload_train.team_baselines import RESULTS_PAGE, TEAM_RESULTS

    label = f"team-ppo-residual_team-hover_s{seed}"
    path = TEAM_RESULTS.parent / f"{label}.zip"
    stored = json.loads(TEAM_RESULTS.read_text())["episode_metrics"][label]["team-hover"]
    assert f"| team-hover | {label} | episodes | 100 |" in RESULTS_PAGE.read_text()
    scenario, picks = TEAM_SUITE["team-hover"], (0, 41, 99)
    results = evaluate_team_scenario(load_policy(str(path)), scenario, seeds=[scenario.seeds[k] for k in picks])
    for k, (_, m) in zip(picks, results):
        for key in ("rmse", "final_error", "effort", "episode_return", "success", "settling_time"):
            assert getattr(m, key) == pytest.approx(stored[key][k], rel=1e-9, abs=1e-12), (label, k, key)
