"""Engine benchmark: the whole vector step (action map, RK4 advance, observation, reward,
termination, info, NEXT_STEP autoreset) of the numpy engine against the torch engine, eager and
compiled, in one run on one machine.

    python benchmarks/engines.py [--sizes 256 4096 65536] [--threads 1 2] [--device cpu|cuda]
                                 [--dtypes float64 float32] [--out benchmarks/engines.json]

Uniform random actions in [−1, 1]³ (episodes end every few dozen steps, so autoresets are part
of every measurement), float64 physics (``--dtypes``: the torch engine also in float32; the numpy
engine is float64 only), 0.02 s period, 3 substeps, with and without the attitude
lag. Each figure is the best of ``--repeats`` timed blocks of env-steps/s, the engines' blocks
interleaved. Compile times: "cold" compiles into an empty inductor cache in a fresh process;
"warm" is a second fresh process on the same cache.

``--baseline DIR`` instead compares this tree with an older one in the same process (issue 20's
"speed no worse"): DIR holds that tree's package renamed ``slungload_gym_old`` (its imports are
relative), e.g. ``git worktree add --detach /tmp/base ba27d1e && mkdir /tmp/old && cp -r
/tmp/base/slungload_gym /tmp/old/slungload_gym_old``, or is a checkout (see
``benchmarks/_interleave.py``). Each engine and size runs three envs (old,
new, new again) in rotating order; the paired ratio new/new is the run's noise floor.

``--clock cpu`` times the blocks in this process's CPU time (``time.process_time``) instead of
wall time: on a machine shared with other jobs, the time this process waits for a core then
does not count (with one torch thread the step runs on the main thread, so CPU time is its
work; memory and cache contention still count).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

if __package__:
    from . import _interleave
else:  # run as a script: python benchmarks/engines.py
    import _interleave

ROOT = Path(__file__).resolve().parents[1]


def _actions(n: int, count: int = 8) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.uniform(-1.0, 1.0, (n, 3)) for _ in range(count)]


CLOCKS = _interleave.CLOCKS


def _time_envs(cases: dict, seconds: float, repeats: int, clock=time.perf_counter) -> dict:
    """Best env-steps/s of each ``name: (env, actions)``, the timed blocks interleaved across the
    envs (one block of each per repeat), so that a machine whose speed drifts within the run
    slows every engine alike."""
    for env, actions in cases.values():
        _interleave.warm_up(env, actions)
    return _interleave.best(_interleave.interleaved(
        {name: partial(timed_block, env, actions, seconds, clock) for name, (env, actions) in cases.items()}, repeats))


def timed_block(env, actions: list, seconds: float, clock=time.perf_counter) -> float:
    """env-steps/s of one timed block of at least `seconds` (and 3 steps) on `clock`, `actions`
    cycled (a single env resets where its episode ends, inside the block)."""
    return _interleave.env_steps_per_second(env, actions, seconds, clock)


def measure(sizes, threads, device: str, seconds: float, repeats: int, engines, dtypes=("float64",)) -> list[dict]:
    import torch

    from slungload_gym import SlungLoadVectorEnv
    from slungload_gym.torch_env import TorchSlungLoadVectorEnv

    rows = []
    for lag, n, dtype_name, thread_count in [(lag, n, d, t) for lag in (False, True) for n in sizes
                                             for d in dtypes for t in threads]:
        options = {"attitude_gain": 3.0} if lag else {}
        dtype = getattr(torch, dtype_name)
        np_actions = _actions(n)
        t_actions = [torch.as_tensor(a, device=device, dtype=dtype) for a in np_actions]
        torch.set_num_threads(thread_count)
        row = {"N": n, "lag": lag, "threads": thread_count, "device": device, "dtype": dtype_name}
        cases = {}
        if "numpy" in engines and device == "cpu" and dtype_name == "float64":
            cases["numpy"] = (SlungLoadVectorEnv(n, **options), np_actions)
        if "eager" in engines:
            cases["torch_eager"] = (TorchSlungLoadVectorEnv(n, device=device, dtype=dtype, **options), t_actions)
        if "compiled" in engines:
            cases["torch_compiled"] = (TorchSlungLoadVectorEnv(n, device=device, dtype=dtype, compile=True,
                                                               **options), t_actions)
        row.update(_time_envs(cases, seconds, repeats))
        for key in ("torch_eager", "torch_compiled"):
            if key in row and "numpy" in row:
                row[f"{key}_vs_numpy"] = row[key] / row["numpy"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def against_baseline(directory: str, sizes, engines, seconds: float, repeats: int, clock_name: str = "wall"
                     ) -> list[dict]:
    """Per engine ("numpy", "compiled"; "single": the single env, once, N = 1) and N: best
    env-steps/s of the old and the new tree and the paired ratios new/old and new/new (medians
    over the repeats), interleaved, on the clock `clock_name` ("wall" or "cpu", see :data:`CLOCKS`)."""
    clock = CLOCKS[clock_name]
    import torch

    from slungload_gym import SlungLoadEnv, SlungLoadVectorEnv
    from slungload_gym.torch_env import TorchSlungLoadVectorEnv

    package = _interleave.import_baseline(directory)
    old_single = importlib.import_module(f"{package}.env").SlungLoadEnv
    old = {"numpy": importlib.import_module(f"{package}.vector_env").SlungLoadVectorEnv,
           "compiled": importlib.import_module(f"{package}.torch_env").TorchSlungLoadVectorEnv,
           "single": lambda n: old_single()}  # a single env resets where its episode ends, in the block
    new = {"numpy": SlungLoadVectorEnv, "compiled": TorchSlungLoadVectorEnv, "single": lambda n: SlungLoadEnv()}
    torch.set_num_threads(1)
    rows = []
    for engine, n in [(e, n) for e in engines if e in new for n in ([1] if e == "single" else sizes)]:
        kwargs = {"compile": True} if engine == "compiled" else {}
        actions = _actions(n) if engine == "numpy" else [a[0] for a in _actions(1)] if engine == "single" \
            else [torch.as_tensor(a) for a in _actions(n)]
        envs = {"old": old[engine](n, **kwargs), "new": new[engine](n, **kwargs), "new_again": new[engine](n, **kwargs)}
        _time_envs({name: (env, actions) for name, env in envs.items()}, seconds, 1, clock)  # warm-up, compiles
        rates = _interleave.interleaved({name: partial(timed_block, env, actions, seconds, clock)
                                         for name, env in envs.items()}, repeats, rotate=True)
        rows.append({"engine": engine, "N": n, "clock": clock_name, "load": round(os.getloadavg()[0], 2),
                     **{f"{name}_best": rate for name, rate in _interleave.best(rates).items()},
                     **{label: _interleave.paired_ratio(rates, a, b) for label, a, b in
                        (("new / old", "new", "old"), ("new_again / old", "new_again", "old"),
                         ("new_again / new (noise)", "new_again", "new"))}})
        print(json.dumps(rows[-1]), flush=True)
    return rows


COMPILE_PROBE = """
import time, torch, numpy as np
torch.set_num_threads(1)
from slungload_gym.torch_env import TorchSlungLoadVectorEnv
start = time.perf_counter()
env = TorchSlungLoadVectorEnv({n}, compile=True, device={device!r})
env.reset(seed=0)
env.step(torch.zeros({n}, 3))
env.step(torch.ones({n}, 3))
print(time.perf_counter() - start)
"""


def compile_times(n: int, device: str) -> dict:
    """Seconds to the first two compiled steps in a fresh process: cold cache, then warm."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TORCHINDUCTOR_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            result = subprocess.run([sys.executable, "-c", COMPILE_PROBE.format(n=n, device=device)], env=env,
                                    capture_output=True, text=True, check=True, cwd=ROOT)
            out[f"{label}_s"] = float(result.stdout.strip().splitlines()[-1])
    return out


TARGETS = {256: 2.0, 4096: 3.0, 65536: 4.0}  # compiled / numpy, whole step, no lag
LAG_TARGET = 0.8  # lag / no-lag, compiled


def target_rows(rows: list[dict]) -> list[tuple[str, int, float, float]]:
    """(ratio, N, measured, minimum) for each target the rows allow."""
    def best(n: int, lag: bool, key: str) -> float | None:
        values = [row[key] for row in rows if row["N"] == n and row["lag"] == lag and key in row
                  and row.get("dtype", "float64") == "float64"]
        return max(values) if values else None

    out = []
    for n in sorted({row["N"] for row in rows}):
        compiled, numpy_rate = best(n, False, "torch_compiled"), best(n, False, "numpy")
        if n in TARGETS and compiled and numpy_rate:
            out.append(("compiled / numpy, no lag", n, compiled / numpy_rate, TARGETS[n]))
        lagged = best(n, True, "torch_compiled")
        if compiled and lagged:
            out.append(("lag / no lag, compiled", n, lagged / compiled, LAG_TARGET))
    return out


def markdown(results: dict) -> str:
    lines = [f"# Engine benchmark ({results['machine']['device']}, {results['machine']['cpu']})", "",
             f"torch {results['machine']['torch']}, numpy {results['machine']['numpy']}, Python "
             f"{results['machine']['python']}; float64 unless the dtype column says otherwise, 0.02 s, 3 substeps, "
             "random actions, NEXT_STEP autoreset. "
             "env-steps/s, best of the repeats.", "",
             "| N | lag | dtype | threads | numpy | torch eager | torch compiled | compiled / numpy |",
             "|---|---|---|---|---|---|---|---|"]
    for row in results["rows"]:
        def fmt(key):
            return f"{row[key] / 1e3:,.0f}k" if key in row else "–"
        ratio = f"{row['torch_compiled_vs_numpy']:.2f}×" if "torch_compiled_vs_numpy" in row else "–"
        lines.append(f"| {row['N']} | {'yes' if row['lag'] else 'no'} | {row.get('dtype', 'float64')} | "
                     f"{row['threads']} | {fmt('numpy')} | "
                     f"{fmt('torch_eager')} | {fmt('torch_compiled')} | {ratio} |")
    targets = target_rows(results["rows"])
    if targets:
        lines += ["", "Targets (the torch-engine issue; compiled at its best thread count, numpy single-threaded):", "",
                  "| ratio | N | measured | target | met |", "|---|---|---|---|---|"]
        for name, n, value, minimum in targets:
            lines.append(f"| {name} | {n} | {value:.2f}× | ≥ {minimum}× | {'yes' if value >= minimum else '**no**'} |")
    if "compile" in results:
        c = results["compile"]
        lines += ["", f"Compile time to the first two steps (N={c['N']}): cold cache {c['cold_s']:.1f} s, "
                      f"warm on-disk cache {c['warm_s']:.1f} s."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 4096, 65536])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--engines", nargs="+", default=["numpy", "eager", "compiled"],
                        choices=["numpy", "eager", "compiled", "single"],
                        help="(single: the single env, with --baseline only)")
    parser.add_argument("--seconds", type=float, default=0.25, help="length of one timed block")
    parser.add_argument("--repeats", type=int, default=16,
                        help="timed blocks per engine, interleaved (many short blocks: on a shared machine whose "
                             "speed swings by 2x within seconds, each engine then meets its fast phases)")
    parser.add_argument("--dtypes", nargs="+", default=["float64"], choices=["float64", "float32"],
                        help="the torch engine's dtypes (numpy runs in float64 only)")
    parser.add_argument("--no-compile-times", action="store_true")
    parser.add_argument("--baseline", metavar="DIR",
                        help="compare with the package slungload_gym_old in DIR (numpy, compiled, single; see above)")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                        help="time the blocks in wall time or in this process's CPU time (see above)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "engines.json"))
    args = parser.parse_args(argv)
    if args.baseline:
        engines = [e for e in args.engines if e in ("numpy", "compiled", "single")]
        rows = against_baseline(args.baseline, args.sizes, engines, args.seconds, args.repeats, args.clock)
        Path(args.out).write_text(json.dumps({"baseline": args.baseline, "rows": rows}, indent=1))
        return 0
    import torch

    machine = {"cpu": _interleave.cpu_name(), "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
               "torch": torch.__version__,
               "device": torch.cuda.get_device_name() if args.device.startswith("cuda") else "CPU"}
    results = {"machine": machine, "rows": measure(args.sizes, args.threads, args.device, args.seconds,
                                                   args.repeats, args.engines, args.dtypes)}
    if not args.no_compile_times and "compiled" in args.engines:
        results["compile"] = dict(N=args.sizes[0], **compile_times(args.sizes[0], args.device))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
