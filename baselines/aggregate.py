"""Aggregates of the benchmark evaluation with confidence intervals, computed with ``rliable``.

Following Agarwal et al., "Deep RL at the edge of the statistical precipice" (NeurIPS 2021), and
their library ``rliable`` (the bootstrap, the aggregates and the probability of improvement are
rliable's; nothing here resamples by hand):

* **Per (group, scenario)**: mean, median and IQM (interquartile mean, 25 % trimmed) of a metric
  with 95 % percentile stratified-bootstrap CIs (:func:`rliable.library.get_interval_estimates`).
  Mean and IQM are rliable's ``aggregate_mean``/``aggregate_iqm`` (the IQM re-implemented without
  scipy's per-call overhead, checked equal); the median is over the samples, since rliable's
  ``aggregate_median`` is a median over tasks (with one scenario: the mean). With 3 seeds the IQM
  trims ⌊3/4⌋ = 0 runs and equals the mean; with ≥ 4 seeds it trims.
  For a group of training seeds the bootstrap is **over seeds (runs)**, a run's score being its
  mean over the scenario's held-out episodes. A single policy (the deterministic reference, or
  one checkpoint) has one run: its CIs are **over episodes** (each episode's value a sample).
* **Probability of improvement** P(X > Y) of a learned group over the reference on a scenario
  (:func:`rliable.metrics.probability_of_improvement`, Mann–Whitney over runs: the reference is
  one run, its score its mean over the same episodes), with a CI over the group's seeds. Lower is
  better for RMSE, so P(I) there is P(RMSE_X < RMSE_ref).
* **RMSE reduction** against the reference, 1 − RMSE_X / RMSE_ref: per seed (reference-normalised
  scores, mean and IQM with CIs over seeds) and, for the seeds' mean, with a paired bootstrap over
  episodes (:class:`rliable.library.StratifiedBootstrap` resampling the same episodes for both).
* **Performance profiles** (:func:`rliable.library.create_performance_profile`,
  :func:`rliable.plot_utils.plot_performance_profiles`): the fraction of episodes with RMSE < τ
  and with normalised return > τ per scenario (runs × episodes, bootstrapped over both), and the
  fraction of (run, scenario) pairs with normalised return > τ across the suite.

The normalised return is the return divided by the scenario's episode length in steps (the
reward is at most 1 per step), so it lies in [0, 1] on every scenario.

rliable draws its resamples from numpy's global generator; every call here seeds it
(:data:`BOOTSTRAP_SEED`) and restores it afterwards, so the numbers are reproducible.
"""

from __future__ import annotations

import contextlib
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

__all__ = ["interval_estimates", "suite_aggregates", "plot_profiles", "CI_METRICS", "STATISTICS",
           "BOOTSTRAP_SEED", "REPS", "format_ci", "episode_ci_table", "require_rliable"]

#: Metrics reported with CIs and whether higher is better.
CI_METRICS = {"success": True, "rmse": False, "final_error": False, "settling_time": False, "effort": False,
              "episode_return": True}
#: The three headline metrics of the issue: mean, median and IQM for each.
HEADLINE_METRICS = ("episode_return", "rmse", "success")
STATISTICS = ("mean", "median", "iqm")
BOOTSTRAP_SEED = 0
REPS = 2000
CONFIDENCE = 0.95


def require_rliable():
    try:
        import rliable  # noqa: F401
        from rliable import library, metrics  # noqa: F401
    except ImportError:
        raise ImportError("the aggregates need rliable: pip install 'slungload-gym[rl]' (or pip install rliable)"
                          ) from None
    from rliable import library, metrics

    return library, metrics


@contextlib.contextmanager
def _seeded(seed: int):
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


def _mean(x: np.ndarray) -> float:
    """rliable's ``aggregate_mean`` for one task (the mean over runs)."""
    return float(np.mean(x))


def _median(x: np.ndarray) -> float:
    """The median over the samples. (rliable's ``aggregate_median`` is the median over *tasks* of the
    per-task means: with one scenario it would be the mean.)"""
    return float(np.median(x))


def _iqm(x: np.ndarray) -> float:
    """rliable's ``aggregate_iqm`` (``scipy.stats.trim_mean(x, 0.25, axis=None)``: drop
    ⌊n/4⌋ samples at each end, mean of the rest) without scipy's per-call overhead, which would
    dominate thousands of bootstrap resamples; ``tests/test_suite_evaluate.py`` checks it equals
    rliable's."""
    a = np.sort(np.asarray(x, dtype=np.float64).reshape(-1))
    cut = int(0.25 * a.size)
    return float(np.mean(a[cut:a.size - cut]))


def interval_estimates(scores: np.ndarray, metrics: Sequence[str], statistics: Sequence[str] = STATISTICS,
                       reps: int = REPS, seed: int = BOOTSTRAP_SEED) -> dict[str, dict[str, list[float]]]:
    """Point estimates and 95 % CIs of ``statistics`` for each metric.

    ``scores`` (n, len(metrics)): one row per sample (a run, or an episode for a single policy).
    Returns {metric: {statistic: [point, low, high]}}. With one sample the CI is the point.
    """
    library, _ = require_rliable()
    aggregate = {"mean": _mean, "median": _median, "iqm": _iqm}
    scores = np.asarray(scores, dtype=np.float64)
    n, m = scores.shape
    if m != len(metrics):
        raise ValueError(f"scores have {m} columns for {len(metrics)} metrics")
    cube = scores[:, None, :]  # (runs, one task, metrics): each metric's column resampled over runs

    def func(x):
        return np.array([aggregate[stat](x[:, :, k]) for stat in statistics for k in range(m)])

    point = func(cube)
    if n > 1 and np.ptp(scores, axis=0).any():
        with _seeded(seed):
            _, cis = library.get_interval_estimates({"x": cube}, func, reps=reps,
                                                    confidence_interval_size=CONFIDENCE)
        low, high = cis["x"]
    else:
        low = high = point
    out: dict[str, dict[str, list[float]]] = {name: {} for name in metrics}
    for i, stat in enumerate(statistics):
        for k, name in enumerate(metrics):
            j = i * m + k
            out[name][stat] = [float(point[j]), float(low[j]), float(high[j])]
    return out


def _probability_of_improvement(x: np.ndarray, y: np.ndarray, higher_is_better: bool, reps: int, seed: int
                                ) -> list[float]:
    """P(X > Y) over runs (x (runs_x,), y (runs_y,)) with a CI from rliable's independent
    stratified bootstrap."""
    library, rly_metrics = require_rliable()
    sign = 1.0 if higher_is_better else -1.0
    sx, sy = sign * np.asarray(x, dtype=np.float64)[:, None], sign * np.asarray(y, dtype=np.float64)[:, None]
    point = float(rly_metrics.probability_of_improvement(sx, sy))
    if sx.shape[0] < 2:
        return [point, point, point]
    cache: dict[tuple[bytes, bytes], float] = {}

    def func(a, b):
        # P(I) does not depend on the order of the runs: a resample's value is cached under its
        # sorted runs, so scipy's Mann–Whitney runs once per distinct multiset, not once per resample
        key = (np.sort(a, axis=0).tobytes(), np.sort(b, axis=0).tobytes())
        if key not in cache:
            cache[key] = float(rly_metrics.probability_of_improvement(a, b))
        return np.array([cache[key]])

    with _seeded(seed):
        _, cis = library.get_interval_estimates({"p": [sx, sy]}, func, reps=reps, confidence_interval_size=CONFIDENCE)
    return [point, float(cis["p"][0][0]), float(cis["p"][1][0])]


def _paired_reduction(learned: np.ndarray, reference: np.ndarray, reps: int, seed: int) -> list[float]:
    """1 − mean(learned)/mean(reference) over the same episodes, CI from a paired bootstrap over
    episodes (rliable's StratifiedBootstrap applies the same resampled indices to both arrays)."""
    library, _ = require_rliable()
    l, r = np.asarray(learned, float)[:, None], np.asarray(reference, float)[:, None]

    def func(a, b):
        return np.array([1.0 - a.mean() / b.mean()])

    point = float(func(l, r)[0])
    with _seeded(seed):
        bs = library.StratifiedBootstrap(l, r)
        ci = bs.conf_int(func, reps=reps, size=CONFIDENCE, method="percentile")
    return [point, float(ci[0][0]), float(ci[1][0])]


def _episode_table(suite_result: Mapping[str, Any]) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """{(policy, scenario): {metric: (episodes,) array}} from a suite result's per-episode data."""
    table: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for policy, by_scenario in suite_result["episode_metrics"].items():
        for scenario, values in by_scenario.items():
            table[(policy, scenario)] = {k: (np.asarray(v, dtype=np.float64) if k != "termination" else list(v))
                                         for k, v in values.items()}
    return table


def suite_aggregates(suite_result: Mapping[str, Any], reps: int = REPS, seed: int = BOOTSTRAP_SEED,
                     reference: str = "reference") -> dict[str, Any]:
    """Every aggregate of a suite result (``ship`` / :func:`baselines.evaluate.evaluate` output with
    ``episode_metrics``). JSON-able: ``groups`` (per (group, scenario): unit, n, stats), and per
    learned (group, scenario) ``improvement`` (P(I) per headline metric) and ``rmse_reduction``."""
    episodes = _episode_table(suite_result)
    members: dict[tuple[str, str], list[str]] = defaultdict(list)
    for s in suite_result["summaries"]:
        members[(s["group"], s["scenario"])].append(s["policy"])
    metrics = list(CI_METRICS)
    groups, comparisons = [], []
    for (group, scenario), policies in sorted(members.items(), key=lambda kv: (kv[0][1], kv[0][0] != reference,
                                                                                 kv[0][0])):
        policies = sorted(policies)
        per_episode = [np.stack([episodes[(p, scenario)][k] for k in metrics], axis=1) for p in policies]
        if len(policies) == 1:
            unit, scores = "episodes", per_episode[0]
        else:
            unit, scores = "seeds", np.stack([e.mean(axis=0) for e in per_episode])
        stats = interval_estimates(scores, metrics, ("mean",), reps=reps, seed=seed)
        head = [metrics.index(k) for k in HEADLINE_METRICS]
        for k, more in interval_estimates(scores[:, head], list(HEADLINE_METRICS), ("median", "iqm"), reps=reps,
                                          seed=seed).items():
            stats[k].update(more)
        groups.append({"group": group, "scenario": scenario, "members": policies, "unit": unit,
                       "n": int(scores.shape[0]), "episodes": int(per_episode[0].shape[0]), "stats": stats})
        if group == reference or (reference, scenario) not in members:
            continue
        ref = episodes[(members[(reference, scenario)][0], scenario)]
        runs = {k: np.array([episodes[(p, scenario)][k].mean() for p in policies]) for k in HEADLINE_METRICS}
        improvement = {k: _probability_of_improvement(runs[k], np.array([ref[k].mean()]), CI_METRICS[k], reps, seed)
                       for k in HEADLINE_METRICS}
        normalised = 1.0 - runs["rmse"] / ref["rmse"].mean()
        per_seed = interval_estimates(normalised[:, None], ["rmse_reduction"], ("mean", "iqm"), reps=reps,
                                      seed=seed)["rmse_reduction"]
        mean_over_seeds = np.mean([episodes[(p, scenario)]["rmse"] for p in policies], axis=0)
        comparisons.append({"group": group, "scenario": scenario, "seeds": len(policies),
                            "improvement": improvement,
                            "rmse_reduction": {"over_seeds": per_seed,
                                               "over_episodes": _paired_reduction(mean_over_seeds, ref["rmse"],
                                                                                  reps, seed)}})
    return {"confidence": CONFIDENCE, "reps": reps, "bootstrap_seed": seed, "groups": groups,
            "comparisons": comparisons}


def format_ci(values: Sequence[float], digits: int) -> str:
    """``point [low, high]``."""
    point, low, high = values
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def episode_ci_table(result: Mapping[str, Any], reps: int = REPS, seed: int = BOOTSTRAP_SEED) -> str:
    """Markdown: for each evaluated (policy, scenario) the mean with a 95 % bootstrap CI **over
    episodes** (a single policy), and for each group with several members the mean with a CI over
    its members (seeds)."""
    digits = {"success": 2, "rmse": 3, "final_error": 3, "settling_time": 2, "effort": 2, "episode_return": 1}
    metrics = list(CI_METRICS)
    by_key = defaultdict(lambda: defaultdict(list))
    for row in result["episodes"]:
        for k in metrics:
            by_key[(row["policy"], row["scenario"])][k].append(row[k])
    header = "| scenario | policy | CI over | n | " + " | ".join(metrics) + " |"
    lines = [header, "|" + "---|" * (4 + len(metrics))]
    for s in result["summaries"]:
        values = by_key[(s["policy"], s["scenario"])]
        scores = np.stack([values[k] for k in metrics], axis=1)
        stats = interval_estimates(scores, metrics, ("mean",), reps=reps, seed=seed)
        cells = [format_ci(stats[k]["mean"], digits[k]) for k in metrics]
        lines.append(f"| {s['scenario']} | {s['policy']} | episodes | {scores.shape[0]} | " + " | ".join(cells) + " |")
    multi = defaultdict(list)
    for s in result["summaries"]:
        multi[(s["group"], s["scenario"])].append(s)
    for (group, scenario), members in multi.items():
        if len(members) < 2:
            continue
        scores = np.array([[m["metrics"][k]["mean"] for k in metrics] for m in members])
        stats = interval_estimates(scores, metrics, ("mean",), reps=reps, seed=seed)
        cells = [format_ci(stats[k]["mean"], digits[k]) for k in metrics]
        lines.append(f"| {scenario} | {group} | seeds | {len(members)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _episode_steps(scenario: str) -> int:
    from slungload_baselines.suite import get_scenario

    env = get_scenario(scenario).make_env()
    try:
        steps = env.spec.max_episode_steps if env.spec is not None else None
        if steps is None:
            steps = env.unwrapped.max_episode_steps
    finally:
        env.close()
    return int(steps)


def plot_profiles(suite_result: Mapping[str, Any], out_dir: Path, scenarios: Iterable[str] = ("hover-lag",
                                                                                             "unknown-mass"),
                  reps: int = REPS, seed: int = BOOTSTRAP_SEED, reference: str = "reference") -> list[Path]:
    """Performance profiles as PNGs in ``out_dir``: one per scenario (RMSE and normalised return
    over episodes) and ``profile_suite.png`` (normalised return over (run, scenario) across the
    scenarios a group ran, for groups evaluated on ≥ 3 scenarios). Returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    library, _ = require_rliable()
    from rliable import plot_utils

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    episodes = _episode_table(suite_result)
    members: dict[tuple[str, str], list[str]] = defaultdict(list)
    for s in suite_result["summaries"]:
        members[(s["group"], s["scenario"])].append(s["policy"])
    steps = {name: _episode_steps(name) for name in {sc for _, sc in members}}
    group_names = sorted({g for g, _ in members}, key=lambda g: (g != reference, g))
    # tab10 repeats after 10 groups (13 with PPO, SAC and TD3 on two scenarios): tab20 then
    palette, n_colors = (plt.get_cmap("tab10"), 10) if len(group_names) <= 10 else (plt.get_cmap("tab20"), 20)
    colors = {g: palette(i % n_colors) for i, g in enumerate(group_names)}
    paths = []

    def below(scores, taus):
        return (scores.reshape(-1)[:, None] < taus[None, :]).mean(axis=0)

    def above(scores, taus):
        return (scores.reshape(-1)[:, None] > taus[None, :]).mean(axis=0)

    for scenario in scenarios:
        here = [g for g in group_names if (g, scenario) in members]
        if not here:
            continue
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
        for ax, (metric, label, func, transform) in zip(axes, (
                ("rmse", "RMSE τ [m]", below, lambda v: v),
                ("episode_return", "normalised return τ (return / episode steps)", above,
                 lambda v: v / steps[scenario]))):
            data = {g: np.stack([transform(episodes[(p, scenario)][metric]) for p in sorted(members[(g, scenario)])])
                    for g in here}  # (runs, episodes)
            values = np.concatenate([d.reshape(-1) for d in data.values()])
            lo, hi = float(values.min()), float(values.max())
            log_scale = metric == "rmse" and lo > 0 and hi > 5 * np.median(values)
            if log_scale:
                taus = np.geomspace(lo / 1.1, hi * 1.1, 201)
            else:
                pad = 0.05 * (hi - lo if hi > lo else 1.0)
                taus = np.linspace(lo - pad, hi + pad, 201)
            with _seeded(seed):
                profiles, cis = library.create_performance_profile(
                    data, taus, custom_profile_func=func, task_bootstrap=True, reps=reps)
            plot_utils.plot_performance_profiles(
                profiles, taus, performance_profile_cis=cis, ax=ax, colors=colors, xlabel=label,
                ylabel="fraction of episodes " + ("with RMSE < τ" if metric == "rmse" else "with score > τ"),
                labelsize="medium", ticklabelsize="small")
            ax.set_title(f"{scenario}: {'RMSE' if metric == 'rmse' else 'normalised return'}", fontsize="medium")
            if log_scale:
                ax.set_xscale("log")
        handles = [plt.Line2D([0], [0], color=colors[g], lw=2) for g in here]
        labels = [f"{g} ({len(members[(g, scenario)])} {'run' if len(members[(g, scenario)]) == 1 else 'seeds'})"
                  for g in here]
        fig.legend(handles, labels, loc="lower center", ncol=min(len(here), 3), fontsize="small", frameon=False)
        fig.suptitle(f"Performance profiles, {scenario}: {suite_result['scenarios'][scenario]['episodes']} held-out "
                     f"episodes per run; shaded: 95 % stratified-bootstrap CI (runs and episodes)", fontsize="medium")
        fig.tight_layout(rect=(0, 0.12, 1, 0.95))
        path = out_dir / f"profile_{scenario}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    # across the suite: normalised return per (run, scenario), groups run on ≥ 3 scenarios
    wide = {g: sorted(sc for gg, sc in members if gg == g) for g in group_names}
    wide = {g: scs for g, scs in wide.items() if len(scs) >= 3}
    if len(wide) >= 2:
        common = sorted(set.intersection(*(set(v) for v in wide.values())))
        data = {}
        for g in wide:
            runs = sorted(members[(g, common[0])])
            data[g] = np.array([[episodes[(p, sc)]["episode_return"].mean() / steps[sc] for sc in common]
                                for p in runs])  # (runs, scenarios)
        taus = np.linspace(0.0, 1.0, 201)
        with _seeded(seed):
            profiles, cis = library.create_performance_profile(data, taus, custom_profile_func=above, reps=reps)
        fig, ax = plt.subplots(figsize=(8, 4.8))
        plot_utils.plot_performance_profiles(
            profiles, taus, performance_profile_cis=cis, ax=ax, colors=colors,
            xlabel="normalised return τ (mean return / episode steps)",
            ylabel="fraction of (run, scenario) with score > τ", labelsize="medium", ticklabelsize="small")
        ax.set_xlim(max(0.0, min(float(d.min()) for d in data.values()) - 0.02), 1.0)
        ax.legend([plt.Line2D([0], [0], color=colors[g], lw=2) for g in data],
                  [f"{g} ({data[g].shape[0]} {'run' if data[g].shape[0] == 1 else 'seeds'})" for g in data],
                  fontsize="small", loc="lower left")
        ax.set_title(f"Across {len(common)} scenarios ({', '.join(common)}); shaded: 95 % CI over runs",
                     fontsize="small")
        fig.tight_layout()
        path = out_dir / "profile_suite.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
