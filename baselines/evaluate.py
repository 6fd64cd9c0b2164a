"""Evaluate policies on the benchmark suite: ``slungload evaluate``.

Every policy is driven through SB3's ``predict(observation, state, episode_start,
deterministic=True)``: the reference controller (:class:`baselines.reference.ReferencePolicy`,
ξ carried in ``state``) and trained SB3 models alike. An SB3 model ``X.zip`` is described by the
sidecar ``X.json`` written at training time (algo, scenario, residual flag, wrapper kwargs); a
residual model is evaluated inside the same :class:`~slungload_gym.wrappers.ResidualPaperControlWrapper`
automatically. Without a sidecar the algorithm is read from the zip and a residual model is
recognised by its observation size (base + 4).

Each scenario runs its fixed held-out seeds (``baselines/suite.py``: 100 per scenario, ≥ 100 000,
disjoint from training and validation seeds; ``env.reset(seed=s)``, then ``episodes − 1``
unseeded resets); ``--episodes N`` instead uses N seeds ``seeds[0], seeds[0]+1, …`` with one
episode each. By default all episodes of a scenario run at once on the native vector env
(:func:`evaluate_scenario_batched`: the same initial conditions as the sequential loop, passed
as reset options; SAME_STEP autoreset; residual models in
:class:`~slungload_gym.wrappers.ResidualPaperControlVectorWrapper`); ``--sequential`` runs the
single-env loop (:func:`evaluate_scenario`). Prints means with 95 % bootstrap CIs (rliable,
:mod:`baselines.aggregate`): over the episodes for a single policy, over the members for a group.
Writes ``episodes.csv`` (one row per episode), ``summary.csv`` and ``summary.json`` into ``--out``,
atomically as a set, then ``manifest.json`` (their sizes and SHA-256) (:func:`write_outputs`).
Metric definitions: :mod:`baselines.metrics`.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slungload_baselines.metrics import METRIC_NAMES, EpisodeMetrics, EpisodeRecorder, episode_metrics, summarize
from slungload_baselines.suite import SUITE, TEAM_SUITE, Scenario, get_scenario
from slungload_gym import termination_name
from slungload_gym.cli import HelpFormatter, argument_error, make_output_dir, output_dir, positive_int
from slungload_gym.wrappers import AUGMENTED_FEATURES, ResidualPaperControlWrapper

__all__ = ["LoadedPolicy", "load_policy", "evaluate_scenario", "evaluate_scenario_batched", "episode_starts",
           "evaluate", "main", "sidecar_path", "algo_class"]

ALGO_NAMES = ("ppo", "sac", "td3")
#: the model-based baselines (``baselines/lqr.py``, ``baselines/mpc.py``; the MPC needs osqp)
MODEL_BASED = ("lqr", "mpc")


def model_based_policy(kind: str, env, weights=None):
    """The LQR or MPC policy for ``env``: ``weights`` (a ``ModelBasedWeights``), by default the
    stored tuned ones (``baselines/model_based_weights.json``)."""
    if kind == "lqr":
        from slungload_baselines.lqr import LQRPolicy

        return LQRPolicy.from_env(env, weights)
    from slungload_baselines.mpc import MPCPolicy

    return MPCPolicy.from_env(env, weights)


def sidecar_path(model_path: str | os.PathLike) -> Path:
    path = Path(model_path)
    return path.with_suffix(".json") if path.suffix in (".zip", ".pt") else Path(str(path) + ".json")


def algo_class(algo: str):
    """The SB3 class of an algorithm name ("ppo", "sac", "td3")."""
    import stable_baselines3 as sb3

    try:
        return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo.lower()]
    except KeyError:
        raise ValueError(f"unknown algo {algo!r}; expected one of {ALGO_NAMES}") from None


def _algo_from_zip(path: Path) -> str:
    """Guess the algorithm from the hyperparameters stored in an SB3 zip."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data").decode())
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{path} is not a Stable-Baselines3 model zip") from None
    if "clip_range" in data:
        return "ppo"
    if "policy_delay" in data:
        return "td3"
    if "ent_coef" in data and "target_entropy" in data:
        return "sac"
    raise ValueError(f"cannot tell the algorithm of {path}; write a sidecar {sidecar_path(path).name}")


class ObservationMismatch(ValueError):
    """The policy was trained on observations of another size than the scenario's env gives."""


@dataclass
class LoadedPolicy:
    """A policy ready for evaluation: ``prepare(env)`` returns (env to step, predictor)."""

    label: str
    kind: str  # "reference" | "sb3" | "apg" (an APG policy: the same predict interface as an SB3 model)
    path: str | None = None
    model: Any = None
    meta: dict = field(default_factory=dict)

    @property
    def residual(self) -> bool:
        return bool(self.meta.get("residual", False))

    @property
    def group(self) -> str:
        """Label shared by the seeds of one training configuration (for mean ± std over seeds)."""
        return str(self.meta.get("group", self.label))

    def prepare(self, env):
        if self.kind == "reference":
            from slungload_baselines.reference import ReferencePolicy

            return env, ReferencePolicy.from_env(env)
        if self.kind in MODEL_BASED:
            return env, model_based_policy(self.kind, env, self.meta.get("weights"))
        base_dim = int(np.prod(env.observation_space.shape))
        model_dim = int(np.prod(self.model.observation_space.shape))
        residual = self.meta.get("residual")
        if residual is None:
            residual = model_dim == base_dim + AUGMENTED_FEATURES
        if residual:
            env = ResidualPaperControlWrapper(env, **self.meta.get("wrapper_kwargs", {}))
        dim = int(np.prod(env.observation_space.shape))
        if dim != model_dim:
            raise ObservationMismatch(f"policy {self.label} expects observations of size {model_dim}, the env gives {dim}"
                             f" (residual={residual}); wrong scenario?")
        return env, self.model

    def prepare_vector(self, env):
        """The batched counterpart of :meth:`prepare` for a SAME_STEP vector env: (vector env to step,
        predictor). A residual model gets :class:`~slungload_gym.wrappers.ResidualPaperControlVectorWrapper`
        with the sidecar's wrapper kwargs. Raises :class:`NotImplementedError` for a kind without a
        batched path (the caller then runs the sequential evaluation)."""
        if self.kind == "reference":
            from slungload_baselines.reference import ReferencePolicy

            return env, ReferencePolicy.from_env(env)
        if self.kind in MODEL_BASED:
            return env, model_based_policy(self.kind, env, self.meta.get("weights"))
        if self.kind not in ("sb3", "apg"):
            raise NotImplementedError(f"no batched evaluation for policy kind {self.kind!r}")
        from slungload_gym.wrappers import ResidualPaperControlVectorWrapper

        base_dim = int(np.prod(env.single_observation_space.shape))
        model_dim = int(np.prod(self.model.observation_space.shape))
        residual = self.meta.get("residual")
        if residual is None:
            residual = model_dim == base_dim + AUGMENTED_FEATURES
        if residual:
            env = ResidualPaperControlVectorWrapper(env, **self.meta.get("wrapper_kwargs", {}))
        dim = int(np.prod(env.single_observation_space.shape))
        if dim != model_dim:
            raise ObservationMismatch(f"policy {self.label} expects observations of size {model_dim}, the env gives {dim}"
                                      f" (residual={residual}); wrong scenario?")
        return env, self.model


def load_policy(spec: str) -> LoadedPolicy:
    """``"reference"`` or the path of an SB3 ``.zip`` (with optional sidecar JSON), or of an APG
    policy ``.zip`` (``slungload train --algo apg``: sidecar ``"algo": "apg"``, or recognised by its
    torch archive), loaded on CPU by :func:`slungload_train.apg.load_apg_policy`."""
    if spec == "reference":
        return LoadedPolicy(label="reference", kind="reference", meta={"group": "reference"})
    if spec in MODEL_BASED:
        return LoadedPolicy(label=spec, kind=spec, meta={"group": spec})
    path = Path(spec)
    if not path.exists() and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if not path.exists():
        raise FileNotFoundError(f"policy {spec!r}: no such model file (and not 'reference')")
    meta: dict = {}
    side = sidecar_path(path)
    if side.exists():
        meta = json.loads(side.read_text())
    if meta.get("algo") == "team-ppo":  # a team residual PPO policy (train/team_ppo.py)
        from slungload_train.team_ppo import load_team_ppo_policy

        return LoadedPolicy(label=meta.get("label") or path.stem, kind="apg", path=str(path),
                            model=load_team_ppo_policy(path), meta=meta)
    if meta.get("algo") == "team-apg" or path.suffix == ".pt":  # a team policy (train/team_apg.py)
        from slungload_train.team_apg import load_team_apg_policy

        return LoadedPolicy(label=meta.get("label") or path.stem, kind="apg", path=str(path),
                            model=load_team_apg_policy(path), meta=meta)
    if meta.get("algo") == "apg" or (not meta.get("algo") and _is_apg_zip(path)):
        from slungload_train.apg import load_apg_policy

        model = load_apg_policy(path)
        meta.setdefault("residual", model.residual)
        return LoadedPolicy(label=meta.get("label") or path.stem, kind="apg", path=str(path), model=model, meta=meta)
    algo = meta.get("algo") or _algo_from_zip(path)
    model = algo_class(algo).load(str(path), device="cpu")
    label = meta.get("label") or path.stem
    return LoadedPolicy(label=label, kind="sb3", path=str(path), model=model, meta=meta)


def _is_apg_zip(path: Path) -> bool:
    """A torch archive (``torch.save``) rather than an SB3 zip (which holds a ``data`` entry)."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return False
    return "data" not in names and any(name.endswith("/data.pkl") for name in names)


def _episode_seeds(scenario: Scenario, episodes: int | None) -> list[tuple[int, bool]]:
    """(seed, seeded-reset?) per episode (:meth:`Scenario.episode_plan`)."""
    if episodes is not None and episodes < 1:
        raise ValueError(f"--episodes must be ≥ 1, got {episodes}")
    return scenario.episode_plan(episodes)


def evaluate_scenario(policy: LoadedPolicy, scenario: Scenario, episodes: int | None = None
                      ) -> list[tuple[int, EpisodeMetrics]]:
    """Run the scenario's fixed episodes; returns [(seed, metrics)]. A team scenario runs in
    :func:`baselines.team_suite.evaluate_team_scenario`."""
    if scenario.is_team:
        from slungload_baselines.team_suite import evaluate_team_scenario

        return evaluate_team_scenario(policy, scenario, episodes)
    env, predictor = policy.prepare(scenario.make_env())
    base = env.unwrapped
    results = []
    try:
        for seed, seeded in _episode_seeds(scenario, episodes):
            obs, info = env.reset(seed=seed) if seeded else env.reset()
            hover_force = (base.params.quad_mass + float(info["load_mass"])) * base.params.gravity
            recorder = EpisodeRecorder(base.dt, hover_force, scenario.success_threshold)
            state, start = None, np.ones(1, dtype=bool)
            terminated = truncated = False
            while not (terminated or truncated):
                action, state = predictor.predict(np.asarray(obs)[None], state=state, episode_start=start,
                                                  deterministic=True)
                start = np.zeros(1, dtype=bool)
                action = np.asarray(action, dtype=np.float32).reshape(3)
                next_obs, reward, terminated, truncated, info = env.step(action)
                if "applied_force" in info:  # residual wrapper: the base action it sent
                    base_action = base.action_from_force(np.asarray(info["applied_force"]))
                else:
                    base_action = action
                force = base.force_from_action(np.clip(base_action, -1.0, 1.0))
                recorder.record(obs, force, float(reward))
                obs = next_obs
            results.append((seed, recorder.finish(obs, bool(terminated), termination_name(info.get("termination", "")))))
    finally:
        env.close()
    return results


def episode_starts(scenario: Scenario, episodes: int | None = None, seeds: Sequence[int] | None = None
                   ) -> list[dict]:
    """The initial conditions of the scenario's evaluation episodes, drawn exactly as the sequential
    evaluation draws them (a single env, ``reset(seed=s)`` then unseeded resets): one dict per
    episode with ``seed``, ``state``, ``load_mass``, ``attitude_gain`` (None without the lag) and
    ``task_params``. ``seeds`` instead gives one seeded episode per listed seed."""
    env = scenario.make_env()
    base = env.unwrapped
    starts = []
    plan = [(int(seed), True) for seed in seeds] if seeds is not None else _episode_seeds(scenario, episodes)
    try:
        for seed, seeded in plan:
            env.reset(seed=seed) if seeded else env.reset()
            params = base.episode_params
            starts.append({"seed": seed, "state": base.state, "load_mass": float(base.load_mass),
                           "attitude_gain": base.attitude_gain,
                           "task_params": np.asarray(params.task_params, dtype=np.float64)})
    finally:
        env.close()
    return starts


def evaluate_scenario_batched(policy: LoadedPolicy, scenario: Scenario, episodes: int | None = None,
                              batch_size: int = 128, seeds: Sequence[int] | None = None
                              ) -> list[tuple[int, EpisodeMetrics]]:
    """:func:`evaluate_scenario` on the native vector env: the same episodes (the sequential run's
    initial conditions, passed as reset options), the policy predicting on the whole batch, SAME_STEP
    autoreset (steps of a sub-env after its first episode ended are discarded), and the same metric
    function (:func:`baselines.metrics.episode_metrics`). Falls back to the sequential evaluation for
    policies without a batched path and for scenarios with random kicks (drawn during the episode
    from the env's own generator). ``seeds``: one seeded episode per listed seed instead of the
    scenario's set (e.g. a subset of it). Returns [(seed, metrics)] in the sequential order.

    Equality with :func:`evaluate_scenario`: the states are bit-identical, so are the metrics of the
    reference policy except ``episode_return`` (the vector env's reward uses numpy's ``exp``, the
    single env's ``math.exp``: ≤ 1e-15 relative per step). An SB3 model's float32 network rounds
    differently for a batch of 1 and of N rows (MKL kernels), so its metrics agree to ~1e-7
    relative (``tests/test_suite_evaluate.py``)."""
    from gymnasium.vector import AutoresetMode

    if batch_size < 1:
        raise ValueError(f"batch_size must be ≥ 1, got {batch_size}")
    if scenario.is_team:  # the team runs one episode at a time (baselines/team_suite.py)
        from slungload_baselines.team_suite import evaluate_team_scenario

        return evaluate_team_scenario(policy, scenario, episodes, seeds)
    if policy.kind not in ("reference", "sb3", "apg", *MODEL_BASED) or scenario.make_kwargs().get("random_impulse_rate", 0.0):
        if seeds is not None:
            return [r for seed in seeds for r in evaluate_scenario(policy, _single_seed(scenario, seed))]
        return evaluate_scenario(policy, scenario, episodes)
    starts = episode_starts(scenario, episodes, seeds)
    results: list[tuple[int, EpisodeMetrics]] = []
    for begin in range(0, len(starts), batch_size):
        results += _run_batch(policy, scenario, starts[begin:begin + batch_size], AutoresetMode.SAME_STEP)
    return results


def _single_seed(scenario: Scenario, seed: int) -> Scenario:
    from dataclasses import replace

    return replace(scenario, seeds=(int(seed),), episodes=1)


def _run_batch(policy: LoadedPolicy, scenario: Scenario, starts: list[dict], mode) -> list[tuple[int, EpisodeMetrics]]:
    n = len(starts)
    env, predictor = policy.prepare_vector(scenario.make_vec_env(n, autoreset_mode=mode))
    base = env.unwrapped
    try:
        options: dict[str, Any] = {"state": np.stack([s["state"] for s in starts]),
                                   "load_mass": np.array([s["load_mass"] for s in starts])}
        if starts[0]["attitude_gain"] is not None:
            options["attitude_gain"] = np.array([s["attitude_gain"] for s in starts])
        task = base.task
        if task.supports_target:
            options["target"] = np.stack([s["task_params"][:3] for s in starts])
        obs, _ = env.reset(options=options)
        got = np.stack(base.episode_params.task_params, axis=1) if base.episode_params.task_params else np.zeros((n, 0))
        want = np.stack([s["task_params"] for s in starts]).reshape(n, -1)
        if not np.array_equal(got, want):
            raise RuntimeError(f"{scenario.name}: the vector env's task parameters differ from the sequential run's")
        horizon = int(base.max_episode_steps)
        e_p = np.zeros((horizon + 1, n, 3))
        nz = np.zeros((horizon + 1, n))
        forces = np.zeros((horizon, n, 3))
        rewards = np.zeros((horizon, n))
        length = np.full(n, -1)
        terminated_at = np.zeros(n, dtype=bool)
        codes = np.zeros(n, dtype=np.int64)
        state, start = None, np.ones(n, dtype=bool)
        active = np.ones(n, dtype=bool)
        t = 0
        while active.any():
            if t >= horizon:
                raise RuntimeError(f"{scenario.name}: episodes ran past max_episode_steps={horizon}")
            current = np.asarray(obs, dtype=np.float64)
            action, state = predictor.predict(current, state=state, episode_start=start, deterministic=True)
            action = np.asarray(action, dtype=np.float32).reshape(n, 3)
            next_obs, reward, terminated, truncated, info = env.step(action)
            base_action = base.action_from_force(np.asarray(info["applied_force"])) if "applied_force" in info \
                else action
            rows = np.flatnonzero(active)
            e_p[t, rows] = current[rows, 0:3]
            nz[t, rows] = current[rows, 8]
            forces[t, rows] = base.force_from_action(np.clip(base_action, -1.0, 1.0))[rows]
            rewards[t, rows] = np.asarray(reward, dtype=np.float64)[rows]
            done = (np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)) & active
            for i in np.flatnonzero(done):
                final = np.asarray(info["final_obs"][i], dtype=np.float64)
                e_p[t + 1, i] = final[0:3]
                nz[t + 1, i] = final[8]
                length[i] = t + 1
                terminated_at[i] = bool(terminated[i])
                codes[i] = int(info["final_info"]["termination"][i])
            active &= ~done
            start = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
            obs = next_obs
            t += 1
    finally:
        env.close()
    results = []
    for i, s in enumerate(starts):
        steps = int(length[i])
        hover_force = (base.params.quad_mass + s["load_mass"]) * base.params.gravity
        metrics = episode_metrics(e_p[:steps + 1, i], nz[:steps + 1, i], forces[:steps, i], rewards[:steps, i],
                                  dt=base.dt, hover_force=hover_force, success_threshold=scenario.success_threshold,
                                  terminated=bool(terminated_at[i]), termination=termination_name(int(codes[i])))
        results.append((s["seed"], metrics))
    return results


def evaluate(policies: Sequence[LoadedPolicy], scenarios: Sequence[Scenario], episodes: int | None = None,
             log=print, batched: bool = True) -> dict:
    """Evaluate every policy on every scenario (batched on the vector env unless ``batched=False``).
    Returns a JSON-able dict with per-episode rows, per-(policy, scenario) summaries, and
    per-(group, scenario) mean ± std over the group's members (e.g. training seeds) of their
    per-policy means."""
    with _torch_threads(1):  # small MLPs on a shared machine: more threads only contend
        return _evaluate(policies, scenarios, episodes, log, batched)


class _torch_threads:
    """Context manager: torch's intra-op threads set to ``n`` if torch is already imported."""

    def __init__(self, n: int) -> None:
        self.n, self.saved = n, None

    def __enter__(self):
        import sys

        torch = sys.modules.get("torch")
        if torch is not None:
            self.saved = torch.get_num_threads()
            torch.set_num_threads(self.n)
        return self

    def __exit__(self, *exc):
        import sys

        if self.saved is not None:
            sys.modules["torch"].set_num_threads(self.saved)


def _evaluate(policies, scenarios, episodes, log, batched) -> dict:
    rows, summaries, skipped = [], [], []
    episode_metrics_: dict[str, dict[str, dict[str, list]]] = {}
    for policy in policies:
        for scenario in scenarios:
            t0 = time.perf_counter()
            try:
                results = (evaluate_scenario_batched if batched else evaluate_scenario)(policy, scenario, episodes)
            except ObservationMismatch as error:  # e.g. a lag-trained model on an instant-thrust scenario
                skipped.append({"policy": policy.label, "scenario": scenario.name, "reason": str(error)})
                log(f"  {policy.label:>28s} {scenario.name:>14s}: skipped ({error})")
                continue
            wall = time.perf_counter() - t0
            for k, (seed, m) in enumerate(results):
                rows.append({"policy": policy.label, "group": policy.group, "scenario": scenario.name,
                             "episode": k, "seed": seed, **m.as_dict()})
            episode_metrics_.setdefault(policy.label, {})[scenario.name] = {
                **{name: [float(getattr(m, name)) for _, m in results] for name in METRIC_NAMES},
                "termination": [m.termination for _, m in results]}
            summary = summarize(m for _, m in results)
            summaries.append({"policy": policy.label, "group": policy.group, "scenario": scenario.name,
                              "episodes": len(results), "wall_time_s": wall, "metrics": summary})
            log(f"  {policy.label:>28s} {scenario.name:>14s}: success {summary['success']['mean']:.2f} "
                f"rmse {summary['rmse']['mean']:.3f} m  ({wall:.1f} s)")
    groups = []
    keys = sorted({(s["group"], s["scenario"]) for s in summaries}, key=lambda k: (k[1], k[0]))
    for group, scen in keys:
        members = [s for s in summaries if s["group"] == group and s["scenario"] == scen]
        metrics = {}
        for name in METRIC_NAMES:
            values = np.array([s["metrics"][name]["mean"] for s in members])
            metrics[name] = {"mean": float(values.mean()), "std": float(values.std())}
        groups.append({"group": group, "scenario": scen, "members": [s["policy"] for s in members],
                       "metrics": metrics})
    scenario_info = {sc.name: {"description": sc.description, "episodes": len(_episode_seeds(sc, episodes)),
                               "seeds": [seed for seed, _ in _episode_seeds(sc, episodes)]} for sc in scenarios}
    return {"episodes": rows, "summaries": summaries, "groups": groups, "skipped": skipped,
            "scenarios": scenario_info, "episode_metrics": episode_metrics_}


TABLE_METRICS = (("success", "succ", 2), ("rmse", "RMSE m", 3), ("final_error", "final m", 3),
                 ("max_swing_deg", "swing° max", 1), ("settling_time", "settle s", 2),
                 ("effort", "effort N²", 2), ("episode_return", "return", 1))


def format_table(entries: Sequence[dict], name_key: str) -> str:
    header = f"| scenario | {name_key} | " + " | ".join(t for _, t, _ in TABLE_METRICS) + " |"
    lines = [header, "|" + "---|" * (2 + len(TABLE_METRICS))]
    order = [*SUITE, *TEAM_SUITE]
    for e in sorted(entries, key=lambda e: (order.index(e["scenario"]) if e["scenario"] in order else 99,
                                            e[name_key])):
        cells = []
        for key, _, digits in TABLE_METRICS:
            m = e["metrics"][key]
            cells.append(f"{m['mean']:.{digits}f} ± {m['std']:.{digits}f}")
        lines.append(f"| {e['scenario']} | {e[name_key]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


OUTPUT_FILES = ("episodes.csv", "summary.csv", "summary.json")
MANIFEST = "manifest.json"


def write_outputs(result: dict, out: Path) -> None:
    """Write ``episodes.csv``, ``summary.csv``, ``summary.json`` and, last, ``manifest.json`` (each
    file's size and SHA-256, and a run id) into ``out``, atomically as a set: each file is written
    in full to a temporary file in ``out`` and moved over the old one (``os.replace``) only when all
    are written, under an exclusive lock on ``out/.evaluate.lock``, so that of near-simultaneous
    evaluations into one folder the last to finish leaves its whole set, a failed one leaves the
    previous set, and no reader ever sees a half-written file."""
    import hashlib
    import io
    import uuid

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fields = ["policy", "group", "scenario", "episode", "seed", *METRIC_NAMES, "termination"]
    texts: dict[str, str] = {}
    with io.StringIO(newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(result["episodes"])
        texts["episodes.csv"] = fh.getvalue()
    with io.StringIO(newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["policy", "group", "scenario", "episodes"]
                        + [f"{n}_{s}" for n in METRIC_NAMES for s in ("mean", "std")])
        for s in result["summaries"]:
            writer.writerow([s["policy"], s["group"], s["scenario"], s["episodes"]]
                            + [s["metrics"][n][k] for n in METRIC_NAMES for k in ("mean", "std")])
        texts["summary.csv"] = fh.getvalue()
    texts["summary.json"] = json.dumps(result, indent=1)
    data = {name: text.encode() for name, text in texts.items()}
    manifest = {"run": uuid.uuid4().hex, "files": {name: {"bytes": len(blob), "sha256": hashlib.sha256(blob).hexdigest()}
                                                   for name, blob in data.items()}}
    data[MANIFEST] = json.dumps(manifest, indent=1).encode()
    staged: dict[str, str] = {}
    try:
        for name, blob in data.items():
            fd, tmp = tempfile.mkstemp(dir=out, prefix=f".{name}.", suffix=".tmp")
            staged[name] = tmp
            with os.fdopen(fd, "wb") as fh:
                os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 would outlive the move
                fh.write(blob)
                fh.flush()
                os.fsync(fh.fileno())
        with _locked(out / ".evaluate.lock"):
            for name in (*OUTPUT_FILES, MANIFEST):  # the manifest last: it names a complete set
                os.replace(staged.pop(name), out / name)
    finally:
        for tmp in staged.values():  # a failure before the moves: the previous set stays whole
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


class _locked:
    """An exclusive ``flock`` on ``path`` (where fcntl exists) for the duration of a ``with``."""

    def __init__(self, path: Path) -> None:
        self.path, self.fh = path, None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # no flock (Windows): the os.replace calls stay atomic one by one
            return self
        self.fh = open(self.path, "a")
        fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()  # releases the lock


def policy_specs(text: str) -> list[str]:
    """argparse ``type=`` of ``--policy``: comma-separated ``reference`` | PATH.zip (PATH alone when
    PATH.zip exists), each checked to exist and to be a zip archive."""
    specs = [item.strip() for item in text.split(",") if item.strip()]
    if not specs:
        raise argparse.ArgumentTypeError(f"no policy in {text!r}")
    for spec in specs:
        if spec == "reference" or spec in MODEL_BASED:
            continue
        path = Path(spec)
        if path.suffix != ".zip" and not path.exists() and path.with_suffix(".zip").is_file():
            path = path.with_suffix(".zip")
        if path.suffix == ".pt" and path.is_file():  # a team APG policy (train/team_apg.py)
            continue
        if path.suffix != ".zip":
            raise argparse.ArgumentTypeError(f"{spec!r} is neither 'reference', 'lqr', 'mpc' nor an SB3 model PATH.zip")
        if not path.is_file():
            raise argparse.ArgumentTypeError(f"{spec!r}: no such model file (and not 'reference')")
        if not zipfile.is_zipfile(path):
            raise argparse.ArgumentTypeError(f"{spec!r} is not a zip archive (an SB3 model .zip)")
    return specs


def scenario_names(text: str) -> list[str]:
    """argparse ``type=`` of ``--suite``: comma-separated names of :data:`baselines.suite.SUITE`
    or :data:`baselines.suite.TEAM_SUITE`."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in SUITE and name not in TEAM_SUITE]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown scenario {', '.join(map(repr, unknown)) or repr(text)}; "
                                         f"choose from {', '.join([*SUITE, *TEAM_SUITE])}")
    return names


def build_parser(prog: str = "slungload evaluate") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    parser.add_argument("--policy", action="append", type=policy_specs, default=None,
                        help="'reference', 'lqr', 'mpc' or PATH.zip; repeatable or comma-separated (default: reference)")
    parser.add_argument("--suite", type=scenario_names, default=",".join(SUITE),
                        help=f"comma-separated scenario names, of the single-quadrotor suite or the team scenarios "
                             f"{','.join(TEAM_SUITE)}")
    parser.add_argument("--episodes", type=positive_int, default=None,
                        help="episodes per scenario (seeds[0], seeds[0]+1, …) (default: the scenario's fixed set)")
    parser.add_argument("--out", type=output_dir, default="outputs/evaluate", help="output directory for CSV/JSON")
    parser.add_argument("--sequential", action="store_true",
                        help="run one episode at a time on the single env (default: all episodes of a scenario "
                             "batched on the native vector env; same episodes, same metrics)")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "slungload evaluate") -> int:
    parser = build_parser(prog)
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # a bad argument (2, message printed) or --help (0): returned like the rest
        return int(stop.code or 0)
    specs = [spec for item in (args.policy or [["reference"]]) for spec in item]
    scenarios = [get_scenario(name) for name in args.suite]
    try:
        policies = [load_policy(spec) for spec in specs]
    except (ValueError, FileNotFoundError) as error:
        return argument_error(parser, f"argument --policy: {error}")
    make_output_dir(args.out)  # refused now, not after the evaluation
    result = evaluate(policies, scenarios, args.episodes, batched=not args.sequential)
    write_outputs(result, Path(args.out))
    print(format_table(result["summaries"], "policy"))
    if any(len(g["members"]) > 1 for g in result["groups"]):
        print("\nmean ± std over the members (seeds) of each group:")
        print(format_table(result["groups"], "group"))
    if result["summaries"]:
        try:
            from slungload_baselines.aggregate import episode_ci_table

            table = episode_ci_table(result)
        except ImportError as error:
            print(f"\n(no confidence intervals: {error})")
        else:
            print("\nmean [95 % CI]: percentile stratified bootstrap (rliable); a single policy's CI is over its "
                  "episodes (\"CI over: episodes\"), a group's over its members' means (\"seeds\"):")
            print(table)
    print(f"\nwrote {args.out}/episodes.csv, summary.csv, summary.json (manifest.json: their sizes and hashes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
