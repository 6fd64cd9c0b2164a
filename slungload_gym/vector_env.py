"""The native vector environment :class:`SlungLoadVectorEnv`: N sub-environments stepped as
rows of (N,) arrays through the same component code as the single environment."""

from __future__ import annotations

from collections import deque
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _validate, episode_start, functional
from .config import EnvConfig
from .core import ConfigAccessors, SubEnvAttributes, parse_autoreset_mode
from .observation import observation_bounds, observation_slices
from ._kernel import join
from .dynamics import SlungLoadParams
from .bodies import flatten, unflatten
from .functional import EpisodeParams, EpisodeState, StepResult
from ._ops import ARRAY_OPS

__all__ = ["SlungLoadVectorEnv"]

_TRAIL_LENGTH = 250
class SlungLoadVectorEnv(SubEnvAttributes, ConfigAccessors, VectorEnv):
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
    1e-12). Seeding: ``reset(seed=s)`` seeds ONE generator for the whole batch, so sub-env i is
    not the single env seeded s + i; with N = 1 the draws match the single env seeded s. To
    start from given states use ``options={"state": (N, dim)}``.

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

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 50,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, render_mode: str | None = None,
                 render_fps: float | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **env_kwargs: Any) -> None:
        self.num_envs = _validate.integer(num_envs, "num_envs", minimum=1, maximum=_validate.MAX_NUM_ENVS)
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        self._cfg = cfg = EnvConfig.from_options(env_kwargs)
        if max_episode_steps is None:
            max_episode_steps = cfg.task.max_episode_steps
        self.max_episode_steps = _validate.integer(max_episode_steps, "max_episode_steps", minimum=1)
        low, high = observation_bounds(cfg)
        self.single_observation_space = spaces.Box(low, high, dtype=cfg.observation_dtype)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._obs_low = low.astype(np.float64)
        self._obs_high = high.astype(np.float64)
        self._set_render_mode(render_mode, render_fps)
        self.observation_slices = observation_slices(cfg.lagged, cfg.hybrid)
        self._has_impulses = bool(cfg.disturbances.impulses)
        self._has_random_kicks = cfg.disturbances.random_impulse_rate > 0.0
        self._state: EpisodeState | None = None
        self._params: EpisodeParams | None = None
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)  # ended, not yet reset (NEXT_STEP, DISABLED)
        self._renderer = None
        self._trail: deque = deque(maxlen=_TRAIL_LENGTH)

    # ------------------------------------------------------------------------------------------
    @property
    def params(self) -> SlungLoadParams:
        """The true parameters (the per-sub-env load masses are ``load_mass``)."""
        return self._cfg.params

    @property
    def elapsed_steps(self) -> np.ndarray:
        self._require_reset()
        return self._state.step.copy()

    @property
    def load_mass(self) -> np.ndarray:
        self._require_reset()
        return self._params.load_mass.copy()

    @property
    def attitude_gain(self) -> np.ndarray | None:
        self._require_reset()
        gain = self._params.attitude_gain
        return None if gain is None else gain.copy()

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

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int] | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, (list, tuple)):
            raise ValueError("SlungLoadVectorEnv.reset seeds one generator for the batch: pass an int seed")
        super().reset(seed=_validate.seed(seed))
        cfg, n = self._cfg, self.num_envs
        options = _validate.mapping(options, "reset options")
        mask = self._pop_reset_mask(options)
        overrides = episode_start.parse_options(cfg, options, n)
        if self._state is None:
            self._allocate()
        idx = np.flatnonzero(mask)
        self._needs_reset[idx] = False
        self._reset_rows(idx, {key: value[idx] for key, value in overrides.items()})
        obs, info = self._observe_rows(idx)
        self._obs[idx] = obs
        full = self._reset_info_template(idx, info, mask)
        return self._obs.copy(), full

    def _allocate(self) -> None:
        n, cfg = self.num_envs, self._cfg
        p = cfg.params
        self._state = EpisodeState(unflatten(tuple(np.zeros(n) for _ in range(cfg.state_dim))), np.zeros(n, dtype=np.int64),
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

    def _reset_rows(self, idx: np.ndarray, overrides: Mapping[str, np.ndarray]) -> None:
        """Draw new episodes for the sub-envs `idx` (the single env's reset, batched)."""
        if idx.size == 0:
            return
        cfg = self._cfg
        episode = episode_start.sample_episodes(cfg, self.np_random, idx.size, overrides)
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
        if self.render_mode is not None and idx[0] == 0:
            self._trail.clear()
            self._trail.append(np.array([c[0] for c in x.load.position]))

    def _observe_rows(self, idx: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Observation and info of the sub-envs `idx` at their current state, with the nominal
        hover force as the held command (the reset-time convention of the single env)."""
        state, params = self._rows(idx)
        with np.errstate(over="ignore", invalid="ignore"):
            result = functional.observe(self._cfg, state, params, ARRAY_OPS)
        return self._assemble(result.observation, idx.size), self._info(result, params, idx.size)

    def _assemble(self, obs_c: tuple, n: int) -> np.ndarray:
        obs = np.empty((n, len(obs_c)))
        for i, c in enumerate(obs_c):
            obs[:, i] = c
        np.clip(obs, self._obs_low, self._obs_high, out=obs)  # float64 first: no overflow in the cast
        return obs.astype(self._cfg.observation_dtype, copy=False)

    def _info(self, result: StepResult, params: EpisodeParams, n: int) -> dict[str, np.ndarray]:
        def scalar(value: Any) -> np.ndarray:  # a float or an (N,) row -> (N,) float64
            return join([value], (n,))[:, 0]

        return functional.info_values(self._cfg, params, result, ARRAY_OPS, scalar, lambda value: join(value, (n,)),
                                      lambda value: scalar(value).astype(np.int64))

    def _reset_info_template(self, idx: np.ndarray, info: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, Any]:
        """Full-size info with the rows `idx` filled and Gymnasium's `_key` masks."""
        n = self.num_envs
        out: dict[str, Any] = {}
        for key, value in info.items():
            full = np.zeros((n,) + value.shape[1:], dtype=value.dtype)
            full[idx] = value
            out[key] = full
            out[f"_{key}"] = mask.copy()
        return out

    # ------------------------------------------------------------------------------------------
    def set_state(self, state: Any) -> np.ndarray:
        """Replace the physical states ((N, dim) or one (dim,) for all, validated like the reset
        option); times and episode parameters are kept. Returns the observations."""
        self._require_reset()
        x = episode_start.validate_state(self._cfg, state, self.num_envs)
        taut = episode_start.cable_taut(self._cfg, x)
        x = unflatten(tuple(np.ascontiguousarray(c) for c in x.T))
        if taut is not None:
            x, taut = functional.release_boundary(self._cfg, self._params, x, taut, ARRAY_OPS)
        self._state = self._state._replace(x=x, cable_taut=taut)
        idx = np.arange(self.num_envs)
        self._obs[:] = self._observe_rows(idx)[0]
        return self._obs.copy()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        # A sub-env that diverges (a "non_finite" termination) overflows like Python floats do in
        # the single env, silently; its row is then restored.
        with np.errstate(over="ignore", invalid="ignore"):
            return self._step(actions)

    def _step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        cfg, n = self._cfg, self.num_envs
        a = self._action_rows(actions)
        mode = self.autoreset_mode
        pending = self._needs_reset.copy()
        if mode == AutoresetMode.DISABLED and pending.any():
            raise RuntimeError(f"sub-env(s) {np.flatnonzero(pending).tolist()} ended and autoreset is DISABLED: "
                               "call reset(options={'reset_mask': mask}) before stepping them again")
        fresh = None
        if mode == AutoresetMode.NEXT_STEP and pending.any():
            # The sub-envs that ended at the previous step start their next episode now, drawn
            # before this period's kicks (the single env's order: reset(), then step()); they keep
            # their fresh state in the step and report its first observation.
            self._reset_rows(np.flatnonzero(pending), {})
            fresh = pending
        random_kicks = None
        if self._has_random_kicks:
            kicked, load_dv, quad_dv = cfg.disturbances.sample_random_kicks(
                self.np_random, n, cfg.dt, None if fresh is None else ~fresh)
            random_kicks = (kicked, tuple(load_dv.T), tuple(quad_dv.T))
        old_obs = self._obs
        self._state, result = functional.step(cfg, self._state, self._params, a, ARRAY_OPS, random_kicks, fresh)
        finite = result.finite
        obs = self._assemble(result.observation, n)
        if not finite.all():
            obs[~finite] = old_obs[~finite]
        terminated = result.termination != 0
        truncated = self._state.step >= self.max_episode_steps
        info = self._info(result, self._params, n)
        reward = np.broadcast_to(result.reward, (n,)).astype(np.float64)
        if self.render_mode is not None:
            x = flatten(self._state.x)
            self._trail.append(np.array([x[0][0], x[1][0], x[2][0]]))
        done = terminated | truncated
        for key in list(info):
            info[f"_{key}"] = np.ones(n, dtype=bool)
        if fresh is not None:
            reward[fresh] = 0.0
            terminated[fresh] = False
            truncated[fresh] = False
            done[fresh] = False
        if mode != AutoresetMode.SAME_STEP:
            self._needs_reset = done.copy()
        elif done.any():
            self._reset_same_step(done, obs, info)
        self._obs = obs
        if self.render_mode == "human":
            self.render()
        return obs.copy(), reward, terminated, truncated, info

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

    def _reset_same_step(self, done: np.ndarray, obs: np.ndarray, info: dict[str, Any]) -> None:
        """SAME_STEP autoreset of the ended sub-envs `done`, in place: their final observation
        and info go to ``info["final_obs"]`` and ``info["final_info"]`` (with ``_key`` masks),
        then their rows of `obs` and `info` take the next episode's first observation and
        reset info."""
        idx = np.flatnonzero(done)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in idx:
            final_obs[i] = obs[i].copy()
        final_info: dict[str, Any] = {}
        for key in list(info):
            if key.startswith("_"):
                continue
            final_info[key] = info[key].copy()
            final_info[f"_{key}"] = done.copy()
        self._reset_rows(idx, {})
        reset_obs, reset_info = self._observe_rows(idx)
        obs[idx] = reset_obs
        for key, value in reset_info.items():
            info[key][idx] = value
        info["final_obs"] = final_obs
        info["_final_obs"] = done.copy()
        info["final_info"] = final_info
        info["_final_info"] = done.copy()

    # ------------------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """Draw sub-env 0 (see :mod:`slungload_gym.render`)."""
        if self.render_mode is None:
            return None
        self._require_reset()
        self._open_renderer()
        p_ref = self.reference()[0][0]
        x = self.state[0]
        r = x[12:15] if self._cfg.lagged else None
        frame = self._renderer.draw(x[0:3], x[6:9], r, p_ref, np.array(self._trail), float(self.time[0]))
        return frame if self.render_mode == "rgb_array" else None

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
