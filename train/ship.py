"""Ship trained runs as baselines: copy models, evaluate them, plot learning curves, write results.

    python -m slungload_train.ship RUN_DIR [RUN_DIR ...] [--dest baselines/checkpoints] [--suite-out DIR]

For every run directory (``train.train`` output) the EvalCallback's best model (``--which best``,
chosen on the eval env's seeds 10_000 + seed, disjoint from every suite seed) or the final
``model.zip`` and its sidecar are copied to ``<dest>/<label>.zip/.json``; each model is evaluated on its training scenario's fixed seeds
and the per-episode means are stored in ``<dest>/results.json`` (what
``tests/test_train_smoke.py`` re-evaluates). One learning-curve PNG per (algo, residual,
scenario) group shows all its seeds. With ``--suite`` the reference and every model are also
evaluated across the whole suite (where observation sizes match) into ``<dest>/suite_results.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import numpy as np

from slungload_baselines.evaluate import evaluate, evaluate_scenario, load_policy
from slungload_baselines.suite import SUITE, get_scenario
from slungload_train.train import plot_learning_curves

DOCUMENTED = ("rmse", "final_error", "max_swing_deg", "settling_time", "effort", "success", "episode_return")


def ship(run_dirs: Sequence[Path], dest: Path, suite: bool = False, which: str = "best") -> dict:
    dest.mkdir(parents=True, exist_ok=True)
    entries, groups = [], defaultdict(list)
    for run in map(Path, run_dirs):
        meta = json.loads((run / "model.json").read_text())
        label = meta["label"]
        source = run / "best" / "best_model.zip" if which == "best" else run / "model.zip"
        if not source.exists():
            raise FileNotFoundError(f"{source} missing")
        meta["shipped_model"] = which
        if which == "best":
            evals = np.load(run / "evaluations.npz")
            means = evals["results"].mean(axis=1)
            meta["best_eval_timestep"] = int(evals["timesteps"][int(means.argmax())])
        shutil.copyfile(source, dest / f"{label}.zip")
        (dest / f"{label}.json").write_text(json.dumps(meta, indent=1))
        groups[meta["group"]].append(run)
        policy = load_policy(str(dest / f"{label}.zip"))
        results = evaluate_scenario(policy, get_scenario(meta["scenario"]))
        metrics = {k: sum(getattr(m, k) for _, m in results) / len(results) for k in DOCUMENTED}
        entries.append({"file": f"{label}.zip", "label": label, "group": meta["group"], "scenario": meta["scenario"],
                        "seeds": [s for s, _ in results], "metrics": metrics,
                        "timesteps": meta["timesteps"], "wall_time_s": meta["wall_time_s"]})
        print(f"{label}: {metrics}")
    for group, runs in groups.items():
        runs = sorted(runs)
        reference_return = None
        scenario = json.loads((runs[0] / "model.json").read_text())["scenario"]
        ref = evaluate_scenario(load_policy("reference"), get_scenario(scenario))
        reference_return = sum(m.episode_return for _, m in ref) / len(ref)
        plot_learning_curves(runs, dest / f"learning_curve_{group}.png", title=group,
                             labels=[r.name for r in runs], reference_return=reference_return)
    previous = json.loads((dest / "results.json").read_text())["checkpoints"] if (dest / "results.json").exists() else []
    merged = {e["file"]: e for e in previous}
    merged.update({e["file"]: e for e in entries})
    (dest / "results.json").write_text(json.dumps({"checkpoints": sorted(merged.values(), key=lambda e: e["file"])},
                                                  indent=1))
    out = {"checkpoints": entries}
    if suite:
        policies = [load_policy("reference")] + [load_policy(str(dest / e["file"])) for e in merged.values()]
        result = evaluate(policies, list(SUITE.values()))
        result.pop("episodes")
        (dest / "suite_results.json").write_text(json.dumps(result, indent=1))
        out["suite"] = result
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slungload_train.ship", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", help="run directories written by slungload train")
    parser.add_argument("--tables", metavar="PATH", default=None,
                        help="only write the markdown tables of <dest>/suite_results.json + results.json to PATH")
    parser.add_argument("--dest", default=str(Path(__file__).resolve().parents[1] / "baselines" / "checkpoints"))
    parser.add_argument("--suite", action="store_true", help="also evaluate everything across the whole suite")
    parser.add_argument("--which", choices=("best", "final"), default="best",
                        help="ship EvalCallback's best model (validation seeds, disjoint from the suite's) or the final one")
    args = parser.parse_args(argv)
    if args.tables:
        dest = Path(args.dest)
        suite_result = json.loads((dest / "suite_results.json").read_text())
        checkpoints = json.loads((dest / "results.json").read_text())["checkpoints"]
        Path(args.tables).write_text(results_tables(suite_result, checkpoints))
        return 0
    if not args.runs:
        parser.error("give run directories (or --tables PATH)")
    ship([Path(r) for r in args.runs], Path(args.dest), suite=args.suite, which=args.which)
    return 0



def results_tables(suite_result: dict, checkpoints: Sequence[dict],
                   metrics: Sequence[tuple[str, str, int]] = (("success", "success", 2), ("rmse", "RMSE [m]", 3),
                                                              ("final_error", "final err [m]", 3),
                                                              ("max_swing_deg", "max swing [°]", 1),
                                                              ("settling_time", "settle [s]", 2),
                                                              ("effort", "effort [N²]", 2),
                                                              ("episode_return", "return", 1))) -> str:
    """Markdown: per scenario, one row per group (mean ± std over its seeds), plus training wall times."""
    lines = []
    by_scenario = defaultdict(list)
    for g in suite_result["groups"]:
        by_scenario[g["scenario"]].append(g)
    for scenario in SUITE:
        rows = by_scenario.get(scenario)
        if not rows:
            continue
        lines.append(f"\n#### {scenario} — {SUITE[scenario].description} "
                     f"({SUITE[scenario].num_episodes} episodes per policy)\n")
        lines.append("| policy | seeds | " + " | ".join(t for _, t, _ in metrics) + " |")
        lines.append("|---|---|" + "---|" * len(metrics))
        for g in sorted(rows, key=lambda g: (g["group"] != "reference", g["group"])):
            source, mark = g["metrics"], ""
            if len(g["members"]) == 1:  # a single policy: ± over its episodes instead of over seeds
                source = next(s["metrics"] for s in suite_result["summaries"]
                              if s["policy"] == g["members"][0] and s["scenario"] == scenario)
                mark = " (± over episodes)"
            cells = [f"{source[k]['mean']:.{d}f} ± {source[k]['std']:.{d}f}" for k, _, d in metrics]
            lines.append(f"| {g['group']}{mark} | {len(g['members'])} | " + " | ".join(cells) + " |")
    lines.append("\n#### Training runs\n")
    lines.append("| checkpoint | scenario | steps | wall time [s] | steps/s |")
    lines.append("|---|---|---|---|---|")
    for e in sorted(checkpoints, key=lambda e: e["file"]):
        lines.append(f"| {e['file']} | {e['scenario']} | {e['timesteps']} | {e['wall_time_s']:.0f} | "
                     f"{e['timesteps'] / max(e['wall_time_s'], 1e-9):.0f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
