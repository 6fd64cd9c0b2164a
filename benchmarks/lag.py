"""Attitude-lag benchmark: env-steps/s of the attitude-lag step (21) against the no-lag step (5),
for the single env, the numpy vector env and the compiled torch engine, this tree against an
older one, in one run on one machine (issue 21 item 3: lag ≥ 0.8× no-lag at every N).

    python benchmarks/lag.py --baseline DIR [--sizes 256 4096 65536] [--engines single numpy compiled]
                             [--seconds 0.2] [--repeats 12] [--out benchmarks/lag.json]

DIR holds the older tree's package renamed ``slungload_gym_old`` (its imports are relative), e.g.
``mkdir /tmp/old && git archive main slungload_gym | tar -x -C /tmp/old && mv
/tmp/old/slungload_gym /tmp/old/slungload_gym_old``, or is a checkout (see
``benchmarks/_interleave.py``). Uniform random actions in [−1, 1]³ with
autoresets (episodes end every few dozen steps; the single env resets by hand), float64, 1
thread, 0.02 s period, 3 substeps, attitude gain k̄ = 3. For each engine and N the four envs
(before / after × no-lag / lag) run short timed blocks in rotating order; each figure is the best
block, each ratio lag / no-lag the median of the repeats' paired ratios.
"""

from __future__ import annotations

import argparse
import importlib
import json
from functools import partial
from pathlib import Path

import numpy as np

if __package__:
    from . import _interleave
else:  # run as a script: python benchmarks/lag.py
    import _interleave

ROOT = Path(__file__).resolve().parents[1]
LAG_TARGET = 0.8  # lag / no-lag env-steps/s (issue 21)
ATTITUDE_GAIN = 3.0


def random_actions(shape: tuple, count: int = 8) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.uniform(-1.0, 1.0, shape).astype(np.float32 if len(shape) == 1 else np.float64)
            for _ in range(count)]


def factories(package: str) -> dict:
    """engine name -> make(N, lagged) for the package `package` (slungload_gym or the baseline)."""
    env_module = importlib.import_module(f"{package}.env")
    vector_module = importlib.import_module(f"{package}.vector_env")

    def options(lagged: bool) -> dict:
        return {"attitude_gain": ATTITUDE_GAIN} if lagged else {}

    def compiled(n: int, lagged: bool):
        torch_module = importlib.import_module(f"{package}.torch_env")
        return torch_module.TorchSlungLoadVectorEnv(n, compile=True, dtype=torch_float64(), **options(lagged))

    return {"single": lambda n, lagged: env_module.SlungLoadEnv(**options(lagged)),
            "numpy": lambda n, lagged: vector_module.SlungLoadVectorEnv(n, **options(lagged)),
            "compiled": compiled}


def torch_float64():
    import torch

    return torch.float64


def measure_case(engine: str, n: int, makers: dict, seconds: float, repeats: int) -> dict:
    """One engine at one N: before / after × no-lag / lag, interleaved (see the module docstring)."""
    envs = {(tree, lagged): makers[tree][engine](n, lagged) for tree in makers for lagged in (False, True)}
    if engine == "single":
        actions = random_actions((3,))
    elif engine == "numpy":
        actions = random_actions((n, 3))
    else:
        import torch

        actions = [torch.as_tensor(a) for a in random_actions((n, 3))]
    for env in envs.values():  # warm-up (and the compiles)
        _interleave.warm_up(env, actions)
    rates = _interleave.interleaved({key: partial(_interleave.env_steps_per_second, env, actions, seconds)
                                     for key, env in envs.items()}, repeats, rotate=True)  # wall clock
    fastest = _interleave.best(rates)
    row = {"engine": engine, "N": 1 if engine == "single" else n}
    for tree in makers:
        row[f"{tree}_no_lag"], row[f"{tree}_lag"] = fastest[(tree, False)], fastest[(tree, True)]
        row[f"{tree}_ratio"] = _interleave.paired_ratio(rates, (tree, True), (tree, False))
    print(json.dumps(row), flush=True)
    return row


def markdown(results: dict) -> str:
    lines = ["# Attitude-lag step against the no-lag step", "",
             f"{results['machine']}; float64, 1 thread, 0.02 s, 3 substeps, k̄ = {ATTITUDE_GAIN}, uniform random "
             "actions with autoresets. env-steps/s, best of the interleaved blocks; ratio = lag / no-lag, the "
             "median of the paired blocks. Before: " + results["baseline_label"] + "; after: this tree."
             + ("" if results.get("max_fusion_size") is None else
                f" Inductor max_fusion_size = {results['max_fusion_size']} (both trees)."), "",
             "| engine | N | before no-lag | before lag | before ratio | after no-lag | after lag | after ratio "
             f"| ≥ {LAG_TARGET}× |", "|---|---|---|---|---|---|---|---|---|"]
    for row in results["rows"]:
        def rate(key):
            return f"{row[key] / 1e3:,.1f}k"
        met = "yes" if row["new_ratio"] >= LAG_TARGET else "**no**"
        lines.append(f"| {row['engine']} | {row['N']} | {rate('old_no_lag')} | {rate('old_lag')} | "
                     f"{row['old_ratio']:.2f}× | {rate('new_no_lag')} | {rate('new_lag')} | {row['new_ratio']:.2f}× "
                     f"| {met} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, metavar="DIR", help="holds the older package slungload_gym_old")
    parser.add_argument("--baseline-label", default="main", help="how the tables name the older tree")
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 4096, 65536])
    parser.add_argument("--engines", nargs="+", default=["single", "numpy", "compiled"],
                        choices=["single", "numpy", "compiled"])
    parser.add_argument("--seconds", type=float, default=0.2, help="length of one timed block")
    parser.add_argument("--repeats", type=int, default=12, help="timed blocks per env, interleaved")
    parser.add_argument("--max-fusion-size", type=int, default=None,
                        help="set torch._inductor.config.max_fusion_size for every compile in the run (default 64: "
                             "the lag step's graph then splits into several loops that store their intermediates)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "lag.json"))
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    if args.max_fusion_size is not None:
        import torch._inductor.config

        torch._inductor.config.max_fusion_size = args.max_fusion_size
    makers = {"old": factories(_interleave.import_baseline(args.baseline)), "new": factories("slungload_gym")}
    cases = [(engine, n) for engine in args.engines for n in ([1] if engine == "single" else args.sizes)]
    rows = [measure_case(engine, n, makers, args.seconds, args.repeats) for engine, n in cases]
    results = {"machine": f"CPU ({platform_line()})", "baseline_label": args.baseline_label, "rows": rows,
               "max_fusion_size": args.max_fusion_size}
    out = Path(args.out)
    out.write_text(json.dumps(results, indent=1))
    out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))
    return 0


def platform_line() -> str:
    import platform

    import torch

    return f"Python {platform.python_version()}, numpy {np.__version__}, torch {torch.__version__}"


if __name__ == "__main__":
    raise SystemExit(main())
