"""Short-horizon analytic policy gradients (APG) through the torch engine: ``slungload train --algo apg``.

    slungload train --algo apg --scenario hover --seed 0            # a hover policy in seconds
    slungload train --algo apg --residual --scenario unknown-mass --seed 0

The policy is trained by backpropagating the return through the simulator itself: the torch
engine (:class:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv` built with
``differentiable=True``) runs N sub-envs, and the loss is minus the mean reward over a window of
H steps (truncated BPTT). Nothing here re-implements the dynamics: every step is the engine's
``step``, i.e. the package's one pure step (RK4 of (5)/(21), the projection onto Ω_x, the reward).

The method, in the order of one iteration:

* **Windows.** H steps of the current policy on all N sub-envs; loss = −mean(rewards) (+ the
  barrier below); one Adam step on its gradient, clipped to ``max_grad_norm`` (global norm).
  Then the state is detached (:func:`detach_env`): the next window starts from where this one
  ended, but no gradient crosses windows.
* **Terminations (masking).** The engine runs in SAME_STEP autoreset: a sub-env that leaves the
  valid region (position error > 3 m, cable angle > 60°, slack cable, out of chart, non-finite)
  terminates, its terminal step's reward counts, and it restarts at once from a fresh random
  state in the same window. The fresh state is a constant, so the gradient path of the ended
  episode stops there (episodes are masked from one another); truncation at the time limit is
  handled the same way. Because a hard termination is invisible to the gradient, an optional
  smooth barrier (``barrier_weight``) penalises approaching the cable-angle limit:
  ``w·relu(cos θ_b − n_z)²/(cos θ_b − cos θ_max)²`` with θ_b = ``barrier_fraction``·θ_max.
* **What the policy observes.** Scratch: the env's observation (e_p, e_v, n, w[, r]), nothing
  else; the load mass is never observed. Residual: the residual wrapper's augmented observation
  (:mod:`slungload_gym.wrappers`): the observation plus the reference force (14)–(15) as a base
  action and the scaled integral k_i,z ξ/σ_i,z, the only trace of a mass error.
* **Residual variant.** u = u_ref(obs, ξ) + residual_bound·a with a = tanh(MLP) ∈ [−1, 1]³,
  the last layer zero-initialised (the untrained policy *is* the reference). u_ref is
  :meth:`slungload_gym.control.PaperController.force`, the same function that serves the numpy
  reference policy and wrapper, run here on torch tensors (one law, not a copy); ξ follows the
  wrapper exactly (ξ ← ξ − dt·e_z after each step, 0 at every new episode).

A trained policy is an :class:`APGPolicy` (an ``nn.Module`` with SB3's ``predict``), saved with
``torch.save`` as ``model.zip`` (a zip archive of tensors and its architecture) beside the
sidecar ``model.json`` that ``slungload evaluate`` reads; residual policies are evaluated inside
the same :class:`~slungload_gym.wrappers.ResidualPaperControlWrapper` as the PPO residuals.

Speed (1 torch thread, measured on a shared 2-core machine): see the docs page
``docs/rl-baselines.md``, "Differentiable training (APG): results", and ``benchmarks/learning_speed.py``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch

from slungload_baselines.suite import SUITE, Scenario, get_scenario
from slungload_gym.control import PaperController, PaperGains
from slungload_gym.observation import OBSERVATION_SLICES
from slungload_gym.wrappers import AUGMENTED_FEATURES, XI_FEATURE_CLIP

__all__ = ["APGPolicy", "APGConfig", "TorchReference", "APGTrainer", "detach_env", "load_apg_policy",
           "save_apg_policy", "train", "APG_FORMAT"]

APG_FORMAT = "slungload-apg-1"
ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}


# ------------------------------------------------------------------------------------------------
# The policy
# ------------------------------------------------------------------------------------------------


class APGPolicy(torch.nn.Module):
    """a = tanh(MLP(obs)) ∈ [−1, 1]³, with Stable-Baselines3's ``predict`` signature.

    Scratch policies output the env's action; residual policies the residual action of the
    residual wrapper (their observation is the wrapper's augmented one). The weights are float32;
    ``predict`` runs on CPU under ``torch.no_grad()`` and is deterministic.

    Args:
        obs_dim: observation size (12, 15, or either + 4 for residual policies).
        hidden: hidden layer widths.
        activation: tanh, relu or elu.
        zero_last: zero-initialise the output layer (a ≡ 0: residual policies start at the reference).
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64), activation: str = "tanh",
                 zero_last: bool = False, residual: bool = False) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation {activation!r} unknown; use one of {sorted(ACTIVATIONS)}")
        self.obs_dim, self.hidden, self.activation = int(obs_dim), tuple(int(h) for h in hidden), activation
        self.residual = bool(residual)
        layers: list[torch.nn.Module] = []
        width = self.obs_dim
        for h in self.hidden:
            layers += [torch.nn.Linear(width, h), ACTIVATIONS[activation]()]
            width = h
        last = torch.nn.Linear(width, 3)
        if zero_last:
            torch.nn.init.zeros_(last.weight)
            torch.nn.init.zeros_(last.bias)
        else:  # small initial actions (SB3 uses gain 0.01 for its action head)
            torch.nn.init.orthogonal_(last.weight, gain=0.01)
            torch.nn.init.zeros_(last.bias)
        self.net = torch.nn.Sequential(*layers, last)

    @property
    def dtype(self) -> torch.dtype:
        return self.net[0].weight.dtype

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs.to(self.dtype)))

    @property
    def observation_space(self):
        """A Box of the policy's observation size (what ``slungload evaluate`` checks)."""
        import gymnasium as gym

        return gym.spaces.Box(-np.inf, np.inf, shape=(self.obs_dim,), dtype=np.float32)

    @property
    def action_space(self):
        import gymnasium as gym

        return gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's signature: (action (…, 3) float32, state unchanged). The policy is memoryless
        (a residual policy's ξ lives in its wrapper)."""
        obs = np.asarray(observation, dtype=np.float32)
        if obs.shape[-1] != self.obs_dim or obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape ({self.obs_dim},) or (n_envs, {self.obs_dim}), "
                             f"got {obs.shape}")
        with torch.no_grad():
            action = self(torch.from_numpy(np.ascontiguousarray(obs))).numpy()
        return action.astype(np.float32, copy=False), state

    def architecture(self) -> dict:
        return {"obs_dim": self.obs_dim, "hidden": list(self.hidden), "activation": self.activation,
                "residual": self.residual}


def save_apg_policy(policy: APGPolicy, path: str | os.PathLike) -> Path:
    """``torch.save`` of the float32 weights and the architecture: a zip archive, loadable with
    ``weights_only=True`` (no pickled code)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu", torch.float32).clone() for k, v in policy.state_dict().items()}
    torch.save({"format": APG_FORMAT, "architecture": policy.architecture(), "state_dict": state}, path)
    return path


def load_apg_policy(path: str | os.PathLike) -> APGPolicy:
    """The :class:`APGPolicy` saved at ``path``, on CPU (no CUDA needed)."""
    blob = torch.load(str(path), map_location="cpu", weights_only=True)
    if not isinstance(blob, dict) or blob.get("format") != APG_FORMAT:
        raise ValueError(f"{path} is not an APG policy (format {APG_FORMAT})")
    arch = blob["architecture"]
    policy = APGPolicy(arch["obs_dim"], arch["hidden"], arch["activation"], residual=arch.get("residual", False))
    policy.load_state_dict(blob["state_dict"])
    policy.eval()
    return policy


# ------------------------------------------------------------------------------------------------
# The reference law on torch (the residual variant)
# ------------------------------------------------------------------------------------------------


class TorchReference:
    """The residual wrapper's math on (N, …) torch tensors, with the one control law.

    ``force`` is :meth:`PaperController.force` itself (array-namespace code) on observation
    slices; :meth:`features`, :meth:`base_action` and :meth:`advance` mirror
    :class:`slungload_gym.wrappers._ResidualCore` (reference action clipped to [−1, 1], ξ feature
    clipped to ±XI_FEATURE_CLIP, ξ ← ξ − dt·e_z).
    """

    def __init__(self, env: Any, residual_bound: Any = 3.0, gains: PaperGains = PaperGains()) -> None:
        self.controller = PaperController(gains, env.nominal_params)
        self.dt = float(env.dt)
        dtype, device = env.dtype, env.device
        offset = np.asarray(env.force_from_action(np.zeros(3)), dtype=np.float64)
        scale = np.asarray(env.force_from_action(np.ones(3)), dtype=np.float64) - offset
        self.offset = torch.as_tensor(offset, dtype=dtype, device=device)
        self.scale = torch.as_tensor(scale, dtype=dtype, device=device)
        bound = np.broadcast_to(np.asarray(residual_bound, dtype=np.float64), (3,))
        self.bound = torch.as_tensor(bound.copy(), dtype=dtype, device=device)
        self.xi_scale = gains.ki_z / gains.sigma_i_z

    def force(self, obs: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
        s = OBSERVATION_SLICES
        obs = obs.to(self.offset.dtype)
        return self.controller.force(obs[..., s["position_error"]], obs[..., s["velocity_error"]],
                                     obs[..., s["cable_direction"]], obs[..., s["relative_velocity"]], xi)

    def features(self, obs: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
        """The augmented observation (…, D + 4) in the engine's dtype."""
        ref = torch.clamp((self.force(obs, xi) - self.offset) / self.scale, -1.0, 1.0)
        xi_feature = torch.clamp(self.xi_scale * xi, -XI_FEATURE_CLIP, XI_FEATURE_CLIP)
        return torch.cat([obs.to(ref.dtype), ref, xi_feature[..., None].to(ref.dtype)], dim=-1)

    def base_action(self, obs: torch.Tensor, xi: torch.Tensor, residual_action: torch.Tensor) -> torch.Tensor:
        u = self.force(obs, xi) + self.bound * residual_action.to(self.bound.dtype)
        return (u - self.offset) / self.scale

    def advance(self, obs: torch.Tensor, xi: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        xi = xi + self.dt * self.controller.integral_rate(obs[..., OBSERVATION_SLICES["position_error"]].to(xi.dtype),
                                                          xi)
        return torch.where(done, torch.zeros_like(xi), xi)


# ------------------------------------------------------------------------------------------------
# The engine
# ------------------------------------------------------------------------------------------------


def detach_env(env: Any, leaves: bool = False) -> torch.Tensor:
    """Truncated BPTT between windows: the torch engine's public ``detach`` (see
    :meth:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv.detach`); returns the observation.
    ``set_state(state.detach())`` would not do: it re-validates |P − p| = L to 1e-9 m, which
    float32 states miss by ~1e-7, and recomputes the observation with the reset convention."""
    return env.unwrapped.detach(leaves=leaves) if hasattr(env, "unwrapped") else env.detach(leaves=leaves)


def make_train_env(scenario: Scenario, num_envs: int, dtype: Any = torch.float32, compile: bool = False,
                   differentiable: bool = True, **overrides: Any):
    """The torch engine on the scenario's kwargs, SAME_STEP autoreset (terminated rows restart
    inside the window, with the graph cut at the boundary)."""
    return scenario.make_vec_env(num_envs, backend="torch", device="cpu", dtype=dtype, compile=compile,
                                 differentiable=differentiable, autoreset_mode="same_step", **overrides)


# ------------------------------------------------------------------------------------------------
# Hyperparameters
# ------------------------------------------------------------------------------------------------


#: a rough upper estimate of the autograd graph's bytes per sub-env and window step (the BPTT window
#: keeps every step's state, action and intermediate tensors alive until the backward pass)
APG_BYTES_PER_ENV_STEP = 16_000


@dataclass
class APGConfig:
    """One run's hyperparameters (``train/hyperparams/apg.yml``, keyed by scenario)."""

    n_envs: int = 256
    horizon: int = 32
    long_horizon: int = 0  # after long_horizon_after env steps the windows grow to this (0: never)
    long_horizon_after: int = 0
    n_timesteps: int = 3_000_000
    learning_rate: float = 3e-3
    lr_final_fraction: float = 1.0  # linear decay of the learning rate to this fraction ...
    lr_decay_steps: int = 0  # ... over this many env steps (0: n_timesteps); independent of --timesteps
    max_grad_norm: float = 1.0
    adam_betas: tuple = (0.9, 0.999)
    hidden: tuple = (64, 64)
    activation: str = "tanh"
    dtype: str = "float32"
    compile_env: bool = True
    compile_policy: bool = False
    warmup_steps: int = 3  # untimed steps that compile every graph before the clock starts
    barrier_weight: float = 0.0
    barrier_fraction: float = 0.75
    residual_bound: float = 3.0
    eval_freq: int = 500_000  # env steps between evaluations on the eval seeds (0: none)
    n_eval_episodes: int = 20

    @classmethod
    def from_dict(cls, table: dict) -> "APGConfig":
        names = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(table) - names)
        if unknown:
            raise ValueError(f"unknown APG hyperparameter(s) {unknown}; known: {sorted(names)}")
        values = dict(table)
        for key in ("hidden", "adam_betas"):
            if key in values:
                values[key] = tuple(values[key])
        config = cls(**values)
        config.validate()
        return config

    def validate(self) -> None:
        for name in ("n_envs", "horizon", "n_timesteps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be ≥ 1, got {getattr(self, name)!r}")
        if not self.learning_rate > 0 or not self.max_grad_norm > 0:
            raise ValueError("learning_rate and max_grad_norm must be > 0")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype!r}")
        if not 0.0 < self.barrier_fraction < 1.0:
            raise ValueError(f"barrier_fraction must lie in (0, 1), got {self.barrier_fraction!r}")

    @property
    def torch_dtype(self) -> torch.dtype:
        return torch.float64 if self.dtype == "float64" else torch.float32

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams" / "apg.yml"


def load_config(scenario: str, residual: bool, path: str | os.PathLike | None = None, **overrides: Any) -> APGConfig:
    """default ← default-residual ← <scenario> ← <scenario>-residual of apg.yml, then overrides."""
    from slungload_train.train import load_hyperparams

    table = load_hyperparams("apg", scenario, residual, path or HYPERPARAMS)
    table.update({k: v for k, v in overrides.items() if v is not None})
    return APGConfig.from_dict(table)


# ------------------------------------------------------------------------------------------------
# Training
# ------------------------------------------------------------------------------------------------


class APGTrainer:
    """The training loop, one window per :meth:`iteration` (usable as a library: the benchmark
    drives it with its own clock and evaluations).

    Args:
        scenario: the suite scenario (its env kwargs build the torch engine).
        residual: train the bounded residual on top of the reference law.
        seed: seeds torch (policy init) and the engine's episode draws.
        config: hyperparameters.
        env_kwargs: extra engine options (e.g. ``observation_dtype=np.float64`` for gradient checks).
    """

    def __init__(self, scenario: Scenario | str, residual: bool, seed: int, config: APGConfig,
                 env_kwargs: dict | None = None) -> None:
        self.scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
        self.residual, self.seed, self.config = bool(residual), int(seed), config
        torch.manual_seed(self.seed)
        cfg = config
        self.env = make_train_env(self.scenario, cfg.n_envs, dtype=cfg.torch_dtype, compile=cfg.compile_env,
                                  **(env_kwargs or {}))
        env = self.env
        base_dim = int(env.single_observation_space.shape[0])
        self.reference = TorchReference(env, cfg.residual_bound) if residual else None
        self.policy = APGPolicy(base_dim + (AUGMENTED_FEATURES if residual else 0), cfg.hidden, cfg.activation,
                                zero_last=residual, residual=residual)
        # compile_policy: the policy with the reference law and its features (one graph per step)
        self._act = torch.compile(self._act_eager, dynamic=False) if cfg.compile_policy else self._act_eager
        self._parameters = list(self.policy.parameters())
        self.optimizer = torch.optim.Adam(self._parameters, lr=cfg.learning_rate, betas=cfg.adam_betas)
        self.iteration_count = 0
        self.num_timesteps = 0
        self._last_horizon = int(cfg.horizon)
        cos_max = env.config.termination.min_cable_cos
        angle_max = math.acos(cos_max)
        self._barrier_cos = math.cos(cfg.barrier_fraction * angle_max)
        self._barrier_scale = 1.0 / (self._barrier_cos - cos_max) ** 2
        self.obs, _ = env.reset(seed=self.seed)
        dtype = cfg.torch_dtype
        self.xi = torch.zeros(cfg.n_envs, dtype=dtype)
        self.detach()
        self._episode_return = torch.zeros(cfg.n_envs, dtype=torch.float64)
        self._episode_length = torch.zeros(cfg.n_envs, dtype=torch.int64)
        self.finished: list[tuple[float, int]] = []  # (return, length) of finished training episodes

    # -- one window -------------------------------------------------------------------------------
    def _act_eager(self, obs: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
        """The env action for observations (and ξ): the policy's, or reference + bounded residual."""
        if self.reference is None:
            return self.policy(obs)
        a = self.policy(self.reference.features(obs, xi))
        return self.reference.base_action(obs, xi, a)

    def _barrier(self, obs: torch.Tensor) -> torch.Tensor:
        nz = obs[:, OBSERVATION_SLICES["cable_direction"]][:, 2]
        return self._barrier_scale * torch.relu(self._barrier_cos - nz) ** 2

    def rollout_loss(self, horizon: int | None = None) -> tuple[torch.Tensor, dict]:
        """H differentiable steps from the current (detached) state; returns (loss, stats). The
        loss is −(mean reward − barrier) over the N·H steps."""
        cfg, env = self.config, self.env
        H = int(horizon or self.current_horizon)
        obs, xi = self.obs, self.xi
        total = 0.0
        reward_sum = 0.0
        for _ in range(H):
            action = self._act(obs, xi)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            done = terminated | truncated
            step_objective = reward
            if cfg.barrier_weight > 0.0:
                step_objective = step_objective - cfg.barrier_weight * self._barrier(next_obs)
            total = total + step_objective.mean()
            reward_sum = reward_sum + reward.detach().mean()
            if self.reference is not None:
                xi = self.reference.advance(obs, xi, done)
            self._track_episodes(reward.detach(), done)
            obs = next_obs
        self.obs, self.xi = obs, xi
        return -total / H, {"reward": float(reward_sum) / H}

    def _track_episodes(self, reward: torch.Tensor, done: torch.Tensor) -> None:
        self._episode_return += reward.to(torch.float64)
        self._episode_length += 1
        if bool(done.any()):
            rows = torch.nonzero(done).flatten()
            for i in rows.tolist():
                self.finished.append((float(self._episode_return[i]), int(self._episode_length[i])))
            self._episode_return[rows] = 0.0
            self._episode_length[rows] = 0

    def iteration(self) -> dict:
        """One window: rollout, backward, clip, Adam step, detach. Returns its statistics."""
        cfg = self.config
        if cfg.lr_final_fraction != 1.0:
            progress = min(1.0, self.num_timesteps / (cfg.lr_decay_steps or cfg.n_timesteps))
            for group in self.optimizer.param_groups:
                group["lr"] = cfg.learning_rate * (1.0 - (1.0 - cfg.lr_final_fraction) * progress)
        self._last_horizon = self.current_horizon
        loss, stats = self.rollout_loss(self._last_horizon)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward(inputs=self._parameters)
        grad_norm = torch.nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        self.detach()
        self.iteration_count += 1
        self.num_timesteps += cfg.n_envs * self._last_horizon
        stats.update(loss=float(loss.detach()), grad_norm=float(grad_norm),
                     lr=self.optimizer.param_groups[0]["lr"])
        return stats

    @property
    def current_horizon(self) -> int:
        cfg = self.config
        if cfg.long_horizon > 0 and self.num_timesteps >= cfg.long_horizon_after:
            return int(cfg.long_horizon)
        return int(cfg.horizon)

    @property
    def done(self) -> bool:
        return self.num_timesteps >= self.config.n_timesteps

    def detach(self) -> None:
        """Cut the graph between windows: the engine's state and observation (and ξ) become
        fresh leaves (see :func:`detach_env`); only the policy's parameters receive gradients."""
        self.obs = detach_env(self.env, leaves=True)
        self.xi = self.xi.detach().requires_grad_()

    def warmup(self) -> float:
        """Untimed steps that compile (or load from the on-disk cache) every graph a window
        uses: the first step of a window (state without grad) and later ones (with grad), a step
        after an autoreset inside a window, and their backward. The state they leave is
        discarded by a fresh reset. Returns seconds."""
        t0 = time.perf_counter()
        steps = int(self.config.warmup_steps)
        with warnings.catch_warnings():
            # dynamo notes that it traces through array_api_compat's lru_cache (harmless here)
            warnings.filterwarnings("ignore", message=".*functools.lru_cache.*", category=UserWarning)
            if steps > 0:
                self._compile_everything(steps)
        return time.perf_counter() - t0

    def _compile_everything(self, steps: int) -> None:
        """Warm-up body: a short window with its backward, then one autoreset and a step after it
        with their backward; afterwards a fresh reset (same seed) and empty episode statistics."""
        loss, _ = self.rollout_loss(horizon=steps)
        loss.backward(inputs=self._parameters)
        self.detach()
        # The autoreset path (the fresh-episode refresh kernel) compiles on the first
        # termination: provoke one now, with a full sideways thrust that carries the load
        # out of the valid region (≈ 1.5 s), the actions still in the graph like in training.
        push = torch.tensor([1.0, 0.0, 0.0], dtype=self.config.torch_dtype)
        for _ in range(self.env.max_episode_steps):
            self.detach()  # no graph is kept across these steps
            action = self._act(self.obs, self.xi) * 0.0 + push
            obs, reward, terminated, truncated, _ = self.env.step(action)
            if bool((terminated | truncated).any()):
                # One more step in the same graph: after an autoreset inside a window the engine
                # hands its compiled step the episode parameters as one (P, N) table (after a
                # detach, as separate rows), a second graph that training would otherwise compile
                # at its first early termination (5 s from the warm cache on a loaded machine).
                obs, reward, _, _, _ = self.env.step(self._act(obs, self.xi) * 0.0 + push)
                (reward.sum() + obs.sum()).backward(inputs=self._parameters)  # AOT autograd compiles backwards lazily
                break
        self.policy.zero_grad(set_to_none=True)
        self.obs, _ = self.env.reset(seed=self.seed)
        self.xi = torch.zeros_like(self.xi).detach()
        self._episode_return.zero_()
        self._episode_length.zero_()
        self.finished.clear()
        self.detach()

    def close(self) -> None:
        self.env.close()


def evaluate_policy_vector(policy: APGPolicy, scenario: Scenario, residual: bool, residual_bound: float,
                           n_episodes: int, seed: int) -> dict:
    """Mean return and load RMSE of one episode per sub-env of the numpy vector env (SAME_STEP,
    the residual wrapper when residual): the trainer's model selection on seeds disjoint from the
    suite's. The suite's own evaluation is :func:`slungload_baselines.evaluate.evaluate_scenario`."""
    from slungload_gym.wrappers import ResidualPaperControlVectorWrapper

    env = scenario.make_vec_env(n_episodes, autoreset_mode="same_step")
    if residual:
        env = ResidualPaperControlVectorWrapper(env, residual_bound=residual_bound)
    obs, _ = env.reset(seed=seed)
    returns = np.zeros(n_episodes)
    sq_err = np.zeros(n_episodes)
    steps = np.zeros(n_episodes)
    alive = np.ones(n_episodes, dtype=bool)
    while alive.any():
        action, _ = policy.predict(obs)
        e_p = np.asarray(obs, dtype=np.float64)[:, 0:3]
        sq_err += alive * np.sum(e_p * e_p, axis=1)
        steps += alive
        obs, reward, terminated, truncated, _ = env.step(action)
        returns += alive * np.asarray(reward, dtype=np.float64)
        alive &= ~(np.asarray(terminated) | np.asarray(truncated))
    env.close()
    return {"mean_return": float(returns.mean()), "returns": returns, "rmse": float(np.mean(np.sqrt(sq_err / steps)))}


def run_name(scenario: str, residual: bool, seed: int) -> str:
    return f"apg{'-residual' if residual else ''}_{scenario}_s{seed}"


def train(scenario: str, residual: bool = False, seed: int = 0, out: str | os.PathLike = "runs",
          timesteps: int | None = None, hyperparams: str | None = None, progress_bar: bool = True,
          tensorboard: bool = True, torch_threads: int = 1, label: str | None = None,
          n_envs: int | None = None, eval_freq: int | None = None, n_eval_episodes: int | None = None,
          callback: Callable[[APGTrainer, dict], bool] | None = None) -> Path:
    """One APG training run (the ``slungload train --algo apg`` entry); returns the run directory.

    The run directory ``<out>/apg[-residual]_<scenario>_s<seed>/`` receives ``model.zip`` (final
    policy) + ``model.json`` (the sidecar), ``best/best_model.zip`` (best mean return on the eval
    seeds seed + 10_000, disjoint from the suite's), ``monitor.csv`` (training episodes, SB3's
    format), ``evaluations.npz``, ``tb/`` (tensorboard: rollout/ep_rew_mean, train/loss,
    train/grad_norm, time/fps, eval/mean_reward, ...) and ``learning_curve.png``.
    """
    from slungload_baselines.machine import cpu_model

    torch.set_num_threads(max(1, int(torch_threads)))
    sc = get_scenario(scenario)
    config = load_config(scenario, residual, hyperparams, n_timesteps=timesteps, n_envs=n_envs,
                         eval_freq=eval_freq, n_eval_episodes=n_eval_episodes)
    name = run_name(scenario, residual, seed)
    from slungload_train.train import available_memory_bytes, create_run_dir

    available = available_memory_bytes()
    need = int(config.n_envs) * max(int(config.horizon), int(config.long_horizon)) * APG_BYTES_PER_ENV_STEP
    if available is not None and need > available:
        raise ValueError(f"argument --n-envs: {config.n_envs:,} sub-envs need about {need / 2**30:,.1f} GiB for "
                         f"the backpropagated windows, more than the {available / 2**30:,.1f} GiB of memory "
                         f"available here; use fewer")
    run_dir = create_run_dir(out, name)  # refuses a run folder that exists (another run into it)
    (run_dir / "best").mkdir()
    t_start = time.perf_counter()
    trainer = APGTrainer(sc, residual, seed, config)
    warmup = trainer.warmup()
    writer = None
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb" / f"{name}_1"))
    total = int(config.n_timesteps)  # whole windows: the run stops at the first window end ≥ total
    bar = None
    if progress_bar:
        import tqdm.rich  # the bar SB3's progress_bar=True (and slungload train) shows

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # tqdm's "rich is experimental"
            bar = tqdm.rich.tqdm(total=total)
    monitor = open(run_dir / "monitor.csv", "w")
    monitor.write("#" + json.dumps({"t_start": time.time(), "env_id": sc.env_id}) + "\n" + "r,l,t\n")
    eval_steps, eval_results, eval_rmse = [], [], []
    best = -math.inf
    train_wall = 0.0
    next_eval = config.eval_freq if config.eval_freq > 0 else None
    reported = 0
    try:
        while not trainer.done:
            t0 = time.perf_counter()
            stats = trainer.iteration()
            train_wall += time.perf_counter() - t0
            steps = trainer.num_timesteps
            for ret, length in trainer.finished[reported:]:
                monitor.write(f"{ret:.6f},{length},{train_wall:.6f}\n")
            new = trainer.finished[reported:]
            reported = len(trainer.finished)
            if writer is not None:
                writer.add_scalar("train/loss", stats["loss"], steps)
                writer.add_scalar("train/grad_norm", stats["grad_norm"], steps)
                writer.add_scalar("train/learning_rate", stats["lr"], steps)
                writer.add_scalar("train/step_reward", stats["reward"], steps)
                writer.add_scalar("time/fps", steps / max(train_wall, 1e-9), steps)
                writer.add_scalar("time/train_wall_s", train_wall, steps)
                if new:
                    window = trainer.finished[-100:]
                    writer.add_scalar("rollout/ep_rew_mean", float(np.mean([r for r, _ in window])), steps)
                    writer.add_scalar("rollout/ep_len_mean", float(np.mean([n for _, n in window])), steps)
            if bar is not None:
                bar.update(max(0, min(steps, total) - bar.n))
            last = trainer.done
            if next_eval is not None and (steps >= next_eval or last):
                result = evaluate_policy_vector(trainer.policy, sc, residual, config.residual_bound,
                                                config.n_eval_episodes, seed + 10_000)
                eval_steps.append(steps)
                eval_results.append(result["returns"])
                eval_rmse.append(result["rmse"])
                if writer is not None:
                    writer.add_scalar("eval/mean_reward", result["mean_return"], steps)
                    writer.add_scalar("eval/rmse", result["rmse"], steps)
                if result["mean_return"] > best:
                    best = result["mean_return"]
                    save_apg_policy(trainer.policy, run_dir / "best" / "best_model.zip")
                while next_eval <= steps:
                    next_eval += config.eval_freq
            if callback is not None and callback(trainer, stats) is False:
                break
    finally:
        monitor.close()
        if bar is not None:
            bar.refresh()
            bar.close()
        if writer is not None:
            writer.close()
        trainer.close()
    save_apg_policy(trainer.policy, run_dir / "model.zip")
    if eval_steps:
        np.savez(run_dir / "evaluations.npz", timesteps=np.asarray(eval_steps), results=np.asarray(eval_results),
                 rmse=np.asarray(eval_rmse))
    from slungload_train.train import _json_ready, plot_learning_curves

    group = f"apg{'-residual' if residual else ''}_{scenario}"
    sidecar = {
        "label": label or name, "group": group, "algo": "apg", "scenario": scenario, "env_id": sc.env_id,
        "env_kwargs": _json_ready(sc.make_kwargs()), "residual": bool(residual),
        "wrapper_kwargs": {"residual_bound": float(config.residual_bound), "augment_observation": True}
        if residual else {},
        "observes": ("the env observation + the residual wrapper's features (reference action, k_i,z ξ/σ_i,z)"
                     if residual else "the env observation (e_p, e_v, n, w[, r]); the load mass is hidden"),
        "seed": int(seed), "timesteps": int(trainer.num_timesteps), "n_envs": config.n_envs,
        "iterations": trainer.iteration_count, "hyperparams": config.as_dict(),
        "wall_time_s": train_wall, "warmup_s": warmup, "end_to_end_s": time.perf_counter() - t_start,
        "steps_per_s": trainer.num_timesteps / max(train_wall, 1e-9),
        "best_eval_return": None if best == -math.inf else best,
        "hardware": {"cpu": cpu_model(), "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                     "env_compiled": bool(trainer.env.compiled)},
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__},
    }
    (run_dir / "model.json").write_text(json.dumps(sidecar, indent=1))
    if (run_dir / "best" / "best_model.zip").exists():
        (run_dir / "best" / "best_model.json").write_text(
            json.dumps(dict(sidecar, label=f"{sidecar['label']}-best", shipped_model="best"), indent=1))
    try:
        plot_learning_curves([run_dir], run_dir / "learning_curve.png", title=label or name)
    except Exception as error:  # plotting must never lose a trained model
        print(f"warning: learning-curve plot failed: {error}", file=sys.stderr)
    print(f"saved {run_dir / 'model.zip'} ({trainer.num_timesteps:,} steps, {train_wall:.1f} s training, "
          f"{warmup:.1f} s warm-up/compile, {sidecar['end_to_end_s']:.1f} s in all)")
    return run_dir


def train_from_args(args: Any) -> Path:
    """``slungload train --algo apg``: :func:`train` from train.py's parsed :class:`Args`
    (``--vec-env``, ``--checkpoint-freq`` and ``--verbose`` do not apply to APG)."""
    return train(args.scenario, residual=args.residual, seed=args.seed, out=args.out, timesteps=args.timesteps,
                 hyperparams=args.hyperparams, progress_bar=args.progress_bar, tensorboard=args.tensorboard,
                 torch_threads=args.torch_threads, label=args.label, n_envs=args.n_envs, eval_freq=args.eval_freq,
                 n_eval_episodes=args.n_eval_episodes)


# ------------------------------------------------------------------------------------------------
# Shipping
# ------------------------------------------------------------------------------------------------

SHIPPED_METRICS = ("rmse", "final_error", "max_swing_deg", "settling_time", "effort", "success", "episode_return")


def ship(run_dirs: Sequence[str | os.PathLike], dest: str | os.PathLike, which: str = "best",
         readme: str | os.PathLike | None = None) -> dict:
    """Copy APG runs to ``dest/<label>.zip/.json``, evaluate each on its scenario's 100 held-out
    episodes (batched, as ``slungload evaluate``) and write ``dest/apg_results.json`` (the layout
    of ``results.json``: per-checkpoint means and per-episode values), one learning-curve PNG
    (return against training wall time) per group and, with ``readme``, its generated table."""
    import shutil
    from collections import defaultdict

    from slungload_baselines.evaluate import evaluate_scenario_batched, load_policy

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    results_path = dest / "apg_results.json"
    previous = json.loads(results_path.read_text())["checkpoints"] if results_path.exists() else []
    entries = {e["file"]: e for e in previous}
    groups: dict[str, list[Path]] = defaultdict(list)
    for run in map(Path, run_dirs):
        meta = json.loads((run / "model.json").read_text())
        source = run / "best" / "best_model.zip" if which == "best" and (run / "best" / "best_model.zip").exists() \
            else run / "model.zip"
        meta["shipped_model"] = "best" if source.parent.name == "best" else "final"
        label = meta["label"]
        shutil.copyfile(source, dest / f"{label}.zip")
        (dest / f"{label}.json").write_text(json.dumps(meta, indent=1))
        policy = load_policy(str(dest / f"{label}.zip"))
        results = evaluate_scenario_batched(policy, get_scenario(meta["scenario"]))
        metrics = {k: float(np.mean([getattr(m, k) for _, m in results])) for k in SHIPPED_METRICS}
        entries[f"{label}.zip"] = {
            "file": f"{label}.zip", "label": label, "group": meta["group"], "scenario": meta["scenario"],
            "seeds": [s for s, _ in results], "metrics": metrics,
            "episodes": {k: [float(getattr(m, k)) for _, m in results] for k in SHIPPED_METRICS},
            "timesteps": meta["timesteps"], "wall_time_s": meta["wall_time_s"], "shipped_model": meta["shipped_model"]}
        groups[meta["group"]].append(run)
        print(f"{label}: " + ", ".join(f"{k} {v:.3f}" for k, v in metrics.items()))
    results_path.write_text(json.dumps({"checkpoints": sorted(entries.values(), key=lambda e: e["file"])}, indent=1))
    for group, runs in groups.items():
        _plot_wall_time(sorted(runs), dest / f"{group}_learning_curve.png", group)
    if readme is not None:
        write_readme_table(Path(readme), results_path)
    return {"checkpoints": sorted(entries.values(), key=lambda e: e["file"])}


APG_BEGIN = "<!-- BEGIN GENERATED by `python -m slungload_train.apg ship` ({name}); do not edit by hand -->"
TABLE_METRICS = ("success", "rmse", "final_error", "settling_time", "effort", "episode_return")


def readme_table(entries: Sequence[Mapping[str, Any]], reference: Mapping[str, Mapping[str, Sequence[float]]]) -> str:
    """The README's table of shipped APG checkpoints (one row each, the means over their held-out
    episodes), closed by the reference's row on the same scenarios (``reference``: scenario ->
    metric -> per-episode values, as ``suite_results.json`` stores them). Titles and digits are
    those of the SB3 tables (:data:`slungload_train.ship.TITLES`, ``DIGITS``)."""
    from slungload_train.ship import DIGITS, TITLES

    columns = [(key, TITLES[key], f".{DIGITS[key]}f") for key in TABLE_METRICS]
    lines = ["| checkpoint (`baselines/checkpoints/`) | scenario | "
             + " | ".join(title for _, title, _ in columns) + " | trained |",
             "|---|---|" + "---|" * len(columns) + "---|"]
    order = {name: k for k, name in enumerate(SUITE)}
    rows = sorted(entries, key=lambda e: (order[e["scenario"]], "residual" in e["group"], e["file"]))
    for e in rows:
        cells = " | ".join(format(e["metrics"][key], fmt) for key, _, fmt in columns)
        lines.append(f"| `{e['file']}` | {e['scenario']} | {cells} | "
                     f"{e['wall_time_s']:.0f} s, {e['timesteps'] / 1e6:.1f} M steps |")
    scenarios = sorted({e["scenario"] for e in entries}, key=order.__getitem__)
    means = {key: " / ".join(format(float(np.mean(reference[s][key])), fmt) for s in scenarios)
             for key, _, fmt in columns}
    lines.append(f"| reference (for comparison) | {' / '.join(scenarios)} | "
                 + " | ".join(means[key] for key in TABLE_METRICS) + " | |")
    return "\n".join(lines) + "\n"


def write_readme_table(readme: Path, results: Path) -> None:
    """Rewrite the README's generated ``apg`` block from ``apg_results.json`` (and the reference's
    episodes in ``suite_results.json`` beside it)."""
    from slungload_train.ship import END, rewrite_block

    entries = json.loads(results.read_text())["checkpoints"]
    reference = json.loads((results.parent / "suite_results.json").read_text())["episode_metrics"]["reference"]
    rewrite_block(readme, "apg", readme_table(entries, reference), APG_BEGIN, END)


def _plot_wall_time(runs: Sequence[Path], png: Path, title: str) -> None:
    """Training-episode return (moving mean) and validation mean return against training wall time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    for k, run in enumerate(runs):
        colour = f"C{k % 10}"
        rows = [line.split(",") for line in (run / "monitor.csv").read_text().splitlines()[2:] if line]
        if rows:
            r = np.array([float(x[0]) for x in rows])
            t = np.array([float(x[2]) for x in rows])
            window = max(1, r.size // 50)
            ax.plot(t[window - 1:], np.convolve(r, np.ones(window) / window, mode="valid"), color=colour, alpha=0.5,
                    lw=1, label=f"{run.name} (training episodes)")
        meta = json.loads((run / "model.json").read_text())
        evals = run / "evaluations.npz"
        if evals.exists():
            data = np.load(evals)
            seconds = data["timesteps"] / meta["steps_per_s"]  # the run's mean rate: steps → training seconds
            ax.plot(seconds, data["results"].mean(axis=1), color=colour, lw=2, marker="o", ms=3,
                    label=f"{run.name} (validation)")
    ax.set_xlabel("training wall time [s] (1 torch thread)")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m slungload_train.apg ship RUN_DIR... [--dest baselines/checkpoints] [--which best|final]``;
    training itself is ``slungload train --algo apg``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m slungload_train.apg", description=main.__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("ship", help="copy, evaluate and document APG runs")
    p.add_argument("runs", nargs="+")
    p.add_argument("--dest", default=str(Path(__file__).resolve().parents[1] / "baselines" / "checkpoints"))
    p.add_argument("--which", choices=("best", "final"), default="best")
    p.add_argument("--readme", default=str(Path(__file__).resolve().parents[1] / "docs" / "rl-baselines.md"),
                   help="the page whose generated 'apg' table is rewritten (docs/rl-baselines.md; '' for none)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    ship(args.runs, args.dest, args.which, args.readme or None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
