"""Training smoke runs and the shipped checkpoints' documented metrics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from slungload_baselines.evaluate import evaluate_scenario, evaluate_scenario_batched, load_policy  # noqa: E402
from slungload_baselines.suite import get_scenario  # noqa: E402
from slungload_gym.wrappers import ResidualPaperControlWrapper  # noqa: E402
from slungload_train.train import load_hyperparams, main  # noqa: E402

CHECKPOINTS = Path(__file__).resolve().parents[1] / "baselines" / "checkpoints"
RESULTS = CHECKPOINTS / "results.json"


def test_hyperparameter_resolution_order(tmp_path):
    yml = tmp_path / "ppo.yml"
    yml.write_text("default: {a: 1, b: 1, c: 1, d: 1}\ndefault-residual: {b: 2}\nfoo: {c: 3}\nfoo-residual: {d: 4}\n")
    assert load_hyperparams("ppo", "foo", True, yml) == {"a": 1, "b": 2, "c": 3, "d": 4}
    assert load_hyperparams("ppo", "foo", False, yml) == {"a": 1, "b": 1, "c": 3, "d": 1}
    assert load_hyperparams("ppo", "bar", False, yml) == {"a": 1, "b": 1, "c": 1, "d": 1}


def test_ppo_residual_smoke_run_saves_an_evaluable_model(tmp_path):
    argv = ["--algo", "ppo", "--residual", "--scenario", "hover-lag", "--seed", "0", "--timesteps", "256",
            "--n-envs", "4", "--eval-freq", "256", "--n-eval-episodes", "1", "--checkpoint-freq", "256",
            "--no-progress-bar", "--no-tensorboard", "--out", str(tmp_path)]
    assert main(argv) == 0
    run = tmp_path / "ppo-residual_hover-lag_s0"
    meta = json.loads((run / "model.json").read_text())
    assert meta["algo"] == "ppo" and meta["residual"] is True and meta["scenario"] == "hover-lag"
    assert meta["timesteps"] >= 256 and meta["wrapper_kwargs"]["residual_bound"] > 0
    assert (run / "monitor.csv").exists() and (run / "evaluations.npz").exists()
    assert (run / "learning_curve.png").stat().st_size > 1000
    policy = load_policy(str(run / "model.zip"))
    env, _ = policy.prepare(get_scenario("hover-lag").make_env())
    assert isinstance(env, ResidualPaperControlWrapper)  # residual models get their wrapper back
    [(seed, metrics)] = evaluate_scenario(policy, get_scenario("hover-lag"), episodes=1)
    assert metrics.length > 0


def test_sac_scratch_smoke_run(tmp_path):
    argv = ["--algo", "sac", "--scenario", "hover", "--seed", "1", "--timesteps", "300", "--eval-freq", "300",
            "--n-eval-episodes", "1", "--no-progress-bar", "--no-tensorboard", "--out", str(tmp_path)]
    assert main(argv) == 0
    policy = load_policy(str(tmp_path / "sac_hover_s1" / "model.zip"))
    assert policy.meta["algo"] == "sac" and not policy.residual


def test_bad_arguments_return_error_code(tmp_path):
    assert main(["--algo", "ppo", "--scenario", "nope", "--out", str(tmp_path), "--no-progress-bar"]) == 2
    with pytest.raises(SystemExit):
        main(["--algo", "a2c"])


def _shipped():
    if not RESULTS.exists():
        return []
    return json.loads(RESULTS.read_text())["checkpoints"]


SUBSET = 10  # episodes re-evaluated per checkpoint: every 10th of the 100 documented ones


@pytest.mark.parametrize("entry", _shipped(), ids=lambda e: e["file"])
def test_shipped_checkpoint_reproduces_documented_metrics(entry):
    """A subset of the held-out episodes, re-run batched, reproduces the stored per-episode values;
    the documented means are the means of all stored episodes (the full numbers: docs/results.md)."""
    scenario = get_scenario(entry["scenario"])
    assert entry["seeds"] == list(scenario.seeds) and len(entry["seeds"]) >= 100
    for key, documented in entry["metrics"].items():
        assert len(entry["episodes"][key]) == len(entry["seeds"])
        assert sum(entry["episodes"][key]) / len(entry["seeds"]) == pytest.approx(documented, rel=1e-12), key
    policy = load_policy(str(CHECKPOINTS / entry["file"]))
    step = len(entry["seeds"]) // SUBSET
    picked = entry["seeds"][::step][:SUBSET]
    results = evaluate_scenario_batched(policy, scenario, seeds=picked)
    assert [seed for seed, _ in results] == picked
    for k, (_, metrics) in enumerate(results):
        index = k * step
        for key in entry["metrics"]:
            assert getattr(metrics, key) == pytest.approx(entry["episodes"][key][index], rel=1e-4, abs=1e-4), \
                (entry["seeds"][index], key)
