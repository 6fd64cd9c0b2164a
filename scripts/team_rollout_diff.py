"""Team rollouts for refactors that must change nothing (issue 22 speed work): every configuration
on the single team env, the numpy team vector env (NEXT_STEP, SAME_STEP, DISABLED autoreset),
eager torch and compiled torch (NEXT_STEP, SAME_STEP), through autoresets (SAME_STEP's final_obs
and final_info recorded too). Writes all observations, rewards, flags, states and info values to an .npz; with a
second .npz, prints the largest difference per configuration and engine.

    python scripts/team_rollout_diff.py OUT.npz [--steps 120] [--no-compile] [--compare BEFORE.npz]
"""
import argparse
import numpy as np
import torch

torch.set_num_threads(1)
import gymnasium as gym  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

import slungload_gym  # noqa: E402,F401

TEAM = "slungload_gym/SlungLoadTeam-v0"
UNEQUAL = dict(quad_masses=(1.0, 1.4, 1.8), cable_lengths=(0.7, 0.9, 1.2))
CONFIGS = {
    "n1": dict(num_quads=1),
    "n2": dict(num_quads=2, quad_masses=(0.9, 1.3), cable_lengths=(0.8, 1.1)),
    "n3": dict(num_quads=3),
    "n3_unequal_mass": dict(num_quads=3, load_mass=(0.4, 0.8), **UNEQUAL),
    "n3_lag_square": dict(num_quads=3, attitude_gain=(4.0, 9.0), task="square", **UNEQUAL),
    "n4_wind_circle": dict(num_quads=4, wind_force=(0.3, 0.0, -0.2), quad_wind_force=(0.0, 0.1, 0.0),
                           task="circle", battery_drain_rate=0.05),
    "n2_velocity_lag": dict(num_quads=2, task="velocity", attitude_gain=3.0),
    "n3_substeps1": dict(num_quads=3, substeps=1, **UNEQUAL),
    "n3_kicks_lag": dict(num_quads=3, attitude_gain=(4.0, 9.0), random_impulse_rate=6.0,
                         random_impulse_scale=0.6, task="square", impulses=[
                             {"time": 0.0, "body": "load", "delta_velocity": (0.2, 0.0, 0.0)},
                             {"time": 0.1, "body": "quad", "index": 1, "delta_velocity": (0.0, 0.5, 0.0)}],
                         **UNEQUAL),
}
COMPILED = ("n1", "n3_unequal_mass", "n3_lag_square", "n4_wind_circle", "n3_kicks_lag")
COMPILED_SAME_STEP = ("n3_kicks_lag",)


def arrays(*values):
    return [np.asarray(v.detach().numpy() if isinstance(v, torch.Tensor) else v, dtype=np.float64) for v in values]


def info_arrays(info):
    return arrays(*[info[k] for k in sorted(info) if not k.startswith("_") and k not in ("final_obs", "final_info")])


def vector_rollout(kw, steps, N=5, **extra):
    env = gym.make_vec(TEAM, num_envs=N, vectorization_mode="vector_entry_point", max_episode_steps=30,
                       **kw, **extra).unwrapped
    disabled = str(extra.get("autoreset_mode", "")).endswith("DISABLED")
    n = env.config.num_quads
    out = []
    obs, info = env.reset(seed=4)
    out += arrays(obs) + info_arrays(info)
    rng = np.random.default_rng(7)
    for _ in range(steps):
        a = rng.uniform(-0.6, 0.6, size=(N, n, 3)).astype(np.float32)
        a = torch.as_tensor(a) if "backend" in extra else a
        obs, r, te, tr, info = env.step(a)
        out += arrays(obs, r, te, tr, env.state) + info_arrays(info)
        if "final_obs" in info:
            final = info["final_obs"]
            final = np.stack([row for row in final if row is not None]) if final.dtype == object else final
            out += arrays(info["_final_obs"], final) + info_arrays(info["final_info"])
        if disabled and (te | tr).any():
            obs, info = env.reset(options={"reset_mask": np.asarray(te | tr)})
            out += arrays(obs) + info_arrays(info)
    return out


def single_rollout(kw, steps):
    env = gym.make(TEAM, max_episode_steps=30, **kw).unwrapped
    n = env.config.num_quads if hasattr(env, "config") else kw.get("num_quads", 3)
    out = []
    obs, info = env.reset(seed=4)
    out += arrays(obs) + info_arrays(info)
    rng = np.random.default_rng(7)
    for t in range(steps):
        obs, r, te, tr, info = env.step(rng.uniform(-0.6, 0.6, size=(n, 3)).astype(np.float32))
        out += arrays(obs, r, te, tr, env.state) + info_arrays(info)
        if te or tr or t % 30 == 29:
            obs, info = env.reset()
            out += arrays(obs)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--compare")
    args = ap.parse_args()
    engines = {"single": lambda kw: single_rollout(kw, args.steps),
               "numpy": lambda kw: vector_rollout(kw, args.steps),
               "numpy_same_step": lambda kw: vector_rollout(kw, args.steps, autoreset_mode=AutoresetMode.SAME_STEP),
               "numpy_disabled": lambda kw: vector_rollout(kw, args.steps, autoreset_mode=AutoresetMode.DISABLED),
               "torch": lambda kw: vector_rollout(kw, args.steps, backend="torch"),
               "torch_same_step": lambda kw: vector_rollout(kw, args.steps, backend="torch",
                                                            autoreset_mode=AutoresetMode.SAME_STEP)}
    if not args.no_compile:
        engines["compiled"] = lambda kw: vector_rollout(dict(kw), args.steps, backend="torch", compile=True)
        engines["compiled_same_step"] = lambda kw: vector_rollout(dict(kw), args.steps, backend="torch", compile=True,
                                                                  autoreset_mode=AutoresetMode.SAME_STEP)
    saved = {}
    for name, kw in CONFIGS.items():
        for engine, run in engines.items():
            if (engine == "compiled" and name not in COMPILED
                    or engine == "compiled_same_step" and name not in COMPILED_SAME_STEP):
                continue
            parts = run(kw)
            for i, a in enumerate(parts):
                saved[f"{name}/{engine}/{i:05d}"] = a
            print(name, engine, len(parts), flush=True)
    np.savez_compressed(args.out, **saved)
    if args.compare:
        before = np.load(args.compare)
        names = set(before.files)  # NpzFile.files is a list: a membership test per key was quadratic
        worst, bitwise = {}, {}
        for key, a in saved.items():
            group = key.rsplit("/", 1)[0]
            if key not in names:
                worst[group] = "missing"
                continue
            b = before[key]
            if a.shape != b.shape:
                worst[group] = f"shape {a.shape} vs {b.shape}"
                continue
            bitwise[group] = bitwise.get(group, True) and np.array_equal(a, b, equal_nan=True)
            both_nan = np.isnan(a) & np.isnan(b)
            d = float(np.max(np.where(both_nan, 0.0, np.abs(a - b)), initial=0.0))
            if not isinstance(worst.get(group, 0.0), str):
                worst[group] = max(worst.get(group, 0.0), d)
        for group, d in worst.items():
            print(f"{group:32s} {d}  bitwise={bitwise.get(group)}")
        print("overall max", max(d for d in worst.values() if not isinstance(d, str)))


if __name__ == "__main__":
    main()
