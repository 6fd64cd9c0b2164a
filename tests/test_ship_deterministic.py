"""Issue 24: square and circle have no random start, so their 100 held-out episodes are one episode
repeated; the generated tables (train/ship.py) report them as one deterministic episode."""

from __future__ import annotations

import json
from pathlib import Path

from slungload_train.ship import deterministic_scenarios, readme_table, results_tables

CHECKPOINTS = Path(__file__).resolve().parents[1] / "baselines" / "checkpoints"


def stored():
    aggregates = json.loads((CHECKPOINTS / "aggregates.json").read_text())
    checkpoints = json.loads((CHECKPOINTS / "results.json").read_text())["checkpoints"]
    suite_result = json.loads((CHECKPOINTS / "suite_results.json").read_text())
    return aggregates, checkpoints, suite_result


def test_square_and_circle_are_found_deterministic_and_really_are():
    aggregates, _, suite_result = stored()
    once = deterministic_scenarios(aggregates)
    assert once == {"square", "circle"}
    for scenario in suite_result["scenarios"]:
        identical = all(len(set(values[scenario][k])) == 1 for values in suite_result["episode_metrics"].values()
                        if scenario in values for k in ("rmse", "episode_return", "final_error"))
        assert identical == (scenario in once), scenario  # every policy: one episode repeated, or not


def test_tables_report_one_deterministic_episode_not_100():
    aggregates, checkpoints, suite_result = stored()
    table = readme_table(aggregates, checkpoints)
    rows = [line.split(" | ") for line in table.splitlines() if line.startswith("| ")]
    square = [r for r in rows if r[0] == "| square"]
    assert square and all("100 episodes" not in r[2] for r in square)
    assert any(r[1] == "reference" and r[2] == "1 episode (deterministic)" for r in square)
    single_runs = ("reference", "lqr", "mpc")  # the deterministic baselines: one run each
    assert all(r[2] == "1 episode (deterministic)" for r in square if r[1] in single_runs)
    assert all(r[2].endswith("seeds × 1 episode") for r in square if r[1] not in single_runs)
    hover = [r for r in rows if r[0] == "| hover"]
    assert any(r[1] == "reference" and r[2] == "100 episodes" for r in hover)
    # 50 bootstrap resamples (as tests/test_suite_evaluate.py's ship --tables run) for the model-based
    # comparisons the docs block recomputes: the stored aggregates' reps took ~25 s, and the episode
    # counts checked here do not depend on the resamples.
    docs = results_tables(suite_result, dict(aggregates, reps=50), checkpoints, [], CHECKPOINTS.parents[1] / "docs")
    assert "**square** (1 deterministic episode: no random start" in docs
    assert "#### circle — " in docs and "(1 deterministic episode: no random start, so its 100 seeds" in docs
    assert "**hover** (100 episodes, seeds 100000–100099)" in docs
