"""Hyperparameter sweeps with Optuna: ``slungload sweep``.

    slungload sweep --algo ppo --scenario hover-lag --trials 20 --timesteps 100000
    slungload sweep --export-best --study ppo_hover-lag --out ppo-hover-lag-tuned.yml

Each worker runs ``--trials`` trials of one Optuna study: a seeded TPE sampler proposes
hyperparameters from ``train/hyperparams/search_space.yml`` (keyed by algo), applied over the
scenario's entry of ``train/hyperparams/<algo>.yml`` (resolved as ``slungload train`` does); the
trial trains for ``--timesteps`` environment steps, an ``EvalCallback`` evaluates it ``--n-evals``
times, each evaluation's mean return is reported to the trial (``trial.report``) and a median pruner
stops a trial below the median of the earlier ones at the same step (``trial.should_prune``). The
trial's value is the mean return of a last evaluation after training (``--objective return``), or
(``--objective rmse``, minimised) the mean load-position RMSE (``baselines/metrics.py``) of
``RMSE_EPISODES`` validation episodes after training, batched; the pruner then sees the negated
returns, so that lower is better throughout.

The study lives in an RDB storage (``--storage``): by default the embedded SQLite file
``runs/sweeps.db`` (no set-up); a PostgreSQL URL such as ``postgresql+psycopg://user@host/db`` shares
one study between workers on several machines (``load_if_exists``: the first worker creates it,
the others join). Every running trial sends a heartbeat (``--heartbeat-interval``); a trial whose
worker died (killed, machine lost) misses them, and the next worker to start a trial marks it FAIL
(``optuna.storages.fail_stale_trials``) after ``--grace-period``. Each trial records its worker
(``host:pid``) and the hyperparameters it applied in its user attributes.

``--export-best`` writes the best trial's hyperparameters merged over the scenario's entry
(``<scenario>``, or ``<scenario>-residual`` for a residual study) of the algo's yml, as a whole
hyperparameter file for ``slungload train --hyperparams FILE``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import random
import socket
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

SEARCH_SPACE = Path(__file__).resolve().parent / "hyperparams" / "search_space.yml"
DEFAULT_STORAGE = "sqlite:///runs/sweeps.db"
# the study's configuration: a worker that asks for another one is refused (its trials would not compare)
STUDY_KEYS = ("algo", "scenario", "residual", "timesteps", "n_envs", "seed")
KINDS = ("float", "int", "categorical")

__all__ = ["main", "build_parser", "load_search_space", "suggest", "apply_overrides", "make_objective",
           "open_storage", "open_study", "export_best", "study_name", "DEFAULT_STORAGE", "SEARCH_SPACE"]


# --- the search space ----------------------------------------------------------------------------

def load_search_space(algo: str, path: str | os.PathLike | None = None) -> dict[str, dict]:
    """The search space of ``algo`` from the yml (name -> spec), checked: a ``ValueError`` names the bad entry.

    A spec is ``{type: float, low, high[, log][, step]}``, ``{type: int, low, high[, log][, step]}`` or
    ``{type: categorical, choices: [...]}``; ``choices`` may also be a mapping ``label: value`` for
    values Optuna cannot store (lists, such as ``net_arch``): the trial records the label. A dotted
    name (``policy_kwargs.net_arch``) sets a nested key.
    """
    import yaml

    path = Path(path) if path else SEARCH_SPACE
    table = yaml.safe_load(path.read_text()) or {}
    if not isinstance(table, dict) or algo not in table:
        raise ValueError(f"{path}: no search space for {algo!r} (keys: {', '.join(map(str, table)) or 'none'})")
    space = table[algo] or {}
    if not isinstance(space, dict) or not space:
        raise ValueError(f"{path}: the search space of {algo!r} must be a non-empty mapping")
    for name, spec in space.items():
        where = f"{path}: {algo}.{name}"
        if not isinstance(spec, dict) or spec.get("type") not in KINDS:
            raise ValueError(f"{where}: needs type: one of {', '.join(KINDS)}")
        if spec["type"] == "categorical":
            choices = spec.get("choices")
            if not isinstance(choices, (list, dict)) or not choices:
                raise ValueError(f"{where}: categorical needs a non-empty list or mapping of choices")
            labels = list(choices) if isinstance(choices, dict) else choices
            if not all(c is None or isinstance(c, (bool, int, float, str)) for c in labels):
                raise ValueError(f"{where}: list choices must be numbers, strings, booleans or null "
                                 f"(use a mapping label: value for lists)")
        else:
            low, high = spec.get("low"), spec.get("high")
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (low, high)) or low >= high:
                raise ValueError(f"{where}: {spec['type']} needs numbers low < high")
            if spec.get("log") and low <= 0:
                raise ValueError(f"{where}: log: true needs low > 0")
            if spec["type"] == "int" and not (float(low).is_integer() and float(high).is_integer()):
                raise ValueError(f"{where}: int needs integer low and high")
    return space


def suggest(trial, space: Mapping[str, Mapping]) -> dict[str, Any]:
    """Sample one value per search-space entry (name -> the value to apply)."""
    values: dict[str, Any] = {}
    for name, spec in space.items():
        kind = spec["type"]
        if kind == "float":
            values[name] = trial.suggest_float(name, float(spec["low"]), float(spec["high"]),
                                               log=bool(spec.get("log", False)), step=spec.get("step"))
        elif kind == "int":
            values[name] = trial.suggest_int(name, int(spec["low"]), int(spec["high"]),
                                             step=int(spec.get("step", 1)), log=bool(spec.get("log", False)))
        else:
            choices = spec["choices"]
            if isinstance(choices, dict):
                label = trial.suggest_categorical(name, list(choices))
                values[name] = copy.deepcopy(choices[label])
            else:
                values[name] = trial.suggest_categorical(name, list(choices))
    return values


def apply_overrides(hp: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``hp`` with ``overrides`` set; a dotted name sets a key of a nested mapping
    (``policy_kwargs.net_arch``), keeping that mapping's other keys."""
    out = copy.deepcopy(dict(hp))
    for name, value in overrides.items():
        *parents, leaf = name.split(".")
        node = out
        for key in parents:
            child = node.get(key)
            node[key] = child = dict(child) if isinstance(child, dict) else {}
            node = child
        node[leaf] = copy.deepcopy(value)
    return out


# --- one trial -----------------------------------------------------------------------------------

def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


OBJECTIVES = ("return", "rmse")
RMSE_EPISODES = 30  # validation episodes of the rmse objective: seeds 15 000 + training seed·100 + k


def make_objective(algo: str, scenario: str, residual: bool, timesteps: int, n_envs: int | None = None,
                   seed: int = 0, space: Mapping[str, Mapping] | None = None, hyperparams: str | None = None,
                   n_evals: int = 5, n_eval_episodes: int = 5, torch_threads: int = 1,
                   objective_name: str = "return") -> Callable:
    """The Optuna objective: train ``algo`` with the trial's hyperparameters, report each
    EvalCallback evaluation's mean return (negated for ``objective_name="rmse"``), prune on the
    pruner's word, return the final mean return, or the mean RMSE [m] of ``RMSE_EPISODES``
    validation episodes.

    The env, the eval env and the model are built by train.py's functions, as ``slungload train``
    builds them (same seeds: ``seed`` for training, ``seed + 10_000`` for evaluation).
    """
    import optuna

    from slungload_train import train as tr

    if objective_name not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective_name!r}")
    space = dict(space if space is not None else load_search_space(algo))
    base = tr.load_hyperparams(algo, scenario, residual, hyperparams)
    sign = -1.0 if objective_name == "rmse" else 1.0

    def objective(trial: optuna.Trial) -> float:
        import torch
        from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
        from stable_baselines3.common.evaluation import evaluate_policy
        from stable_baselines3.common.utils import set_random_seed

        from slungload_baselines.evaluate import algo_class

        trial.set_user_attr("worker", worker_id())
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", os.getpid())
        overrides = suggest(trial, space)
        hp = apply_overrides(base, overrides)
        run_cfg = {k: hp.pop(k) for k in tr.RUN_KEYS if k in hp}
        envs = int(n_envs or run_cfg.get("n_envs", 16 if algo == "ppo" else 1))
        if algo == "ppo" and "batch_size" in hp and "n_steps" in hp:  # a minibatch no larger than a rollout
            rollout = int(hp["n_steps"]) * envs
            if int(hp["batch_size"]) > rollout:
                hp["batch_size"] = overrides["batch_size"] = rollout
        trial.set_user_attr("overrides", _jsonable(overrides))
        trial.set_user_attr("n_envs", envs)
        trial.set_user_attr("timesteps", int(timesteps))

        torch.set_num_threads(max(1, int(torch_threads)))
        args = tr.Args(algo=algo, scenario=scenario, seed=seed, residual=residual, n_envs=envs)
        set_random_seed(seed)
        with tempfile.TemporaryDirectory(prefix="slungload-sweep-") as tmp:
            env = tr.make_train_env(args, run_cfg, Path(tmp) / "monitor.csv")
            eval_env = tr.make_eval_env(args, run_cfg)
            eval_env.seed(seed + 10_000)
            try:
                algo_kwargs = dict(hp)
                algo_kwargs["policy_kwargs"] = tr.policy_kwargs_from_config(algo_kwargs.get("policy_kwargs"))
                policy = algo_kwargs.pop("policy", "MlpPolicy")
                if run_cfg.get("action_noise_std") and algo in ("td3", "sac"):
                    import numpy as np
                    from stable_baselines3.common.noise import NormalActionNoise

                    std = float(run_cfg["action_noise_std"])
                    algo_kwargs["action_noise"] = NormalActionNoise(np.zeros(3), std * np.ones(3))
                model = algo_class(algo)(policy, env, seed=seed, device="cpu", verbose=0, **algo_kwargs)
                model.set_logger(tr.quiet_logger(0))  # SB3's default logger leaves an empty /tmp/SB3-* folder
                reporter = _TrialReporter(trial, BaseCallback, sign)
                evaluation = EvalCallback(eval_env, n_eval_episodes=int(n_eval_episodes),
                                          eval_freq=max(int(timesteps) // (int(n_evals) * env.num_envs), 1),
                                          callback_after_eval=reporter.callback, deterministic=True, verbose=0)
                t0 = time.perf_counter()
                model.learn(total_timesteps=int(timesteps), callback=evaluation, progress_bar=False)
                trial.set_user_attr("wall_s", round(time.perf_counter() - t0, 3))
                trial.set_user_attr("trained_timesteps", int(model.num_timesteps))
                if reporter.pruned:
                    raise optuna.TrialPruned(f"pruned at {reporter.last_step} steps "
                                             f"(mean return {reporter.last_value:.3f})")
                if objective_name == "rmse":
                    value = validation_rmse(model, scenario, residual, run_cfg, seed)
                    trial.set_user_attr("rmse_episodes", RMSE_EPISODES)
                else:
                    value, _ = evaluate_policy(model, eval_env, n_eval_episodes=int(n_eval_episodes),
                                               deterministic=True)
            finally:
                env.close()
                eval_env.close()
        return float(value)

    return objective


def validation_rmse(model: Any, scenario: str, residual: bool, run_cfg: Mapping[str, Any], seed: int) -> float:
    """Mean load-position RMSE [m] of the model over ``RMSE_EPISODES`` episodes of the scenario
    on validation seeds (15 000 + seed·100 + k, inside [10 000, 20 000): disjoint from training and
    from the suite's test seeds), batched as ``slungload evaluate`` runs them."""
    from slungload_baselines.evaluate import LoadedPolicy, evaluate_scenario_batched
    from slungload_baselines.suite import get_scenario

    wrapper_kwargs = {"residual_bound": float(run_cfg.get("residual_bound", 3.0)),
                      "augment_observation": bool(run_cfg.get("augment_observation", True))} if residual else {}
    policy = LoadedPolicy(label="trial", kind="sb3", model=model,
                          meta={"residual": residual, "wrapper_kwargs": wrapper_kwargs})
    seeds = [15_000 + 100 * seed + k for k in range(RMSE_EPISODES)]
    results = evaluate_scenario_batched(policy, get_scenario(scenario), seeds=seeds)
    return float(sum(metrics.rmse for _, metrics in results) / len(results))


class _TrialReporter:
    """The EvalCallback's ``callback_after_eval``: report (times ``sign``), then stop training if the
    pruner says so."""

    def __init__(self, trial, base_callback: type, sign: float = 1.0) -> None:
        self.trial, self.pruned, self.last_step, self.last_value = trial, False, 0, float("nan")
        reporter = self

        class ReportToTrial(base_callback):
            def _on_step(self) -> bool:
                reporter.last_step = int(self.num_timesteps)
                reporter.last_value = float(self.parent.last_mean_reward)
                reporter.trial.report(sign * reporter.last_value, reporter.last_step)
                if reporter.trial.should_prune():
                    reporter.pruned = True
                    return False  # EvalCallback passes it on: model.learn stops after this step
                return True

        self.callback = ReportToTrial()


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda v: v.item() if hasattr(v, "item") else str(v)))


# --- the study -----------------------------------------------------------------------------------

def study_name(algo: str, scenario: str, residual: bool) -> str:
    return f"{algo}{'-residual' if residual else ''}_{scenario}"


def open_storage(url: str, heartbeat_interval: int | None = None, grace_period: int | None = None,
                 attempts: int = 5):
    """Optuna's ``RDBStorage`` for ``url`` (SQLite: its folder is created), with the heartbeat on
    when ``heartbeat_interval`` is given. Retries a few times: workers that start together on an
    empty database race to create Optuna's tables, and the losers succeed once the tables exist."""
    import optuna
    import sqlalchemy
    from optuna.exceptions import ExperimentalWarning

    parsed = sqlalchemy.engine.make_url(url)
    engine_kwargs: dict[str, Any] = {}
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            folder = Path(parsed.database).expanduser().parent
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise ValueError(f"argument --storage: cannot create the SQLite folder {str(folder)!r}: "
                                 f"{error.strerror or error}") from None
        engine_kwargs["connect_args"] = {"timeout": 60}  # workers sharing one file wait for its lock
    else:
        engine_kwargs["pool_pre_ping"] = True
    kwargs: dict[str, Any] = {"engine_kwargs": engine_kwargs}
    if heartbeat_interval:
        kwargs["heartbeat_interval"] = int(heartbeat_interval)
        kwargs["grace_period"] = int(grace_period) if grace_period else None
        import inspect

        names = inspect.signature(optuna.storages.RDBStorage).parameters
        kwargs["heartbeat_stale_trial_callback" if "heartbeat_stale_trial_callback" in names
               else "failed_trial_callback"] = _report_stale_trial
    for attempt in range(attempts):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ExperimentalWarning)
                return optuna.storages.RDBStorage(url, **kwargs)
        except sqlalchemy.exc.SQLAlchemyError:
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 + random.random() * (attempt + 1))
    raise AssertionError("unreachable")


def _report_stale_trial(study, trial) -> None:
    worker = trial.user_attrs.get("worker", "unknown worker")
    print(f"trial {trial.number} of {worker} sent no heartbeat within the grace period: marked FAIL",
          file=sys.stderr)


def open_study(storage, name: str, config: Mapping[str, Any] | None = None, sampler_seed: int | None = 0,
               startup_trials: int = 5, create: bool = True, direction: str = "maximize"):
    """Create or join (``load_if_exists``) the study ``name``: maximise the return (or minimise,
    ``direction``), seeded TPE, median pruner. ``config`` is recorded on the study by its first worker; a later worker whose
    config differs gets a ``ValueError``."""
    import optuna

    sampler = optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=startup_trials)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=startup_trials, n_warmup_steps=0)
    if not create:
        try:
            return optuna.load_study(study_name=name, storage=storage, sampler=sampler, pruner=pruner)
        except KeyError:
            raise ValueError(f"no study {name!r} in this storage (--study, --storage)") from None
    study = optuna.create_study(study_name=name, storage=storage, sampler=sampler, pruner=pruner,
                                direction=direction, load_if_exists=True)
    if study.direction.name.lower() != direction:
        raise ValueError(f"study {name!r} was created to {study.direction.name.lower()}, this worker would "
                         f"{direction} (--objective); use another --study name")
    if config:
        recorded = study.user_attrs
        clashes = {k: (recorded[k], v) for k, v in config.items() if k in recorded and recorded[k] != v}
        if clashes:
            text = ", ".join(f"{k}: study {a!r}, this worker {b!r}" for k, (a, b) in clashes.items())
            raise ValueError(f"study {name!r} was created with another configuration ({text}); "
                             f"use another --study name")
        for key, value in config.items():
            if key not in recorded:
                study.set_user_attr(key, value)
    return study


def fail_stale_trials(study) -> int:
    """Mark the trials of dead workers (no heartbeat within the grace period) FAIL; how many were."""
    import optuna
    from optuna.exceptions import ExperimentalWarning
    from optuna.trial import TrialState

    before = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
    return len({t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))} - before)


def export_best(study, out: str | os.PathLike, hyperparams: str | os.PathLike | None = None) -> dict:
    """Write the best trial's hyperparameters merged over the scenario's entry of the algo's yml
    (the whole file, so that ``slungload train --hyperparams out`` resolves them); returns the
    new entry. A dotted name's mapping (``policy_kwargs``) is written whole, merged over the
    resolved one, since the yml's entries replace top-level keys. The study's ``n_envs`` is written
    too where it differs from the yml's (PPO's rollout is n_steps x n_envs); its budget is not."""
    import yaml

    from slungload_train import train as tr

    attrs = study.user_attrs
    missing = [k for k in ("algo", "scenario", "residual") if k not in attrs]
    if missing:
        raise ValueError(f"study {study.study_name!r} has no {', '.join(missing)}: not made by slungload sweep")
    algo, scenario, residual = attrs["algo"], attrs["scenario"], bool(attrs["residual"])
    try:
        best = study.best_trial
    except ValueError:
        raise ValueError(f"study {study.study_name!r} has no complete trial yet") from None
    overrides = best.user_attrs.get("overrides", best.params)
    base_path = Path(hyperparams) if hyperparams else tr.HYPERPARAMS_DIR / f"{algo}.yml"
    table = yaml.safe_load(base_path.read_text()) or {}
    resolved = tr.load_hyperparams(algo, scenario, residual, base_path)
    key = f"{scenario}-residual" if residual else scenario
    entry = dict(table.get(key) or {})
    for name, value in overrides.items():
        top = name.split(".")[0]
        if "." in name:
            nested = apply_overrides({top: entry.get(top, resolved.get(top, {}))}, {name: value})
            entry[top] = nested[top]
        else:
            entry[top] = value
    n_envs = best.user_attrs.get("n_envs", attrs.get("n_envs"))
    if n_envs is not None and int(n_envs) != resolved.get("n_envs"):  # the rollout the trial was tuned with
        entry["n_envs"] = int(n_envs)
    table[key] = entry
    header = (f"# {algo} hyperparameters: {base_path.name} with the best trial of study {study.study_name!r}\n"
              f"# (trial {best.number}, {_objective_text(study, best.value)}, {best.user_attrs.get('timesteps', '?')} steps, "
              f"{best.user_attrs.get('n_envs', '?')} envs) in entry {key!r}; written by slungload sweep --export-best.\n"
              f"# Train with: slungload train --algo {algo} --scenario {scenario}{' --residual' if residual else ''} "
              f"--hyperparams {Path(out).name}\n")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + yaml.safe_dump(_jsonable(table), sort_keys=False, default_flow_style=None))
    return entry


def _objective_text(study, value: float) -> str:
    return (f"mean validation RMSE {value:.6g} m" if study.user_attrs.get("objective") == "rmse"
            else f"mean return {value:.6g}")


# --- command line --------------------------------------------------------------------------------

def build_parser(prog: str = "slungload sweep") -> argparse.ArgumentParser:
    from slungload_gym.cli import HelpFormatter, non_negative_int, output_file, positive_int, yaml_file

    from slungload_train.train import ALGOS

    yml = yaml_file(".yml", ".yaml", what="yml file")
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    p.add_argument("--algo", choices=ALGOS, default="ppo", help="the SB3 algorithm")
    p.add_argument("--scenario", default="hover-lag", help="the benchmark-suite scenario to train on")
    p.add_argument("--residual", action=argparse.BooleanOptionalAction, default=False,
                   help="tune a residual correction on top of the paper's controller")
    p.add_argument("--trials", type=positive_int, default=20, help="trials this worker runs")
    p.add_argument("--timesteps", type=positive_int, default=100_000, help="environment steps per trial")
    p.add_argument("--n-envs", type=positive_int, default=None,
                   help="parallel sub-envs per trial (default: the yml's n_envs, else 16 for PPO and 1 for SAC/TD3)")
    p.add_argument("--storage", default=DEFAULT_STORAGE,
                   help="SQLAlchemy URL of the study's database, e.g. postgresql+psycopg://user@host/db")
    p.add_argument("--study", default=None, help="study name (default: <algo>[-residual]_<scenario>)")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="training seed of every trial (evaluation: seed + 10_000)")
    p.add_argument("--sampler-seed", type=non_negative_int, default=None,
                   help="seed of the TPE sampler (default: --seed); give each worker of one study its own")
    p.add_argument("--startup-trials", type=non_negative_int, default=5,
                   help="trials sampled at random before TPE, and completed before the median pruner prunes")
    p.add_argument("--n-evals", type=positive_int, default=5, help="evaluations per trial reported to the pruner")
    p.add_argument("--n-eval-episodes", type=positive_int, default=5, help="episodes per evaluation")
    p.add_argument("--objective", choices=OBJECTIVES, default="return",
                   help="a trial's value: the final mean return (maximised) or the mean load-position RMSE of "
                        f"{RMSE_EPISODES} validation episodes (minimised; the pruner sees negated returns)")
    p.add_argument("--search-space", type=yml, default=None,
                   help="search-space yml (default: train/hyperparams/search_space.yml)")
    p.add_argument("--hyperparams", type=yml, default=None,
                   help="hyperparameter yml the trials start from (default: train/hyperparams/<algo>.yml)")
    p.add_argument("--heartbeat-interval", type=non_negative_int, default=30,
                   help="seconds between a running trial's heartbeats (0: off)")
    p.add_argument("--grace-period", type=positive_int, default=None,
                   help="seconds without a heartbeat after which a trial counts as dead (default: 2 x interval)")
    p.add_argument("--torch-threads", type=positive_int, default=1, help="torch.set_num_threads per worker")
    p.add_argument("--export-best", action="store_true",
                   help="write the study's best trial as a hyperparameter yml (--out) instead of running trials")
    p.add_argument("--out", type=output_file, default=None, help="the yml --export-best writes")
    return p


def main(argv: Sequence[str] | None = None, prog: str = "slungload sweep") -> int:
    from slungload_baselines.suite import SUITE
    from slungload_gym.cli import argument_error

    parser = build_parser(prog)
    args = parser.parse_args(argv)
    if args.export_best and not args.out:
        return argument_error(parser, "--export-best needs --out FILE.yml")
    if args.scenario not in SUITE:
        return argument_error(parser, f"argument --scenario: unknown scenario {args.scenario!r}; "
                                      f"choose from {', '.join(SUITE)}")
    try:
        import optuna
    except ModuleNotFoundError as error:
        if (error.name or "").split(".")[0] not in ("optuna", "sqlalchemy"):
            raise
        print(f"{prog}: needs optuna (optional). Install: pip install -c constraints.txt -e '.[rl,sweep]'",
              file=sys.stderr)
        return 2
    if not args.export_best:  # before any trial starts: a missing rl extra is one line, not a failed trial
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    problem = storage_url_problem(args.storage)
    if problem:
        return argument_error(parser, f"argument --storage: {problem}")
    name = args.study or study_name(args.algo, args.scenario, args.residual)
    try:
        if args.export_best:
            storage = open_storage(args.storage)
            study = open_study(storage, name, create=False)
            entry = export_best(study, args.out, args.hyperparams)
            print(f"best trial {study.best_trial.number} ({_objective_text(study, study.best_value)}) of {name!r} -> "
                  f"{args.out}: {entry}")
            return 0
        space = load_search_space(args.algo, args.search_space)
        storage = open_storage(args.storage, args.heartbeat_interval or None, args.grace_period)
        from slungload_train.train import load_hyperparams

        hp = load_hyperparams(args.algo, args.scenario, args.residual, args.hyperparams)
        n_envs = int(args.n_envs or hp.get("n_envs", 16 if args.algo == "ppo" else 1))
        from slungload_train.train import check_memory

        check_memory(args.algo, "native" if args.algo == "ppo" else "dummy", n_envs, hp)  # argument --n-envs: ...
        config = {"algo": args.algo, "scenario": args.scenario, "residual": bool(args.residual),
                  "timesteps": int(args.timesteps), "n_envs": n_envs, "seed": int(args.seed)}
        config["objective"] = args.objective
        study = open_study(storage, name, config,
                           sampler_seed=args.seed if args.sampler_seed is None else args.sampler_seed,
                           startup_trials=args.startup_trials,
                           direction="minimize" if args.objective == "rmse" else "maximize")
    except ImportError as error:  # the storage's database driver (RDBStorage re-raises it as ImportError)
        missing = error if isinstance(error, ModuleNotFoundError) else error.__cause__
        driver = (getattr(missing, "name", None) or "").split(".")[0]
        if driver not in ("psycopg", "psycopg2", "pymysql", "MySQLdb"):
            raise
        print(f"{prog}: the storage {_safe_url(args.storage)} needs {driver} (optional). "
              f"Install: pip install -c constraints.txt -e '.[sweep]'", file=sys.stderr)
        return 2
    except (ValueError, KeyError) as error:  # a bad yml, a clashing or missing study
        text = str(error)
        if args.search_space and text.startswith(f"{Path(args.search_space)}:"):
            text = f"argument --search-space: {text}"
        elif args.hyperparams and text.startswith(f"{Path(args.hyperparams)}:"):
            text = f"argument --hyperparams: {text}"
        print(f"{prog}: error: {text}", file=sys.stderr)
        return 2
    except OSError as error:  # --export-best's --out, unwritable after all
        print(f"{prog}: error: argument --out: cannot write {args.out!r}: {error.strerror or error}", file=sys.stderr)
        return 2
    except Exception as error:  # the database: unreachable, refused, ...
        import sqlalchemy

        if not isinstance(error, sqlalchemy.exc.OperationalError):
            raise
        reason = str(error.orig or error).strip().splitlines()[0]
        print(f"{prog}: error: cannot open the storage {_safe_url(args.storage)}: {reason}", file=sys.stderr)
        return 2
    stale = fail_stale_trials(study)
    if stale:
        print(f"marked {stale} trial(s) of dead workers FAIL", file=sys.stderr)
    objective = make_objective(args.algo, args.scenario, args.residual, args.timesteps, n_envs, args.seed,
                               space, args.hyperparams, args.n_evals, args.n_eval_episodes, args.torch_threads,
                               args.objective)
    print(f"worker {worker_id()}: {args.trials} trial(s) of study {name!r} in {_safe_url(args.storage)}",
          file=sys.stderr)
    # ValueError: hyperparameters that make SB3 refuse or diverge (NaN actions) fail that trial only
    study.optimize(objective, n_trials=args.trials, catch=(ValueError,), gc_after_trial=False)
    states: dict[str, int] = {}
    for trial in study.get_trials(deepcopy=False):
        states[trial.state.name] = states.get(trial.state.name, 0) + 1
    summary = ", ".join(f"{n} {s.lower()}" for s, n in sorted(states.items()))
    try:
        best = study.best_trial
        print(f"study {name!r}: {summary}; best trial {best.number}: {_objective_text(study, best.value)}, "
              f"{best.params}")
    except ValueError:
        print(f"study {name!r}: {summary}; no complete trial yet")
    return 0


def storage_url_problem(url: str) -> str | None:
    """What is wrong with an RDB storage URL before any connection: not a URL, or a dialect that
    SQLAlchemy does not know (``bogus://x``); None when SQLAlchemy can load its dialect. (A missing
    database driver, e.g. psycopg, is reported when the storage opens.)"""
    import sqlalchemy

    try:
        sqlalchemy.engine.make_url(url).get_dialect()
    except sqlalchemy.exc.NoSuchModuleError:
        scheme = url.split("://", 1)[0]
        return (f"unknown database {scheme!r} in {_safe_url(url)}; use sqlite:///PATH or "
                f"postgresql+psycopg://USER@HOST/DB")
    except sqlalchemy.exc.ArgumentError as error:
        return f"not a database URL: {url!r} ({error})"
    except ModuleNotFoundError:
        return None  # the dialect's driver: reported as a missing optional dependency when opened
    return None


def _safe_url(url: str) -> str:
    try:
        import sqlalchemy

        return sqlalchemy.engine.make_url(url).render_as_string(hide_password=True)
    except Exception:  # never let logging break a worker
        return "the storage"


if __name__ == "__main__":
    raise SystemExit(main())
