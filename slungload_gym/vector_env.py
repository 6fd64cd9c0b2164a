"""The native vector environment :class:`SlungLoadVectorEnv`: N sub-environments stepped as
rows of (N,) arrays through the same component code as the single environment.

What it shares with the torch engine (options, seeding, reset masks, random kicks, rendering,
the autoreset algorithm) is :class:`~slungload_gym._batched.BatchedEngine`; this module holds
its numpy rows: allocation, the reset of rows in place, the step's transition and the info
values as (N,) rows by their kind."""

from __future__ import annotations

import math
from itertools import repeat
from typing import Any, Mapping

import numpy as np
from gymnasium.vector import AutoresetMode

from . import _validate, episode_start, functional
from ._batched import BatchedEngine
from .bodies import flatten, unflatten
from .config import EnvConfig
from .functional import EpisodeParams, EpisodeState, StepResult
from .observation import observation_bounds
from ._ops import ARRAY_OPS, NUMPY_FLOAT_OPS

__all__ = ["SlungLoadVectorEnv"]

# Each kind of info value (functional.INFO_SPEC) as (N,) or (N, k) rows of its dtype.
_INFO_DTYPES = {"f": np.float64, "v": np.float64, "i": np.int64}


class _FloatRows:
    """A small batch stepped row by row: each sub-env as the single env holds it (an
    EpisodeState and EpisodeParams of Python floats) through the same :func:`functional.step`
    on :data:`~slungload_gym._ops.NUMPY_FLOAT_OPS`, whose results equal the (N,) rows' bitwise.

    A numpy call costs about a microsecond whatever N, and the batched step makes hundreds, so
    up to a few dozen rows the float step (the single env's) is the faster one. The rows are
    read from the engine's (N,) arrays, and after a step they are ahead of them: the engine
    writes its arrays from them only when it reads its state (:meth:`arrays`). Each step's
    results become arrays through one (N, K) float64 table (:meth:`_table`), each output a
    view or one cast of its columns, so a step makes about ten numpy calls."""

    def __init__(self, cfg: EnvConfig, obs_low: np.ndarray, obs_high: np.ndarray) -> None:
        self.cfg = cfg
        self._spec = functional.info_spec(cfg)
        self._vectors = tuple(i for i, (_, kind) in enumerate(self._spec) if kind == "v")  # tuples among the values
        self._bounds = tuple(zip(obs_low.tolist(), obs_high.tolist()))
        # A float32 observation inside the Box's ball (result.inside) needs no clipping (as in the
        # single env): only rounding can put |n_i| or |r_i| above 1, and the cast rounds it to 1.
        self._clip_inside = cfg.observation_dtype != np.float32
        # The table's columns: the observation, reward, terminated, truncated, done, then the info
        # values (laid out from the first values' vector lengths).
        self._info_columns: list | None = None
        self._width = 0  # the table's columns
        self._rows: list | None = None  # each sub-env's EpisodeState of floats
        self._source: EpisodeState | None = None  # the engine's arrays the rows equal (None: ahead of them)
        self._params: tuple = (None, [])  # (the engine's EpisodeParams, its rows)

    @property
    def ahead(self) -> bool:
        """Whether the rows stepped since the engine's arrays were written."""
        return self._rows is not None and self._source is None

    def forget(self) -> None:
        """Read the rows again at the next call (the engine replaced or wrote its arrays)."""
        self._rows, self._source, self._params = None, None, (None, [])

    def states(self, state: EpisodeState) -> list[EpisodeState]:
        """The rows (read from the engine's `state` unless they are ahead of it or equal it)."""
        if self.ahead or (self._rows is not None and self._source is state):
            return self._rows
        taut = repeat(None) if state.cable_taut is None else state.cable_taut.tolist()
        self._rows = [EpisodeState(unflatten(x), k, pointer, phase) for x, k, pointer, phase in
                      zip(zip(*(c.tolist() for c in flatten(state.x))), state.step.tolist(),
                          state.impulse_pointer.tolist(), taut)]
        self._source = state
        return self._rows

    def arrays(self) -> EpisodeState:
        """The rows as the engine's EpisodeState of (N,) arrays (which they then equal)."""
        rows, hybrid = self._rows, self.cfg.hybrid
        columns = np.array([flatten(row.x) + ((row.step, row.impulse_pointer, row.cable_taut) if hybrid else
                                              (row.step, row.impulse_pointer)) for row in rows], dtype=np.float64).T
        dim = self.cfg.state_dim
        counters = columns[dim:dim + 2].astype(np.int64)
        self._source = EpisodeState(unflatten([columns[i] for i in range(dim)]), counters[0], counters[1],
                                    columns[dim + 2] != 0.0 if hybrid else None)
        return self._source

    def params(self, params: EpisodeParams) -> list[EpisodeParams]:
        held, rows = self._params
        if held is not params:
            gains = repeat(None) if params.attitude_gain is None else params.attitude_gain.tolist()
            tasks = zip(*(c.tolist() for c in params.task_params)) if params.task_params else repeat(())
            rows = [EpisodeParams(params.quad_mass, mass, params.cable_length, gain, tuple(task))
                    for mass, gain, task in zip(params.load_mass.tolist(), gains, tasks)]
            self._params = (params, rows)
        return rows

    def step(self, state: EpisodeState, params: EpisodeParams, actions: list, kicks: tuple | None,
             fresh: np.ndarray | None, max_episode_steps: int) -> tuple:
        """:func:`functional.step` of every row (`actions`: N lists of 3; the rows `fresh`, just
        reset, are observed as they are, with reward 0 and both flags False), which are then
        ahead of `state`: (observations (clipped, of the observation dtype), rewards, terminated,
        truncated, done, info, the rows whose integration was not finite)."""
        cfg, ops = self.cfg, NUMPY_FLOAT_OPS
        kick_rows = repeat(None) if kicks is None else \
            zip(kicks[0].tolist(), zip(*(c.tolist() for c in kicks[1])), zip(*(c.tolist() for c in kicks[2])))
        param_rows = self.params(params)
        new_rows, results, flags, not_finite = [], [], [], []
        for i, (row, row_params, action, kick, is_fresh) in enumerate(zip(
                self.states(state), param_rows, actions, kick_rows, repeat(False) if fresh is None else fresh.tolist())):
            if is_fresh:
                result = functional.observe(cfg, row, row_params, ops)
                flags.append((0.0, False, False, False))
            else:
                row, result = functional.step(cfg, row, row_params, action, ops, kick)
                terminated, truncated = result.termination != 0, row.step >= max_episode_steps
                flags.append((result.reward, terminated, truncated, terminated or truncated))
                if not result.finite:
                    not_finite.append(i)
            new_rows.append(row)
            results.append(result)
        self._rows, self._source = new_rows, None
        return self._table(results, param_rows, flags) + (not_finite,)

    def observe(self, state: EpisodeState, params: EpisodeParams, idx: np.ndarray) -> tuple[np.ndarray, dict]:
        """:func:`functional.observe` of the rows `idx`: (observations, info)."""
        rows, param_rows = self.states(state), self.params(params)
        chosen = [param_rows[i] for i in idx.tolist()]
        results = [functional.observe(self.cfg, rows[i], row_params, NUMPY_FLOAT_OPS)
                   for i, row_params in zip(idx.tolist(), chosen)]
        outputs = self._table(results, chosen, repeat((0.0, False, False, False)))
        return outputs[0], outputs[-1]

    def _line(self, result: StepResult, row_params: EpisodeParams, flags: tuple) -> tuple:
        """One row of the table: the observation clipped to the Box, `flags`, then the info
        values (each vector as its components)."""
        obs = result.observation
        if self._clip_inside or not result.inside:
            obs = tuple(low if c < low else high if c > high else c for c, (low, high) in zip(obs, self._bounds))
        line = obs + flags
        values, start = functional.info_values(self.cfg, row_params, result, NUMPY_FLOAT_OPS), 0
        if self._info_columns is None:
            self._lay_out_info(values, len(line))
        for i in self._vectors:
            line = line + values[start:i] + tuple(values[i])
            start = i + 1
        return line + values[start:]

    def _table(self, results: list[StepResult], param_rows: list[EpisodeParams], flags: Any) -> tuple:
        """The rows' results and `flags` (reward, terminated, truncated, done per row) as
        arrays: (observations, rewards, terminated, truncated, done, info rows by kind)."""
        cfg = self.cfg
        lines = [self._line(*line) for line in zip(results, param_rows, flags)]
        # (No rows: a reset of none, after the first reset laid out the columns.)
        columns = np.array(lines, dtype=np.float64).T if lines else np.empty((self._width, 0))
        at = cfg.obs_dim
        booleans = columns[at + 1:at + 4].astype(bool)  # terminated, truncated, done
        info = {key: columns[c].T if kind == "v" else columns[c].astype(np.int64) if kind == "i" else columns[c]
                for key, kind, c in self._info_columns}
        return columns[:at].T.astype(cfg.observation_dtype), columns[at], booleans[0], booleans[1], booleans[2], info

    def _lay_out_info(self, values: tuple, column: int) -> None:
        """(key, kind, table column: an index, or a slice for a vector) of each info value, from `column` on."""
        self._info_columns = []
        for (key, kind), value in zip(self._spec, values):
            width = len(value) if kind == "v" else 1
            self._info_columns.append((key, kind, slice(column, column + width) if kind == "v" else column))
            column += width
        self._width = column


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

    Up to ``ROW_BY_ROW_MAX_ENVS`` sub-envs are stepped row by row on Python floats (the single
    env's step, with numpy's exp, sin, cos, asin and atan2), which at small N is several times
    faster than a batched step of (N,) arrays and gives the same values bit for bit.
    """

    # The measured crossover (benchmarks/small_n.py --crossover): row by row 1.23x the arrays at N = 16, 0.84x at 24.
    ROW_BY_ROW_MAX_ENVS = 16

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, render_mode: str | None = None,
                 render_fps: float | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **env_kwargs: Any) -> None:
        super().__init__(num_envs, max_episode_steps, render_mode, render_fps, autoreset_mode, env_kwargs)
        low, high = observation_bounds(self._cfg)
        self._obs_low = low.astype(np.float64)
        self._obs_high = high.astype(np.float64)
        self._float_rows = _FloatRows(self._cfg, low, high) if self.num_envs <= self.ROW_BY_ROW_MAX_ENVS else None

    _float_rows: _FloatRows | None = None

    @property
    def _state(self) -> EpisodeState | None:
        """The sub-envs' EpisodeState of (N,) arrays (written from the float rows when they are ahead)."""
        if self._float_rows is not None and self._float_rows.ahead:
            self._arrays = self._float_rows.arrays()
        return self._arrays

    @_state.setter
    def _state(self, state: EpisodeState | None) -> None:
        self._arrays = state
        if self._float_rows is not None:
            self._float_rows.forget()

    @property
    def row_by_row(self) -> bool:
        """Whether the sub-envs are stepped row by row on Python floats (N <= ROW_BY_ROW_MAX_ENVS)."""
        return self._float_rows is not None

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
        table = np.empty((len(keys), self.num_envs), dtype=bool)
        table[:] = mask
        return {key: table[i] for i, key in enumerate(keys)}  # one array (row) each, as Gymnasium's vector envs give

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
        if self._float_rows is not None:
            self._float_rows.forget()

    def _observe_rows(self, idx: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Observation and info of the sub-envs `idx` at their current state, with the nominal
        hover force as the held command (the reset-time convention of the single env)."""
        if self._float_rows is not None:
            return self._float_rows.observe(self._state, self._params, idx)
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

    def _action_rows(self, actions: Any) -> np.ndarray | list:
        """The actions (N, 3) as three contiguous float64 (N,) rows, checked (shape, finite);
        stepped row by row, as N lists of 3 floats."""
        n = self.num_envs
        if self._float_rows is not None and type(actions) is np.ndarray and actions.shape == (n, 3) \
                and actions.dtype in (np.float32, np.float64):
            rows = actions.tolist()  # Python floats (float32 -> float is exact)
            if math.isfinite(sum(map(sum, rows))):  # (a finite sum that overflowed: the check below)
                return rows
        if type(actions) is np.ndarray and actions.dtype in (np.float32, np.float64):
            a = actions.astype(np.float64)  # fast path
        else:
            a = _validate.real_array(actions, "actions")
        if a.shape != (n, 3):
            raise ValueError(f"actions must have shape ({n}, 3), got shape {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise ValueError(f"actions must be finite (NaN or inf in sub-env(s) {bad.tolist()})")
        return a.tolist() if self._float_rows is not None else a.T.copy()  # three contiguous (N,) rows

    def _transition(self, actions: np.ndarray | list, kicks: tuple | None, fresh: np.ndarray | None) -> tuple:
        cfg, n = self._cfg, self.num_envs
        old_obs = self._obs
        if self._float_rows is not None:
            obs, reward, terminated, truncated, done, info, not_finite = self._float_rows.step(
                self._arrays, self._params, actions, kicks, fresh, self.max_episode_steps)
            if not_finite:
                obs[not_finite] = old_obs[not_finite]
            return obs, reward, terminated, truncated, done, info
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
