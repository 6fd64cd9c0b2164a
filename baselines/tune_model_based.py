"""Tune the LQR/MPC weights on validation seeds only: ``python -m slungload_baselines.tune_model_based``.

Stage 1 (LQR): a seeded Optuna TPE search (as ``slungload sweep``) over the diagonal weights of
:class:`~slungload_baselines.lqr.ModelBasedWeights` (log-uniform; R = effort·I fixed at
1e-2 N⁻², since only the ratio Q/R matters). A trial's value, minimised, is the mean over the
tuning scenarios of RMSE_LQR / RMSE_reference (the paper's controller on the same episodes) plus
the fraction of terminated episodes, so that every scenario weighs the same.
Stage 2 (MPC): the horizon H on a small grid with the stage-1 weights, same objective.

Episodes: seeds 10 000 + s, s = 0 … ``--episodes``−1 (the validation range of ``slungload train``,
disjoint from the suite's held-out seeds ≥ 100 000; a ValueError refuses anything else); the
square and the circle start at rest on their reference, so one episode each. Writes the chosen
weights to ``baselines/model_based_weights.json`` (which the policies load by default) with every
trial's parameters and value.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from slungload_baselines.evaluate import LoadedPolicy, evaluate_scenario_batched, load_policy
from slungload_baselines.lqr import WEIGHTS_PATH, ModelBasedWeights
from slungload_baselines.suite import HELD_OUT_SEED_MIN, VALIDATION_SEED_RANGE, get_scenario

__all__ = ["validation_seeds", "score", "main", "TUNING_SCENARIOS", "SEARCH_SPACE"]

TUNING_SCENARIOS = ("hover", "hover-lag", "unknown-mass", "square")  # impulse and circle left out: time (docs/results.md)
SINGLE_EPISODE = ("square", "circle")  # deterministic start: every episode is the same
#: name → (low, high), log-uniform
SEARCH_SPACE = {"position": (0.1, 100.0), "position_z": (0.1, 100.0), "velocity": (0.01, 10.0),
                "angle": (0.01, 100.0), "angle_rate": (0.001, 10.0), "thrust_angle": (0.001, 10.0),
                "integral": (0.01, 100.0)}
HORIZONS = (25, 50, 75)


def validation_seeds(count: int) -> list[int]:
    seeds = [VALIDATION_SEED_RANGE[0] + s for s in range(int(count))]
    if not seeds or seeds[-1] >= VALIDATION_SEED_RANGE[1] or seeds[-1] >= HELD_OUT_SEED_MIN:
        raise ValueError(f"episodes must give seeds inside the validation range {VALIDATION_SEED_RANGE}, got {count!r}")
    return seeds


def _run(policy: LoadedPolicy, scenario: str, episodes: int) -> tuple[float, float]:
    """(mean RMSE, terminated fraction) on the validation episodes of one scenario."""
    seeds = validation_seeds(1 if scenario in SINGLE_EPISODE else episodes)
    results = evaluate_scenario_batched(policy, get_scenario(scenario), seeds=seeds)
    return float(np.mean([m.rmse for _, m in results])), float(np.mean([m.terminated for _, m in results]))


def score(kind: str, weights: ModelBasedWeights, reference: dict[str, float], episodes: int,
          scenarios: Sequence[str] = TUNING_SCENARIOS) -> tuple[float, dict]:
    """The objective of the module docstring and the per-scenario (RMSE, terminated) values."""
    policy = LoadedPolicy(label=kind, kind=kind, meta={"group": kind, "weights": weights})
    per = {name: _run(policy, name, episodes) for name in scenarios}
    value = float(np.mean([rmse / reference[name] + term for name, (rmse, term) in per.items()]))
    return value, per


def tune(trials: int, episodes: int, seed: int, log=print) -> dict:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    reference = {name: _run(load_policy("reference"), name, episodes)[0] for name in TUNING_SCENARIOS}
    log(f"reference RMSE on the validation episodes: {reference}")
    history = []

    def objective(trial) -> float:
        params = {k: trial.suggest_float(k, lo, hi, log=True) for k, (lo, hi) in SEARCH_SPACE.items()}
        value, per = score("lqr", ModelBasedWeights(**params), reference, episodes)
        history.append({"trial": trial.number, "params": params, "value": value, "scenarios": per})
        log(f"  trial {trial.number:3d}: {value:.4f}  " + " ".join(f"{k} {v[0]:.3f}" for k, v in per.items()))
        return value

    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed))
    defaults = asdict(ModelBasedWeights())
    study.enqueue_trial({k: defaults[k] for k in SEARCH_SPACE})  # the untuned defaults as trial 0
    study.optimize(objective, n_trials=trials)
    best = ModelBasedWeights(**study.best_params)
    horizons = []
    for h in HORIZONS:
        value, per = score("mpc", replace(best, horizon=h), reference, max(episodes // 2, 1))
        horizons.append({"horizon": h, "value": value, "scenarios": per})
        log(f"  MPC H = {h}: {value:.4f}")
    chosen = min(horizons, key=lambda e: (round(e["value"], 4), e["horizon"]))
    return {"weights": asdict(replace(best, horizon=chosen["horizon"])), "best_lqr_value": study.best_value,
            "reference_rmse": reference, "trials": history, "horizons": horizons}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slungload_baselines.tune_model_based",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40, help="Optuna trials for the LQR weights")
    parser.add_argument("--episodes", type=int, default=16, help="validation episodes per random-start scenario")
    parser.add_argument("--seed", type=int, default=0, help="the TPE sampler's seed")
    parser.add_argument("--out", default=str(WEIGHTS_PATH), help="where to write the chosen weights")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    result = tune(args.trials, args.episodes, args.seed)
    result.update({"command": f"python -m slungload_baselines.tune_model_based --trials {args.trials} "
                              f"--episodes {args.episodes} --seed {args.seed}",
                   "validation_seeds": [VALIDATION_SEED_RANGE[0], VALIDATION_SEED_RANGE[0] + args.episodes - 1],
                   "wall_time_s": time.perf_counter() - t0})
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}: {result['weights']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
