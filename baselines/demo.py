"""``slungload demo``: the paper's controller flies the default task; prints metrics, writes a plot."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import slungload_gym  # noqa: F401  (registers the env ids)

from .reference import ReferencePolicy
from .reproduce import _standard_panels, _swing_deg, rollout


def main(argv: list[str] | None = None, prog: str = "slungload demo") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__)
    parser.add_argument("--env-id", default="slungload_gym/SlungLoad-v0", help="registered env id")
    parser.add_argument("--seed", type=int, default=0, help="reset seed (start offset and swing)")
    parser.add_argument("--attitude-gain", type=float, default=None,
                        help="turn on the attitude inner loop (21) with this gain k̄ [1/s]")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output directory")
    args = parser.parse_args(argv)

    kwargs = {} if args.attitude_gain is None else {"attitude_gain": args.attitude_gain}
    env = gym.make(args.env_id, **kwargs)
    policy = ReferencePolicy.from_env(env)
    start = time.perf_counter()
    traj = rollout(env, policy, seed=args.seed)
    wall = time.perf_counter() - start
    a = traj.arrays()
    error = np.linalg.norm(a["state"][:, 0:3] - a["reference"], axis=1)
    settled = np.nonzero(error >= 0.05)[0]
    settling_time = float(a["time"][settled[-1] + 1]) if settled.size and settled[-1] + 1 < len(error) else (
        0.0 if not settled.size else float("nan"))
    metrics = {
        "env_id": args.env_id,
        "seed": args.seed,
        "steps": len(a["time"]),
        "simulated_s": float(a["time"][-1] + env.unwrapped.dt),
        "ended_by": traj.termination,
        "initial_position_error_m": float(error[0]),
        "final_position_error_m": float(error[-1]),
        "load_position_rmse_m": float(np.sqrt(np.mean(error ** 2))),
        "settling_time_5cm_s": settling_time,
        "max_swing_deg": float(_swing_deg(traj).max()),
        "wall_time_s": wall,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    _standard_panels(traj, f"The paper's controller (14)–(15) on {args.env_id}, seed {args.seed}", args.out / "demo.png")
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    width = max(map(len, metrics))
    for key, value in metrics.items():
        print(f"{key:<{width}}  {value:.4g}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    print(f"plot: {args.out / 'demo.png'}")
    env.close()
    return 0
