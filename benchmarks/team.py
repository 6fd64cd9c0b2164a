"""Team-lift engine speed (issue 22), in one run: the numpy team vector env at n = 3 against the
single-quadrotor numpy vector env, and the compiled torch team engine against the numpy team
engine, at N = 4096 (float64, 0.02 s, 3 substeps, zero actions, NEXT_STEP autoreset).

Blocks of 10 steps are interleaved, the best block counts; a block is timed in this process's
CPU time (time.process_time: on a shared machine the time other processes take is not counted;
with one thread it is the step's cost). Writes benchmarks/team.json.

``--baseline CHECKOUT`` adds that checkout's team engines (its ``slungload_gym`` package copied
under another name and imported beside this one), stepped in the same interleaved blocks: a
before/after comparison in one run.

    python benchmarks/team.py [--num-envs 4096] [--threads 1] [--blocks 7] [--baseline /work/main]
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import time
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np

import slungload_gym  # noqa: F401  (registers the ids)

if __package__:
    from . import _interleave
else:  # run as a script: python benchmarks/team.py
    import _interleave


def _baseline_engines(checkout: str, N: int, torch) -> dict:
    """The team numpy and compiled torch engines of another checkout's package (copied as
    ``slungload_gym_baseline``: its imports are relative, so both packages load side by side)."""
    package = _interleave.import_baseline(checkout, "slungload_gym_baseline")
    make = importlib.import_module(f"{package}.team.vector_env").make_team_vector_env
    return {"baseline_team_numpy": (make(num_envs=N, max_episode_steps=500), np.zeros((N, 3, 3), np.float32)),
            "baseline_team_torch_compiled": (make(num_envs=N, max_episode_steps=500, backend="torch", compile=True),
                                             torch.zeros(N, 3, 3, dtype=torch.float64))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--blocks", type=int, default=7)
    parser.add_argument("--baseline", help="another checkout whose team engines are timed alongside")
    parser.add_argument("--out", default=str(Path(__file__).with_name("team.json")))
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    N = args.num_envs
    make = dict(num_envs=N, vectorization_mode="vector_entry_point")
    engines = {
        "single_numpy": (gym.make_vec("slungload_gym/SlungLoad-v1", **make), np.zeros((N, 3), np.float32)),
        "team_numpy": (gym.make_vec("slungload_gym/SlungLoadTeam-v0", **make), np.zeros((N, 3, 3), np.float32)),
    }
    compiled = gym.make_vec("slungload_gym/SlungLoadTeam-v0", backend="torch", compile=True, **make)
    engines["team_torch_compiled"] = (compiled, torch.zeros(N, 3, 3, dtype=torch.float64))
    if args.baseline:
        engines.update(_baseline_engines(args.baseline, N, torch))
    first_steps = {}  # the compiled engines' include the compile (or the cache's load)
    for name, (env, action) in engines.items():
        start = time.perf_counter()
        _interleave.warm_up(env, [action], 1)
        first_steps[name] = round(time.perf_counter() - start, 1)
    blocks = {name: partial(_interleave.env_steps_per_second, env, [action], 0.0, _interleave.CLOCKS["cpu"], 10)
              for name, (env, action) in engines.items()}  # exactly 10 steps, in CPU time
    rates = _interleave.best(_interleave.interleaved(blocks, args.blocks))
    result = {
        "num_envs": N, "num_quads": 3, "threads": args.threads, "torch": torch.__version__, "numpy": np.__version__,
        "python": platform.python_version(), "machine": platform.processor() or platform.machine(),
        "env_steps_per_s": {k: round(v) for k, v in rates.items()},
        "team_over_single_numpy": rates["team_numpy"] / rates["single_numpy"],
        "compiled_over_numpy_team": rates["team_torch_compiled"] / rates["team_numpy"],
        "first_steps_s": first_steps, "clock": "process_time",
    }
    if args.baseline:
        result["baseline"] = args.baseline
        result["baseline_team_over_single_numpy"] = rates["baseline_team_numpy"] / rates["single_numpy"]
        result["baseline_compiled_over_numpy_team"] = (rates["baseline_team_torch_compiled"]
                                                       / rates["baseline_team_numpy"])
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
