"""Residual PPO on the centralised team env (issue 22): SB3's PPO corrects the reference team law.

    python -m slungload_train.team_ppo --scenario team-hover --seeds 0,1,2   # train and ship
    python -m slungload_train.team_baselines --reevaluate                    # evaluate, rows, docs

The single env's residual pipeline (``slungload train --algo ppo --residual``,
:mod:`slungload_gym.wrappers`) for ``SlungLoadTeam-v0``: one agent acts for the whole team,

    u_i = u_ref,i(obs, ξ) + ``residual_bound``·a_i,   a = (a_1 … a_n) ∈ [−1, 1]^(3n)   [N]

with u_ref the reference team controller (:class:`slungload_gym.team.control.TeamController`,
nominal parameters from the env) and ξ the integral of (15), ξ̇ = −e_z (E6) by forward Euler at
the control period, 0 at every reset. With a = 0 the policy *is* the reference. The agent sees the
team observation (6 + 6n) followed by the features the single wrapper appends: the reference
forces as env actions (3n, clipped to [−1, 1]) and k_i,z ξ / σ_i,z clipped to ±``XI_FEATURE_CLIP``.

Training runs PPO (``HYPERPARAMS``, MLP policy, CPU, one torch thread) on the team numpy vector
env (SAME_STEP autoreset, one generator seeded ``seed``) through
:class:`baselines.sb3_vec_env.SB3VecEnvAdapter` and :class:`TeamResidualVectorWrapper`; the final
model is shipped (no validation-based selection: the budget has no room for it) as the SB3 zip
``baselines/checkpoints/team-ppo-residual_<scenario>_s<seed>.zip`` with a sidecar ``.json``
(``"algo": "team-ppo"``) from which :func:`load_team_ppo_policy` rebuilds the policy. Evaluated,
it is a :class:`TeamResidualPPOPolicy` (SB3's ``predict``, ξ carried in ``state``) and runs in
:mod:`baselines.team_suite` as any team policy does.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from slungload_baselines.suite import TEAM_SUITE, get_scenario
from slungload_gym.team.control import TeamController
from slungload_gym.wrappers import XI_FEATURE_CLIP

__all__ = ["TeamResidual", "TeamResidualVectorWrapper", "TeamResidualPPOPolicy", "train_team_ppo",
           "save_team_ppo_policy", "load_team_ppo_policy", "HYPERPARAMS", "TEAM_PPO_ALGO", "main"]

TEAM_PPO_ALGO = "team-ppo"
REPO = Path(__file__).resolve().parents[1]
CHECKPOINTS = REPO / "baselines" / "checkpoints"
#: PPO's constructor arguments (train/hyperparams/ppo.yml's defaults, shorter rollouts for the budget)
HYPERPARAMS: dict[str, Any] = {"n_steps": 128, "batch_size": 512, "n_epochs": 5, "learning_rate": 3e-4,
                               "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0,
                               "vf_coef": 0.5, "max_grad_norm": 0.5,
                               "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -2.3}}


class TeamResidual:
    """The residual math of the module docstring, batched over sub-envs (rows).

    Args:
        env: a team env (single or vector; its ``unwrapped`` gives the config and ``action_from_force``).
        residual_bound: the residual's bound per force component [N], finite and ≥ 0.
    """

    def __init__(self, env: Any, residual_bound: float = 2.0) -> None:
        base = getattr(env, "unwrapped", env)
        self.residual_bound = float(residual_bound)
        if not np.isfinite(self.residual_bound) or self.residual_bound < 0.0:
            raise ValueError(f"residual_bound must be finite and ≥ 0 newtons, got {residual_bound!r}")
        self.controller = TeamController.from_env(base)
        self.action_from_force = base.action_from_force
        self.dt, self.num_quads = float(base.config.dt), int(base.config.num_quads)
        space = getattr(base, "single_observation_space", None) or base.observation_space
        self.observation_space = space
        self.xi_scale = self.controller.gains.ki_z / self.controller.gains.sigma_i_z
        extra = 3 * self.num_quads
        low = np.concatenate([space.low, -np.ones(extra), [-XI_FEATURE_CLIP]]).astype(np.float32)
        high = np.concatenate([space.high, np.ones(extra), [XI_FEATURE_CLIP]]).astype(np.float32)
        self.agent_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.agent_action_space = gym.spaces.Box(-1.0, 1.0, shape=(extra,), dtype=np.float32)

    def observe(self, obs: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """The agent's observations (N, 6 + 6n + 3n + 1) float32 for team observations (N, 6 + 6n)."""
        obs = np.asarray(obs, dtype=np.float64)
        reference = np.clip(self.action_from_force(self.controller.force_from_observation(obs, xi)), -1.0, 1.0)
        xi_feature = np.clip(self.xi_scale * xi, -XI_FEATURE_CLIP, XI_FEATURE_CLIP)
        return np.concatenate([obs, reference.reshape(obs.shape[0], -1), xi_feature[:, None]], axis=1).astype(np.float32)

    def env_action(self, obs: np.ndarray, xi: np.ndarray, residual: Any) -> np.ndarray:
        """The env actions (N, n, 3) float32 of u_ref(obs, ξ) + bound·clip(residual, −1, 1)."""
        a = np.asarray(residual, dtype=np.float64)
        if a.shape != (np.shape(obs)[0], 3 * self.num_quads) or not np.all(np.isfinite(a)):
            raise ValueError(f"residual must be finite with shape ({np.shape(obs)[0]}, {3 * self.num_quads}), "
                             f"got {a.shape}")
        force = self.controller.force_from_observation(np.asarray(obs, dtype=np.float64), xi)
        force = force + self.residual_bound * np.clip(a, -1.0, 1.0).reshape(-1, self.num_quads, 3)
        return np.asarray(self.action_from_force(force), dtype=np.float32)

    def advance(self, obs: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """ξ after a step taken on ``obs``: ξ + dt·ξ̇, ξ̇ = −e_z (E6)."""
        return xi + self.dt * self.controller.integral_rate(np.asarray(obs, dtype=np.float64)[:, 0:3])


class TeamResidualVectorWrapper(gym.vector.VectorWrapper):
    """The team vector env (SAME_STEP autoreset) seen by the residual agent: actions (N, 3n),
    observations :meth:`TeamResidual.observe`; ξ of a sub-env that finished restarts at 0 (its
    returned observation is the next episode's first) and ``info["final_obs"]`` rows are augmented
    with the ξ the finished episode reached, for the bootstrap at truncation."""

    def __init__(self, env: gym.vector.VectorEnv, residual_bound: float = 2.0) -> None:
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode")
        if getattr(mode, "name", None) != "SAME_STEP":
            raise ValueError(f"TeamResidualVectorWrapper needs SAME_STEP autoreset, got {mode!r}")
        self.residual = TeamResidual(env, residual_bound)
        self.single_observation_space = self.residual.agent_observation_space
        self.single_action_space = self.residual.agent_action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, env.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, env.num_envs)
        self.xi, self.last_obs = np.zeros(env.num_envs), None

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.xi, self.last_obs = np.zeros(self.num_envs), np.asarray(obs, dtype=np.float64)
        return self.residual.observe(self.last_obs, self.xi), info

    def step(self, actions: Any):
        obs, rewards, terminated, truncated, info = self.env.step(
            self.residual.env_action(self.last_obs, self.xi, actions))
        xi = self.residual.advance(self.last_obs, self.xi)
        done = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        if np.any(done) and "final_obs" in info:
            final = np.full(self.num_envs, None, dtype=object)
            rows = np.flatnonzero(done)
            augmented = self.residual.observe(np.stack([np.asarray(info["final_obs"][i]) for i in rows]), xi[rows])
            final[rows] = list(augmented)
            info = {**info, "final_obs": final}
        self.xi, self.last_obs = np.where(done, 0.0, xi), np.asarray(obs, dtype=np.float64)
        return self.residual.observe(self.last_obs, self.xi), rewards, terminated, truncated, info


class TeamResidualPPOPolicy:
    """A trained residual PPO model over team observations, with SB3's ``predict``: returns the
    env actions (N, n, 3) and ξ after the step (N,) (0 where ``episode_start``).

    The deterministic residual is the Gaussian policy's mean, action_net(policy_net(obs)), run on a
    float64 copy of those two layers of the SB3 policy (what SB3's ``predict(deterministic=True)``
    computes in float32, up to rounding): float32 matrix products round differently with the batch
    size, so episodes would depend on how many run together; in float64 they agree to ~1e-15.
    ``deterministic=False`` samples with SB3's own ``predict``."""

    def __init__(self, model: Any, scenario: str, residual_bound: float) -> None:
        import copy

        import torch

        self.model, self.scenario = model, scenario
        env = get_scenario(scenario).make_env()
        self.residual = TeamResidual(env, residual_bound)
        env.close()
        if tuple(model.observation_space.shape) != self.residual.agent_observation_space.shape:
            raise ValueError(f"the model takes observations {model.observation_space.shape}, the residual agent of "
                             f"{scenario} sees {self.residual.agent_observation_space.shape}")
        policy = model.policy  # MlpPolicy: a Flatten feature extractor shared by actor and critic
        self.mean = torch.nn.Sequential(copy.deepcopy(policy.mlp_extractor.policy_net),
                                        copy.deepcopy(policy.action_net)).to(torch.float64).eval()

    def residual_action(self, agent_obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The agent's residual (N, 3n) in [−1, 1] for its observations (N, 6 + 6n + 3n + 1)."""
        if not deterministic:
            return self.model.predict(agent_obs, deterministic=False)[0]
        import torch

        with torch.no_grad():
            mean = self.mean(torch.as_tensor(np.asarray(agent_obs, dtype=np.float64))).numpy()
        return np.clip(mean, -1.0, 1.0)

    @property
    def observation_space(self) -> gym.spaces.Box:
        """The team env's observation space (what :mod:`baselines.team_suite` checks)."""
        return self.residual.observation_space

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        obs = np.asarray(observation, dtype=np.float64)
        batch = obs.reshape(-1, self.residual.observation_space.shape[0])
        xi = np.zeros(batch.shape[0]) if state is None else np.array(state, dtype=np.float64).reshape(-1)
        if episode_start is not None:
            xi = np.where(np.asarray(episode_start, dtype=bool).reshape(-1), 0.0, xi)
        action = self.residual.env_action(batch, xi, self.residual_action(self.residual.observe(batch, xi), deterministic))
        return (action[0] if obs.ndim == 1 else action), self.residual.advance(batch, xi)


def _make_model(scenario: str, seed: int, n_envs: int, residual_bound: float, hyperparams: dict):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from slungload_baselines.sb3_vec_env import SB3VecEnvAdapter

    vector_env = get_scenario(scenario).make_vec_env(n_envs, autoreset_mode="same_step")
    env = VecMonitor(SB3VecEnvAdapter(TeamResidualVectorWrapper(vector_env, residual_bound)))
    kwargs = {k: v for k, v in hyperparams.items() if k != "policy_kwargs"}
    policy_kwargs = {**hyperparams.get("policy_kwargs", {}), "activation_fn": torch.nn.Tanh}
    return PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, policy_kwargs=policy_kwargs, **kwargs)


def train_team_ppo(scenario: str, seed: int, timesteps: int = 409_600, n_envs: int = 32,
                   residual_bound: float = 2.0, hyperparams: dict | None = None, log=print) -> tuple[Any, dict]:
    """Train one residual PPO model; returns it and the run's record (wall time, steps, the mean
    training-episode return after each rollout)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.utils import set_random_seed

    hyperparams = dict(HYPERPARAMS if hyperparams is None else hyperparams)
    set_random_seed(seed)
    model = _make_model(scenario, seed, n_envs, residual_bound, hyperparams)
    curve: list[list[float]] = []

    class RolloutLog(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            returns = [e["r"] for e in self.model.ep_info_buffer]
            if returns:
                curve.append([int(self.num_timesteps), float(np.mean(returns))])
                if len(curve) % 5 == 1:
                    log(f"  seed {seed} step {self.num_timesteps}: mean training return {curve[-1][1]:.2f} "
                        f"({time.perf_counter() - t0:.0f} s)")

    t0 = time.perf_counter()
    model.learn(total_timesteps=int(timesteps), callback=RolloutLog())
    wall = time.perf_counter() - t0
    model.get_env().close()
    record = {"seed": int(seed), "scenario": scenario, "n_envs": int(n_envs), "residual_bound": float(residual_bound),
              "timesteps": int(model.num_timesteps), "wall_time_s": wall,
              "steps_per_s": model.num_timesteps / max(wall, 1e-9), "hyperparams": hyperparams,
              "training_returns": curve}
    return model, record


def save_team_ppo_policy(model: Any, record: dict, dest: Path = CHECKPOINTS) -> Path:
    """``<dest>/team-ppo-residual_<scenario>_s<seed>.zip`` and its sidecar ``.json``; returns the zip."""
    import stable_baselines3
    import torch

    from slungload_baselines.machine import cpu_model

    label = f"team-ppo-residual_{record['scenario']}_s{record['seed']}"
    path = Path(dest) / f"{label}.zip"
    model.save(str(path))
    meta = {"algo": TEAM_PPO_ALGO, "label": label, "group": f"team-ppo-residual_{record['scenario']}",
            "env_id": get_scenario(record["scenario"]).env_id, "residual": True, "shipped_model": "final",
            "vec_env": "native",  # one generator seeded `seed` (slungload_train.ship.seed_ranges)
            "hardware": {"cpu": cpu_model(), "cores": os.cpu_count(), "torch_threads": torch.get_num_threads()},
            "versions": {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
                         "stable_baselines3": stable_baselines3.__version__},
            "command": f"python -m slungload_train.team_ppo --scenario {record['scenario']} --seeds {record['seed']} "
                       f"--timesteps {record['timesteps']} --n-envs {record['n_envs']} "
                       f"--residual-bound {record['residual_bound']}", **record}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    return path


def load_team_ppo_policy(path: str | Path) -> TeamResidualPPOPolicy:
    """The :class:`TeamResidualPPOPolicy` of a shipped zip and its sidecar (CPU)."""
    from stable_baselines3 import PPO

    path = Path(path)
    meta = json.loads(path.with_suffix(".json").read_text())
    if meta.get("algo") != TEAM_PPO_ALGO:
        raise ValueError(f"{path} is not a team residual PPO policy (sidecar algo {meta.get('algo')!r})")
    return TeamResidualPPOPolicy(PPO.load(str(path), device="cpu"), meta["scenario"], meta["residual_bound"])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slungload_train.team_ppo", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="team-hover", choices=list(TEAM_SUITE))
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds (each in [0, 10 000))")
    parser.add_argument("--timesteps", type=int, default=409_600)
    parser.add_argument("--n-envs", type=int, default=32)
    parser.add_argument("--residual-bound", type=float, default=2.0, help="the residual's bound per component [N]")
    parser.add_argument("--dest", default=str(CHECKPOINTS))
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    for seed in (int(s) for s in args.seeds.split(",")):
        model, record = train_team_ppo(args.scenario, seed, args.timesteps, args.n_envs, args.residual_bound)
        path = save_team_ppo_policy(model, record, Path(args.dest))
        print(f"wrote {path} ({record['wall_time_s']:.0f} s, {record['timesteps']} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
