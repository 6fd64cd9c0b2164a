"""Counter-based generator benchmark: Philox4x32-10 words per second on numpy, torch eager and
torch compiled, plus float64 uniforms and normals, in one run on one machine.

    python benchmarks/counter_rng.py [--words 1000000] [--threads 1] [--device cpu|cuda]

Each figure is the best of ``--repeats`` timed calls, the backends' calls interleaved (one call
of each per repeat), so that a machine whose speed drifts slows every backend alike. The draws
are made as an engine would: ``rows`` sub-envs × ``words / rows`` words each (one key, the
sub-env index and the episode in the counter). Also timed: ``keys_from_seeds`` for N rows (the
work of a seeded reset that gives row i the key of seed s + i).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from slungload_gym import counter_rng as rng


def _best_rate(calls: dict, count: int, repeats: int) -> dict:
    best = dict.fromkeys(calls, 0.0)
    for call in calls.values():
        call()  # warm-up (and the compile)
    for _ in range(repeats):
        for name, call in calls.items():
            start = time.perf_counter()
            call()
            best[name] = max(best[name], count / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--words", type=int, default=10 ** 6)
    parser.add_argument("--rows", type=int, default=4096)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    backend = rng.torch_words(args.device)
    blocks = args.words // 4 // args.rows
    key = rng.key_from_seed(0)
    sub_env_np = np.arange(args.rows, dtype=np.int64)
    sub_env_t = torch.arange(args.rows, device=args.device)
    key_t = tuple(torch.full((args.rows,), k, device=args.device) for k in key)

    def torch_words(key0, key1, sub_env):
        return torch.stack(rng.block_words((key0, key1), sub_env, 1, blocks, backend=backend))

    def torch_draws(key0, key1, sub_env):
        u = rng.uniform((key0, key1), sub_env, 1, 2 * blocks, backend=backend)
        return u, rng.normal((key0, key1), sub_env, 1, 2 * blocks, stream=1, backend=backend)

    compiled_words = torch.compile(torch_words, fullgraph=True, dynamic=False)
    compiled_draws = torch.compile(torch_draws, fullgraph=True, dynamic=False)
    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)
    count = 4 * blocks * args.rows
    words = _best_rate({
        "numpy": lambda: rng.block_words(key, sub_env_np, 1, blocks),
        "torch eager": lambda: (torch_words(*key_t, sub_env_t), sync()),
        "torch compiled": lambda: (compiled_words(*key_t, sub_env_t), sync()),
    }, count, args.repeats)
    draws = _best_rate({
        "numpy": lambda: (rng.uniform(key, sub_env_np, 1, 2 * blocks), rng.normal(key, sub_env_np, 1, 2 * blocks, stream=1)),
        "torch eager": lambda: (torch_draws(*key_t, sub_env_t), sync()),
        "torch compiled": lambda: (compiled_draws(*key_t, sub_env_t), sync()),
    }, count, args.repeats)
    print(f"{count:.3g} words ({args.rows} rows x {4 * blocks}), {args.threads} thread(s), device {args.device}")
    for name in words:
        print(f"  {name:15s} words {words[name] / 1e6:8.1f} M/s   uniform64 + normal64 (same words) "
              f"{draws[name] / 1e6:8.1f} Mwords/s")
    for n in (4096, 65536):
        start = time.perf_counter()
        rng.keys_from_seeds(0, n)
        print(f"  keys_from_seeds(0, {n}) (numpy): {(time.perf_counter() - start) * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
