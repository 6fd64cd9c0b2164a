"""``slungload demo --team N``: the reference team controller
(:class:`slungload_gym.team.control.TeamController`) flies ``SlungLoadTeam-v0`` with n
quadrotors; prints the metrics and writes ``team_demo.png`` (the paths from above, the load's
position error, the tensions, the heights) and ``team_metrics.json`` under ``--out``."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

import slungload_gym  # noqa: F401  (registers the env ids)
from slungload_gym import termination_name
from slungload_gym.cli import HelpFormatter, argument_error, make_output_dir, non_negative_int, output_dir
from slungload_gym.tasks import make_task
from slungload_gym.team.control import TeamController

from .metrics import SETTLE_RADIUS
from .team_options import add_team_arguments, team_options

__all__ = ["fly_team", "team_metrics", "main"]


def fly_team(env: gym.Env, controller: TeamController, seed: int = 0) -> dict[str, np.ndarray]:
    """One episode under the controller through the env's observations (ξ by forward Euler at the
    control period, as the reference policies); the recorded arrays (one row per period, the
    reset's included)."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    xi, rows = 0.0, []
    while True:
        rows.append((base.time, base.state, info["reference_position"], info["tension"], xi))
        forces = controller.force_from_observation(np.asarray(obs, dtype=np.float64), xi)
        xi += base.config.dt * float(controller.integral_rate(np.asarray(obs[0:3], dtype=np.float64)))
        obs, _, terminated, truncated, info = env.step(base.action_from_force(forces))
        if terminated or truncated:
            rows.append((base.time, base.state, info["reference_position"], info["tension"], xi))
            break
    t, states, refs, tensions, integral = (np.array(column) for column in zip(*rows))
    return {"time": t, "state": states, "reference": refs, "tension": tensions, "integral": integral,
            "termination": int(info["termination"]), "truncated": bool(truncated)}


def team_metrics(run: dict[str, np.ndarray], num_quads: int) -> dict[str, Any]:
    """Final and RMS position error, settling (the last time the error exceeded SETTLE_RADIUS
    after the last jump of the reference), the smallest tension, the largest cable deviation."""
    t, states, refs = run["time"], run["state"], run["reference"]
    error = np.linalg.norm(states[:, 0:3] - refs, axis=1)
    jumps = np.nonzero(np.any(np.diff(refs, axis=0) != 0.0, axis=1))[0]
    start = jumps[-1] + 1 if jumps.size else 0
    outside = np.nonzero(error[start:] > SETTLE_RADIUS)[0]
    settle = None if outside.size and outside[-1] == error.size - start - 1 else \
        float(t[start + outside[-1] + 1] - t[start]) if outside.size else 0.0
    return {
        "num_quads": num_quads,
        "simulated_s": float(t[-1]),
        "ended_by": "time_limit" if run["termination"] == 0 else termination_name(run["termination"]),
        "initial_position_error_m": float(error[0]),
        "final_position_error_m": float(error[-1]),
        "rms_position_error_m": float(np.sqrt(np.mean(error ** 2))),
        f"settling_time_s (last reference segment, {SETTLE_RADIUS} m)": settle,
        "min_tension_N": float(run["tension"].min()),
        "final_tensions_N": [float(v) for v in run["tension"][-1]],
        "final_integral_ms": float(run["integral"][-1]),
    }


def plot_team(run: dict[str, np.ndarray], num_quads: int, title: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, x, refs = run["time"], run["state"], run["reference"]
    k = num_quads
    quads = x[:, 6:6 + 3 * k].reshape(-1, k, 3)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    top, err, ten, hgt = axes.ravel()
    top.plot(refs[:, 0], refs[:, 1], "k+", ms=12, label="reference")
    top.plot(x[:, 0], x[:, 1], "k-", lw=1.5, label="load")
    for i in range(k):
        top.plot(quads[:, i, 0], quads[:, i, 1], lw=0.8, label=f"quad {i + 1}")
    top.set(xlabel="x [m]", ylabel="y [m]", title="paths seen from above", aspect="equal")
    top.legend(fontsize=8)
    for axis, name in enumerate("xyz"):
        err.plot(t, x[:, axis] - refs[:, axis], label=f"$e_{name}$")
    err.plot(t, np.linalg.norm(x[:, 0:3] - refs, axis=1), "k", lw=1, label="|p − p_ref|")
    err.set(xlabel="t [s]", ylabel="[m]", title="load position error")
    err.legend(fontsize=8)
    for i in range(k):
        ten.plot(t, run["tension"][:, i], label=f"$T_{i + 1}$")
    ten.set(xlabel="t [s]", ylabel="[N]", title="cable tensions")
    ten.legend(fontsize=8)
    hgt.plot(t, x[:, 2], "k", label="load")
    hgt.plot(t, refs[:, 2], "k:", label="reference")
    for i in range(k):
        hgt.plot(t, quads[:, i, 2], lw=0.8, label=f"quad {i + 1}")
    hgt.set(xlabel="t [s]", ylabel="z [m]", title="heights")
    hgt.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None, prog: str = "slungload demo") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=HelpFormatter)
    add_team_arguments(parser)
    parser.add_argument("--task", choices=("hover", "square", "circle"), default="square", help="the env's task")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="reset seed")
    parser.add_argument("--out", type=output_dir, default="outputs/demo", help="output directory")
    args = parser.parse_args(argv)
    try:
        env = gym.make("slungload_gym/SlungLoadTeam-v0", task=args.task, observation_dtype=np.float64,
                       max_episode_steps=make_task(args.task).max_episode_steps, **team_options(args))
        controller = TeamController.from_env(env, load_mass=args.nominal_load_mass)
    except ValueError as error:
        return argument_error(parser, str(error))
    out = make_output_dir(args.out)
    start = time.perf_counter()
    run = fly_team(env, controller, args.seed)
    wall = time.perf_counter() - start
    metrics = {"task": args.task, "seed": args.seed, "load_mass_kg": float(env.unwrapped.load_mass),
               "nominal_load_mass_kg": controller.load_mass, **team_metrics(run, controller.num_quads),
               "wall_time_s": wall}
    png, metrics_json = out / "team_demo.png", out / "team_metrics.json"
    plot_team(run, controller.num_quads, f"Reference team controller, {controller.num_quads} quadrotors, "
              f"{args.task} (seed {args.seed})", png)
    metrics_json.write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    width = max(map(len, metrics))
    for key, value in metrics.items():
        print(f"{key:<{width}}  {value:.4g}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    print(f"plot: {png}")
    print(f"metrics: {metrics_json}")
    env.close()
    return 0
