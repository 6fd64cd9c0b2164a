"""Performance benchmark: ``slungload bench [--quick] [--out DIR] [--profile]``.

Measures in ONE process on the same machine, with ``time.perf_counter``, a warm-up, a calibrated
number of steps per repeat and pre-sampled action arrays (so the RNG is not timed):

* single env steps/s through ``gym.make`` (ours, Pendulum-v1, CartPole-v1; reset on termination or
  truncation for all three);
* vector env-steps/s of our native vector env at N = 1, 16, 256, 1024, 4096, next to
  ``SyncVectorEnv(Pendulum-v1)`` and ``SyncVectorEnv`` of our single env at the same N
  (SAME_STEP autoreset everywhere);
* the SB3 adapter's per-step overhead (adapter.step vs the raw vector env step);
* SB3 PPO steps/s on the adapter at N=256 (full ``learn`` and rollout collection alone) next to a
  zero-cost null ``VecEnv`` with the same spaces (the ceiling);
* memory per sub-env (bytes of the vector env's (N, ...) arrays / N, and tracemalloc of building N=4096
  minus N=16, divided by 4080);
* the hybrid slack–taut cable (``cable_model="hybrid"``) next to the taut cable, interleaved: single
  and vector (N = 256, 4096) steps/s under near-hover actions, where no event occurs (counted), and
  the episode lengths and ends of random-action episodes in both models.

Reported rates are the best repeat (least disturbed on a shared machine); medians are in the JSON.
Writes ``DIR/bench.json`` and ``DIR/bench.md`` (machine, table, ratios vs targets).
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import json
import os
import platform
import pstats
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import slungload_gym  # noqa: F401  (registers the slungload_gym/* ids)
from slungload_baselines.machine import cpu_model
from slungload_gym.cli import (HelpFormatter, make_output_dir, non_negative_int, output_dir, output_file, positive_float,
                               positive_int, slungload_env_id)

OUR_ID = "slungload_gym/SlungLoad-v1"
VECTOR_NS = (1, 16, 256, 1024, 4096)
QUICK_VECTOR_NS = (1, 16, 256, 1024)
TARGETS = {  # name -> (minimum, aim); the single-env and PPO targets are those of the torch-engine issue
    "single_vs_pendulum": (0.7, 1.0),
    "vector4096_vs_sync_pendulum4096": (14.0, 20.0),
    "vector4096_vs_best_sync_pendulum": (14.0, 20.0),
    "vector4096_vs_vector1024": (1.3, None),
    "ppo_adapter_vs_null": (0.9, None),
    "hybrid_single_vs_taut": (0.7, None),
    "hybrid_vector4096_vs_taut": (0.7, None),
}
HYBRID_VECTOR_NS = (256, 4096)


# --- timing helpers ---------------------------------------------------------------------------------

class Case:
    """One timed workload: ``run(actions)`` over a list of per-call actions cycled from ``pool``."""

    def __init__(self, run: Callable[[list], Any], pool: Sequence[Any], items_per_call: int, min_calls: int = 3):
        self.run, self.pool, self.items_per_call, self.min_calls = run, pool, items_per_call, min_calls
        self.n_calls = min_calls
        self.rates: list[float] = []

    def actions(self, n_calls: int) -> list:
        return [self.pool[i % len(self.pool)] for i in range(n_calls)]

    def timed(self, n_calls: int) -> float:
        actions = self.actions(n_calls)
        gc.collect()
        t0 = time.perf_counter()
        self.run(actions)
        return time.perf_counter() - t0

    def calibrate(self, target_s: float) -> None:
        self.run(self.actions(min(len(self.pool), 2)))  # warm-up (caches, lazy allocations)
        n_probe = self.min_calls
        per_call = max(self.timed(n_probe) / n_probe, 1e-7)
        if per_call * n_probe < target_s / 4:  # refine on a longer probe for cheap calls
            n_probe = int(min(max(target_s / 4 / per_call, n_probe), 200_000))
            per_call = max(self.timed(n_probe) / n_probe, 1e-7)
        self.n_calls = int(max(self.min_calls, target_s / per_call))

    def result(self) -> dict[str, Any]:
        return {"best": max(self.rates), "median": statistics.median(self.rates), "calls_per_repeat": self.n_calls,
                "items_per_call": self.items_per_call, "repeats": len(self.rates)}


def measure_interleaved(cases: dict[str, Case], target_s: float, repeats: int) -> dict[str, dict[str, Any]]:
    """Calibrate each case to ~``target_s`` per repeat, then time repeats round-robin (case A, B, C, A, ...)
    so that compared workloads see the same machine load; items/s best and median per case."""
    for case in cases.values():
        case.calibrate(target_s)
    for _ in range(repeats):
        for case in cases.values():
            case.rates.append(case.n_calls * case.items_per_call / case.timed(case.n_calls))
    return {name: case.result() for name, case in cases.items()}


def action_pool(space: gym.Space, count: int, seed: int) -> list:
    space.seed(seed)
    return [space.sample() for _ in range(count)]


# --- env factories ----------------------------------------------------------------------------------

def make_native_vector(env_id: str, num_envs: int, **kwargs):
    """Our native vector env (vector_entry_point, SAME_STEP); falls back to SyncVectorEnv SAME_STEP for plain ids."""
    spec = gym.spec(env_id)
    if spec.vector_entry_point is not None:
        kwargs.setdefault("autoreset_mode", "same_step")  # like the SyncVectorEnv peers (and SB3)
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs), "native"
    return make_sync_vector(env_id, num_envs, **kwargs), "sync"


def make_sync_vector(env_id: str, num_envs: int, **kwargs) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: gym.make(env_id, **kwargs) for _ in range(num_envs)],
                         autoreset_mode=AutoresetMode.SAME_STEP)


def single_env_run(env: gym.Env) -> Callable[[list], None]:
    step, reset = env.step, env.reset

    def run(actions: list) -> None:
        for action in actions:
            _, _, terminated, truncated, _ = step(action)
            if terminated or truncated:
                reset()
    return run


def vector_env_run(vec) -> Callable[[list], None]:
    step = vec.step

    def run(actions: list) -> None:
        for action in actions:
            step(action)
    return run


def bench_single(env_ids: dict[str, str], target_s: float, repeats: int, seed: int) -> dict[str, Any]:
    """Single envs through gym.make, timed interleaved: name -> steps/s."""
    cases, envs = {}, []
    for name, env_id in env_ids.items():
        env = gym.make(env_id)
        env.reset(seed=seed)
        envs.append(env)
        cases[name] = Case(single_env_run(env), action_pool(env.action_space, 1024, seed), 1)
    results = measure_interleaved(cases, target_s, repeats)
    for env in envs:
        env.close()
    return results


def bench_vector(factories: dict[str, Callable[[int], Any]], num_envs: int, target_s: float, repeats: int,
                 seed: int) -> dict[str, Any]:
    """Vector envs at the same N, timed interleaved: name -> env-steps/s (+ build time)."""
    cases, vecs, build_s = {}, [], {}
    for name, factory in factories.items():
        t0 = time.perf_counter()
        vec = factory(num_envs)
        build_s[name] = time.perf_counter() - t0
        vec.reset(seed=seed)
        vecs.append(vec)
        cases[name] = Case(vector_env_run(vec), action_pool(vec.action_space, 8, seed), num_envs)
    results = measure_interleaved(cases, target_s, repeats)
    for name, vec in zip(factories, vecs):
        results[name]["build_s"] = build_s[name]
        vec.close()
    return results


# --- hybrid cable -----------------------------------------------------------------------------------

def _near_hover_pool(env, count: int, seed: int, spread: float = 0.03) -> list:
    """Actions within ±spread of the nominal hover force's action: the cable stays taut."""
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    hover = base.action_from_force([0.0, 0.0, base.nominal_params.hover_force])
    rng = np.random.default_rng(seed)
    return [(hover + rng.uniform(-spread, spread, 3)).astype(np.float32) for _ in range(count)]


def bench_hybrid(env_id: str, target_s: float, repeats: int, seed: int, vector_ns: Sequence[int] = HYBRID_VECTOR_NS
                 ) -> dict[str, Any]:
    """Taut and hybrid cable, timed interleaved under near-hover actions (no events), single and
    vector; the events seen during the timing are counted so that "no event" is checked."""
    out: dict[str, Any] = {"single": {}, "vector": {}}
    cases, envs = {}, {}
    for model in ("taut", "hybrid"):
        env = gym.make(env_id, cable_model=model)
        env.reset(seed=seed)
        envs[model] = env
        cases[model] = Case(single_env_run(env), _near_hover_pool(env, 1024, seed), 1)
    out["single"] = measure_interleaved(cases, target_s, repeats)
    for model, env in envs.items():
        out["single"][model]["events"] = _count_events(env, _near_hover_pool(env, 1024, seed)) if model == "hybrid" \
            else 0
        env.close()
    for n in vector_ns:
        cases, vecs = {}, {}
        for model in ("taut", "hybrid"):
            vec = make_native_vector(env_id, n, cable_model=model)[0]
            vec.reset(seed=seed)
            vecs[model] = vec
            pool = [np.tile(a, (n, 1)) + np.random.default_rng(seed + i).uniform(-0.01, 0.01, (n, 3)).astype(np.float32)
                    for i, a in enumerate(_near_hover_pool(vec, 8, seed))]
            cases[model] = Case(vector_env_run(vec), pool, n)
        timed = measure_interleaved(cases, target_s, repeats if n < 1024 else max(2, min(repeats, 3)))
        events = 0
        vecs["hybrid"].reset(seed=seed)
        for actions in cases["hybrid"].pool[:8] * 4:
            info = vecs["hybrid"].step(actions)[4]
            events += int(info["jerks"].sum() + info["slack_events"].sum())
        timed["hybrid"]["events"] = events
        out["vector"][str(n)] = timed
        for vec in vecs.values():
            vec.close()
    return out


def _count_events(env, actions: list) -> int:
    env.reset(seed=0)
    events = 0
    for action in actions:
        _, _, terminated, truncated, info = env.step(action)
        events += int(info["jerks"]) + int(info["slack_events"])
        if terminated or truncated:
            env.reset()
    return events


def random_action_episodes(env_id: str, num_episodes: int, seed: int) -> dict[str, Any]:
    """Episode lengths and how they end under uniform random actions, taut against hybrid cable
    (native vector env, one episode per sub-env, the registered time limit)."""
    from slungload_gym import TERMINATION_REASONS

    out: dict[str, Any] = {}
    for model in ("taut", "hybrid"):
        vec = gym.make_vec(env_id, num_envs=num_episodes, vectorization_mode="vector_entry_point",
                           cable_model=model, autoreset_mode="disabled")
        vec.reset(seed=seed)
        vec.action_space.seed(seed)
        length = np.zeros(num_episodes, dtype=np.int64)
        ended = np.zeros(num_episodes, dtype=bool)
        reason = np.zeros(num_episodes, dtype=np.int64)
        jerks = 0
        while not ended.all():
            actions = vec.action_space.sample()
            _, _, terminated, truncated, info = vec.step(actions)
            running = ~ended
            length[running] += 1
            if model == "hybrid":
                jerks += int(info["jerks"][running].sum())
            newly = running & (terminated | truncated)
            reason[newly & terminated] = info["termination"][newly & terminated]
            reason[newly & truncated & ~terminated] = -1
            ended |= newly
            if ended.all():
                break
            done = terminated | truncated  # finished sub-envs go on from a fresh start (ignored)
            if done.any():
                vec.reset(options={"reset_mask": done})
        vec.close()
        counts = {("time_limit" if code == -1 else TERMINATION_REASONS[code]): int((reason == code).sum())
                  for code in sorted(set(reason.tolist()))}
        out[model] = {"episodes": num_episodes, "mean_length": float(length.mean()),
                      "median_length": float(np.median(length)),
                      "quantiles_10_50_90": [float(q) for q in np.quantile(length, (0.1, 0.5, 0.9))],
                      "ends": counts, **({"jerks_per_episode": jerks / num_episodes} if model == "hybrid" else {})}
    return out


# --- SB3 --------------------------------------------------------------------------------------------

def make_null_vec_env(observation_space: gym.Space, action_space: gym.Space, num_envs: int):
    """Zero-cost SB3 VecEnv with the given spaces: zeros, never done (the throughput ceiling)."""
    from stable_baselines3.common.vec_env import VecEnv

    class NullVecEnv(VecEnv):
        render_mode = None

        def __init__(self):
            super().__init__(num_envs, observation_space, action_space)
            self._obs = np.zeros((num_envs, *observation_space.shape), observation_space.dtype)
            self._rewards = np.zeros(num_envs, np.float32)
            self._dones = np.zeros(num_envs, bool)
            self._infos = [{} for _ in range(num_envs)]

        def reset(self):
            return self._obs

        def step_async(self, actions):
            pass

        def step_wait(self):
            return self._obs, self._rewards, self._dones, self._infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None):
            setattr(self, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self, method_name)(*args, **kwargs) for _ in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._get_indices(indices)]

    return NullVecEnv()


def bench_ppo(make_venvs: dict[str, Callable[[], Any]], n_steps: int, iterations: int, repeats: int, seed: int,
              batch_size: int, n_epochs: int) -> dict[str, Any]:
    """PPO ``learn`` steps/s and rollout-collection steps/s (policy inference + env + buffer) for each
    VecEnv, repeats interleaved across the VecEnvs."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import Logger

    models, callbacks = {}, {}
    for name, make_venv in make_venvs.items():
        model = PPO("MlpPolicy", make_venv(), n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs, seed=seed,
                    device="cpu", verbose=0)
        model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default leaves an empty /tmp/SB3-* folder
        model.learn(total_timesteps=n_steps * model.env.num_envs)  # warm-up: setup, first reset, torch kernels
        callbacks[name] = CallbackList([])
        callbacks[name].init_callback(model)
        models[name] = model
    learn_rates = {name: [] for name in models}
    rollout_rates = {name: [] for name in models}
    for _ in range(repeats):
        for name, model in models.items():
            per_iteration = n_steps * model.env.num_envs
            gc.collect()
            t0 = time.perf_counter()
            model.learn(total_timesteps=iterations * per_iteration, reset_num_timesteps=False)
            learn_rates[name].append(iterations * per_iteration / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            for _ in range(iterations):
                model.collect_rollouts(model.env, callbacks[name], model.rollout_buffer, n_rollout_steps=n_steps)
            rollout_rates[name].append(iterations * per_iteration / (time.perf_counter() - t0))
    results = {}
    for name, model in models.items():
        results[name] = {
            "learn": {"best": max(learn_rates[name]), "median": statistics.median(learn_rates[name])},
            "rollout": {"best": max(rollout_rates[name]), "median": statistics.median(rollout_rates[name])},
            "num_envs": model.env.num_envs, "n_steps": n_steps, "iterations": iterations, "batch_size": batch_size,
            "n_epochs": n_epochs, "repeats": repeats}
        model.env.close()
    return results


def bench_adapter_overhead(env_id: str, num_envs: int, target_s: float, repeats: int, seed: int) -> dict[str, Any]:
    """adapter.step (default, and with ``done_info_keys=()``) vs stepping the same vector env instance
    directly, interleaved."""
    from slungload_baselines.sb3_vec_env import SB3VecEnvAdapter

    vec, kind = make_native_vector(env_id, num_envs)
    adapters = {"adapter": SB3VecEnvAdapter(vec), "adapter_minimal": SB3VecEnvAdapter(vec, done_info_keys=())}
    for adapter in adapters.values():
        adapter.seed(seed)
        adapter.reset()
    pool = action_pool(vec.action_space, 8, seed)

    def stepper(adapter) -> Callable[[list], None]:
        def run(actions: list) -> None:
            step = adapter.step
            for action in actions:
                step(action)
        return run
    cases = {"raw": Case(vector_env_run(vec), pool, num_envs)}
    cases.update({name: Case(stepper(adapter), pool, num_envs) for name, adapter in adapters.items()})
    timed = measure_interleaved(cases, target_s, repeats)
    vec.close()
    raw = timed["raw"]
    result = {"num_envs": num_envs, "kind": kind, "raw": raw}
    for name in adapters:
        result[name] = timed[name]
        result[f"{name}_overhead_us_per_batch_step"] = (1.0 / timed[name]["best"] - 1.0 / raw["best"]) * num_envs * 1e6
        result[f"{name}_ratio"] = timed[name]["best"] / raw["best"]
    return result


# --- memory -----------------------------------------------------------------------------------------

def array_bytes(obj: Any, num_envs: int, depth: int = 4, seen: set[int] | None = None) -> int:
    """Bytes of the distinct numpy arrays reachable from ``obj`` (attributes, dicts, lists) with an axis
    of length ``num_envs``."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth < 0:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        base = obj if obj.base is None else obj.base
        if isinstance(base, np.ndarray) and base is not obj:
            return array_bytes(base, num_envs, depth, seen)
        return obj.nbytes if num_envs in obj.shape else 0
    if isinstance(obj, dict):
        return sum(array_bytes(v, num_envs, depth - 1, seen) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(array_bytes(v, num_envs, depth - 1, seen) for v in obj[:64])
    if hasattr(obj, "__dict__") and not isinstance(obj, type) and type(obj).__module__.split(".")[0] not in (
            "numpy", "builtins"):
        return sum(array_bytes(v, num_envs, depth - 1, seen) for v in vars(obj).values())
    return 0


def traced_bytes(factory: Callable[[int], Any], num_envs: int, seed: int) -> int:
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    vec = factory(num_envs)
    vec.reset(seed=seed)
    vec.step(vec.action_space.sample())
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    vec.close()
    del vec
    return after - before


def bench_memory(env_id: str, seed: int, large: int, small: int = 16) -> dict[str, Any]:
    native = lambda n: make_native_vector(env_id, n)[0]  # noqa: E731
    vec = native(large)
    vec.reset(seed=seed)
    vec.step(vec.action_space.sample())
    arrays = array_bytes(vec.unwrapped, large)
    vec.close()
    traced = (traced_bytes(native, large, seed) - traced_bytes(native, small, seed)) / (large - small)
    sync_n = min(large, 256)
    sync = (traced_bytes(lambda n: make_sync_vector(env_id, n), sync_n, seed)
            - traced_bytes(lambda n: make_sync_vector(env_id, n), small, seed)) / (sync_n - small)
    return {"num_envs": large, "array_bytes_per_env": arrays / large, "traced_bytes_per_env": traced,
            "sync_single_env_traced_bytes_per_env": sync, "sync_num_envs": sync_n}


# --- profiling --------------------------------------------------------------------------------------

def profile(run: Callable[[list], None], actions: list, top: int = 20) -> tuple[str, list[dict[str, Any]]]:
    profiler = cProfile.Profile()
    profiler.enable()
    run(actions)
    profiler.disable()
    stream = io.StringIO()
    stats = pstats.Stats(profiler, stream=stream).sort_stats("tottime")
    stats.print_stats(top)
    rows = []
    for (filename, line, name), (cc, nc, tt, ct, _) in sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]:
        rows.append({"function": f"{Path(filename).name}:{line}({name})", "calls": nc,
                     "tottime_s": tt, "cumtime_s": ct})
    return stream.getvalue(), rows


def run_profiles(env_id: str, out: Path, seed: int, num_envs: int) -> dict[str, Any]:
    env = gym.make(env_id)
    env.reset(seed=seed)
    pool = action_pool(env.action_space, 1024, seed)
    text_single, rows_single = profile(single_env_run(env), [pool[i % 1024] for i in range(20_000)])
    vec, _ = make_native_vector(env_id, num_envs)
    vec.reset(seed=seed)
    vpool = action_pool(vec.action_space, 8, seed)
    text_vec, rows_vec = profile(vector_env_run(vec), [vpool[i % 8] for i in range(100)])
    (out / "profile_single.txt").write_text(text_single)
    (out / f"profile_vector_{num_envs}.txt").write_text(text_vec)
    return {"single_20000_steps": rows_single, f"vector_{num_envs}_100_steps": rows_vec}


# --- report -----------------------------------------------------------------------------------------

def machine_info() -> dict[str, Any]:
    cpu = cpu_model()
    versions = {"python": platform.python_version(), "numpy": np.__version__, "gymnasium": gym.__version__}
    for name in ("stable_baselines3", "torch"):
        module = sys.modules.get(name)
        if module is not None:
            versions[name] = module.__version__
    info = {"cpu": cpu, "logical_cores": os.cpu_count(), "platform": platform.platform(), **versions}
    try:
        info["usable_cores"] = len(os.sched_getaffinity(0))
        info["load_average_at_start"] = os.getloadavg()
    except (AttributeError, OSError):
        pass
    return info


def compute_ratios(results: dict[str, Any]) -> dict[str, Any]:
    single = results["single"]
    vector = results["vector"]
    ratios: dict[str, Any] = {}

    def put(name: str, numerator: float | None, denominator: float | None, what: str) -> None:
        minimum, aim = TARGETS[name]
        value = None if numerator is None or denominator is None else numerator / denominator
        ratios[name] = {"value": value, "minimum": minimum, "aim": aim, "what": what,
                        "meets_minimum": None if value is None else bool(value >= minimum)}

    best = lambda entry: None if entry is None else entry["best"]  # noqa: E731
    put("single_vs_pendulum", best(single.get("ours")), best(single.get("Pendulum-v1")),
        "single env steps/s / Pendulum-v1 steps/s (gym.make)")
    ours4096 = vector["ours"].get("4096")
    put("vector4096_vs_sync_pendulum4096", best(ours4096), best(vector["sync_pendulum"].get("4096")),
        "vector env N=4096 / SyncVectorEnv(Pendulum-v1, 4096)")
    sync_rates = [entry["best"] for entry in vector["sync_pendulum"].values()]
    put("vector4096_vs_best_sync_pendulum", best(ours4096), max(sync_rates) if sync_rates else None,
        "vector env N=4096 / fastest SyncVectorEnv(Pendulum-v1) at any N (conservative)")
    put("vector4096_vs_vector1024", best(ours4096), best(vector["ours"].get("1024")),
        "vector env N=4096 / vector env N=1024 (env-steps/s)")
    hybrid = results.get("hybrid")
    if hybrid:
        put("hybrid_single_vs_taut", best(hybrid["single"].get("hybrid")), best(hybrid["single"].get("taut")),
            "hybrid cable / taut cable, single env steps/s, no event")
        n_largest = "4096" if "4096" in hybrid["vector"] else max(hybrid["vector"], key=int)
        largest = hybrid["vector"][n_largest]  # --quick times N = 256 only: the label says which N was timed
        put("hybrid_vector4096_vs_taut", best(largest.get("hybrid")), best(largest.get("taut")),
            f"hybrid cable / taut cable, vector env N={n_largest} env-steps/s, no event")
    ppo = results.get("ppo", {})
    engines = [ppo[key]["learn"]["best"] for key in ("adapter", "adapter_torch") if key in ppo]
    put("ppo_adapter_vs_null", max(engines) if engines else None, ppo.get("null", {}).get("learn", {}).get("best"),
        "PPO learn steps/s on the adapter (fastest CPU engine) / on a null VecEnv")
    return ratios


def _fmt(rate: float | None) -> str:
    if rate is None:
        return "–"
    if rate >= 1e6:
        return f"{rate / 1e6:.2f} M"
    if rate >= 1e3:
        return f"{rate / 1e3:.1f} k"
    return f"{rate:.0f}"


def markdown(results: dict[str, Any]) -> str:
    m = results["machine"]
    lines = [
        "# slungload_gym benchmark",
        "",
        f"Machine: {m['cpu']}, {m.get('usable_cores', m['logical_cores'])} usable cores "
        f"({m['logical_cores']} logical), load average at start {', '.join(f'{x:.2f}' for x in m.get('load_average_at_start', ()))}; "
        f"Python {m['python']}, numpy {m['numpy']}, gymnasium {m['gymnasium']}"
        + (f", SB3 {m['stable_baselines3']}, torch {m['torch']} (threads {results['settings']['torch_threads']})"
           if "torch" in m else "") + ".",
        f"Mode: {'quick' if results['settings']['quick'] else 'full'}; rates are the best of "
        f"{results['settings']['repeats']} repeats of ~{results['settings']['target_s']} s, float64 physics, "
        f"control period 0.02 s, random actions (episodes end and autoreset), wall time {results['wall_s']:.0f} s.",
        "",
        "## Single env (gym.make, steps/s)",
        "",
        "| env | steps/s (best) | median | vs Pendulum-v1 |",
        "|---|---:|---:|---:|",
    ]
    single = results["single"]
    pend = single.get("Pendulum-v1", {}).get("best")
    for name, entry in single.items():
        ratio = f"{entry['best'] / pend:.2f}×" if pend else "–"
        label = results["settings"].get("env_id", OUR_ID) if name == "ours" else name
        lines.append(f"| {label} | {_fmt(entry['best'])} | {_fmt(entry['median'])} | {ratio} |")
    vector = results["vector"]
    lines += ["", f"## Vector env (env-steps/s; ours = {results['settings'].get('env_id', OUR_ID)}, "
              f"{vector['kind']} vector env)", "",
              "| N | ours | SyncVectorEnv(Pendulum-v1) | SyncVectorEnv(ours single) | ours / Sync(Pendulum) "
              "| ours / Sync(ours) |", "|---:|---:|---:|---:|---:|---:|"]
    for n in results["settings"]["vector_ns"]:
        key = str(n)
        ours = vector["ours"].get(key, {}).get("best")
        pend_n = vector["sync_pendulum"].get(key, {}).get("best")
        sync_ours = vector["sync_ours"].get(key, {}).get("best")
        r1 = f"{ours / pend_n:.1f}×" if ours and pend_n else "–"
        r2 = f"{ours / sync_ours:.1f}×" if ours and sync_ours else "–"
        lines.append(f"| {n} | {_fmt(ours)} | {_fmt(pend_n)} | {_fmt(sync_ours)} | {r1} | {r2} |")
    if results.get("adapter"):
        lines += ["", "## SB3 adapter overhead (adapter.step vs raw vector env step, same instance, interleaved)", "",
                  "| N | raw env-steps/s | adapter (default) | ratio | µs per batch step "
                  "| adapter, done_info_keys=() | ratio | µs per batch step |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for entry in results["adapter"]:
            lines.append(f"| {entry['num_envs']} | {_fmt(entry['raw']['best'])} | {_fmt(entry['adapter']['best'])} "
                         f"| {entry['adapter_ratio']:.2f} | {entry['adapter_overhead_us_per_batch_step']:.0f} "
                         f"| {_fmt(entry['adapter_minimal']['best'])} | {entry['adapter_minimal_ratio']:.2f} "
                         f"| {entry['adapter_minimal_overhead_us_per_batch_step']:.0f} |")
    if results.get("ppo"):
        ppo = results["ppo"]
        a, z = ppo["adapter"], ppo["null"]
        lines += ["", f"## SB3 PPO (N={a['num_envs']}, n_steps={a['n_steps']}, batch_size={a['batch_size']}, "
                  f"n_epochs={a['n_epochs']}, {a['iterations']} iterations per repeat, device=cpu)", "",
                  "| VecEnv | learn steps/s | rollout-only steps/s |", "|---|---:|---:|",
                  f"| SB3VecEnvAdapter(ours) | {_fmt(a['learn']['best'])} | {_fmt(a['rollout']['best'])} |"]
        if "adapter_torch" in ppo:
            t = ppo["adapter_torch"]
            lines += [f"| SB3VecEnvAdapter(ours, torch compiled, numpy at the boundary) | {_fmt(t['learn']['best'])} "
                      f"| {_fmt(t['rollout']['best'])} |"]
        lines += [f"| null VecEnv (ceiling) | {_fmt(z['learn']['best'])} | {_fmt(z['rollout']['best'])} |"]
        for key, label in (("adapter", "ratio (numpy engine)"), ("adapter_torch", "ratio (torch compiled)")):
            if key in ppo:
                e = ppo[key]
                lines += [f"| {label} | {e['learn']['best'] / z['learn']['best']:.2f} | "
                          f"{e['rollout']['best'] / z['rollout']['best']:.2f} |"]
    if results.get("memory"):
        mem = results["memory"]
        lines += ["", "## Memory per sub-env", "",
                  f"- native vector env arrays with an N axis, N={mem['num_envs']}: "
                  f"{mem['array_bytes_per_env']:.0f} B per sub-env",
                  f"- tracemalloc (build+reset+step N={mem['num_envs']} minus N=16) / {mem['num_envs'] - 16}: "
                  f"{mem['traced_bytes_per_env']:.0f} B per sub-env",
                  f"- SyncVectorEnv of the single env (tracemalloc, N={mem['sync_num_envs']} minus 16): "
                  f"{mem['sync_single_env_traced_bytes_per_env']:.0f} B per sub-env"]
    if results.get("render", {}).get("frames_per_s"):
        rend = results["render"]
        lines += ["", "## Rendering (env.render(), rgb_array 640×480)", "",
                  f"- {rend['library']}: {rend['frames_per_s']:.0f} frames/s "
                  f"({rend['ms_per_frame_median']:.2f} ms median per frame, {rend['n_frames']} frames)"]
    if results.get("hybrid"):
        hybrid = results["hybrid"]
        lines += ["", "## Hybrid slack–taut cable (near-hover actions: no event; interleaved with the taut cable)", "",
                  "| env | taut steps/s | hybrid steps/s | hybrid / taut | events while timed |",
                  "|---|---:|---:|---:|---:|"]
        rows = [("single", hybrid["single"])] + [(f"vector N={n}", entry) for n, entry in hybrid["vector"].items()]
        for label, entry in rows:
            t, h = entry["taut"]["best"], entry["hybrid"]["best"]
            lines.append(f"| {label} | {_fmt(t)} | {_fmt(h)} | {h / t:.2f} | {entry['hybrid'].get('events', '–')} |")
        episodes = hybrid.get("random_episodes")
        if episodes:
            lines += ["", f"Random-action episodes ({episodes['taut']['episodes']} per model, uniform actions, "
                      "the registered 500-step limit):", "",
                      "| cable | mean length | 10 / 50 / 90 % | how they end |", "|---|---:|---:|---|"]
            for model in ("taut", "hybrid"):
                e = episodes[model]
                ends = ", ".join(f"{k} {v}" for k, v in sorted(e["ends"].items(), key=lambda kv: -kv[1]))
                q = " / ".join(f"{x:.0f}" for x in e["quantiles_10_50_90"])
                extra = f"; {e['jerks_per_episode']:.1f} jerks per episode" if "jerks_per_episode" in e else ""
                lines.append(f"| {model} | {e['mean_length']:.1f} | {q} | {ends}{extra} |")
    lines += ["", "## Ratios vs targets", "", "| ratio | measured | minimum | aim | meets minimum |",
              "|---|---:|---:|---:|:---:|"]
    for name, r in results["ratios"].items():
        value = "–" if r["value"] is None else f"{r['value']:.2f}×"
        ok = "n/a" if r["meets_minimum"] is None else ("yes" if r["meets_minimum"] else "**no**")
        aim = "–" if r["aim"] is None else f"{r['aim']}×"
        lines.append(f"| {r['what']} | {value} | {r['minimum']}× | {aim} | {ok} |")
    return "\n".join(lines) + "\n"


# --- main -------------------------------------------------------------------------------------------

def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short version (<= ~30 s): N up to 1024, shorter repeats")
    parser.add_argument("--out", type=output_dir, default="outputs/bench", help="output folder for bench.json and bench.md")
    parser.add_argument("--env-id", type=slungload_env_id, default=OUR_ID,
                        help="the slungload_gym env to measure as 'ours' (a registered id; its vector_entry_point "
                             "is the native vector env, else SyncVectorEnv)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seed of the resets and the action pools")
    parser.add_argument("--repeats", type=positive_int, default=None,
                        help="timed repeats per measurement (default: 7, quick 2)")
    parser.add_argument("--target-seconds", type=positive_float, default=None,
                        help="duration of one repeat [s] (default: 0.2, quick 0.05)")
    parser.add_argument("--no-sb3", action="store_true", help="skip the SB3 adapter / PPO measurements")
    parser.add_argument("--profile", action="store_true",
                        help="also cProfile the single env and the vector env at the largest N (profile_*.txt)")
    parser.add_argument("--copy-to", type=output_file, default=None,
                        help="also write the markdown table to this path (e.g. docs/benchmark.md)")
    return parser


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    args = build_parser(prog).parse_args(argv)
    if not args.no_sb3:  # fail now, not after the env timings (torch itself is imported after them)
        import importlib.util

        for name in ("torch", "stable_baselines3"):
            if importlib.util.find_spec(name) is None:
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    start = time.perf_counter()
    quick = args.quick
    repeats = args.repeats or (2 if quick else 7)
    target_s = args.target_seconds or (0.05 if quick else 0.2)
    vector_ns = QUICK_VECTOR_NS if quick else VECTOR_NS
    seed = args.seed
    out = make_output_dir(args.out)

    def log(message: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {message}", flush=True)

    results: dict[str, Any] = {"machine": machine_info(), "settings": {
        "quick": quick, "repeats": repeats, "target_s": target_s, "vector_ns": list(vector_ns), "seed": seed,
        "env_id": args.env_id, "torch_threads": None}}

    # Env timings first: importing torch measurably slows small-numpy Python loops on some machines.
    results["single"] = bench_single({"ours": args.env_id, "Pendulum-v1": "Pendulum-v1", "CartPole-v1": "CartPole-v1"},
                                     target_s, repeats, seed)
    log("single: " + ", ".join(f"{k} {_fmt(v['best'])}" for k, v in results["single"].items()) + " steps/s")

    vector: dict[str, Any] = {"ours": {}, "sync_pendulum": {}, "sync_ours": {}}
    vector["kind"] = make_native_vector(args.env_id, 1)[1]
    factories = {"ours": lambda k: make_native_vector(args.env_id, k)[0],
                 "sync_pendulum": lambda k: make_sync_vector("Pendulum-v1", k),
                 "sync_ours": lambda k: make_sync_vector(args.env_id, k)}
    for n in vector_ns:
        # SyncVectorEnv costs ~N x a single step per call: at large N fewer repeats (>= 3 calls each)
        timed = bench_vector(factories, n, target_s, repeats if n < 1024 else max(2, min(repeats, 3)), seed)
        for name, entry in timed.items():
            vector[name][str(n)] = entry
        log(f"vector N={n}: " + ", ".join(f"{k} {_fmt(v['best'])}" for k, v in timed.items()) + " env-steps/s")
    results["vector"] = vector

    if not args.no_sb3:
        import torch

        from slungload_baselines.sb3_vec_env import SB3VecEnvAdapter

        torch.set_num_threads(1)  # stable numbers on a shared machine; same for adapter and null ceiling
        results["settings"]["torch_threads"] = torch.get_num_threads()
        results["machine"] = machine_info()
        results["adapter"] = [bench_adapter_overhead(args.env_id, n, target_s, repeats, seed)
                              for n in ((256,) if quick else (256, 4096))]
        for entry in results["adapter"]:
            log(f"adapter N={entry['num_envs']}: ratio {entry['adapter_ratio']:.3f} "
                f"(done_info_keys=(): {entry['adapter_minimal_ratio']:.3f})")
        num_envs = 64 if quick else 256
        probe, _ = make_native_vector(args.env_id, 1)
        obs_space, act_space = probe.single_observation_space, probe.single_action_space
        probe.close()
        venvs = {"adapter": lambda: SB3VecEnvAdapter(make_native_vector(args.env_id, num_envs)[0]),
                 "null": lambda: make_null_vec_env(obs_space, act_space, num_envs)}
        if not quick:  # the compiled torch engine through numpy at the boundary (compiles once)
            from slungload_baselines.sb3_vec_env import make_sb3_vec_env

            venvs["adapter_torch"] = lambda: make_sb3_vec_env(args.env_id, num_envs, backend="torch", compile=True)
        results["ppo"] = bench_ppo(
            venvs,
            n_steps=16, iterations=1 if quick else 2, repeats=1 if quick else 3, seed=seed,
            batch_size=min(1024, 16 * num_envs), n_epochs=1 if quick else 4)
        log(f"PPO N={num_envs}: adapter {_fmt(results['ppo']['adapter']['learn']['best'])}, null "
            f"{_fmt(results['ppo']['null']['learn']['best'])} steps/s (learn)")

    results["hybrid"] = bench_hybrid(args.env_id, target_s, repeats, seed,
                                     (256,) if quick else HYBRID_VECTOR_NS)
    results["hybrid"]["random_episodes"] = random_action_episodes(args.env_id, 200 if quick else 1000, seed)
    log("hybrid cable: single " + f"{results['hybrid']['single']['hybrid']['best'] / results['hybrid']['single']['taut']['best']:.2f}"
        + "x taut; random-action mean length taut "
        f"{results['hybrid']['random_episodes']['taut']['mean_length']:.0f}, hybrid "
        f"{results['hybrid']['random_episodes']['hybrid']['mean_length']:.0f} steps")

    results["memory"] = bench_memory(args.env_id, seed, large=1024 if quick else 4096)
    log(f"memory: {results['memory']['array_bytes_per_env']:.0f} B arrays, "
        f"{results['memory']['traced_bytes_per_env']:.0f} B traced per sub-env")

    try:  # rgb_array frames/s (pygame, the 'render' extra)
        from slungload_gym.render import measure_render_fps

        results["render"] = measure_render_fps(n_frames=100 if quick else 500, env_id=args.env_id, seed=seed)
        log(f"render: {results['render']['frames_per_s']:.0f} frames/s (640x480 rgb_array)")
    except ImportError as error:
        results["render"] = {"error": str(error)}

    results["ratios"] = compute_ratios(results)
    if args.profile:
        results["profile"] = run_profiles(args.env_id, out, seed, max(vector_ns))
        log("profiles written")
    results["wall_s"] = time.perf_counter() - start
    (out / "bench.json").write_text(json.dumps(results, indent=2, default=float))
    table = markdown(results)
    (out / "bench.md").write_text(table)
    if args.copy_to:
        Path(args.copy_to).parent.mkdir(parents=True, exist_ok=True)
        Path(args.copy_to).write_text(table)
    print(table)
    log(f"wrote {out / 'bench.json'} and {out / 'bench.md'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
