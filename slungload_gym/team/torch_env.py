"""The torch team engine :class:`TorchTeamVectorEnv`: N team sub-environments as (N,) torch
tensors, stepped by the same pure step (:mod:`slungload_gym.team.step`) as the numpy engine,
eager or under ``torch.compile``, and optionally differentiable (imports torch)."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv

from .. import _validate
from .._ops import torch_ops
from ..bodies import Physics
from .._batched import SubEnvAttributes, parse_autoreset_mode, pop_reset_mask
from .._shell import ConfigAccessors
from ..torch_program import announce_first_call, own_code
from ..functional import EpisodeState, manifold_tolerance
from . import kicks, model, step as team_step
from .config import TeamConfig, configure_vector_env

__all__ = ["TorchTeamVectorEnv"]

# Inductor fuses at most 64 nodes into one kernel by default: the team step (3 substeps x 4
# stages of the n-cable field, the projection, observation and reward) then ran as 12 loops
# over the rows with ~240 intermediate (N,) buffers written and read back and ~200 allocated per
# call; with the limit raised it is one loop (intermediates stay in registers, 47 buffers), and
# the C++ wrapper calls it without the Python wrapper's per-buffer cost (benchmarks/team.md).
# Applied on the CPU (where it was measured); other devices keep inductor's defaults.
COMPILE_OPTIONS = {"max_fusion_size": 4096, "cpp_wrapper": True}


class TorchTeamVectorEnv(SubEnvAttributes, ConfigAccessors, VectorEnv):
    """N team sub-environments on torch; the numpy :class:`~slungload_gym.team.vector_env.TeamVectorEnv`'s
    API (NEXT_STEP, SAME_STEP or DISABLED autoreset), with every value a tensor on ``device``.
    SAME_STEP's ``info["final_obs"]`` is dense (N, D), its rows valid where ``_final_obs``, as
    the single torch engine's; ``final_info`` holds the ended step's info with ``_key`` masks.

    Args: ``num_envs``, ``max_episode_steps``, ``autoreset_mode`` and the team env's keywords,
    plus ``device``, ``dtype`` (torch.float64 default, or float32), ``compile`` (the step under
    ``torch.compile``, fixed shapes: ended rows are reset on the host, outside the graph) and
    ``differentiable`` (keep the autograd graph: gradients flow to the actions and to a state
    given with :meth:`set_state`, through RK4, the tensions' solve and the projection; they
    stop at autoresets). Episodes and random kicks are drawn on the host by the numpy engine's
    code and generator, so from the same seed and actions both engines give the same rollouts.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, device: Any = "cpu",
                 dtype: Any = torch.float64, compile: bool = False, differentiable: bool = False,
                 **env_kwargs: Any) -> None:
        self.num_envs = _validate.integer(num_envs, "num_envs", minimum=1, maximum=_validate.MAX_NUM_ENVS)
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        try:
            self.device = torch.device(device)
        except (RuntimeError, TypeError):
            raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda', got {device!r}") from None
        if dtype not in (torch.float64, torch.float32):
            raise ValueError(f"dtype must be torch.float64 or torch.float32, got {dtype!r}")
        self.dtype = dtype
        for name, flag in (("compile", compile), ("differentiable", differentiable)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"{name} must be a bool, got {flag!r}")
        self.differentiable = bool(differentiable)
        cfg, low, high = configure_vector_env(self, env_kwargs, max_episode_steps)
        self.render_mode = None
        self.ops = torch_ops(self.device, self.dtype)
        self._obs_low = torch.as_tensor(low.astype(np.float64), dtype=self.dtype, device=self.device)
        self._obs_high = torch.as_tensor(high.astype(np.float64), dtype=self.dtype, device=self.device)
        self._obs_dtype = torch.float32 if cfg.observation_dtype == np.float32 else torch.float64
        self._x: tuple | None = None
        self._rows_owned = False  # whether self._x and the step count are this env's own tensors (writable in place)
        self._needs_reset = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        self.compiled = bool(compile)
        options = COMPILE_OPTIONS if self.device.type == "cpu" else None  # measured on CPU only
        # own_code: a private code object, so that each env has its own dynamo cache (see there).
        self._kernel = (announce_first_call(self, "_kernel", torch.compile(own_code(self._step_kernel), dynamic=False,
                                                                          options=options), "team step")
                        if compile else self._step_kernel)

    # ------------------------------------------------------------------------------------------
    @property
    def state(self) -> torch.Tensor:
        """The flat physical states (N, dim)."""
        self._require_reset()
        return torch.stack(self._x, dim=1)

    @property
    def load_mass(self) -> torch.Tensor:
        self._require_reset()
        return self._mass

    def _tensor(self, value: Any) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(value), dtype=self.dtype, device=self.device)

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[torch.Tensor, dict[str, Any]]:
        if isinstance(seed, (list, tuple)):
            raise ValueError("TorchTeamVectorEnv.reset seeds one generator for the batch: pass an int seed")
        super().reset(seed=_validate.seed(seed))
        N = self.num_envs
        options = _validate.mapping(options, "reset options")
        mask = pop_reset_mask(options, self.num_envs, self._state is not None)
        overrides = self._cfg.parse_options(options, N, manifold_tolerance(self.dtype))
        self._reset_rows(mask, {key: value[mask] for key, value in overrides.items()})
        self._needs_reset = self._needs_reset & ~torch.as_tensor(mask, device=self.device)
        with self._grad_context():
            result = team_step.observe(self._cfg, self._episode_state(), self._current_params(), self.ops)
            obs = self._assemble(result.observation)
            info = self._info(result, self._current_params())
        self._obs = obs
        return obs, info

    def _reset_rows(self, mask: np.ndarray, overrides: Mapping[str, np.ndarray]) -> None:
        """Draw new episodes for the rows `mask` on the host (the numpy engine's draws)."""
        cfg, N = self._cfg, self.num_envs
        rows = int(mask.sum())
        if rows == 0:
            return
        episode = cfg.sample_episodes(self.np_random, rows, overrides)
        if self._x is None:
            self._x = tuple(torch.zeros(N, dtype=self.dtype, device=self.device) for _ in range(cfg.state_dim))
            self._step_count = torch.zeros(N, dtype=self.dtype, device=self.device)
            self._mass = torch.zeros(N, dtype=self.dtype, device=self.device)
            self._gains = None if not cfg.lagged else torch.ones(N, cfg.num_quads, dtype=self.dtype,
                                                                  device=self.device)
            self._task_params = torch.zeros(N, cfg.task.num_params, dtype=self.dtype, device=self.device)
        keep = torch.as_tensor(mask, device=self.device)
        if self._rows_owned and not self.differentiable:  # the step's own rows: write the new episodes in
            index = torch.as_tensor(np.flatnonzero(mask), device=self.device)
            for row, column in zip(self._x, self._tensor(episode["state"].T)):
                row.index_copy_(0, index, column)
            self._step_count.index_fill_(0, index, 0.0)
        else:
            states = torch.zeros(N, cfg.state_dim, dtype=self.dtype, device=self.device)
            states[keep] = self._tensor(episode["state"])
            self._x = tuple(torch.where(keep, states[:, k], row) for k, row in enumerate(self._x))
            self._step_count = torch.where(keep, 0.0, self._step_count)
            self._rows_owned = True
        mass = self._mass.clone()
        mass[keep] = self._tensor(episode["load_mass"])
        self._mass = mass
        if self._gains is not None:
            gains = self._gains.clone()
            gains[keep] = self._tensor(episode["attitude_gain"])
            self._gains = gains
        task = self._task_params.clone()
        task[keep] = self._tensor(episode["task_params"]).reshape(rows, -1)
        self._task_params = task

    def set_state(self, state: Any) -> torch.Tensor:
        """Replace the physical states ((N, dim), validated on the host); a tensor keeps its
        autograd graph (with ``differentiable=True``). Returns the observations."""
        self._require_reset()
        self._cfg.validate_state(state, self.num_envs, None, manifold_tolerance(self.dtype))
        given = state if isinstance(state, torch.Tensor) else self._tensor(state)
        given = torch.broadcast_to(given.to(self.device, self.dtype), (self.num_envs, self._cfg.state_dim))
        self._x = tuple(given[:, k] for k in range(given.shape[1]))
        self._rows_owned = False  # views of the caller's tensor
        with self._grad_context():
            self._obs = self._assemble(team_step.observe(self._cfg, self._episode_state(), self._current_params(),
                                                         self.ops).observation)
        return self._obs

    def _grad_context(self):
        return torch.enable_grad() if self.differentiable else torch.no_grad()

    @property
    def _state(self) -> EpisodeState | None:
        """The episode state (what ConfigAccessors' checks read): None before the first reset."""
        return None if self._x is None else self._episode_state()

    def _episode_state(self) -> EpisodeState:
        return EpisodeState(self._x, self._step_count, 0, None)

    @property
    def _params(self) -> team_step.TeamParams | None:
        """The episode parameters (ConfigAccessors' ``episode_params``): None before the first reset."""
        return None if self._x is None else self._current_params()

    def _current_params(self) -> team_step.TeamParams:
        return _team_params(self._cfg, self._mass, self._gains, self._task_params)

    def _assemble(self, components: tuple) -> torch.Tensor:
        obs = torch.stack(torch.broadcast_tensors(*components), dim=1)
        return torch.clamp(obs, self._obs_low, self._obs_high).to(self._obs_dtype)

    def _info(self, result: team_step.TeamResult, params: team_step.TeamParams) -> dict[str, torch.Tensor]:
        N = self.num_envs
        zero = torch.zeros(N, dtype=self.dtype, device=self.device)

        def scalar(value: Any) -> torch.Tensor:
            return zero + value

        def vector(value: tuple) -> torch.Tensor:
            if isinstance(value[0], tuple):
                return torch.stack([vector(v) for v in value], dim=1)
            return torch.stack([scalar(v) for v in value], dim=-1)

        return team_step.info_values(self._cfg, params, result, self.ops, scalar, vector,
                                     lambda value: torch.zeros(N, dtype=torch.int64, device=self.device) + value)

    # ------------------------------------------------------------------------------------------
    def _step_kernel(self, x: tuple, step_count: torch.Tensor, mass: torch.Tensor, gain_rows: Any,
                     task_rows: torch.Tensor, action_rows: torch.Tensor, fresh: torch.Tensor) -> tuple:
        """The pure step of every row (compiled with ``compile=True``): new state, observation
        (transposed, (obs_dim, N)), reward, termination code and info. Every input is a
        contiguous row per component (gains (n, N), task parameters (P, N), actions (n, 3, N)):
        strided loads keep the compiled loops from vectorising."""
        cfg = self._cfg
        params = _params_of_rows(cfg, mass, None if gain_rows is None else tuple(gain_rows),
                                 tuple(task_rows))
        a = tuple(tuple(action_rows[i, k] for k in range(3)) for i in range(cfg.num_quads))
        state, result = team_step.step(cfg, EpisodeState(x, step_count, 0, None), params, a, self.ops, fresh)
        x_new = tuple(torch.broadcast_to(c, fresh.shape) for c in state.x)
        obs_rows = torch.stack(torch.broadcast_tensors(*result.observation), dim=0)
        obs_rows = torch.clamp(obs_rows, self._obs_low[:, None], self._obs_high[:, None]).to(self._obs_dtype)
        return (x_new, state.step, obs_rows, result.reward + 0.0 * mass, result.termination, result.finite,
                self._info(result, params))

    def step(self, actions: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        self._require_reset()
        N, n = self.num_envs, self._cfg.num_quads
        a = actions if isinstance(actions, torch.Tensor) else torch.as_tensor(np.asarray(actions, dtype=np.float64))
        a = a.to(self.device, self.dtype)
        if a.shape != (N, n, 3):
            raise ValueError(f"actions must have shape ({N}, {n}, 3), got shape {tuple(a.shape)}")
        if not bool(torch.isfinite(a.detach().sum())) and not bool(torch.isfinite(a).all()):  # one sum when finite
            raise ValueError("actions must be finite (NaN or inf)")
        pending = self._needs_reset
        pending_host = pending.cpu().numpy()
        resetting = bool(pending_host.any())
        if self.autoreset_mode == AutoresetMode.DISABLED and resetting:
            raise RuntimeError("sub-env(s) ended and autoreset is DISABLED: call reset(options={'reset_mask': mask})")
        if resetting:
            self._reset_rows(pending_host, {})
        with self._grad_context():
            x, step_count, obs_rows, reward, code, finite, info = self._kernel(
                self._x, self._step_count, self._mass, None if self._gains is None else self._gains.T.contiguous(),
                self._task_rows(pending_host), a.permute(1, 2, 0).contiguous(), pending)
        if self.differentiable or not bool(finite.all()):
            obs = torch.where(finite[:, None], obs_rows.T, self._obs).contiguous()
        else:  # every row finite: the new observations, in one copy
            obs = obs_rows.T.contiguous()
        self._x, self._step_count, self._obs, self._rows_owned = x, step_count, obs, True
        terminated = code != 0
        truncated = step_count >= self.max_episode_steps
        if resetting:  # the rows just reset report no reward and no end
            terminated, truncated = terminated & ~pending, truncated & ~pending
            reward = torch.where(pending, 0.0, reward)
        done = terminated | truncated
        every_row = torch.ones(N, dtype=torch.bool, device=self.device)  # one mask for every key, as final_info's
        for key in list(info):
            info[f"_{key}"] = every_row
        if self.autoreset_mode != AutoresetMode.SAME_STEP:
            self._needs_reset = done
        elif bool(done.any()):
            obs, info = self._reset_same_step(done, obs, info)
        return obs, reward, terminated, truncated, info

    def _task_rows(self, pending: np.ndarray) -> torch.Tensor:
        """The step's (P, N) task rows; with random kicks, this period's draws ride below them
        (:func:`~slungload_gym.team.kicks.kick_rows`, (P + 4 + 3n, N)), drawn after the NEXT_STEP
        resets for the rows that step, as in the numpy engine."""
        rows = self._task_params.T
        cfg = self._cfg
        if cfg.random_kicks:
            drawn = kicks.sample_random_kicks(cfg, self.np_random, self.num_envs, ~pending if pending.any() else None)
            rows = torch.cat([rows, self._tensor(kicks.kick_rows(drawn))])
        return rows.contiguous()

    def _reset_same_step(self, done: torch.Tensor, obs: torch.Tensor, info: dict[str, torch.Tensor]) -> tuple:
        """SAME_STEP: ``final_obs`` (dense (N, D), rows valid where ``_final_obs``, as the single
        torch engine's) and ``final_info`` (the step's info, ``_key`` masks `done`) of the ended
        rows, then those rows reset and observed afresh in ``obs`` and ``info``."""
        final_info = {key: value.clone() for key, value in info.items() if not key.startswith("_")}
        final_info.update({f"_{key}": done for key in list(final_info)})
        self._reset_rows(done.cpu().numpy(), {})
        with self._grad_context():
            result = team_step.observe(self._cfg, self._episode_state(), self._current_params(), self.ops)
            fresh_obs = self._assemble(result.observation)
            fresh_info = self._info(result, self._current_params())
        rows = done[:, None]
        new_obs = torch.where(rows, fresh_obs, obs)
        for key, value in fresh_info.items():
            info[key] = torch.where(done.reshape((-1,) + (1,) * (value.dim() - 1)), value, info[key])
        self._obs = new_obs
        info.update(final_obs=obs, _final_obs=done, final_info=final_info, _final_info=done)
        return new_obs, info


def _team_params(cfg: TeamConfig, mass: torch.Tensor, gains: Any, task_params: torch.Tensor) -> team_step.TeamParams:
    gain_rows = None if gains is None else tuple(gains[:, i] for i in range(cfg.num_quads))
    return _params_of_rows(cfg, mass, gain_rows, tuple(task_params[:, k] for k in range(cfg.task.num_params)))


def _params_of_rows(cfg: TeamConfig, mass: torch.Tensor, gain_rows: tuple | None, task_rows: tuple
                    ) -> team_step.TeamParams:
    """The step's parameters; task rows beyond the task's P are this period's random kicks
    (:meth:`TorchTeamVectorEnv._task_rows`)."""
    physics = Physics(mass, cfg.quad_masses, cfg.cable_lengths, cfg.gravity, gain_rows, cfg.load_force,
                      cfg.quad_forces)
    P = cfg.task.num_params
    random_kicks = kicks.kicks_of_rows(task_rows[P:], cfg.num_quads) if len(task_rows) > P else None
    return team_step.TeamParams(mass, gain_rows, tuple(task_rows[:P]), model.constants(physics), random_kicks)
