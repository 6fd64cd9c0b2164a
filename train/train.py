"""Train an SB3 agent on a benchmark-suite scenario: ``slungload train``.

    slungload train --algo ppo --residual --scenario hover-lag --seed 0 --timesteps 150000 --out runs

PPO runs on the native vector env through :class:`baselines.sb3_vec_env.SB3VecEnvAdapter`
(``n_envs`` from the yml), SAC/TD3 on a ``DummyVecEnv`` of ``--n-envs`` single envs (default 1;
``--vec-env`` picks either VecEnv for any algorithm). ``--residual`` wraps
the env(s) in the residual wrapper of :mod:`slungload_gym.wrappers` (the agent corrects the
paper's controller). Hyperparameters come from ``train/hyperparams/{algo}.yml``: the merge of
``default``, ``default-residual`` (residual runs), ``<scenario>`` and ``<scenario>-residual``.

The run directory ``<out>/<algo>[-residual]_<scenario>_s<seed>/`` (created by this run alone: one
that exists is refused, :func:`create_run_dir`) receives ``model.zip`` and its
sidecar ``model.json`` (everything ``slungload evaluate`` needs), ``monitor.csv`` (training
episodes), ``evaluations.npz`` + ``best/best_model.zip`` (EvalCallback), ``checkpoints/``,
``tb/`` (tensorboard) and ``learning_curve.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("ppo", "sac", "td3", "apg")  # apg: analytic policy gradients on the torch engine (train/apg.py)
# yml keys that configure the run, not the SB3 constructor
RUN_KEYS = ("n_envs", "n_timesteps", "residual_bound", "augment_observation", "eval_freq",
            "n_eval_episodes", "checkpoint_freq", "action_noise_std")
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


@dataclass
class Args:
    algo: str = "ppo"
    """the SB3 algorithm: ppo, sac or td3; or apg (analytic policy gradients through the differentiable torch engine, train/apg.py)"""
    scenario: str = "hover-lag"
    """the benchmark-suite scenario to train on (baselines.suite.SUITE key)"""
    seed: int = 0
    """seed of torch/numpy/python, the training env and the eval env (seed + 10_000)"""
    residual: bool = False
    """train a residual correction on top of the paper's controller instead of the force directly"""
    timesteps: int | None = None
    """total environment steps (default: n_timesteps from the yml)"""
    out: str = "runs"
    """parent directory of the run directory"""
    n_envs: int | None = None
    """number of parallel sub-envs (default: the yml's n_envs, else 16 for PPO and 1 for SAC/TD3)"""
    vec_env: str | None = None
    """the VecEnv: native (the batched SlungLoadVectorEnv via SB3VecEnvAdapter) or dummy (DummyVecEnv of single envs; same physics) (default: native for PPO, dummy for SAC/TD3)"""
    eval_freq: int | None = None
    """environment steps between EvalCallback evaluations (default: yml or 10_000)"""
    n_eval_episodes: int | None = None
    """episodes per EvalCallback evaluation (default: yml or 5)"""
    checkpoint_freq: int | None = None
    """environment steps between checkpoints (default: yml or 50_000)"""
    torch_threads: int = 1
    """torch.set_num_threads (CPU training of small MLPs is fastest single-threaded)"""
    progress_bar: bool = True
    """show a tqdm/rich progress bar (its total: the steps really trained, whole rollouts)"""
    tensorboard: bool = True
    """write tensorboard logs under <run>/tb"""
    hyperparams: str | None = None
    """path of an alternative hyperparameter yml (default: train/hyperparams/<algo>.yml)"""
    label: str | None = None
    """name stored in the sidecar (default: <algo>[-residual]_<scenario>_s<seed>)"""
    group: str | None = None
    """the results tables' group of seeds (default: <algo>[-residual]_<scenario>; give another for a
    differently configured run, e.g. tuned hyperparameters)"""
    verbose: int = 0
    """SB3 verbosity"""


VEC_ENVS = ("native", "dummy")


def _argument_types() -> dict[str, Any]:
    """``type=`` per :class:`Args` field: bad values end in argparse's error (exit code 2)."""
    from slungload_gym.cli import non_negative_int, output_dir, positive_int, yaml_file

    return {"seed": non_negative_int, "timesteps": positive_int, "n_envs": positive_int, "eval_freq": positive_int,
            "n_eval_episodes": positive_int, "checkpoint_freq": positive_int, "torch_threads": positive_int,
            "verbose": non_negative_int, "hyperparams": yaml_file(".yml", ".yaml", what="hyperparameter file"),
            "out": output_dir}


def build_parser(prog: str = "slungload train") -> argparse.ArgumentParser:
    """An argparse parser generated from :class:`Args` (help = the field docstrings)."""
    import ast
    import inspect

    from slungload_gym.cli import HelpFormatter

    source = inspect.getsource(Args)
    docs: dict[str, str] = {}
    body = ast.parse(source).body[0].body
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = str(nxt.value.value)
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    types = _argument_types()
    choices = {"algo": ALGOS, "vec_env": VEC_ENVS}
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        help_text = docs.get(f.name, "")
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=help_text)
        else:
            kind = types.get(f.name, int if "int" in str(f.type) else str)
            parser.add_argument(flag, type=kind, default=f.default, help=help_text, choices=choices.get(f.name))
    return parser


def resolve_vec_env(args: Args) -> str:
    """``args.vec_env``, or its default: native for PPO, dummy for SAC/TD3."""
    vec_env = args.vec_env or ("native" if args.algo == "ppo" else "dummy")
    if vec_env not in VEC_ENVS:
        raise ValueError(f"--vec-env must be native or dummy, got {vec_env!r}")
    return vec_env


def planned_timesteps(model, total_timesteps: int) -> int:
    """The environment steps ``model.learn(total_timesteps)`` really takes from 0: SB3 only stops
    between whole rollouts, so PPO rounds up to a multiple of n_steps·n_envs and SAC/TD3 (train_freq
    in steps) to a multiple of train_freq·n_envs. (train_freq in episodes: n_envs, a lower bound.)"""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    chunk = int(model.n_envs)
    if isinstance(model, OnPolicyAlgorithm):
        chunk *= int(model.n_steps)
    else:
        train_freq = getattr(model, "train_freq", None)
        if train_freq is not None and getattr(train_freq, "unit", None) == TrainFrequencyUnit.STEP:
            chunk *= int(train_freq.frequency)
    return -(-int(total_timesteps) // chunk) * chunk


def _progress_bar(total: int):
    """SB3's tqdm/rich progress bar, with the total the run really trains and updates clamped to it."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingProgressBar(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.total, self.pbar = int(total), None

        def _on_training_start(self) -> None:
            import tqdm.rich  # what SB3's progress_bar=True uses (needs tqdm and rich)

            self.pbar = tqdm.rich.tqdm(total=self.total)

        def _on_step(self) -> bool:
            step = min(self.training_env.num_envs, self.total - self.pbar.n)
            if step > 0:
                self.pbar.update(step)
            return True

        def _on_training_end(self) -> None:
            self.pbar.refresh()
            self.pbar.close()

    return TrainingProgressBar()


def load_hyperparams(algo: str, scenario: str, residual: bool, path: str | os.PathLike | None = None) -> dict:
    """Merge default ← default-residual ← <scenario> ← <scenario>-residual from the algo's yml."""
    import yaml

    path = Path(path) if path else HYPERPARAMS_DIR / f"{algo}.yml"
    table = yaml.safe_load(path.read_text()) or {}
    keys = ["default"] + (["default-residual"] if residual else []) + [scenario] + \
        ([f"{scenario}-residual"] if residual else [])
    merged: dict = {}
    for key in keys:
        entry = table.get(key) or {}
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: entry {key!r} must be a mapping")
        merged.update(entry)
    return merged


def policy_kwargs_from_config(raw: dict | None) -> dict:
    """SB3 ``policy_kwargs`` from a yml entry (``activation_fn`` given by name)."""
    import torch

    kwargs = dict(raw or {})
    if "activation_fn" in kwargs:
        name = str(kwargs["activation_fn"]).lower()
        if name not in ACTIVATIONS:
            raise ValueError(f"activation_fn {name!r} unknown; use one of {sorted(ACTIVATIONS)}")
        kwargs["activation_fn"] = getattr(torch.nn, ACTIVATIONS[name])
    return kwargs


def run_name(args: Args) -> str:
    return f"{args.algo}{'-residual' if args.residual else ''}_{args.scenario}_s{args.seed}"


class RunFolderExists(ValueError):
    """``create_run_dir``: the run folder is there already (another run into it, running or done)."""


def create_run_dir(out: str | os.PathLike, name: str) -> Path:
    """Create the run folder ``<out>/<name>`` for one run alone: ``os.mkdir`` without ``exist_ok`` is
    the lock, so of two runs of one configuration into one ``--out`` exactly one gets the folder and
    the other a :class:`RunFolderExists` (``argument --out: ...``) before it writes anything."""
    from slungload_gym.cli import make_output_dir

    run_dir = make_output_dir(out) / name
    try:
        os.mkdir(run_dir)
    except FileExistsError:
        raise RunFolderExists(f"argument --out: the run folder {str(run_dir)!r} exists already (another run of "
                              f"{name}, running or finished); remove it, or give another --out or --seed") from None
    except OSError as error:
        raise ValueError(f"argument --out: cannot create {str(run_dir)!r}: {error.strerror or error}") from None
    return run_dir


#: bytes per sub-env of the training process beyond its fixed cost, by vector env: tracemalloc's peak
#: over building, resetting and stepping VecMonitor(SB3VecEnvAdapter(native)) measured 1.8 kB per
#: sub-env (N = 1024 … 8192) and VecMonitor(DummyVecEnv(single envs)) 13 kB (N = 16 … 256); about 4–5×
#: that here, for what tracemalloc does not see (object headers of the interpreter, allocator slack).
BYTES_PER_SUB_ENV = {"native": 8_000, "dummy": 64_000}


def available_memory_bytes() -> int | None:
    """MemAvailable of /proc/meminfo (else the physical memory), or None where neither is known."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def training_memory_bytes(algo: str, vec_env: str, n_envs: int, hp: dict, obs_dim: int = 20) -> int:
    """A rough upper estimate of what ``n_envs`` sub-envs cost a run: the envs themselves
    (:data:`BYTES_PER_SUB_ENV`) and, for PPO, its rollout buffer (n_steps rows of float32
    observation, action and six scalars per sub-env, plus the float64 copy SB3 makes of a rollout)."""
    per_env = BYTES_PER_SUB_ENV["native" if vec_env == "native" else "dummy"]
    if algo == "ppo":
        per_env += int(hp.get("n_steps", 2048)) * (obs_dim + 3 + 6) * (4 + 8)
    return int(n_envs) * per_env


def check_memory(algo: str, vec_env: str, n_envs: int, hp: dict, available: int | None = None) -> None:
    """A ``ValueError`` naming ``--n-envs`` when the estimate of :func:`training_memory_bytes`
    exceeds the memory available, instead of a run that the kernel kills without a word."""
    available = available_memory_bytes() if available is None else available
    need = training_memory_bytes(algo, vec_env, n_envs, hp)
    if available is not None and need > available:
        raise ValueError(f"argument --n-envs: {n_envs:,} sub-envs need about {_gib(need)} for the envs"
                         + (" and PPO's rollout buffer" if algo == "ppo" else "")
                         + f", more than the {_gib(available)} of memory available here; use fewer")


def _gib(n: int) -> str:
    return f"{n / 2**30:,.1f} GiB"


def quiet_logger(verbose: int):
    """An SB3 logger with no output folder: SB3's own default (``configure_logger`` without a
    tensorboard folder) creates an empty ``/tmp/SB3-<timestamp>`` folder per run. Prints SB3's
    table to stdout when ``verbose`` ≥ 1, as SB3 does."""
    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose >= 1 else [])


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "quad_mass"):  # SlungLoadParams
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    return value


def make_train_env(args: Args, hp: dict, monitor_path: Path):
    """The SB3 VecEnv the agent trains on."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from slungload_baselines.suite import get_scenario
    from slungload_gym.wrappers import ResidualPaperControlVectorWrapper, ResidualPaperControlWrapper

    scenario = get_scenario(args.scenario)
    wrapper_kwargs = residual_wrapper_kwargs(hp)
    # SAC/TD3 take any number of sub-envs too (one replay buffer, train_freq counted per VecEnv step)
    n_envs = int(args.n_envs or hp.get("n_envs", 16 if args.algo == "ppo" else 1))
    if n_envs < 1:
        raise ValueError(f"--n-envs must be ≥ 1, got {n_envs}")
    if resolve_vec_env(args) == "native":
        from slungload_baselines.sb3_vec_env import SB3VecEnvAdapter

        vector_env = scenario.make_vec_env(n_envs, autoreset_mode="same_step")  # SB3's VecEnv semantics
        if args.residual:
            vector_env = ResidualPaperControlVectorWrapper(vector_env, **wrapper_kwargs)
        return VecMonitor(SB3VecEnvAdapter(vector_env), filename=str(monitor_path))

    def make():
        env = scenario.make_env()
        if args.residual:
            env = ResidualPaperControlWrapper(env, **wrapper_kwargs)
        return env

    return VecMonitor(DummyVecEnv([make] * n_envs), filename=str(monitor_path))


def make_eval_env(args: Args, hp: dict):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from slungload_baselines.suite import get_scenario
    from slungload_gym.wrappers import ResidualPaperControlWrapper

    scenario = get_scenario(args.scenario)

    def make():
        env = scenario.make_env()
        if args.residual:
            env = ResidualPaperControlWrapper(env, **residual_wrapper_kwargs(hp))
        return env

    return VecMonitor(DummyVecEnv([make]))


def residual_wrapper_kwargs(hp: dict) -> dict:
    """The residual wrapper's keyword arguments from a run's resolved hyperparameters."""
    return {"residual_bound": float(hp.get("residual_bound", 3.0)),
            "augment_observation": bool(hp.get("augment_observation", True))}


def train(args: Args) -> Path:
    """Run one training; returns the run directory."""
    if args.algo == "apg":  # not SB3: short-horizon analytic policy gradients (train/apg.py)
        from slungload_train.apg import train_from_args

        return train_from_args(args)
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.utils import set_random_seed

    from slungload_baselines.machine import cpu_model
    from slungload_baselines.evaluate import algo_class
    from slungload_baselines.suite import get_scenario

    if args.algo not in ALGOS:
        raise ValueError(f"--algo must be one of {ALGOS}, got {args.algo!r}")
    scenario = get_scenario(args.scenario)
    torch.set_num_threads(max(1, int(args.torch_threads)))
    hp = load_hyperparams(args.algo, args.scenario, args.residual, args.hyperparams)
    run_cfg = {k: hp.pop(k) for k in RUN_KEYS if k in hp}
    timesteps = int(run_cfg.get("n_timesteps", 100_000) if args.timesteps is None else args.timesteps)
    if timesteps < 1:
        raise ValueError(f"--timesteps must be ≥ 1, got {timesteps}")
    check_memory(args.algo, resolve_vec_env(args), int(args.n_envs or run_cfg.get("n_envs", 16 if args.algo == "ppo" else 1)),
                 hp)
    run_dir = create_run_dir(args.out, run_name(args))

    set_random_seed(args.seed)
    env = make_train_env(args, run_cfg, run_dir / "monitor.csv")
    eval_env = make_eval_env(args, run_cfg)
    eval_env.seed(args.seed + 10_000)
    n_envs = env.num_envs
    eval_freq = int(args.eval_freq or run_cfg.get("eval_freq", 10_000))
    checkpoint_freq = int(args.checkpoint_freq or run_cfg.get("checkpoint_freq", 50_000))
    callbacks = CallbackList([
        CheckpointCallback(save_freq=max(checkpoint_freq // n_envs, 1), save_path=str(run_dir / "checkpoints"),
                           name_prefix="model"),
        EvalCallback(eval_env, n_eval_episodes=int(args.n_eval_episodes or run_cfg.get("n_eval_episodes", 5)),
                     eval_freq=max(eval_freq // n_envs, 1), log_path=str(run_dir),
                     best_model_save_path=str(run_dir / "best"), deterministic=True, verbose=0),
    ])
    algo_kwargs = dict(hp)
    algo_kwargs["policy_kwargs"] = policy_kwargs_from_config(algo_kwargs.get("policy_kwargs"))
    policy = algo_kwargs.pop("policy", "MlpPolicy")
    if run_cfg.get("action_noise_std") and args.algo in ("td3", "sac"):
        from stable_baselines3.common.noise import NormalActionNoise

        std = float(run_cfg["action_noise_std"])
        algo_kwargs["action_noise"] = NormalActionNoise(np.zeros(3), std * np.ones(3))
    model = algo_class(args.algo)(policy, env, seed=args.seed, device="cpu", verbose=args.verbose,
                                   tensorboard_log=str(run_dir / "tb") if args.tensorboard else None,
                                   **algo_kwargs)
    if not args.tensorboard:
        model.set_logger(quiet_logger(args.verbose))
    planned = planned_timesteps(model, timesteps)
    if planned != timesteps:
        print(f"note: {args.algo} stops only between whole rollouts of {planned_timesteps(model, 1)} steps: "
              f"training {planned:,} steps for --timesteps {timesteps:,}")
    if args.progress_bar:
        callbacks.callbacks.append(_progress_bar(planned))
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=callbacks, progress_bar=False, tb_log_name=run_name(args))
    wall = time.perf_counter() - t0
    model.save(str(run_dir / "model.zip"))
    try:
        episode_steps = eval_env.get_attr("spec")[0].max_episode_steps
    except (AttributeError, IndexError):
        episode_steps = None
    env.close()
    eval_env.close()

    import stable_baselines3

    label = args.label or run_name(args)
    sidecar = {
        "label": label, "group": args.group or f"{args.algo}{'-residual' if args.residual else ''}_{args.scenario}",
        "algo": args.algo, "scenario": args.scenario, "env_id": scenario.env_id,
        "env_kwargs": _json_ready(scenario.make_kwargs()), "residual": bool(args.residual),
        "wrapper_kwargs": residual_wrapper_kwargs(run_cfg) if args.residual else {},
        "seed": args.seed, "timesteps": int(model.num_timesteps), "n_envs": n_envs,
        "vec_env": resolve_vec_env(args),
        "hyperparams": _json_ready({**hp, **run_cfg}), "wall_time_s": wall,
        "steps_per_s": model.num_timesteps / max(wall, 1e-9),
        "hardware": {"cpu": cpu_model(), "cores": os.cpu_count(), "torch_threads": torch.get_num_threads()},
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
                     "stable_baselines3": stable_baselines3.__version__},
    }
    (run_dir / "model.json").write_text(json.dumps(sidecar, indent=1))
    title = label
    if not read_monitor(run_dir / "monitor.csv")[1].size:  # the budget ended every episode early
        has_evals = (run_dir / "evaluations.npz").exists()
        length = f" (an episode lasts up to {episode_steps} steps)" if episode_steps else ""
        print(f"warning: no training episode finished in {model.num_timesteps:,} steps, "
              f"{model.num_timesteps // n_envs:,} per sub-env{length}: {run_dir / 'learning_curve.png'} "
              + ("shows the evaluations only" if has_evals else "is empty"), file=sys.stderr)
        title = f"{label}: no training episode finished"
    try:
        plot_learning_curves([run_dir], run_dir / "learning_curve.png", title=title)
    except Exception as error:  # plotting must never lose a trained model
        print(f"warning: learning-curve plot failed: {error}", file=sys.stderr)
    print(f"saved {run_dir / 'model.zip'} ({model.num_timesteps} steps, {wall:.0f} s)")
    return run_dir


def read_monitor(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative timesteps, episode returns) from an SB3 monitor CSV (sorted by wall time)."""
    import csv

    rows = []
    with open(path) as fh:
        lines = [line for line in fh if not line.startswith("#")]
    for row in csv.DictReader(lines):
        rows.append((float(row["t"]), float(row["r"]), float(row["l"])))
    rows.sort()
    if not rows:
        return np.zeros(0), np.zeros(0)
    t, r, length = map(np.asarray, zip(*rows))
    return np.cumsum(length), r


def plot_learning_curves(run_dirs: Sequence[Path], png: Path, title: str = "", labels: Sequence[str] | None = None,
                         reference_return: float | None = None) -> Path:
    """Training-episode return (smoothed) and EvalCallback mean return vs timesteps, one colour per run.

    Thick lines with dots: the EvalCallback's mean return; faint lines of the same colour: the
    return of the training episodes (monitor.csv), a moving mean over 1/50 of them. The legend
    says so in one grey entry for the faint lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    faint_drawn = False
    for k, run_dir in enumerate(run_dirs):
        run_dir = Path(run_dir)
        colour = f"C{k % 10}"
        name = labels[k] if labels else run_dir.name
        monitor = run_dir / "monitor.csv"
        if monitor.exists():
            steps, returns = read_monitor(monitor)
            if returns.size:
                window = max(1, returns.size // 50)
                smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
                ax.plot(steps[window - 1:], smooth, color=colour, alpha=0.35, lw=1)
                faint_drawn = True
        evals = run_dir / "evaluations.npz"
        if evals.exists():
            data = np.load(evals)
            ax.plot(data["timesteps"], data["results"].mean(axis=1), color=colour, lw=2, marker="o", ms=3,
                    label=f"{name} (eval)")
    if faint_drawn:  # one legend entry for every run's faint line (its colour is the run's)
        ax.plot([], [], color="0.45", alpha=0.6, lw=1,
                label="faint: training-episode return (moving mean over 1/50 of the episodes)")
    if reference_return is not None:
        ax.axhline(reference_return, color="k", ls="--", lw=1, label="reference controller (suite test seeds)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.set_title(title or "learning curve")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # a short run may have no evaluation yet
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return png


def main(argv: Sequence[str] | None = None, prog: str = "slungload train") -> int:
    from slungload_baselines.suite import SUITE
    from slungload_gym.cli import argument_error

    parser = build_parser(prog)
    namespace = parser.parse_args(argv)
    args = Args(**{f.name: getattr(namespace, f.name) for f in dataclasses.fields(Args)})
    if args.scenario not in SUITE:  # checked here, before torch is imported
        return argument_error(parser, f"argument --scenario: unknown scenario {args.scenario!r}; "
                                      f"choose from {', '.join(SUITE)}")
    try:
        train(args)
    except ValueError as error:
        return argument_error(parser, str(error))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
