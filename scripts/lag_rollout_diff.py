"""How far the attitude-lag rollouts of scripts/rollout_hash.py ("lag": k̄ = 2.5, 400 steps,
random actions, seed 3; and the same with float64 observations) move between an older tree and
this one, per engine: the largest absolute difference of observations, rewards and (single env)
states, and whether every termination, truncation and reset happened at the same step.

    python scripts/lag_rollout_diff.py DIR [STEPS]

DIR holds the older tree's package renamed ``slungload_gym_old`` (see benchmarks/lag.py)."""
import importlib
import json
import sys

import numpy as np
import torch

torch.set_num_threads(1)
sys.path.insert(0, sys.argv[1])
STEPS = int(sys.argv[2]) if len(sys.argv) > 2 else 400
CONFIGS = {"lag": {"attitude_gain": 2.5}, "lag_obs64": {"attitude_gain": 2.5, "observation_dtype": "float64"}}
OPTIONS: dict = {}


def single(package):
    env = importlib.import_module(f"{package}.env").SlungLoadEnv(**OPTIONS)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=3)
    out = {"obs": [obs], "reward": [], "state": [], "flags": []}
    for _ in range(STEPS):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        out["obs"].append(obs), out["reward"].append(reward), out["state"].append(np.asarray(env.state))
        out["flags"].append((terminated, truncated))
        if terminated or truncated:
            obs, _ = env.reset()
            out["obs"].append(obs)
    return out


def vector(package, module, name, n=4, **extra):
    env = getattr(importlib.import_module(f"{package}.{module}"), name)(n, **OPTIONS, **extra)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=3)
    out = {"obs": [np.asarray(obs)], "reward": [], "flags": []}
    for _ in range(STEPS):
        action = rng.uniform(-1, 1, (n, 3))
        action = torch.as_tensor(action, dtype=torch.float32) if extra else action.astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        out["obs"].append(np.asarray(obs)), out["reward"].append(np.asarray(reward))
        out["flags"].append((np.asarray(terminated).tolist(), np.asarray(truncated).tolist()))
    return out


def compare(old, new):
    row = {"same_flags": old["flags"] == new["flags"], "episodes_ended": int(np.sum(np.asarray(new["flags"])))}
    for key in ("obs", "reward", "state"):
        if key in old and len(old[key]) == len(new[key]):
            row[f"{key}_max_abs"] = float(max(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)))
                                              for a, b in zip(old[key], new[key])))
    return row


engines = {"single": lambda p: single(p),
           "vector": lambda p: vector(p, "vector_env", "SlungLoadVectorEnv"),
           "torch": lambda p: vector(p, "torch_env", "TorchSlungLoadVectorEnv", compile=False, dtype=torch.float64)}
report = {}
for config, OPTIONS in CONFIGS.items():
    report[config] = {name: compare(run("slungload_gym_old"), run("slungload_gym")) for name, run in engines.items()}
print(json.dumps(report, indent=1))
