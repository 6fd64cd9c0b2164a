"""``slungload demo``: the paper's controller flies the default task; prints metrics, writes a plot."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import slungload_gym  # noqa: F401  (registers the env ids)
from slungload_gym import termination_name
from slungload_gym.cli import HelpFormatter, non_negative_int, positive_float, slungload_env_id

from .metrics import SETTLE_RADIUS, EpisodeRecorder
from .reference import ReferencePolicy
from .reproduce import _standard_panels, rollout


def main(argv: list[str] | None = None, prog: str = "slungload demo") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--env-id", type=slungload_env_id, default="slungload_gym/SlungLoad-v1",
                        help="registered slungload_gym env id")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="reset seed (start offset and swing)")
    parser.add_argument("--attitude-gain", type=positive_float, default=None,
                        help="turn on the attitude inner loop (21) with this gain k̄ [1/s] "
                             "(default: the env's, off = the force acts at once)")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output directory")
    args = parser.parse_args(argv)

    kwargs = {} if args.attitude_gain is None else {"attitude_gain": args.attitude_gain}
    env = gym.make(args.env_id, **kwargs)
    policy = ReferencePolicy.from_env(env)
    start = time.perf_counter()
    traj = rollout(env, policy, seed=args.seed)
    wall = time.perf_counter() - start
    base = env.unwrapped
    recorder = EpisodeRecorder(base.dt, base.params.hover_force, success_threshold=SETTLE_RADIUS)
    for obs, force, reward in zip(traj.observation, traj.force, traj.reward):
        recorder.record(obs, force, reward)
    ended_by = termination_name(traj.termination)
    episode = recorder.finish(traj.final_observation, terminated=ended_by != "time_limit", termination=ended_by)
    gain = base.attitude_gain
    metrics = {
        "env_id": args.env_id,
        "seed": args.seed,
        "attitude_gain": gain,
        "simulated_s": episode.length * base.dt,
        "ended_by": ended_by,
        "initial_position_error_m": float(np.linalg.norm(traj.observation[0][0:3])),
        **{k: v for k, v in episode.as_dict().items() if k not in ("termination", "terminated")},
        "wall_time_s": wall,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    _standard_panels(traj, f"The paper's controller (14)–(15) on {args.env_id}, seed {args.seed}", args.out / "demo.png")
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    width = max(map(len, metrics))
    for key, value in metrics.items():
        if key == "attitude_gain":
            value = "off (the force acts at once)" if value is None else f"k̄ = {value:.4g} 1/s (attitude loop (21))"
        print(f"{key:<{width}}  {value:.4g}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    if ended_by != "time_limit":
        print(f"terminated early at t = {metrics['simulated_s']:.4g} s: {ended_by}")
    print("units: m, deg, s, N² (effort), N (mean_force); definitions in baselines/metrics.py")
    print(f"plot: {args.out / 'demo.png'}")
    env.close()
    return 0
