"""``slungload demo``: the paper's controller flies the default task; prints metrics, writes a plot.

With ``--cable-model hybrid`` the cable may go slack: the load is kicked upward hard enough to
slacken it (a Fig. 5-like kick, ``--kick``), and a drop-and-catch of the bare dynamics (issue
11's u = −0.5(M + m)g for 0.2 s, then 2(M + m)g) is added; ``hybrid.png`` plots |P − p| and the
tension over time for both.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import slungload_gym  # noqa: F401  (registers the env ids)
from slungload_gym import termination_name
from slungload_gym.cli import (HelpFormatter, argument_error, make_output_dir, non_negative_float, non_negative_int,
                               output_dir, positive_float, slungload_env_id)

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
    parser.add_argument("--cable-model", choices=("taut", "hybrid"), default="taut",
                        help="the paper's rigid cable, or the hybrid slack–taut cable")
    parser.add_argument("--restitution", type=float, default=0.0,
                        help="hybrid cable: the jerk's restitution e in [0, 1]")
    parser.add_argument("--kick", type=non_negative_float, default=3.0,
                        help="hybrid cable: upward Δv [m/s] given to the load at t = 2 s (0 = none)")
    parser.add_argument("--out", type=output_dir, default="outputs/demo", help="output directory")
    args = parser.parse_args(argv)
    args.out = Path(args.out)
    if not 0.0 <= args.restitution <= 1.0:
        parser.error(f"argument --restitution: must lie in [0, 1], got {args.restitution}")
    given = argv if argv is not None else sys.argv[1:]
    for flag, used in (("--restitution", args.restitution != 0.0), ("--kick", any(a.startswith("--kick") for a in given))):
        if args.cable_model == "taut" and used:
            parser.error(f"argument {flag}: needs --cable-model hybrid")

    kwargs = {} if args.attitude_gain is None else {"attitude_gain": args.attitude_gain}
    if args.cable_model == "hybrid":
        kwargs.update(cable_model="hybrid", restitution=args.restitution)
        if args.kick > 0.0:
            kwargs["impulses"] = [dict(time=2.0, body="load", delta_velocity=(0.0, 0.0, args.kick))]
    try:
        env = gym.make(args.env_id, **kwargs)
    except ValueError as error:  # a value the env refuses (e.g. k̄ above its bound): name our flag
        return argument_error(parser, f"argument {_flag_of(error)}: {error}")
    make_output_dir(args.out)  # before the work: an unwritable --out is refused at once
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
    # the hybrid run writes its own names: a taut demo's demo.png and metrics.json stay as they were
    suffix = "_hybrid" if args.cable_model == "hybrid" else ""
    demo_png, metrics_json = args.out / f"demo{suffix}.png", args.out / f"metrics{suffix}.json"
    _standard_panels(traj, f"The paper's controller (14)–(15) on {args.env_id}, seed {args.seed}"
                     + (f", hybrid cable (e = {args.restitution:g})" if suffix else ""), demo_png)
    if args.cable_model == "hybrid":
        metrics.update(_hybrid_figure(traj, base, args.restitution, args.out / "hybrid.png"))
    metrics_json.write_text(json.dumps(metrics, indent=2))
    width = max(map(len, metrics))
    for key, value in metrics.items():
        if key == "attitude_gain":
            value = "off (the force acts at once)" if value is None else f"k̄ = {value:.4g} 1/s (attitude loop (21))"
        print(f"{key:<{width}}  {value:.4g}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    if ended_by != "time_limit":
        print(f"terminated early at t = {metrics['simulated_s']:.4g} s: {ended_by}")
    print("units: m, deg, s, N² (effort), N (mean_force); definitions in baselines/metrics.py")
    print(f"plot: {demo_png}")
    print(f"metrics: {metrics_json}")
    if args.cable_model == "hybrid":
        print(f"plot: {args.out / 'hybrid.png'} (|P − p| and the tension; slack phases shaded)")
    env.close()
    return 0


_FLAGS = {"attitude_gain": "--attitude-gain", "restitution": "--restitution", "impulses": "--kick",
          "cable_model": "--cable-model"}


def _flag_of(error: ValueError) -> str:
    """The demo flag behind the env parameter a ValueError names first (``--env-id`` if none)."""
    import re

    names = re.findall(r"[A-Za-z_]+", str(error))
    return next((_FLAGS[name] for name in names if name in _FLAGS), "--env-id")


def drop_and_catch(restitution: float = 0.0, duration: float = 1.0, dt: float = 0.02):
    """Issue 11's 1-D drop and catch on the bare dynamics: u = −0.5(M + m)g for 0.2 s, then
    2(M + m)g, from hover. Returns (times, |P − p|, tension, events)."""
    from slungload_gym.dynamics import SlungLoadParams, integrate_hybrid

    p = SlungLoadParams()
    weight = (p.quad_mass + p.load_mass) * p.gravity
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p.cable_length, 0.0, 0.0, 0.0])
    taut, times, lengths, tensions, events = True, [0.0], [p.cable_length], [p.load_mass * p.gravity], []
    mu = p.quad_mass * p.load_mass / (p.quad_mass + p.load_mass)
    for k in range(int(round(duration / dt))):
        u = np.array([0.0, 0.0, -0.5 * weight if k * dt < 0.2 - 1e-9 else 2.0 * weight])
        x, taut, period_events = integrate_hybrid(x, u, dt, p, taut=taut, restitution=restitution)
        events += [(k * dt + ev.time, ev.kind, ev.energy_loss) for ev in period_events]
        d = x[6:9] - x[0:3]
        n = d / np.linalg.norm(d)
        w = x[9:12] - x[3:6]
        tension = mu * (u @ n / p.quad_mass + w @ w / p.cable_length) if taut else 0.0  # (6), E1
        times.append((k + 1) * dt)
        lengths.append(float(np.linalg.norm(d)))
        tensions.append(float(tension))
    return np.array(times), np.array(lengths), np.array(tensions), events


def _shade_slack(ax, times, slack):
    for t0, t1, s in zip(times[:-1], times[1:], slack[1:]):
        if s:
            ax.axvspan(t0, t1, color="0.85", lw=0)


def _hybrid_figure(traj, base, restitution: float, path: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    L = base.params.cable_length
    times, lengths, tensions, events = drop_and_catch(restitution)
    state = np.array(traj.state)
    t_env = np.array(traj.time)
    ratio = np.linalg.norm(state[:, 6:9] - state[:, 0:3], axis=1) / L
    tension = np.array(traj.tension)
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex="col")
    slack = lengths < L - 1e-9
    for ax in axes[:, 0]:
        _shade_slack(ax, times, slack)
    axes[0, 0].plot(times, lengths, color="C0")
    axes[0, 0].axhline(L, color="k", lw=0.6, ls="--")
    axes[0, 0].set_ylabel("|P − p| [m]")
    axes[0, 0].set_title("Drop and catch (dynamics): u = −0.5(M+m)g for 0.2 s, then 2(M+m)g")
    axes[1, 0].plot(times, tensions, color="C3")
    axes[1, 0].set_ylabel("tension T [N]")
    axes[1, 0].set_xlabel("t [s]")
    for t, kind, _ in events:
        for ax in axes[:, 0]:
            ax.axvline(t, color="C2" if kind == "jerk" else "C1", lw=0.8, ls=":")
    env_slack = ratio < 1.0 - 1e-9
    for ax in axes[:, 1]:
        _shade_slack(ax, t_env, env_slack)
    axes[0, 1].plot(t_env, ratio, color="C0")
    axes[0, 1].set_ylabel("|P − p| / L")
    axes[0, 1].set_title(f"Env + the paper's controller, load kicked up at 2 s (e = {restitution:g})")
    axes[1, 1].plot(t_env, tension, color="C3")
    axes[1, 1].set_ylabel("tension T [N]")
    axes[1, 1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    jerks = [t for t, kind, _ in events if kind == "jerk"]
    return {"drop_and_catch_jerk_times_s": jerks,
            "drop_and_catch_energy_loss_J": float(sum(loss for *_, loss in events)),
            "env_slack_steps": int(env_slack.sum()),
            "env_min_length_ratio": float(ratio.min())}
