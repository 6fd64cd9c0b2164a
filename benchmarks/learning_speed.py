"""Learning-speed benchmark: APG (train/apg.py) against SB3 PPO (shipped hyperparameters), same
run, same machine.

    python benchmarks/learning_speed.py [--scenarios hover hover-lag unknown-mass] [--seeds 0 1 2]
        [--apg-seconds 30] [--ppo-seconds 40] [--out benchmarks/learning_speed.json] [--end-to-end]

For every scenario and seed, each learner trains under a wall-clock budget while its current
policy is evaluated at fixed training-time marks (the training clock is stopped while it is
evaluated) on the scenario's 100 held-out test episodes of the real Gymnasium env
(:func:`slungload_baselines.evaluate.evaluate_scenario_batched`: the suite's seeds, batched on the
numpy vector env, the same episodes and metrics as ``slungload evaluate``). Recorded: training
wall time and env-steps until the policy first reaches

* (a) the reference controller's mean return on those episodes,
* (b) the shipped PPO residual's mean RMSE (``baselines/checkpoints/results.json``, mean of its 3
  seeds; there is no hover PPO residual, so none on hover),
* (c) an RMSE 30 % below the reference's,
* (d) success 1.00 (every test episode),

each only at an evaluation mark (resolution: the marks, 0.5 s apart for APG up to 10 s; PPO
every 2 s, one rollout = 4096 steps ≈ 1 s). A run stops at its budget or once (a)–(d) all
hold. "sustained" is the first mark from which every later mark of the run still meets the
target (the return of a policy near the reference's level can dip below it again). Learners: APG scratch on hover and hover-lag and APG residual on unknown-mass, against PPO
scratch / PPO residual on the same scenarios with ``train/hyperparams/ppo.yml`` (16 native
envs). Both use 1 torch thread (stated in the output); APG's compile warm-up is excluded from
its training time and reported separately (cold on the first run of a process whose inductor
cache is empty, near zero for the next seeds of the same shapes).

``--end-to-end`` also times ``slungload train --algo apg --scenario hover-lag --seed 0`` as a fresh
process with a warm compile cache (import, engine build, warm-up, training to the env-steps at
which seed 0 reached (a) for good, i.e. its sustained (a), saving), and evaluates what it saved
(training is deterministic: the same policy as the benchmark's at that step count).
``--reuse JSON`` takes the learning runs from an earlier output and redoes only the tables and
the end-to-end timing. Writes JSON, a markdown table beside
it and a PNG of the learning curves against wall time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {"hover": False, "hover-lag": False, "unknown-mass": True}  # residual?


def _marks(step: float, until: float, then: float, budget: float) -> list[float]:
    marks, t = [], step
    while t <= budget + 1e-9:
        marks.append(round(t, 3))
        t += step if t < until else then
    return marks


def _evaluate(model: Any, kind: str, scenario, residual: bool, wrapper_kwargs: dict) -> dict:
    from slungload_baselines.evaluate import LoadedPolicy, evaluate_scenario_batched

    policy = LoadedPolicy(label="bench", kind=kind, model=model,
                          meta={"residual": residual, "wrapper_kwargs": wrapper_kwargs})
    results = evaluate_scenario_batched(policy, scenario)
    return {key: float(np.mean([getattr(m, key) for _, m in results]))
            for key in ("episode_return", "rmse", "success", "final_error", "effort")}


class _Tracker:
    """Training-time marks, evaluations and first hits of the targets."""

    def __init__(self, targets: dict, marks: list[float], evaluate: Callable[[], dict]) -> None:
        self.targets, self.marks, self.evaluate = targets, list(marks), evaluate
        self.curve: list[dict] = []
        self.hits: dict[str, dict | None] = {name: None for name in targets}
        self.eval_seconds = 0.0

    def due(self, train_time: float) -> bool:
        return bool(self.marks) and train_time >= self.marks[0]

    def record(self, train_time: float, steps: int) -> None:
        t0 = time.perf_counter()
        metrics = self.evaluate()
        self.eval_seconds += time.perf_counter() - t0
        while self.marks and self.marks[0] <= train_time:
            self.marks.pop(0)
        point = {"train_s": round(train_time, 3), "steps": int(steps), **{k: round(v, 5) for k, v in metrics.items()}}
        self.curve.append(point)
        for name, (metric, better, value) in self.targets.items():
            if self.hits[name] is None and value is not None:
                ok = metrics[metric] >= value if better == "higher" else metrics[metric] <= value
                if ok:
                    self.hits[name] = {"train_s": point["train_s"], "steps": point["steps"]}

    @property
    def all_hit(self) -> bool:
        return all(hit is not None for name, hit in self.hits.items() if self.targets[name][2] is not None)


def run_apg(scenario_name: str, seed: int, budget: float, targets: dict) -> dict:
    import torch

    from slungload_baselines.suite import get_scenario
    from slungload_train.apg import APGTrainer, load_config

    residual = VARIANTS[scenario_name]
    scenario = get_scenario(scenario_name)
    config = load_config(scenario_name, residual)
    t0 = time.perf_counter()
    trainer = APGTrainer(scenario, residual, seed, config)
    build = time.perf_counter() - t0
    warmup = trainer.warmup()
    wrapper = {"residual_bound": config.residual_bound} if residual else {}
    tracker = _Tracker(targets, _marks(0.5, 10.0, 2.0, budget),
                       lambda: _evaluate(trainer.policy, "apg", scenario, residual, wrapper))
    train_time = 0.0
    while train_time < budget and not trainer.done:
        t = time.perf_counter()
        trainer.iteration()
        train_time += time.perf_counter() - t
        if tracker.due(train_time):
            tracker.record(train_time, trainer.num_timesteps)
            if tracker.all_hit:
                break
    if not tracker.curve or tracker.curve[-1]["steps"] != trainer.num_timesteps:
        tracker.record(train_time, trainer.num_timesteps)
    trainer.close()
    return {"learner": "apg-residual" if residual else "apg", "scenario": scenario_name, "seed": seed,
            "hits": tracker.hits, "curve": tracker.curve, "train_s": train_time, "steps": trainer.num_timesteps,
            "steps_per_s": trainer.num_timesteps / max(train_time, 1e-9), "build_s": build, "warmup_s": warmup,
            "eval_s": tracker.eval_seconds, "torch_threads": torch.get_num_threads(), "env_compiled": trainer.env.compiled}


def run_ppo(scenario_name: str, seed: int, budget: float, targets: dict, workdir: Path) -> dict:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.utils import set_random_seed

    from slungload_baselines.evaluate import algo_class
    from slungload_baselines.suite import get_scenario
    from slungload_train.train import (RUN_KEYS, Args, load_hyperparams, make_train_env, policy_kwargs_from_config,
                                       residual_wrapper_kwargs)

    residual = VARIANTS[scenario_name]
    scenario = get_scenario(scenario_name)
    hp = load_hyperparams("ppo", scenario_name, residual)
    run_cfg = {k: hp.pop(k) for k in RUN_KEYS if k in hp}
    args = Args(algo="ppo", scenario=scenario_name, seed=seed, residual=residual)
    set_random_seed(seed)
    env = make_train_env(args, run_cfg, workdir / f"ppo_{scenario_name}_{seed}.monitor.csv")
    kwargs = dict(hp)
    kwargs["policy_kwargs"] = policy_kwargs_from_config(kwargs.get("policy_kwargs"))
    policy_name = kwargs.pop("policy", "MlpPolicy")
    model = algo_class("ppo")(policy_name, env, seed=seed, device="cpu", verbose=0, **kwargs)
    from slungload_train.train import quiet_logger

    model.set_logger(quiet_logger(0))  # SB3's default logger leaves an empty /tmp/SB3-* folder
    wrapper = residual_wrapper_kwargs(run_cfg) if residual else {}
    tracker = _Tracker(targets, _marks(2.0, budget, 2.0, budget),
                       lambda: _evaluate(model, "sb3", scenario, residual, wrapper))

    class Clock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.start = time.perf_counter()
            self.paused = 0.0

        def train_time(self) -> float:
            return time.perf_counter() - self.start - self.paused

        def _on_step(self) -> bool:
            t = self.train_time()
            if tracker.due(t):
                t_eval = time.perf_counter()
                tracker.record(t, self.model.num_timesteps)
                self.paused += time.perf_counter() - t_eval
                if tracker.all_hit:
                    return False
            return t < budget

    clock = Clock()
    model.learn(total_timesteps=10**9, callback=clock, progress_bar=False)
    train_time = clock.train_time()
    if not tracker.curve or tracker.curve[-1]["steps"] != model.num_timesteps:
        tracker.record(train_time, model.num_timesteps)
    env.close()
    return {"learner": "ppo-residual" if residual else "ppo", "scenario": scenario_name, "seed": seed,
            "hits": tracker.hits, "curve": tracker.curve, "train_s": train_time, "steps": int(model.num_timesteps),
            "steps_per_s": model.num_timesteps / max(train_time, 1e-9), "eval_s": tracker.eval_seconds,
            "n_envs": env.num_envs, "torch_threads": torch.get_num_threads()}


def scenario_targets(scenario_name: str) -> tuple[dict, dict]:
    """(targets, the figures they come from) for one scenario."""
    from slungload_baselines.evaluate import evaluate_scenario_batched, load_policy
    from slungload_baselines.suite import get_scenario

    results = evaluate_scenario_batched(load_policy("reference"), get_scenario(scenario_name))
    ref = {key: float(np.mean([getattr(m, key) for _, m in results])) for key in ("episode_return", "rmse", "success")}
    shipped = json.loads((ROOT / "baselines" / "checkpoints" / "results.json").read_text())["checkpoints"]
    ppo_res = [e["metrics"]["rmse"] for e in shipped if e["group"] == f"ppo-residual_{scenario_name}"]
    ppo_rmse = float(np.mean(ppo_res)) if ppo_res else None
    targets = {
        "a_reference_return": ("episode_return", "higher", ref["episode_return"]),
        "b_ppo_residual_rmse": ("rmse", "lower", ppo_rmse),
        "c_rmse_30pct_below_reference": ("rmse", "lower", 0.7 * ref["rmse"]),
        "d_success_1": ("success", "higher", 1.0),
    }
    return targets, {"reference": ref, "ppo_residual_rmse": ppo_rmse, "ppo_residual_seeds": len(ppo_res)}


def end_to_end(timesteps: int, seed: int = 0) -> dict:
    """``slungload train --algo apg --scenario hover-lag`` as a fresh process (warm cache)."""
    out = Path(tempfile.mkdtemp(prefix="apg_e2e_"))
    cmd = [sys.executable, "-m", "slungload_gym.cli", "train", "--algo", "apg", "--scenario", "hover-lag", "--seed",
           str(seed), "--timesteps", str(timesteps), "--out", str(out), "--no-progress-bar", "--no-tensorboard"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    from slungload_baselines.evaluate import evaluate_scenario_batched, load_policy
    from slungload_baselines.suite import get_scenario

    run = out / f"apg_hover-lag_s{seed}"
    meta = json.loads((run / "model.json").read_text())
    results = evaluate_scenario_batched(load_policy(str(run / "model.zip")), get_scenario("hover-lag"))
    return {"command": " ".join(["slungload"] + cmd[3:]), "wall_s": wall, "timesteps": meta["timesteps"],
            "train_s": meta["wall_time_s"], "warmup_s": meta["warmup_s"],
            "return": float(np.mean([m.episode_return for _, m in results])),
            "rmse": float(np.mean([m.rmse for _, m in results]))}


def sustained(run: dict, target: dict) -> dict | None:
    """The first mark from which all later marks of the run meet the target."""
    curve, value = run["curve"], target["value"]
    if value is None:
        return None
    ok = [(p[target["metric"]] >= value) if target["better"] == "higher" else (p[target["metric"]] <= value)
          for p in curve]
    for i in range(len(curve)):
        if all(ok[i:]):
            return {"train_s": curve[i]["train_s"], "steps": curve[i]["steps"]}
    return None


def _fmt(hit: dict | None, budget: float) -> str:
    return f"{hit['train_s']:.1f} s / {hit['steps'] / 1e3:.0f} k" if hit else f"> {budget:.0f} s"


def markdown(result: dict) -> str:
    lines = [f"# Learning speed: APG vs SB3 PPO ({result['machine']['cpu']}, {result['machine']['cores']} cores, "
             f"torch threads {result['machine']['torch_threads']}, machine shared with other work)", "",
             "Training wall time / env-steps until the policy first reaches each target, evaluated on the "
             "100 held-out test episodes of the real env (evaluation time excluded; APG warm-up excluded, listed). "
             f"Budgets: APG {result['budgets']['apg_s']:.0f} s, PPO {result['budgets']['ppo_s']:.0f} s per run.", ""]
    for name, block in result["scenarios"].items():
        src = block["targets_from"]
        ppo_rmse = src["ppo_residual_rmse"]
        lines += [f"## {name}", "",
                  f"reference: return {src['reference']['episode_return']:.1f}, RMSE {src['reference']['rmse']:.3f} m, "
                  f"success {src['reference']['success']:.2f}; shipped PPO residual RMSE "
                  + (f"{ppo_rmse:.3f} m" if ppo_rmse is not None else "— (none shipped)"), "",
                  "| learner | seed | (a) return ≥ ref | (a) sustained | (b) RMSE ≤ PPO-res | (c) RMSE ≤ 0.7·ref | "
                  "(d) success 1.00 | final return | final RMSE | steps/s | warm-up s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for run in block["runs"]:
            budget = result["budgets"]["apg_s" if run["learner"].startswith("apg") else "ppo_s"]
            h = run["hits"]
            last = run["curve"][-1]
            cells = [_fmt(h["a_reference_return"], budget),
                     _fmt(run["sustained"]["a_reference_return"], budget),
                     "—" if ppo_rmse is None else _fmt(h["b_ppo_residual_rmse"], budget),
                     _fmt(h["c_rmse_30pct_below_reference"], budget), _fmt(h["d_success_1"], budget)]
            lines.append(f"| {run['learner']} | {run['seed']} | " + " | ".join(cells)
                         + f" | {last['episode_return']:.1f} | {last['rmse']:.3f} | {run['steps_per_s'] / 1e3:.0f} k | "
                         + (f"{run['warmup_s']:.1f}" if "warmup_s" in run else "—") + " |")
        speed = block.get("speedup_a")
        if speed:
            lines += ["", f"Time to (a), median over seeds: APG {speed['apg_s']}, PPO {speed['ppo_s']}: "
                          f"{speed['ratio']}; sustained: APG {speed['sustained_apg_s']}, PPO "
                          f"{speed['sustained_ppo_s']}: {speed['sustained_ratio']}."]
        lines.append("")
    if result.get("end_to_end"):
        e = result["end_to_end"]
        lines += ["## End to end (hover-lag, warm compile cache)", "",
                  f"training to seed 0's sustained (a): {e['timesteps']:,} env-steps; reference return "
                  f"{e['reference_return']:.1f}", "",
                  f"`{e['command']}`: {e['wall_s']:.1f} s in all (training {e['train_s']:.1f} s, warm-up "
                  f"{e['warmup_s']:.1f} s, {e['timesteps']:,} steps); the saved policy: return {e['return']:.1f}, "
                  f"RMSE {e['rmse']:.3f} m on the 100 test episodes.", ""]
    return "\n".join(lines)


README_BEGIN = "<!-- BEGIN GENERATED by `python benchmarks/learning_speed.py` ({name}); do not edit by hand -->"
README_COLUMNS = (("a_reference_return", "hits", "return ≥ reference"), ("a_reference_return", "sustained", "sustained (stays ≥)"),
                  ("b_ppo_residual_rmse", "hits", "RMSE ≤ PPO residual's"),
                  ("c_rmse_30pct_below_reference", "hits", "RMSE ≤ 0.7 × reference"), ("d_success_1", "hits", "success 1.00"))


def readme_table(result: dict) -> str:
    """The README's learning-speed table: per scenario and target, the median over seeds of the
    training time to the first hit (or to the sustained hit), APG against PPO, and their ratio."""
    lines = ["| scenario (APG vs PPO variant) | " + " | ".join(title for _, _, title in README_COLUMNS) + " |",
             "|---|" + "---|" * len(README_COLUMNS)]
    budgets = result["budgets"]
    for name, block in result["scenarios"].items():
        apg = [r for r in block["runs"] if r["learner"].startswith("apg")]
        ppo = [r for r in block["runs"] if r["learner"].startswith("ppo")]
        cells = []
        for key, field, _ in README_COLUMNS:
            if block["targets"][key]["value"] is None:
                cells.append("— (no PPO residual shipped)")
                continue
            a, p = _median_hit(apg, key, field), _median_hit(ppo, key, field)
            a_s = f"{a:.1f} s" if math.isfinite(a) else f"> {budgets['apg_s']:.0f} s"
            cells.append(f"{a_s} vs {_seconds(p, budgets['ppo_s'])} ({_ratio(a, p, budgets['ppo_s'], '×')})")
        lines.append(f"| {name} ({apg[0]['learner']} vs {ppo[0]['learner']}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _median_hit(runs: list[dict], key: str, field: str = "hits") -> float | None:
    values = [r[field][key]["train_s"] if r[field][key] else math.inf for r in runs]
    return float(np.median(values)) if values else None


def _seconds(t: float, budget: float) -> str:
    """A median time to a target, or "> budget" where the median run never reached it."""
    return f"{t:.1f} s" if math.isfinite(t) else f"> {budget:.0f} s"


def _ratio(apg_s: float, ppo_s: float, ppo_budget: float, unit: str, unreached: str = "") -> str:
    """PPO's time over APG's (a lower bound from PPO's budget where PPO never reached the target)."""
    if not math.isfinite(apg_s):
        return "APG did not reach it"
    if math.isfinite(ppo_s):
        return f"{ppo_s / apg_s:.1f}{unit}"
    return f"> {ppo_budget / apg_s:.1f}{unit}{unreached}"


def _speedup(apg_runs: list[dict], ppo_runs: list[dict], ppo_budget: float) -> dict:
    out = {}
    for field, prefix in (("hits", ""), ("sustained", "sustained_")):
        a = _median_hit(apg_runs, "a_reference_return", field)
        p = _median_hit(ppo_runs, "a_reference_return", field)
        out.update({f"{prefix}apg_s": f"{a:.1f} s" if math.isfinite(a) else "—",
                    f"{prefix}ppo_s": _seconds(p, ppo_budget),
                    f"{prefix}ratio": _ratio(a, p, ppo_budget, "x faster",
                                             " (PPO did not reach it within its budget)")})
    return out


def plot(result: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["scenarios"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.6 * len(names), 3.8), dpi=110, squeeze=False)
    for ax, name in zip(axes[0], names):
        block = result["scenarios"][name]
        for run in block["runs"]:
            colour = "C0" if run["learner"].startswith("apg") else "C3"
            t = [p["train_s"] for p in run["curve"]]
            r = [p["episode_return"] for p in run["curve"]]
            ax.plot(t, r, color=colour, lw=1.3, alpha=0.85, marker="." if len(t) < 40 else None,
                    label=run["learner"] if run["seed"] == block["runs"][0]["seed"] else None)
        ax.axhline(block["targets_from"]["reference"]["episode_return"], color="k", ls="--", lw=1, label="reference")
        ax.set_xscale("log")
        ax.set_ylim(0, 500)
        ax.set_xlabel("training wall time [s] (log)")
        ax.set_ylabel("mean return, 100 test episodes")
        ax.set_title(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"APG vs PPO, {result['machine']['torch_threads']} torch thread, one line per seed", fontsize=9)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--apg-seconds", type=float, default=30.0, help="APG training budget per run [s]")
    parser.add_argument("--ppo-seconds", type=float, default=40.0, help="PPO training budget per run [s]")
    parser.add_argument("--no-ppo", action="store_true", help="APG only")
    parser.add_argument("--end-to-end", action="store_true", help="also time a fresh `slungload train --algo apg` "
                        "process on hover-lag (warm cache)")
    parser.add_argument("--reuse", default=None, help="JSON of an earlier run: keep its learning runs, redo the "
                        "tables and (with --end-to-end) the end-to-end timing")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "learning_speed.json"))
    parser.add_argument("--readme", default=str(ROOT / "docs" / "rl-baselines.md"),
                        help="page whose generated 'learning-speed' table is rewritten (docs/rl-baselines.md; '' for none)")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from slungload_baselines.machine import cpu_model

    started = time.perf_counter()
    result: dict = {"machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                                "shared": "yes: other work ran on the same 2 cores during the run",
                                "python": platform.python_version(), "torch": torch.__version__},
                    "budgets": {"apg_s": args.apg_seconds, "ppo_s": args.ppo_seconds}, "scenarios": {}}
    workdir = Path(tempfile.mkdtemp(prefix="learning_speed_"))
    if args.reuse:
        previous = json.loads(Path(args.reuse).read_text())
        result.update(machine=previous["machine"], budgets=previous["budgets"], scenarios=previous["scenarios"],
                      learning_runs_s=previous.get("learning_runs_s", previous.get("total_s")))
        args.scenarios = []
    for name in args.scenarios:
        targets, source = scenario_targets(name)
        runs = []
        for seed in args.seeds:
            run = run_apg(name, seed, args.apg_seconds, targets)
            print(f"{name} {run['learner']} s{seed}: " + ", ".join(
                f"{k[0]} {v['train_s']:.1f}s" if v else f"{k[0]} -" for k, v in run["hits"].items()), flush=True)
            runs.append(run)
        if not args.no_ppo:
            for seed in args.seeds:
                run = run_ppo(name, seed, args.ppo_seconds, targets, workdir)
                print(f"{name} {run['learner']} s{seed}: " + ", ".join(
                    f"{k[0]} {v['train_s']:.1f}s" if v else f"{k[0]} -" for k, v in run["hits"].items()), flush=True)
                runs.append(run)
        block = {"targets": {k: {"metric": m, "better": b, "value": v} for k, (m, b, v) in targets.items()},
                 "targets_from": source, "runs": runs}
        result["scenarios"][name] = block
    if not args.reuse:
        result["learning_runs_s"] = time.perf_counter() - started
    for block in result["scenarios"].values():
        for run in block["runs"]:
            run["sustained"] = {k: sustained(run, t) for k, t in block["targets"].items()}
        apg_runs = [r for r in block["runs"] if r["learner"].startswith("apg")]
        ppo_runs = [r for r in block["runs"] if r["learner"].startswith("ppo")]
        if apg_runs and ppo_runs:
            block["speedup_a"] = _speedup(apg_runs, ppo_runs, result["budgets"]["ppo_s"])
    if args.end_to_end:
        lag = result["scenarios"].get("hover-lag", {})
        seed0 = [r for r in lag.get("runs", []) if r["learner"] == "apg" and r["seed"] == 0]
        hit = seed0[0]["sustained"]["a_reference_return"] if seed0 else None
        steps = int(hit["steps"]) if hit else 600_000
        result["end_to_end"] = end_to_end(steps)
        if lag:
            result["end_to_end"]["reference_return"] = lag["targets"]["a_reference_return"]["value"]
    result["total_s"] = time.perf_counter() - started
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    out.with_suffix(".md").write_text(markdown(result))
    if args.readme:
        from slungload_train.ship import END, rewrite_block

        rewrite_block(Path(args.readme), "learning-speed", readme_table(result), README_BEGIN, END)
    try:
        plot(result, out.with_suffix(".png"))
    except Exception as error:  # the figures are a convenience
        print(f"warning: plot failed: {error}", file=sys.stderr)
    print(markdown(result))
    print(f"wrote {out}, {out.with_suffix('.md')}, {out.with_suffix('.png')} ({result['total_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
