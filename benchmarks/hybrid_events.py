"""Hybrid cable with events: env-steps/s of ``cable_model="hybrid"`` against the taut cable, on the
numpy vector env and the eager torch engine (the compiled engine refuses the hybrid cable), in one
run on one machine.

    python benchmarks/hybrid_events.py [--sizes 256 4096] [--seconds 0.5] [--repeats 6]
                                       [--engines numpy torch] [--out benchmarks/hybrid_events.json]
                                       [--before BEFORE.json] [--clock wall|cpu]
    python benchmarks/hybrid_events.py --runs 'before_*.json' 'after_*.json'   # alternated runs' table

Uniform random actions in [−1, 1]³, so that the cable goes slack and jerks often (RL
exploration's regime) and episodes end and autoreset (NEXT_STEP) inside every block; float64,
one thread, 0.02 s period, 3 substeps. Two option sets: "default" and "every disturbance" (wind
on the load and on the quad, random impulses, the battery's drain and the attitude lag). Each
figure is the best of ``--repeats`` timed blocks; the blocks of the taut and hybrid envs of one
(engine, N, options) are interleaved, so a machine whose speed drifts slows both alike. The
hybrid rows also report the jerks and slack events per 1000 env-steps seen while timing.
``--before``: a JSON this script wrote for an earlier version of the package (run it with that
version on PYTHONPATH); its ratios are shown next to this run's and kept in the JSON.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import time
from functools import partial
from pathlib import Path

import numpy as np

if __package__:
    from . import _interleave
else:  # run as a script: python benchmarks/hybrid_events.py
    import _interleave

ROOT = Path(__file__).resolve().parents[1]

OPTION_SETS = {
    "default": {},
    "every_disturbance": {"wind_force": (0.5, -0.3, 0.1), "quad_wind_force": (0.2, 0.1, 0.0),
                          "random_impulse_rate": 1.0, "battery_drain_rate": 0.01, "attitude_gain": 3.0},
}
TARGETS = {"default": 0.5, "every_disturbance": 0.3}  # hybrid / taut (issue 21, Definition of done)


def _build(engine: str, n: int, options: dict):
    if engine == "numpy":
        from slungload_gym.vector_env import SlungLoadVectorEnv

        return SlungLoadVectorEnv(n, **options)
    import torch

    from slungload_gym.torch_env import TorchSlungLoadVectorEnv

    return TorchSlungLoadVectorEnv(n, compile=False, dtype=torch.float64, **options)


def _action_blocks(engine: str, n: int, count: int = 16) -> list:
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1.0, 1.0, (n, 3)) for _ in range(count)]
    if engine == "numpy":
        return actions
    import torch

    return [torch.as_tensor(a, dtype=torch.float64) for a in actions]


class _EventCount:
    """The jerks and slack events of the steps it observes (a step's result), and their env-steps."""

    def __init__(self) -> None:
        self.env_steps = self.jerks = self.slack_events = 0

    def __call__(self, result: tuple) -> None:
        info = result[4]
        self.env_steps += np.asarray(info["jerks"]).size
        self.jerks += int(np.asarray(info["jerks"]).sum())
        self.slack_events += int(np.asarray(info["slack_events"]).sum())


def _time_pair(envs: dict, actions: list, seconds: float, repeats: int, clock=time.perf_counter,
               setup: dict | None = None) -> dict:
    """Best env-steps/s of each env of `envs` (name: env), blocks interleaved, timed by `clock`; the
    hybrid env's jerks and slack events counted over its timed steps. `setup` (name: callable) is
    called before each block of that env."""
    setup = setup or {}
    for name, env in envs.items():
        setup.get(name, lambda: None)()
        _interleave.warm_up(env, actions)
    events = _EventCount()
    blocks = {name: partial(_interleave.env_steps_per_second, env, actions, seconds, clock, 2,
                            events if name == "hybrid" else None) for name, env in envs.items()}
    best = _interleave.best(_interleave.interleaved(blocks, repeats, setup=setup))
    best["jerks_per_1k_env_steps"] = 1e3 * events.jerks / max(events.env_steps, 1)
    best["slack_events_per_1k_env_steps"] = 1e3 * events.slack_events / max(events.env_steps, 1)
    return best


def measure(sizes, engines, seconds: float, repeats: int, clock=time.perf_counter) -> list[dict]:
    rows = []
    for engine in engines:
        for n in sizes:
            for label, options in OPTION_SETS.items():
                envs = {"taut": _build(engine, n, options), "hybrid": _build(engine, n, dict(options,
                                                                                           cable_model="hybrid"))}
                row = {"engine": engine, "N": n, "options": label}
                row.update(_time_pair(envs, _action_blocks(engine, n), seconds, repeats, clock))
                row["hybrid_vs_taut"] = row["hybrid"] / row["taut"]
                rows.append(row)
                print(json.dumps(row), flush=True)
    return rows


def measure_ab(sizes, engines, seconds: float, repeats: int, clock, before_hybrid: str) -> list[dict]:
    """As :func:`measure`, with a third env in the same interleaved blocks: the hybrid cable run by
    the module file `before_hybrid` (an earlier ``slungload_gym/_hybrid.py``) in place of the
    package's own (functional.advance_hybrid and relative_kick swapped before each block)."""
    from slungload_gym import _hybrid, functional

    before = _interleave.load_module_file(before_hybrid, "slungload_gym._hybrid_before")

    def use(module):
        return lambda: setattr(functional, "advance_hybrid", module.advance_hybrid) or setattr(
            functional, "relative_kick", module.relative_kick)

    rows = []
    for engine in engines:
        for n in sizes:
            for label, options in OPTION_SETS.items():
                hybrid = dict(options, cable_model="hybrid")
                envs = {"taut": _build(engine, n, options), "hybrid_before": _build(engine, n, hybrid),
                        "hybrid": _build(engine, n, hybrid)}
                row = {"engine": engine, "N": n, "options": label}
                row.update(_time_pair(envs, _action_blocks(engine, n), seconds, repeats, clock,
                                      {"taut": use(_hybrid), "hybrid_before": use(before), "hybrid": use(_hybrid)}))
                use(_hybrid)()
                row["hybrid_vs_taut"] = row["hybrid"] / row["taut"]
                row["before_vs_taut"] = row["hybrid_before"] / row["taut"]
                rows.append(row)
                print(json.dumps(row), flush=True)
    return rows


def markdown(results: dict) -> str:
    before = {(row["engine"], row["N"], row["options"]): row for row in results.get("before", {}).get("rows", [])}
    lines = [f"# Hybrid cable with events ({results['machine']['cpu']})", "",
             f"numpy {results['machine']['numpy']}, torch {results['machine']['torch']}; float64, 1 thread, "
             f"{'CPU time (time.process_time)' if results.get('clock') == 'cpu' else 'wall-clock time'}, "
             "uniform random actions, NEXT_STEP autoreset; env-steps/s, best of the interleaved blocks. "
             "Targets (issue 21): hybrid / taut ≥ 0.5× by default, ≥ 0.3× with every disturbance.", "",
             "| engine | N | options | taut | hybrid | hybrid / taut | target | jerks / 1k env-steps | before: taut, "
             "hybrid, hybrid / taut |", "|---|---|---|---|---|---|---|---|---|"]
    for row in results["rows"]:
        key = (row["engine"], row["N"], row["options"])
        target = TARGETS[row["options"]]
        met = "yes" if row["hybrid_vs_taut"] >= target else "**no**"
        lines.append(f"| {row['engine']} | {row['N']} | {row['options']} | {row['taut'] / 1e3:,.1f}k | "
                     f"{row['hybrid'] / 1e3:,.1f}k | {row['hybrid_vs_taut']:.2f}× | ≥ {target}× ({met}) | "
                     f"{row['jerks_per_1k_env_steps']:.1f} | {_before_cell(before.get(key), row)} |")
    return "\n".join(lines) + "\n"


def runs_table(before_runs: list[dict], after_runs: list[dict]) -> str:
    """Markdown: hybrid / taut of each (engine, N, options) in every run of `before_runs` and
    `after_runs` (JSONs this script wrote, run in alternation), with the median after."""
    def ratios(runs, key):  # an A/B run (--ab-before) holds its before ratio too
        table = {}
        for run in runs:
            for row in run["rows"]:
                table.setdefault((row["engine"], row["N"], row["options"]), []).append(row.get(key,
                                                                                              row["hybrid_vs_taut"]))
        return table

    before, after = ratios(before_runs, "before_vs_taut"), ratios(after_runs, "hybrid_vs_taut")
    lines = [f"| engine | N | options | before: hybrid / taut, {len(before_runs)} runs | after: hybrid / taut, "
             f"{len(after_runs)} runs | after, median | target |", "|---|---|---|---|---|---|---|"]
    for key, values in after.items():
        median, target = float(np.median(values)), TARGETS[key[2]]
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {', '.join(f'{v:.2f}' for v in before.get(key, []))} | "
                     f"{', '.join(f'{v:.2f}' for v in values)} | {median:.2f}× | ≥ {target}× "
                     f"({'yes' if median >= target else '**no**'}) |")
    return "\n".join(lines) + "\n"


def _before_cell(row: dict | None, this: dict) -> str:
    if "hybrid_before" in this:  # --ab-before: timed in the same blocks
        return (f"{this['taut'] / 1e3:,.1f}k, {this['hybrid_before'] / 1e3:,.1f}k, {this['before_vs_taut']:.2f}× "
                "(same blocks)")
    if row is None:
        return "–"
    return f"{row['taut'] / 1e3:,.1f}k, {row['hybrid'] / 1e3:,.1f}k, {row['hybrid_vs_taut']:.2f}×"


def _machine(torch_version: str) -> dict:
    return {"cpu": _interleave.cpu_name(), "cores": os.cpu_count(),
            "python": platform.python_version(), "numpy": np.__version__, "torch": torch_version}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 4096])
    parser.add_argument("--engines", nargs="+", default=["numpy", "torch"], choices=["numpy", "torch"])
    parser.add_argument("--seconds", type=float, default=0.5, help="length of one timed block")
    parser.add_argument("--repeats", type=int, default=6, help="timed blocks per env, interleaved")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "hybrid_events.json"))
    parser.add_argument("--before", help="a JSON of this script run on an earlier version, shown alongside")
    parser.add_argument("--clock", choices=list(_interleave.CLOCKS), default="wall",
                        help="cpu: this process's CPU time (time.process_time), steadier on a shared machine")
    parser.add_argument("--ab-before", metavar="HYBRID_PY",
                        help="also time an earlier slungload_gym/_hybrid.py in the same blocks (before/after A/B)")
    parser.add_argument("--runs", nargs=2, metavar=("BEFORE_GLOB", "AFTER_GLOB"),
                        help="measure nothing: print the table of the JSONs of alternated runs (before, after)")
    args = parser.parse_args(argv)
    if args.runs:
        before, after = ([json.loads(Path(path).read_text()) for path in sorted(glob.glob(pattern))]
                         for pattern in args.runs)
        print(runs_table(before, after))
        return 0
    import torch

    torch.set_num_threads(1)
    clock = _interleave.CLOCKS[args.clock]
    rows = measure(args.sizes, args.engines, args.seconds, args.repeats, clock) if not args.ab_before else \
        measure_ab(args.sizes, args.engines, args.seconds, args.repeats, clock, args.ab_before)
    results = {"machine": _machine(torch.__version__), "clock": args.clock, "rows": rows}
    if args.before:
        results["before"] = json.loads(Path(args.before).read_text())
    out = Path(args.out)
    out.write_text(json.dumps(results, indent=1) + "\n")
    out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
