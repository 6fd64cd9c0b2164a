"""Per-step compute time of the model-based baselines, and the MPC's constraint check at scale.

    python benchmarks/mpc_solve.py                      # timings → benchmarks/model_based_timing.json
    python benchmarks/mpc_solve.py --constraints 10000  # also: 10 000 random states, no violation

Timings: one single env per suite scenario, one episode from the scenario's first held-out seed,
``predict`` timed around each call (perf_counter). Three numbers per controller and scenario:
``step`` (the whole predict call of the policy as evaluated: for the MPC, the unconstrained
minimiser and OSQP only where a constraint would be violated), and for the MPC ``osqp`` (the same
episode with OSQP forced at every step, ``always_solve=True``: the solver's own cost, warm-started),
median and p99 in ms. The issue's target is the MPC's median ≤ 2 ms per step at the default horizon.

Constraints: random error states (positions ±3 m, velocities ±2 m/s, cable angles ±0.5 rad,
rates ±2 rad/s, ξ ±1 m·s), each QP solved by OSQP; a violation is a constraint value outside its
bounds by more than 10 × OSQP's tolerance eps_abs + eps_rel·|value|∞. Infeasible QPs (none
expected for these ranges: the angle box is reachable) are counted separately.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "model_based_timing.json"


def _episode_times(policy_factory, scenario) -> list[float]:
    env = scenario.make_env()
    policy = policy_factory(env)
    obs, _ = env.reset(seed=scenario.seeds[0])
    state, start, times = None, np.ones(1, dtype=bool), []
    done = False
    while not done:
        t0 = time.perf_counter()
        action, state = policy.predict(obs[None], state=state, episode_start=start)
        times.append(time.perf_counter() - t0)
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, _ = env.step(action.reshape(3))
        done = terminated or truncated
    env.close()
    return times


def _stats(times: list[float]) -> dict:
    ms = 1e3 * np.asarray(times[1:])  # the first call builds the OSQP solver
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "steps": int(ms.size)}


def timings(scenarios) -> dict:
    from slungload_baselines.lqr import LQRPolicy
    from slungload_baselines.mpc import MPCPolicy
    from slungload_baselines.reference import ReferencePolicy

    factories = {"reference": ReferencePolicy.from_env, "lqr": LQRPolicy.from_env, "mpc": MPCPolicy.from_env,
                 "mpc (OSQP every step)": lambda env: MPCPolicy.from_env(env, always_solve=True)}
    out = {}
    for scenario in scenarios:
        out[scenario.name] = {name: _stats(_episode_times(factory, scenario)) for name, factory in factories.items()}
        print(scenario.name, {k: f"{v['median_ms']:.3f} / {v['p99_ms']:.3f} ms" for k, v in out[scenario.name].items()},
              flush=True)
    return out


def constraint_check(count: int, seed: int = 0) -> dict:
    import gymnasium as gym

    import slungload_gym  # noqa: F401
    from slungload_baselines.mpc import MPCPolicy

    policy = MPCPolicy.from_env(gym.make("slungload_gym/SlungLoad-v1"))
    qp = policy.qp
    rng = np.random.default_rng(seed)
    worst, active, infeasible, violations = 0.0, 0, 0, 0
    for _ in range(count):
        s0 = np.zeros(qp.n)
        s0[0:3], s0[3:6] = rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3)
        s0[6:8], s0[8:10], s0[10:] = rng.uniform(-0.5, 0.5, 2), rng.uniform(-2, 2, 2), rng.uniform(-1, 1, qp.n - 10)
        free = qp.free_response(s0[None], None)
        g = qp.gradient(free, None, None)
        low, high = qp.bounds(free)
        active += int(not qp.feasible(qp.unconstrained(g), low, high)[0])
        solution, status = qp.solve_qp(0, g[0], low[0], high[0])
        if solution is None:
            infeasible += 1
            continue
        values = qp.constraint_matrix @ solution
        tol = qp.settings["eps_abs"] + qp.settings["eps_rel"] * np.max(np.abs(values))
        excess = float(max(np.max(low[0] - values), np.max(values - high[0]), 0.0))
        worst = max(worst, excess / tol)
        violations += int(excess > 10 * tol)
    result = {"states": count, "active_constraint_sets": active, "infeasible": infeasible,
              "violations_beyond_10_tol": violations, "worst_excess_in_tolerances": worst}
    print("constraints:", result, flush=True)
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--constraints", type=int, default=0, help="random states for the constraint check")
    parser.add_argument("--suite", default=None, help="comma-separated scenarios (default: all)")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args(argv)
    from slungload_baselines.suite import SUITE, get_scenario
    from slungload_baselines.lqr import load_weights

    scenarios = [get_scenario(n) for n in args.suite.split(",")] if args.suite else list(SUITE.values())
    result = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
              "horizon": load_weights().horizon, "timings": timings(scenarios)}
    if args.constraints:
        result["constraints"] = constraint_check(args.constraints)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
