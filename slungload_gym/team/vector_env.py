"""The native numpy team vector env :class:`TeamVectorEnv`: N team sub-environments stepped as
(N,) rows through the same component code (:mod:`slungload_gym.team.step`) as the single team
env, and :func:`make_team_vector_env`, the registered ``vector_entry_point``."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from .. import _validate
from .._kernel import join
from .._ops import ARRAY_OPS
from .._batched import SubEnvAttributes, parse_autoreset_mode, pop_reset_mask
from .._shell import ConfigAccessors
from ..functional import EpisodeState
from . import kicks, step as team_step
from ..vectorize import BACKENDS, reject_torch_options
from .config import configure_vector_env
from .env import make_params
from .workspace import CableWorkspace

__all__ = ["TeamVectorEnv", "make_team_vector_env", "BACKENDS"]



def make_team_vector_env(num_envs: int = 1, *, backend: str = "numpy", **kwargs: Any) -> VectorEnv:
    """``gym.make_vec("slungload_gym/SlungLoadTeam-v0", num_envs=N,
    vectorization_mode="vector_entry_point", backend=...)``: the numpy engine (default) or the
    torch one (``backend="torch"``, keywords ``device``, ``dtype``, ``compile``,
    ``differentiable``; imports torch)."""
    if backend == "numpy":
        reject_torch_options(kwargs)
        return TeamVectorEnv(num_envs, **kwargs)
    if backend == "torch":
        from .torch_env import TorchTeamVectorEnv

        return TorchTeamVectorEnv(num_envs, **kwargs)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


class TeamVectorEnv(SubEnvAttributes, ConfigAccessors, VectorEnv):
    """N independent :class:`~slungload_gym.team.env.SlungLoadTeamEnv` sub-environments as rows.

    Args as :class:`slungload_gym.SlungLoadVectorEnv` (``num_envs``, ``max_episode_steps``
    (default 500), ``autoreset_mode`` NEXT_STEP (default), SAME_STEP or DISABLED) plus every
    keyword of the single team env. Actions (N, n, 3); observations (N, 6 + 6n[+3n]); info a
    dict of arrays with Gymnasium's ``_key`` masks (``tension`` (N, n), ``cable_angles``
    (N, n, 2), ``attitude_gain`` (N, n)). ``reset(seed=s)`` seeds one generator for the batch:
    with N = 1 the draws equal the single team env seeded s. Reset options as the single env's,
    batched, plus ``reset_mask``. Random kicks are drawn each step after the NEXT_STEP resets,
    for the rows that step (:func:`slungload_gym.team.kicks.sample_random_kicks`).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, **env_kwargs: Any) -> None:
        self.num_envs = _validate.integer(num_envs, "num_envs", minimum=1, maximum=_validate.MAX_NUM_ENVS)
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        cfg, low, high = configure_vector_env(self, env_kwargs, max_episode_steps)
        self._obs_low, self._obs_high = low.astype(np.float64), high.astype(np.float64)
        self.render_mode = None
        self._state: EpisodeState | None = None
        self._params: team_step.TeamParams | None = None
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)

    @property
    def state(self) -> np.ndarray:
        """The flat physical states (N, dim), a copy."""
        self._require_reset()
        return np.stack(self._state.x, axis=1)

    @property
    def load_mass(self) -> np.ndarray:
        self._require_reset()
        return self._params.load_mass.copy()

    @property
    def elapsed_steps(self) -> np.ndarray:
        self._require_reset()
        return self._state.step.copy()

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, (list, tuple)):
            raise ValueError("TeamVectorEnv.reset seeds one generator for the batch: pass an int seed")
        super().reset(seed=_validate.seed(seed))
        cfg, N = self._cfg, self.num_envs
        options = _validate.mapping(options, "reset options")
        mask = pop_reset_mask(options, self.num_envs, self._state is not None)
        overrides = cfg.parse_options(options, N)
        if self._state is None:
            self._allocate()
        idx = np.flatnonzero(mask)
        self._needs_reset[idx] = False
        self._reset_rows(idx, {key: value[idx] for key, value in overrides.items()})
        obs, info = self._observe_rows(idx)
        self._obs[idx] = obs
        full: dict[str, Any] = {}
        for key, value in info.items():
            full[key] = np.zeros((N,) + value.shape[1:], dtype=value.dtype)
            full[key][idx] = value
            full[f"_{key}"] = mask.copy()
        return self._obs.copy(), full

    def _allocate(self) -> None:
        cfg, N = self._cfg, self.num_envs
        self._state = EpisodeState(tuple(np.zeros(N) for _ in range(cfg.state_dim)), np.zeros(N, dtype=np.int64),
                                   0, None)
        self._mass = np.full(N, cfg.nominal_load_mass)
        self._gains = np.ones((N, cfg.num_quads)) if cfg.lagged else None
        self._task_params = np.zeros((N, cfg.task.num_params))
        self._obs = np.zeros((N, cfg.obs_dim), dtype=cfg.observation_dtype)
        self._workspace = CableWorkspace(cfg.num_quads, N)

    def _rebuild_params(self) -> None:
        gains = None if self._gains is None else tuple(np.ascontiguousarray(g) for g in self._gains.T)
        self._params = make_params(self._cfg, self._mass.copy(), gains,
                                   tuple(np.ascontiguousarray(c) for c in self._task_params.T)
                                   )._replace(workspace=self._workspace)

    def _reset_rows(self, idx: np.ndarray, overrides: Mapping[str, np.ndarray]) -> None:
        if idx.size == 0:
            return
        episode = self._cfg.sample_episodes(self.np_random, idx.size, overrides)
        for row, value in zip(self._state.x, episode["state"].T):
            row[idx] = value
        self._state.step[idx] = 0
        self._mass[idx] = episode["load_mass"]
        if self._gains is not None:
            self._gains[idx] = episode["attitude_gain"]
        self._task_params[idx] = episode["task_params"]
        self._rebuild_params()

    def _observe_rows(self, idx: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        state = EpisodeState(tuple(c[idx] for c in self._state.x), self._state.step[idx], 0, None)
        params = make_params(self._cfg, self._mass[idx], None if self._gains is None else tuple(self._gains[idx].T),
                             tuple(c[idx] for c in self._params.task_params))
        with np.errstate(over="ignore", invalid="ignore"):
            result = team_step.observe(self._cfg, state, params, ARRAY_OPS)
        return self._assemble(result.observation, idx.size), self._info(result, params, idx.size)

    def _assemble(self, obs_c: tuple, rows: int, out: np.ndarray | None = None) -> np.ndarray:
        """The (rows, D) observations: each component clipped in float64 (no overflow in the
        cast) straight into its column of the observation dtype (one pass per component), into
        ``out`` if given."""
        out = np.empty((rows, len(obs_c)), dtype=self._cfg.observation_dtype) if out is None else out
        for j, (component, low, high) in enumerate(zip(obs_c, self._obs_low, self._obs_high)):
            np.clip(component, low, high, out=out[:, j])
        return out

    def _info(self, result: team_step.TeamResult, params: team_step.TeamParams, rows: int) -> dict[str, np.ndarray]:
        def scalar(value: Any) -> np.ndarray:
            return np.array(np.broadcast_to(value, (rows,)), dtype=np.float64)

        def vector(value: tuple) -> np.ndarray:
            if not isinstance(value[0], tuple):
                return join(value, (rows,))
            out = np.empty((rows, len(value), len(value[0])))  # (n, k) entries
            for i, entry in enumerate(value):
                for j, component in enumerate(entry):
                    out[:, i, j] = component
            return out

        return team_step.info_values(self._cfg, params, result, ARRAY_OPS, scalar, vector,
                                     lambda value: np.array(np.broadcast_to(value, (rows,)), dtype=np.int64))

    # ------------------------------------------------------------------------------------------
    def _action_rows(self, actions: Any) -> tuple:
        N, n = self.num_envs, self._cfg.num_quads
        if type(actions) is np.ndarray and actions.dtype in (np.float32, np.float64):
            a = actions  # cast row by row below (exact), without an (N, n, 3) float64 copy
        else:
            a = _validate.real_array(actions, "actions")
        if a.shape != (N, n, 3):
            raise ValueError(f"actions must have shape ({N}, {n}, 3), got shape {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).reshape(N, -1).all(axis=1))
            raise ValueError(f"actions must be finite (NaN or inf in sub-env(s) {bad.tolist()})")
        return tuple(tuple(np.ascontiguousarray(a[:, i, k], dtype=np.float64) for k in range(3)) for i in range(n))

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        with np.errstate(over="ignore", invalid="ignore"):
            return self._step(actions)

    def _step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        N = self.num_envs
        a = self._action_rows(actions)
        pending = self._needs_reset.copy()
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and pending.any():
            raise RuntimeError(f"sub-env(s) {np.flatnonzero(pending).tolist()} ended and autoreset is DISABLED: "
                               "call reset(options={'reset_mask': mask}) before stepping them again")
        fresh = None
        if mode == AutoresetMode.NEXT_STEP and pending.any():
            self._reset_rows(np.flatnonzero(pending), {})
            fresh = pending
        self._state, result = team_step.step(self._cfg, self._state, self._kicked_params(fresh), a, ARRAY_OPS, fresh)
        self._state = self._state._replace(x=tuple(_own_row(c, N) for c in self._state.x))
        finite = np.broadcast_to(result.finite, (N,))
        kept = None if finite.all() else self._obs[~finite]  # rows whose integration overflowed keep theirs
        obs = self._assemble(result.observation, N, out=self._obs)  # in place: one new (N, D) array a step
        if kept is not None:
            obs[~finite] = kept
        terminated = np.broadcast_to(result.termination != 0, (N,)).copy()
        truncated = self._state.step >= self.max_episode_steps
        info = self._info(result, self._params, N)
        for key in list(info):
            info[f"_{key}"] = np.ones(N, dtype=bool)
        reward = np.broadcast_to(result.reward, (N,)).astype(np.float64)
        if fresh is not None:
            reward[fresh], terminated[fresh], truncated[fresh] = 0.0, False, False
        done = terminated | truncated
        if mode != AutoresetMode.SAME_STEP:
            self._needs_reset = done.copy()
        elif done.any():
            self._reset_same_step(done, obs, info)
        self._obs = obs
        return obs.copy(), reward, terminated, truncated, info

    def _kicked_params(self, fresh: np.ndarray | None) -> team_step.TeamParams:
        """The episode parameters with this period's random kicks, drawn after the NEXT_STEP
        resets for the rows that step (the single env's order: reset(), then step())."""
        cfg = self._cfg
        if not cfg.random_kicks:
            return self._params
        kicked, load_dv, quad_dv = kicks.sample_random_kicks(cfg, self.np_random, self.num_envs,
                                                             None if fresh is None else ~fresh)
        return self._params._replace(random_kicks=(kicked, tuple(load_dv.T), tuple(tuple(q.T) for q in
                                                                               quad_dv.transpose(1, 0, 2))))

    def _reset_same_step(self, done: np.ndarray, obs: np.ndarray, info: dict[str, Any]) -> None:
        """SAME_STEP: the ended rows' final observation/info go to ``final_obs``/``final_info``,
        then the rows take the next episode's first observation and reset info."""
        idx = np.flatnonzero(done)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in idx:
            final_obs[i] = obs[i].copy()
        final_info = {}
        for key in [k for k in info if not k.startswith("_")]:
            final_info[key] = info[key].copy()
            final_info[f"_{key}"] = done.copy()
        self._reset_rows(idx, {})
        reset_obs, reset_info = self._observe_rows(idx)
        obs[idx] = reset_obs
        for key, value in reset_info.items():
            info[key][idx] = value
        info.update(final_obs=final_obs, _final_obs=done.copy(), final_info=final_info, _final_info=done.copy())


def _own_row(value: Any, rows: int) -> np.ndarray:
    """A writable (N,) float64 row of a step's component (a constant or a read-only view otherwise)."""
    if isinstance(value, np.ndarray) and value.shape == (rows,) and value.flags.writeable:
        return value
    return np.array(np.broadcast_to(value, (rows,)), dtype=np.float64)
