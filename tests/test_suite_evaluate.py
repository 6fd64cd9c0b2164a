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


# --- held-out seeds, batched evaluation, confidence intervals (issue 12) ----------------------------

from pathlib import Path  # noqa: E402

from slungload_baselines.evaluate import LoadedPolicy, evaluate_scenario_batched  # noqa: E402
from slungload_baselines.suite import (EPISODES, HELD_OUT_SEED_MIN, TRAINING_SEED_RANGE,  # noqa: E402
                                       VALIDATION_SEED_RANGE)

CHECKPOINTS = Path(__file__).resolve().parents[1] / "baselines" / "checkpoints"


def test_suite_seeds_are_held_out_from_training_and_validation():
    assert EPISODES >= 100
    for scenario in SUITE.values():
        assert scenario.num_episodes >= 100
        assert min(scenario.seeds) >= HELD_OUT_SEED_MIN
    assert TRAINING_SEED_RANGE[1] <= VALIDATION_SEED_RANGE[0] and VALIDATION_SEED_RANGE[1] <= HELD_OUT_SEED_MIN
    from slungload_train.ship import check_seed_ranges, seed_ranges

    sidecars = sorted(CHECKPOINTS.glob("*.json"))
    suite_seeds = {s for sc in SUITE.values() for s in sc.seeds}
    for side in sidecars:
        meta = json.loads(side.read_text())
        if "seed" not in meta:  # results.json, suite_results.json, aggregates.json
            continue
        check_seed_ranges(meta)
        used = seed_ranges(meta)
        for low, high in used.values():
            assert not suite_seeds & set(range(low, high + 1)), side.name
    # the training CLI's validation env: seed + 10 000 (train/train.py, train/sweep.py)
    train_src = (Path(__file__).resolve().parents[1] / "train" / "train.py").read_text()
    assert "eval_env.seed(args.seed + 10_000)" in train_src


def _assert_same_episodes(sequential, batched, return_rel=1e-12, rel=0.0):
    assert [s for s, _ in sequential] == [s for s, _ in batched]
    for (seed, a), (_, b) in zip(sequential, batched):
        da, db = a.as_dict(), b.as_dict()
        for key in da:
            if key == "termination":
                assert da[key] == db[key], (seed, key)
            elif key == "episode_return" or rel:
                assert db[key] == pytest.approx(da[key], rel=max(rel, return_rel) if key == "episode_return" else rel,
                                                abs=1e-12), (seed, key)
            else:
                assert da[key] == db[key], (seed, key, da[key], db[key])


@pytest.mark.parametrize("name", list(SUITE))
def test_batched_evaluation_equals_sequential_for_the_reference(name):
    """Same episodes, bit-identical metrics (the return to 1e-12: the vector env's reward uses numpy's
    exp, the single env's math.exp)."""
    episodes = 2 if name in ("square", "impulse") else 4
    policy = load_policy("reference")
    _assert_same_episodes(evaluate_scenario(policy, SUITE[name], episodes),
                          evaluate_scenario_batched(policy, SUITE[name], episodes))


class _ElementwisePolicy:
    """An SB3-like deterministic policy with no reductions over a row (so a batch computes exactly
    what single rows do): a = tanh(−0.8 e_p − 0.3 e_v + 0.5 · last three features)."""

    def __init__(self, dim):
        import gymnasium as gym

        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        o = np.asarray(obs, dtype=np.float64)
        return np.tanh(-0.8 * o[..., 0:3] - 0.3 * o[..., 3:6] + 0.5 * o[..., -3:]).astype(np.float32), None


@pytest.mark.parametrize("name", ["hover-lag", "unknown-mass", "impulse"])
@pytest.mark.parametrize("residual", [True, False])
def test_batched_evaluation_equals_sequential_for_a_model(name, residual):
    """The SB3 path (plain and residual: ResidualPaperControlWrapper vs its vector counterpart with the
    sidecar's wrapper kwargs) gives the same per-episode metrics."""
    dim = SUITE[name].make_env().observation_space.shape[0] + (4 if residual else 0)
    policy = LoadedPolicy(label="stub", kind="sb3", model=_ElementwisePolicy(dim),
                          meta={"residual": residual, "wrapper_kwargs": {"residual_bound": 2.0,
                                                                         "augment_observation": True}})
    episodes = 2 if name == "impulse" else 5
    _assert_same_episodes(evaluate_scenario(policy, SUITE[name], episodes),
                          evaluate_scenario_batched(policy, SUITE[name], episodes, batch_size=3))


def test_batched_evaluation_of_a_shipped_checkpoint_matches_sequential():
    """A real SB3 network: float32 matmuls round differently for 1 and N rows (MKL), so the metrics
    agree to ~1e-7 relative rather than bit for bit."""
    pytest.importorskip("stable_baselines3")
    policy = load_policy(str(CHECKPOINTS / "ppo-residual_hover-lag_s0.zip"))
    scenario = SUITE["hover-lag"]
    _assert_same_episodes(evaluate_scenario(policy, scenario, 3), evaluate_scenario_batched(policy, scenario, 3),
                          rel=1e-5)


def test_batched_evaluation_on_chosen_seeds():
    policy = load_policy("reference")
    scenario = SUITE["hover"]
    picked = [scenario.seeds[7], scenario.seeds[3]]
    batched = evaluate_scenario_batched(policy, scenario, seeds=picked)
    assert [s for s, _ in batched] == picked
    full = dict(evaluate_scenario_batched(policy, scenario, 8))
    for seed, m in batched:
        assert m == full[seed]


def test_evaluate_cli_reports_confidence_intervals_over_episodes(tmp_path, capsys):
    pytest.importorskip("rliable")
    assert main(["--policy", "reference", "--suite", "hover-lag", "--episodes", "20", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "CI over" in out and "over its episodes" in out
    row = next(line for line in out.splitlines() if line.startswith("| hover-lag | reference | episodes | 20 |"))
    cells = row.strip("|").split("|")
    point, low, high = (float(v) for v in cells[5].replace("[", " ").replace("]", " ").replace(",", " ").split())
    assert low < point < high  # the RMSE column: a real interval


def _synthetic_suite(rng):
    episodes = 100
    ref = {"rmse": rng.uniform(0.15, 0.35, episodes), "success": (rng.uniform(size=episodes) < 0.5).astype(float)}
    result = {"summaries": [{"policy": "reference", "group": "reference", "scenario": "hover-lag"}],
              "episode_metrics": {}, "scenarios": {}}
    members = {}
    for j, shift in enumerate((0.70, 0.72, 0.75)):
        members[f"algo_s{j}"] = {"rmse": ref["rmse"] * shift, "success": np.ones(episodes)}
        result["summaries"].append({"policy": f"algo_s{j}", "group": "algo", "scenario": "hover-lag"})
    for name, values in {"reference": ref, **members}.items():
        row = {k: rng.uniform(0, 1, episodes) for k in ("final_error", "settling_time", "effort")}
        row.update(values)
        row["episode_return"] = 500 - 100 * row["rmse"]
        result["episode_metrics"].setdefault(name, {})["hover-lag"] = {k: list(v) for k, v in row.items()}
    return result, ref, members


def test_suite_aggregates_with_rliable():
    pytest.importorskip("rliable")
    from slungload_baselines.aggregate import suite_aggregates

    result, ref, members = _synthetic_suite(np.random.default_rng(3))
    state = np.random.get_state()
    first = suite_aggregates(result, reps=300)
    assert json.dumps(first) == json.dumps(suite_aggregates(result, reps=300))  # seeded: reproducible
    assert all(a == b for a, b in zip(state[1], np.random.get_state()[1]))  # the global generator is restored
    groups = {g["group"]: g for g in first["groups"]}
    assert groups["reference"]["unit"] == "episodes" and groups["reference"]["n"] == 100
    assert groups["algo"]["unit"] == "seeds" and groups["algo"]["n"] == 3
    for g in groups.values():
        for metric in ("episode_return", "rmse", "success"):
            for stat in ("mean", "median", "iqm"):
                point, low, high = g["stats"][metric][stat]
                assert low <= point + 1e-12 and point <= high + 1e-12, (g["group"], metric, stat)
    point, low, high = groups["reference"]["stats"]["rmse"]["mean"]
    assert point == pytest.approx(ref["rmse"].mean()) and high - low > 0.01
    seed_means = [members[f"algo_s{j}"]["rmse"].mean() for j in range(3)]
    assert groups["algo"]["stats"]["rmse"]["mean"][0] == pytest.approx(np.mean(seed_means))
    assert groups["algo"]["stats"]["rmse"]["median"][0] == pytest.approx(np.median(seed_means))
    [comp] = first["comparisons"]
    assert comp["improvement"]["rmse"][0] == 1.0  # every seed's RMSE is below the reference's
    reduction = comp["rmse_reduction"]
    assert reduction["over_seeds"]["mean"][0] == pytest.approx(1 - np.mean([0.70, 0.72, 0.75]))
    low, high = reduction["over_seeds"]["mean"][1:]
    assert 1 - 0.75 - 1e-9 <= low <= high <= 1 - 0.70 + 1e-9  # a bootstrap over the three seeds
    assert reduction["over_episodes"][0] == pytest.approx(1 - np.mean([0.70, 0.72, 0.75]))


def test_iqm_equals_rliables():
    pytest.importorskip("rliable")
    from rliable import metrics as rly_metrics

    from slungload_baselines.aggregate import _iqm

    rng = np.random.default_rng(1)
    for n in (1, 3, 4, 5, 7, 100):
        x = rng.normal(size=(n, 1))
        assert _iqm(x) == pytest.approx(float(rly_metrics.aggregate_iqm(x)), rel=1e-12, abs=1e-15)


def test_published_tables_match_the_stored_results():
    """The generated table of docs/rl-baselines.md (it was the README's) is what ship --tables makes of
    the committed JSON."""
    from slungload_train.ship import TABLES_PAGE, generated_block, readme_table

    aggregates = json.loads((CHECKPOINTS / "aggregates.json").read_text())
    checkpoints = json.loads((CHECKPOINTS / "results.json").read_text())["checkpoints"]
    readme = TABLES_PAGE.read_text()
    block = generated_block(readme, "readme").strip()
    assert block == readme_table(aggregates, checkpoints).strip()
    suite_result = json.loads((CHECKPOINTS / "suite_results.json").read_text())
    for policy, by_scenario in suite_result["episode_metrics"].items():
        for scenario, values in by_scenario.items():
            assert len(values["rmse"]) == SUITE[scenario].num_episodes >= 100, (policy, scenario)


def test_ship_tables_regenerates_docs_blocks(tmp_path):
    pytest.importorskip("rliable")
    pytest.importorskip("matplotlib")
    import shutil

    from slungload_train.ship import BEGIN, END, tables

    dest = tmp_path / "checkpoints"
    dest.mkdir()
    for name in ("suite_results.json", "results.json"):
        shutil.copy(CHECKPOINTS / name, dest / name)
    docs = {}
    for name in ("readme", "results"):
        docs[name] = tmp_path / f"{name}.md"
        docs[name].write_text(f"intro\n{BEGIN.format(name=name)}\nold\n{END.format(name=name)}\noutro\n")
    aggregates = tables(dest, readme=docs["readme"], results_md=docs["results"], figures_dir=tmp_path / "figures",
                        reps=50)
    assert (dest / "aggregates.json").exists() and aggregates["reps"] == 50
    for name, text in ((n, p.read_text()) for n, p in docs.items()):
        assert text.startswith("intro\n") and text.endswith("outro\n") and "\nold\n" not in text
    shipped = json.loads((dest / "results.json").read_text())["checkpoints"]
    n_seeds = sum(e["group"] == "ppo-residual_hover-lag" for e in shipped)  # the group's shipped seeds
    assert f"| hover-lag | ppo-residual_hover-lag | {n_seeds} seeds |" in docs["readme"].read_text()
    results = docs["results"].read_text()
    assert "### Performance profiles" in results and "IQM" in results
    for png in ("profile_hover-lag.png", "profile_unknown-mass.png", "profile_suite.png"):
        assert (tmp_path / "figures" / png).stat().st_size > 10_000
        assert f"]({(tmp_path / 'figures' / png).as_posix()})" in results or f"figures/{png}" in results
