"""The team scenarios of the benchmark suite (issue 22, Baselines): seeds, determinism, the
evaluated reference against an independent rollout, the team readings of the metrics, and the
documented rows against the shipped results."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from slungload_baselines.evaluate import ObservationMismatch, load_policy
from slungload_baselines.suite import (EPISODES, HELD_OUT_SEED_MIN, SUITE, TEAM_SUITE, TRAINING_SEED_RANGE,
                                       VALIDATION_SEED_RANGE, get_scenario)
from slungload_baselines.team_suite import evaluate_team_scenario
from slungload_gym.team.control import TeamController


def _short(name: str, steps: int, **kwargs) -> "object":
    scenario = TEAM_SUITE[name]
    return replace(scenario, env_kwargs={**scenario.env_kwargs, "max_episode_steps": steps, **kwargs})


def test_team_seeds_follow_the_suite_rule_and_are_held_out():
    assert list(SUITE) == ["hover", "hover-lag", "unknown-mass", "square", "impulse", "battery-drain", "circle"]
    for k, scenario in enumerate([*SUITE.values(), *TEAM_SUITE.values()]):
        assert scenario.seeds == tuple(range((k + 1) * 100_000, (k + 1) * 100_000 + EPISODES)), scenario.name
        assert min(scenario.seeds) >= HELD_OUT_SEED_MIN > max(TRAINING_SEED_RANGE[1], VALIDATION_SEED_RANGE[1])
    for name, scenario in TEAM_SUITE.items():
        assert scenario.is_team and get_scenario(name) is scenario
        env = scenario.make_env()
        assert env.unwrapped.num_quads == 3 and env.action_space.shape == (3, 3)
        env.close()
    assert not any(s.is_team for s in SUITE.values())
    from pathlib import Path

    from slungload_train.ship import check_seed_ranges, seed_ranges

    team_seeds = {s for sc in TEAM_SUITE.values() for s in sc.seeds}
    for side in sorted((Path(__file__).resolve().parents[1] / "baselines" / "checkpoints").glob("team-*.json")):
        meta = json.loads(side.read_text())
        check_seed_ranges(meta)
        assert all(not team_seeds & set(range(lo, hi + 1)) for lo, hi in seed_ranges(meta).values()), side.name


def test_team_unknown_mass_controller_assumes_the_nominal_mass():
    env = TEAM_SUITE["team-unknown-mass"].make_env()
    masses = []
    for seed in TEAM_SUITE["team-unknown-mass"].seeds[:20]:
        env.reset(seed=seed)
        masses.append(env.unwrapped.load_mass)
    assert TeamController.from_env(env).load_mass == 0.145
    assert 0.05 <= min(masses) and max(masses) <= 0.40 and np.ptp(masses) > 0.1
    env.close()


def test_team_episodes_are_deterministic_and_batched_equals_sequential():
    """Also with a sub-env that ends first: seed 1 000 094's cable goes slack at the first step."""
    policy = load_policy("reference")
    scenario = _short("team-unknown-mass", 120)
    seeds = [scenario.seeds[0], scenario.seeds[94], scenario.seeds[1]]
    first = evaluate_team_scenario(policy, scenario, seeds=seeds, batched=False)
    again = evaluate_team_scenario(policy, scenario, seeds=seeds, batched=False)
    batched = evaluate_team_scenario(policy, scenario, seeds=seeds)
    assert [s for s, _ in first] == [s for s, _ in batched] == seeds
    assert first[1][1].termination == "slack_cable" and first[1][1].length == 1
    for (_, a), (_, b), (_, c) in zip(first, again, batched):
        assert a == b  # same seed, same episode, bit for bit
        for key, value in a.as_dict().items():
            assert c.as_dict()[key] == (value if isinstance(value, str) else pytest.approx(value, rel=1e-12, abs=1e-12))
    assert len({m.episode_return for _, m in first}) == 3  # the seeds draw different episodes


def test_evaluated_reference_return_matches_an_independent_rollout():
    """The mean return of the evaluator equals a hand-written loop of TeamController through the env."""
    scenario = _short("team-hover", 150)
    results = evaluate_team_scenario(load_policy("reference"), scenario, 3)
    env = scenario.make_env()
    base = env.unwrapped
    controller = TeamController.from_env(env)
    returns = []
    for seed in scenario.seeds[:3]:
        obs, _ = env.reset(seed=seed)
        xi, total, done = 0.0, 0.0, False
        while not done:
            force = controller.force_from_observation(np.asarray(obs, dtype=np.float64), xi)
            xi -= base.config.dt * float(obs[2])  # ξ̇ = −e_z (E6)
            obs, reward, terminated, truncated, _ = env.step(base.action_from_force(force).astype(np.float32))
            total += reward
            done = terminated or truncated
        returns.append(total)
    env.close()
    assert np.mean([m.episode_return for _, m in results]) == pytest.approx(np.mean(returns), rel=1e-12)
    assert all(m.length == 150 for _, m in results)


def test_team_metrics_vanish_at_the_formation_equilibrium():
    """Started at rest in the formation on the target, the team's resultant force is (Σ M_i + m) g e3
    and every cable lies along its formation direction: effort, swing and error are zero, so the
    metrics read the resultant and the formation, not one quadrotor or the vertical (float64
    observations: a float32 n_i alone puts arccos 0.01° off)."""
    rest = {"initial_position_range": 0.0, "initial_velocity_range": 0.0, "observation_dtype": np.float64}
    scenario = _short("team-hover", 60, initial_swing_range=0.0, **rest)
    (_, m), = evaluate_team_scenario(load_policy("reference"), scenario, 1)
    assert m.rmse < 1e-8 and m.max_swing_deg < 1e-5 and m.effort < 1e-12  # |Σu_i − (ΣM_i + m)g e3| < 1e-6 N
    assert m.mean_force == pytest.approx((3 * 1.442 + 0.145) * 9.81, rel=1e-9)
    tilted = _short("team-hover", 60, initial_swing_range=0.2, **rest)
    (_, swung), = evaluate_team_scenario(load_policy("reference"), tilted, 1)
    assert swung.max_swing_deg > 1.0 and swung.effort > 1e-4


def test_single_quadrotor_policies_are_refused_on_team_scenarios():
    from pathlib import Path

    from slungload_baselines.evaluate import evaluate

    checkpoint = Path(__file__).resolve().parents[1] / "baselines" / "checkpoints" / "apg_hover_s0.zip"
    policy = load_policy(str(checkpoint))
    with pytest.raises(ObservationMismatch, match="team"):
        evaluate_team_scenario(policy, _short("team-hover", 5), 1)
    result = evaluate([policy], [_short("team-hover", 5)], 1, log=lambda *_: None)
    assert result["skipped"] and not result["summaries"]


def test_evaluate_cli_runs_a_team_scenario(tmp_path):
    from slungload_baselines.evaluate import main

    assert main(["--suite", "team-hover", "--episodes", "2", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [s["scenario"] for s in summary["summaries"]] == ["team-hover"]
    assert summary["scenarios"]["team-hover"]["seeds"] == [800_000, 800_001]


def test_documented_team_rows_are_the_shipped_results():
    """docs/results.md's 'team' block is what ``python -m slungload_train.team_baselines`` writes
    from the stored JSON; stored episodes reproduce (two of team-hover, one of team-unknown-mass;
    team-square's 3000-step episode is left to the regeneration command, for the test's time)."""
    pytest.importorskip("rliable")
    from slungload_train.ship import END, generated_block
    from slungload_train.team_baselines import RESULTS_PAGE, TEAM_BEGIN, TEAM_RESULTS, team_policies, team_table

    stored = json.loads(TEAM_RESULTS.read_text())
    block = generated_block(RESULTS_PAGE.read_text(), "team", TEAM_BEGIN, END)
    assert block.strip() == team_table(stored).strip()
    policies = [load_policy(spec) for spec in team_policies()]
    assert {(s["policy"], s["scenario"], s["episodes"]) for s in stored["summaries"]} == \
        {(p.label, name, EPISODES) for p in policies for name in TEAM_SUITE}
    checks = [(policies[0], "team-hover", (0, 57)), (policies[0], "team-unknown-mass", (94,))]
    checks += [(p, "team-hover", (3,)) for p in policies[1:2]]
    for policy, name, picks in checks:
        scenario, episodes = TEAM_SUITE[name], stored["episode_metrics"][policy.label][name]
        for k, (seed, m) in zip(picks, evaluate_team_scenario(policy, scenario, seeds=[scenario.seeds[k] for k in picks])):
            for key in ("rmse", "final_error", "effort", "episode_return", "success"):
                assert getattr(m, key) == pytest.approx(episodes[key][k], rel=1e-9, abs=1e-12), (policy.label, seed, key)


def test_untrained_team_apg_policy_is_the_reference_and_one_window_trains():
    """The residual's last layer starts at zero: the policy's actions are the reference's (the same
    law on torch tensors); one window of the differentiable engine gives a finite loss and moves it."""
    torch = pytest.importorskip("torch")
    from slungload_baselines.team_suite import TeamReferencePolicy
    from slungload_train.team_apg import TeamAPGPolicy, train_team_apg

    torch.set_num_threads(1)
    env = TEAM_SUITE["team-hover"].make_env()
    obs = np.stack([env.reset(seed=s)[0] for s in (800_000, 800_001, 800_002)])
    xi = np.array([0.0, 0.3, -0.2])
    reference = TeamReferencePolicy.from_env(env)
    want, want_xi = reference.predict(obs, state=xi)
    got, got_xi = TeamAPGPolicy("team-hover").predict(obs, state=xi)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)  # float32 actions of one float64 law
    np.testing.assert_allclose(got_xi, want_xi, rtol=1e-15, atol=0)
    policy, record = train_team_apg("team-hover", 0, iterations=2, n_envs=4, horizon=4, learning_rate=1e-2,
                                    log=lambda *_: None)
    assert np.all(np.isfinite(record["window_rewards"])) and record["timesteps"] == 32
    moved, _ = policy.predict(obs, state=xi)
    assert np.max(np.abs(moved - want)) > 1e-4
    env.close()
