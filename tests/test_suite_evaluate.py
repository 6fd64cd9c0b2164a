"""Benchmark suite definitions, metric definitions, and evaluation of the reference controller."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from slungload_baselines.evaluate import evaluate_scenario, load_policy, main
from slungload_baselines.metrics import EpisodeRecorder, summarize
from slungload_baselines.suite import HOVER_LAG_FACTOR, SUITE, UNKNOWN_MASS_RANGE, Scenario, get_scenario
from slungload_gym.analysis import closed_loop_jacobian
from slungload_gym.control import PaperGains
from slungload_gym.dynamics import SlungLoadParams


def _max_real_eig(k: float) -> float:
    return float(np.linalg.eigvals(closed_loop_jacobian(SlungLoadParams(), PaperGains(), attitude_gain=k)).real.max())


def test_required_scenarios_present_and_well_formed():
    required = {"hover", "hover-lag", "unknown-mass", "square", "impulse", "battery-drain", "circle"}
    assert required <= set(SUITE)
    for name, scenario in SUITE.items():
        assert scenario.name == name and isinstance(scenario, Scenario)
        assert len(set(scenario.seeds)) == len(scenario.seeds) >= 1
        with pytest.raises(Exception):
            scenario.env_kwargs["x"] = 1  # read-only
    all_seeds = [s for sc in SUITE.values() for s in sc.seeds]
    assert len(all_seeds) == len(set(all_seeds)), "scenarios must not share evaluation seeds"
    with pytest.raises(ValueError, match="unknown scenario"):
        get_scenario("nope")


@pytest.mark.parametrize("name", list(SUITE))
def test_each_scenario_env_builds_and_steps(name):
    env = SUITE[name].make_env()
    obs, info = env.reset(seed=SUITE[name].seeds[0])
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(np.zeros(3, np.float32))
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)
    env.close()


def test_hover_lag_gain_just_above_the_critical_gain_from_eigenvalues():
    k = SUITE["hover-lag"].make_kwargs()["attitude_gain"]
    # independent critical gain: bisection on the sign of max Re λ of the analysis Jacobian
    lo, hi = 0.5, 10.0
    assert _max_real_eig(lo) > 0 > _max_real_eig(hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _max_real_eig(mid) > 0 else (lo, mid)
    critical = 0.5 * (lo + hi)
    assert k > critical
    assert k == pytest.approx(HOVER_LAG_FACTOR * critical, rel=1e-3)
    assert _max_real_eig(k) < 0 < _max_real_eig(0.95 * critical)


def test_unknown_mass_range_exceeds_the_integral_reach_e8():
    scenario = SUITE["unknown-mass"]
    nominal = scenario.env_kwargs["nominal_params"]
    gains = PaperGains()
    reach = gains.sigma_i_z * (nominal.quad_mass + nominal.load_mass) / nominal.gravity  # |m − m̂| < reach
    low, high = scenario.env_kwargs["load_mass"]
    assert (low, high) == UNKNOWN_MASS_RANGE
    assert low < nominal.load_mass < high
    assert high - nominal.load_mass > 2 * reach  # a large part of the range is beyond the reach


def test_metrics_on_a_hand_made_episode():
    dt = 0.1
    rec = EpisodeRecorder(dt=dt, hover_force=10.0, success_threshold=0.1)
    errors = [0.5, 0.3, 0.05, 0.2, 0.05, 0.02, 0.01, 0.01, 0.01, 0.01, 0.01]  # 11 obs = 10 steps + final
    angle = math.radians(30.0)
    for k, e in enumerate(errors[:-1]):
        obs = np.zeros(12)
        obs[0] = e
        obs[6:9] = (math.sin(angle), 0.0, math.cos(angle)) if k == 0 else (0.0, 0.0, 1.0)
        rec.record(obs, (3.0, 0.0, 14.0), 1.0)
    final = np.zeros(12)
    final[0], final[8] = errors[-1], 1.0
    m = rec.finish(final, terminated=False)
    assert m.rmse == pytest.approx(math.sqrt(np.mean(np.square(errors))))
    assert m.settling_time == pytest.approx(4 * dt)  # last sample ≥ 0.1 m is index 3 (0.2 m)
    assert m.max_swing_deg == pytest.approx(30.0)
    assert m.rms_swing_deg == pytest.approx(math.sqrt(30.0 ** 2 / 11))
    assert m.effort == pytest.approx(3.0 ** 2 + 4.0 ** 2)
    assert m.mean_force == pytest.approx(math.hypot(3.0, 14.0))
    assert m.final_error == pytest.approx(np.mean(errors[-10:]))
    assert m.success == 1.0 and m.episode_return == 10.0 and m.length == 10
    never = EpisodeRecorder(dt=dt, hover_force=10.0, success_threshold=0.1)
    never.record(np.r_[1.0, np.zeros(7), 1.0, np.zeros(3)], (0, 0, 10), 0.0)
    m2 = never.finish(np.r_[1.0, np.zeros(7), 1.0, np.zeros(3)], terminated=True, termination="cable_angle")
    assert m2.settling_time == pytest.approx(dt) and m2.success == 0.0 and m2.terminated == 1.0
    s = summarize([m, m2])
    assert s["success"]["mean"] == 0.5


def test_reference_hovers_on_the_hover_scenario():
    results = evaluate_scenario(load_policy("reference"), get_scenario("hover"), episodes=2)
    assert len(results) == 2
    for _, m in results:
        values = [getattr(m, k) for k in ("rmse", "final_error", "max_swing_deg", "effort", "episode_return")]
        assert all(math.isfinite(v) for v in values)
        assert m.terminated == 0.0 and m.success == 1.0
        assert m.final_error < 0.05
        assert m.rmse < 0.5  # starts up to 0.5 m per axis away, converges within the 10 s


def test_evaluate_cli_writes_outputs(tmp_path, capsys):
    assert main(["--policy", "reference", "--suite", "hover", "--episodes", "1", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["summaries"][0]["scenario"] == "hover"
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 2
    assert "| hover | reference |" in capsys.readouterr().out
    assert main(["--policy", "reference", "--suite", "nope", "--out", str(tmp_path)]) == 2
    assert main(["--policy", str(tmp_path / "missing.zip"), "--suite", "hover", "--out", str(tmp_path)]) == 2
