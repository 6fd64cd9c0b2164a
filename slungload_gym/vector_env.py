"""The native vector environment :class:`SlungLoadVectorEnv`: N sub-environments stepped as
rows of (N,) arrays through the same component code as the single environment.

What it shares with the torch engine (options, seeding, reset masks, random kicks, rendering,
the autoreset algorithm) is :class:`~slungload_gym._batched.BatchedEngine`; this module holds
its numpy rows: allocation, the reset of rows in place, the step's transition and the info
values as (N,) rows by their kind."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from gymnasium.vector import AutoresetMode

from . import _validate, episode_start, functional
from ._batched import BatchedEngine
from .bodies import flatten, unflatten
from .functional import EpisodeParams, EpisodeState, StepResult
from .observation import observation_bounds
from ._ops import ARRAY_OPS

__all__ = ["SlungLoadVectorEnv"]

# Each kind of info value (functional.INFO_SPEC) as (N,) or (N, k) rows of its dtype.
_INFO_DTYPES = {"f": np.float64, "v": np.float64, "i": np.int64}


class SlungLoadVectorEnv(BatchedEngine):
    """N independent :class:`~slungload_gym.env.SlungLoadEnv` sub-environments, batched natively.

    Args:
        num_envs: N, from 1 to ``_validate.MAX_NUM_ENVS`` = 2**26.
        max_episode_steps: per-sub-env truncation (the single env gets it from gym.make's
            TimeLimit); None = the task's registered length (hover 500, square 3000, circle 1500,
            velocity 1000). ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``
            passes the registered value, so both truncate at the same step.
        render_mode, render_fps: as the single env; ``render()`` draws sub-env 0.
        **env_kwargs: every keyword argument of :class:`~slungload_gym.env.SlungLoadEnv`.

    Every sub-env has its own load mass, attitude gain, task parameters, start, time, impulse
    schedule pointer and random kicks; the observation, reward, termination and info values are
    exactly the single env's (the same code on arrays; ``tests/test_vector_env.py`` checks to
    1e-12). Seeding: with ``episode_draws="legacy"`` (v1) ``reset(seed=s)`` seeds ONE generator
    for the whole batch, so sub-env i is not the single env seeded s + i; with N = 1 the draws
    match the single env seeded s. With ``episode_draws="counter"`` (v2) sub-env i draws exactly
    what the single env seeded s + i draws (Philox, :class:`~slungload_gym.episode_start.CounterDraws`).
    To start from given states use ``options={"state": (N, dim)}``.

    Autoreset (``autoreset_mode``, also ``metadata["autoreset_mode"]`` and the attribute
    ``autoreset_mode``; Gymnasium's three modes, https://farama.org/Vector-Autoreset-Mode):

    * ``AutoresetMode.NEXT_STEP`` (default, what Gymnasium's vector wrappers expect): when sub-env
      i ends, step returns its final observation and info; the *next* step resets it (its action
      is ignored) and returns the new episode's first observation with reward 0 and both flags
      False.
    * ``AutoresetMode.SAME_STEP`` (what SB3's VecEnv API and TorchRL expect): step returns the
      first observation of the next episode in row i at once, with ``info["final_obs"]`` (object
      array, row i = the final observation, None elsewhere), ``info["_final_obs"]`` (bool mask),
      ``info["final_info"]`` (the final step's info dict of arrays, with ``_key`` masks set for
      the ended sub-envs) and the top-level info row i = the new episode's reset info.
    * ``AutoresetMode.DISABLED``: ended sub-envs must be reset by the caller with
      ``reset(options={"reset_mask": mask})`` before the next step (TorchRL's preferred mode).

    With ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point",
    autoreset_mode=...)`` the mode is a keyword argument (Gymnasium passes a custom vector env's
    arguments only as kwargs). Names ("next_step", "same_step", "disabled") work too.

    Info: a dict of (N,) numpy arrays (``cable_angles`` (N, 2), ``reference_*`` (N, 3),
    ``termination`` int64 codes, names in ``slungload_gym.TERMINATION_REASONS``), each with
    Gymnasium's ``_key`` mask.

    Reset options: those of the single env, batched ((N, ...) or broadcast from one value:
    ``state`` (N, dim) or (dim,), ``target``, ``load_mass``, ``attitude_gain``) plus
    ``reset_mask`` ((N,) bool: reset only those sub-envs; infos' masks mark them).
    """

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, render_mode: str | None = None,
                 render_fps: float | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **env_kwargs: Any) -> None:
        super().__init__(num_envs, max_episode_steps, render_mode, render_fps, autoreset_mode, env_kwargs)
        low, high = observation_bounds(self._cfg)
        self._obs_low = low.astype(np.float64)
        self._obs_high = high.astype(np.float64)

    # ------------------------------------------------------------------------------------------
    @property
    def elapsed_steps(self) -> np.ndarray:
        self._require_reset()
        return self._state.step.copy()

    @property
    def thrust_efficiency(self) -> np.ndarray:
        return np.broadcast_to(self._cfg.disturbances.thrust_efficiency(self.time, ARRAY_OPS), (self.num_envs,)).copy()

    @property
    def state(self) -> np.ndarray:
        """Physical states (N, 12 or 15), a copy."""
        self._require_reset()
        return np.stack(flatten(self._state.x), axis=1)

    def reference(self) -> tuple[np.ndarray, np.ndarray]:
        """(p_ref, v_ref), each (N, 3), at the sub-envs' current times."""
        self._require_reset()
        return self._cfg.task.reference_array(self.time, np.stack(self._params.task_params, axis=1)
                                              if self._params.task_params else None)

    # -- the base's hooks: numpy rows -----------------------------------------------------------
    @staticmethod
    def _engine_mask(mask: np.ndarray) -> np.ndarray:
        return mask

    @staticmethod
    def _engine_rows(rows: np.ndarray) -> np.ndarray:
        return rows

    @staticmethod
    def _host(value: np.ndarray) -> np.ndarray:
        return np.asarray(value)

    @staticmethod
    def _public(rows: np.ndarray) -> np.ndarray:
        return rows.copy()

    @staticmethod
    def _step_context() -> Any:
        # A sub-env that diverges (a "non_finite" termination) overflows like Python floats do in
        # the single env, silently; its row is then restored.
        return np.errstate(over="ignore", invalid="ignore")

    def _observation(self) -> np.ndarray:
        return self._obs.copy()

    def _trail_point(self) -> np.ndarray:
        return np.array([c[0] for c in self._state.x.load.position])

    def _masks(self, mask: np.ndarray, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        return {key: mask.copy() for key in keys}  # one array each, as Gymnasium's vector envs give

    def _with_masks(self, info: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
        return {**info, **self._masks(mask, self._mask_keys)}

    # ------------------------------------------------------------------------------------------
    def _allocate(self) -> None:
        n, cfg = self.num_envs, self._cfg
        p = cfg.params
        self._state = EpisodeState(unflatten(tuple(np.zeros(n) for _ in range(cfg.state_dim))),
                                   np.zeros(n, dtype=np.int64),
                                   np.zeros(n, dtype=np.int64), np.ones(n, dtype=bool) if cfg.hybrid else None)
        self._params = EpisodeParams(p.quad_mass, np.full(n, p.load_mass), p.cable_length,
                                     np.ones(n) if cfg.lagged else None,
                                     tuple(np.zeros(n) for _ in range(cfg.task.num_params)))
        self._obs = np.zeros((n, cfg.obs_dim), dtype=cfg.observation_dtype)

    def _rows(self, idx: np.ndarray) -> tuple[EpisodeState, EpisodeParams]:
        state, params = self._state, self._params
        gain = params.attitude_gain
        taut = state.cable_taut
        return (EpisodeState(unflatten(tuple(c[idx] for c in flatten(state.x))), state.step[idx], state.impulse_pointer[idx],
                             None if taut is None else taut[idx]),
                params._replace(load_mass=params.load_mass[idx], attitude_gain=None if gain is None else gain[idx],
                                task_params=tuple(c[idx] for c in params.task_params)))

    def _reset_rows(self, mask: np.ndarray, overrides: Mapping[str, np.ndarray], keep: np.ndarray) -> None:
        """Draw new episodes for the sub-envs of `mask` (the single env's reset, batched)."""
        idx = np.flatnonzero(mask)
        cfg = self._cfg
        episode = self._draws.episodes(self.np_random, mask, overrides)
        p = cfg.params
        params = EpisodeParams(p.quad_mass, episode["load_mass"], p.cable_length, episode["attitude_gain"],
                               tuple(np.ascontiguousarray(c) for c in episode["task_params"].T))
        x = unflatten(tuple(np.ascontiguousarray(c) for c in episode["state"].T))
        if cfg.hybrid:
            taut = episode_start.cable_taut(cfg, episode["state"])
            x, pointer, taut = functional.reset_kicks(cfg, params, x, ARRAY_OPS, taut)
            self._state.cable_taut[idx] = taut
        else:
            x, pointer = functional.reset_kicks(cfg, params, x, ARRAY_OPS)
        # The shell owns these rows: fill them in place.
        for row, value in zip(flatten(self._state.x), flatten(x)):
            row[idx] = value
        self._state.step[idx] = 0
        self._state.impulse_pointer[idx] = pointer
        self._params.load_mass[idx] = params.load_mass
        if cfg.lagged:
            self._params.attitude_gain[idx] = params.attitude_gain
        for row, value in zip(self._params.task_params, params.task_params):
            row[idx] = value

    def _observe_rows(self, idx: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Observation and info of the sub-envs `idx` at their current state, with the nominal
        hover force as the held command (the reset-time convention of the single env)."""
        state, params = self._rows(idx)
        result = functional.observe(self._cfg, state, params, ARRAY_OPS)
        return self._assemble(result.observation, idx.size), self._info(result, params, idx.size)

    def _observe_reset(self, mask: np.ndarray, keep: np.ndarray, given_state: Any) -> tuple[np.ndarray, dict]:
        """The reset rows' observations and info; the other rows' info values are 0 (masked)."""
        idx = np.flatnonzero(mask)
        obs, info = self._observe_rows(idx)
        self._obs[idx] = obs
        full = {}
        for key, value in info.items():
            full[key] = np.zeros((self.num_envs,) + value.shape[1:], dtype=value.dtype)
            full[key][idx] = value
        return self._obs.copy(), self._with_masks(full, mask)

    def _assemble(self, obs_c: tuple, n: int) -> np.ndarray:
        obs = np.empty((n, len(obs_c)))
        for i, c in enumerate(obs_c):
            obs[:, i] = c
        np.clip(obs, self._obs_low, self._obs_high, out=obs)  # float64 first: no overflow in the cast
        return obs.astype(self._cfg.observation_dtype, copy=False)

    def _info(self, result: StepResult, params: EpisodeParams, n: int) -> dict[str, np.ndarray]:
        """The info values of `result` as rows by their kind: (n,) float64 or int64, (n, k) float64."""
        info = {}
        for (key, kind), value in zip(self._info_kinds.items(), functional.info_values(self._cfg, params, result,
                                                                                         ARRAY_OPS)):
            parts = value if kind == "v" else (value,)
            rows = np.empty((n, len(parts)), dtype=_INFO_DTYPES[kind])
            for i, c in enumerate(parts):
                rows[:, i] = c
            info[key] = rows if kind == "v" else rows[:, 0]
        return info

    def _set_state(self, given: Any, checked: np.ndarray, taut: np.ndarray | None) -> None:
        x = unflatten(tuple(np.ascontiguousarray(c) for c in checked.T))
        if taut is not None:
            x, taut = functional.release_boundary(self._cfg, self._params, x, taut, ARRAY_OPS)
        self._state = self._state._replace(x=x, cable_taut=taut)
        self._obs[:] = self._observe_rows(np.arange(self.num_envs))[0]

    def _action_rows(self, actions: Any) -> np.ndarray:
        """The actions (N, 3) as three contiguous float64 (N,) rows, checked (shape, finite)."""
        n = self.num_envs
        if type(actions) is np.ndarray and actions.dtype in (np.float32, np.float64):
            a = actions.astype(np.float64)  # fast path
        else:
            a = _validate.real_array(actions, "actions")
        if a.shape != (n, 3):
            raise ValueError(f"actions must have shape ({n}, 3), got shape {a.shape}")
        a = a.T.copy()  # three contiguous (N,) rows
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=0))
            raise ValueError(f"actions must be finite (NaN or inf in sub-env(s) {bad.tolist()})")
        return a

    def _transition(self, actions: np.ndarray, kicks: tuple | None, fresh: np.ndarray | None) -> tuple:
        cfg, n = self._cfg, self.num_envs
        old_obs = self._obs
        self._state, result = functional.step(cfg, self._state, self._params, actions, ARRAY_OPS, kicks, fresh)
        finite = result.finite
        obs = self._assemble(result.observation, n)
        if not finite.all():
            obs[~finite] = old_obs[~finite]
        terminated = result.termination != 0
        truncated = self._state.step >= self.max_episode_steps
        reward = np.broadcast_to(result.reward, (n,)).astype(np.float64)
        if fresh is not None:
            reward[fresh] = 0.0
            terminated[fresh] = False
            truncated[fresh] = False
        return obs, reward, terminated, truncated, terminated | truncated, self._info(result, self._params, n)

    def _observe_fresh_rows(self, rows: np.ndarray, obs: np.ndarray, info: dict[str, np.ndarray]) -> tuple:
        idx = np.flatnonzero(rows)
        reset_obs, reset_info = self._observe_rows(idx)
        obs[idx] = reset_obs
        for key, value in reset_info.items():
            info[key][idx] = value
        return obs, info

    def _publish_info(self, info: dict[str, np.ndarray], final: bool = False) -> dict[str, np.ndarray]:
        return {key: value.copy() for key, value in info.items()} if final else info

    def _final_observations(self, obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Gymnasium's object array: row i the final observation where sub-env i ended, else None."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(done):
            final_obs[i] = obs[i].copy()
        return final_obs
