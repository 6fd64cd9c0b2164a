"""Hash rollouts of 15 configurations on every engine (single env, numpy vector env, eager torch),
for refactors that must change nothing (issue 20): run it before and after, then compare the JSON.

    python scripts/rollout_hash.py before.json [STEPS]     # 400 steps per rollout by default

Each hash covers observations, rewards, flags and (single env) the state and every info value,
through terminations and autoresets; a configuration that fails to build records its error."""
import hashlib, json, sys
import numpy as np
import torch
torch.set_num_threads(1)
from slungload_gym import SlungLoadEnv
from slungload_gym.vector_env import SlungLoadVectorEnv
from slungload_gym.torch_env import TorchSlungLoadVectorEnv

CONFIGS = {
    "default": {},
    "lag": {"attitude_gain": 2.5},
    "square": {"task": "square"},
    "circle": {"task": "circle"},
    "velocity": {"task": "velocity"},
    "mass": {"load_mass": (0.3, 0.8)},
    "battery": {"battery_drain_rate": 0.01},
    "wind": {"wind_force": (0.5, -0.3, 0.1), "quad_wind_force": (0.2, 0.1, 0.0)},
    "impulses": {"impulses": [{"time": 1.0, "body": "load", "delta_velocity": (1.0, 0.0, 0.0)}, {"time": 2.0, "body": "quad", "delta_velocity": (0.0, 1.0, 0.5)}]},
    "random_kicks": {"random_impulse_rate": 0.5},
    "hybrid": {"cable_model": "hybrid"},
    "hybrid_kicks": {"cable_model": "hybrid", "random_impulse_rate": 1.0, "restitution": 0.3},
    "hybrid_lag": {"cable_model": "hybrid", "attitude_gain": 3.0},
    "obs64": {"observation_dtype": "float64"},
    "coarse": {"control_period": 0.2, "random_impulse_rate": 0.5},
}
STEPS = int(sys.argv[2]) if len(sys.argv) > 2 else 400

def h(*arrays):
    m = hashlib.sha256()
    for a in arrays:
        m.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return m.hexdigest()[:16]

def info_arr(info):
    return [np.asarray(info[k], dtype=np.float64) for k in sorted(info) if not k.startswith("_") and k not in ("final_obs", "final_info", "episode")]

def single(kw):
    try:
        env = SlungLoadEnv(**kw)
    except Exception as e:
        return f"ERR {type(e).__name__}: {e}"
    rng = np.random.default_rng(1)
    obs, info = env.reset(seed=3); m = hashlib.sha256(); m.update(h(obs, *info_arr(info)).encode())
    for t in range(STEPS):
        obs, r, te, tr, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        m.update(h(obs, r, te, tr, env.state, *info_arr(info)).encode())
        if te or tr:
            obs, info = env.reset(); m.update(h(obs).encode())
    return m.hexdigest()[:16]

def vector(cls, kw, N=4, **extra):
    try:
        env = cls(N, **kw, **extra)
    except Exception as e:
        return f"ERR {type(e).__name__}: {e}"
    rng = np.random.default_rng(1)
    obs, info = env.reset(seed=3); m = hashlib.sha256(); m.update(h(np.asarray(obs)).encode())
    for t in range(STEPS):
        a = rng.uniform(-1, 1, (N, 3))
        if cls is TorchSlungLoadVectorEnv:
            a = torch.as_tensor(a, dtype=torch.float32)
        else:
            a = a.astype(np.float32)
        obs, r, te, tr, info = env.step(a)
        m.update(h(np.asarray(obs), np.asarray(r), np.asarray(te), np.asarray(tr)).encode())
    return m.hexdigest()[:16]

out = {}
for name, kw in CONFIGS.items():
    out[name] = {"single": single(kw), "vector": vector(SlungLoadVectorEnv, kw),
                 "torch": vector(TorchSlungLoadVectorEnv, kw, compile=False, dtype=torch.float64)}
    print(name, out[name], flush=True)
json.dump(out, open(sys.argv[1], "w"), indent=1)
