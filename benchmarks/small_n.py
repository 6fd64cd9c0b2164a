"""Small-N benchmark (issue 21, "Small N"): the native numpy vector env that
``gym.make_vec("slungload_gym/SlungLoad-v1", num_envs=N)`` returns against Gymnasium's
``SyncVectorEnv`` of the single env at N = 1, 2, 8, 16, and at N = 4096 against
``SyncVectorEnv(Pendulum-v1)``; with ``--crossover`` also the row-by-row float path against the
batched (N,) array path at N around ``SlungLoadVectorEnv.ROW_BY_ROW_MAX_ENVS``.

    python benchmarks/small_n.py [--seconds 0.25] [--repeats 7] [--crossover] [--out benchmarks/small_n.json]

Uniform random actions in [−1, 1]³ (episodes end every few dozen steps, so autoresets are part
of every measurement), NEXT_STEP autoreset (both envs' default), float32 observations. In each
repeat every case of one N runs one timed block, the cases interleaved in one process, so that
a machine whose speed drifts within the run slows them alike. Reported: env-steps/s (best
block) and the ratio of each repeat's pair of blocks (median over the repeats, and the
smallest), which is the figure the targets are checked on. Writes ``--out`` (json) and the
same name with ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import slungload_gym  # noqa: F401  (registers the ids)
from slungload_gym.vector_env import SlungLoadVectorEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.engines import timed_block  # noqa: E402

OUR_ID = "slungload_gym/SlungLoad-v1"
SMALL_NS = (1, 2, 8, 16)
LARGE_N = 4096
TARGETS = {"native / Sync(single)": 1.0, "native / Sync(Pendulum-v1)": 30.0}
CROSSOVER_NS = (8, 16, 24, 32, 48, 64)


class _BatchedVectorEnv(SlungLoadVectorEnv):
    """The numpy engine always on its (N,) arrays (the crossover's reference)."""

    ROW_BY_ROW_MAX_ENVS = 0


class _RowVectorEnv(SlungLoadVectorEnv):
    """The numpy engine stepped row by row at any N."""

    ROW_BY_ROW_MAX_ENVS = 1 << 26


def _actions(n: int, count: int = 16) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.uniform(-1.0, 1.0, (n, 3)).astype(np.float32) for _ in range(count)]


def compare(cases: dict, n: int, seconds: float, repeats: int) -> dict:
    """Interleaved blocks of each ``name: env`` (all of N sub-envs); the first case is the one
    the others' paired ratios divide."""
    actions = _actions(n)
    for env in cases.values():
        env.reset(seed=0)
        for a in actions[:4]:
            env.step(a)
    rates = {name: [] for name in cases}
    for _ in range(repeats):
        for name, env in cases.items():
            rates[name].append(timed_block(env, actions, seconds))
    first = next(iter(cases))
    row = {"N": n, **{f"{name}_best": max(values) for name, values in rates.items()}}
    for name in list(cases)[1:]:
        ratios = [a / b for a, b in zip(rates[first], rates[name])]
        row[f"{first} / {name}"] = {"median": statistics.median(ratios), "min": min(ratios)}
    for env in cases.values():
        env.close()
    return row


def measure(seconds: float, repeats: int, crossover: bool) -> dict:
    rows = []
    for n in SMALL_NS:
        native = gym.make_vec(OUR_ID, num_envs=n)
        assert isinstance(native, SlungLoadVectorEnv), type(native)
        sync = gym.make_vec(OUR_ID, num_envs=n, vectorization_mode="sync")
        rows.append(compare({"native": native, "Sync(single)": sync}, n, seconds, repeats))
        print(json.dumps(rows[-1]), flush=True)
    large = compare({"native": gym.make_vec(OUR_ID, num_envs=LARGE_N),
                     "Sync(Pendulum-v1)": gym.make_vec("Pendulum-v1", num_envs=LARGE_N, vectorization_mode="sync")},
                    LARGE_N, max(seconds, 1.0), max(3, repeats // 2))
    rows.append(large)
    print(json.dumps(large), flush=True)
    cross = []
    if crossover:
        for n in CROSSOVER_NS:
            cross.append(compare({"row_by_row": _RowVectorEnv(n, max_episode_steps=500),
                                  "batched": _BatchedVectorEnv(n, max_episode_steps=500)}, n, seconds, repeats))
            print(json.dumps(cross[-1]), flush=True)
    return {"rows": rows, "crossover": cross}


def target_rows(rows: list[dict]) -> list[tuple[str, int, float, float, float]]:
    """(ratio, N, median paired ratio, smallest, target) of each target."""
    out = []
    for row in rows:
        for key, target in TARGETS.items():
            if key in row:
                out.append((key, row["N"], row[key]["median"], row[key]["min"], target))
    return out


def markdown(results: dict) -> str:
    m = results["machine"]
    lines = [f"# Small-N benchmark ({m['cpu']}, {m['python']}, numpy {m['numpy']}, gymnasium {m['gymnasium']})", "",
             f"Load average at start {m['load_average']}. Random actions, NEXT_STEP autoreset, "
             f"{results['settings']['repeats']} interleaved blocks of {results['settings']['seconds']} s per case "
             "(N = 4096: 1 s). env-steps/s of the best block; ratios paired per repeat.", "",
             "| N | native | SyncVectorEnv | native / Sync (median) | smallest | target | met |",
             "|---|---|---|---|---|---|---|"]
    for key, n, median, smallest, target in target_rows(results["rows"]):
        row = next(r for r in results["rows"] if r["N"] == n)
        other = key.split(" / ")[1]
        lines.append(f"| {n} | {row['native_best'] / 1e3:,.1f}k | {row[other + '_best'] / 1e3:,.1f}k ({other}) | "
                     f"{median:.2f}× | {smallest:.2f}× | ≥ {target:g}× | {'yes' if median >= target else '**no**'} |")
    if results["crossover"]:
        lines += ["", "Row by row (Python floats) against the batched (N,) arrays, the same engine:", "",
                  "| N | row by row | batched | row / batched (median) |", "|---|---|---|---|"]
        for row in results["crossover"]:
            lines.append(f"| {row['N']} | {row['row_by_row_best'] / 1e3:,.1f}k | {row['batched_best'] / 1e3:,.1f}k | "
                         f"{row['row_by_row / batched']['median']:.2f}× |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=0.25, help="length of one timed block [s]")
    parser.add_argument("--repeats", type=int, default=7, help="timed blocks per case")
    parser.add_argument("--crossover", action="store_true", help="also row by row against batched near the threshold")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("small_n.json"))
    args = parser.parse_args()
    results = {"machine": {"cpu": platform.processor() or platform.machine(), "python": platform.python_version(),
                           "numpy": np.__version__, "gymnasium": gym.__version__,
                           "load_average": [round(x, 2) for x in os.getloadavg()]},
               "settings": {"seconds": args.seconds, "repeats": args.repeats,
                            "row_by_row_max_envs": SlungLoadVectorEnv.ROW_BY_ROW_MAX_ENVS}}
    results.update(measure(args.seconds, args.repeats, args.crossover))
    args.out.write_text(json.dumps(results, indent=1))
    args.out.with_suffix(".md").write_text(markdown(results))
    for key, n, median, smallest, target in target_rows(results["rows"]):
        print(f"{key:28s} N={n:5d}: {median:6.2f}x (smallest {smallest:.2f}x; target >= {target:g}x) "
              f"{'met' if median >= target else 'NOT met'}")


if __name__ == "__main__":
    main()
