"""The batched-engine base :class:`BatchedEngine`: what the numpy engine
(:class:`~slungload_gym.vector_env.SlungLoadVectorEnv`, (N,) numpy rows) and the torch engine
(:class:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv`, (N,) tensors) share.

The base owns the constructor preamble (options, spaces, render mode), seeding and the reset
options, the reset mask and the DISABLED rule, the random kicks' draws, the accessors, rendering
and closing, and the one autoreset algorithm of :meth:`BatchedEngine.step` for Gymnasium's three
modes, with one order of random draws for both engines: the rows that ended at the previous
step are reset first (NEXT_STEP), then this period's kicks are drawn for the rows that step,
then one evaluation (``functional.step(..., fresh=mask)``) steps the others and observes the
fresh rows; with SAME_STEP the rows that end are reset after the step and observed again.

An engine supplies its rows: :meth:`~BatchedEngine._allocate`, :meth:`~BatchedEngine._reset_rows`,
:meth:`~BatchedEngine._observe_reset`, :meth:`~BatchedEngine._set_state`,
:meth:`~BatchedEngine._transition`, :meth:`~BatchedEngine._observe_fresh_rows`,
:meth:`~BatchedEngine._publish_info`, and the conversions between host arrays and its own.
Also here: :func:`parse_autoreset_mode` and :class:`SubEnvAttributes`.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _validate, episode_start, functional
from ._shell import TRAIL_LENGTH, ConfigAccessors
from .config import EnvConfig
from .dynamics import SlungLoadParams
from .observation import observation_bounds, observation_slices

__all__ = ["BatchedEngine", "SubEnvAttributes", "parse_autoreset_mode", "pop_reset_mask"]

_AUTORESET_NAMES = {"next_step": AutoresetMode.NEXT_STEP, "nextstep": AutoresetMode.NEXT_STEP,
                    "same_step": AutoresetMode.SAME_STEP, "samestep": AutoresetMode.SAME_STEP,
                    "disabled": AutoresetMode.DISABLED}


def parse_autoreset_mode(mode: Any) -> AutoresetMode:
    """An :class:`~gymnasium.vector.AutoresetMode` from itself or its name ("next_step",
    "same_step", "disabled", any case, or the enum's values "NextStep", "SameStep", "Disabled")."""
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str) and mode.lower() in _AUTORESET_NAMES:
        return _AUTORESET_NAMES[mode.lower()]
    raise ValueError(f"autoreset_mode must be an AutoresetMode or one of 'next_step', 'same_step', 'disabled'; "
                     f"got {mode!r}")


class SubEnvAttributes:
    """Gymnasium's ``VectorEnv.call`` / ``get_attr`` / ``set_attr`` for the native vector envs
    (skrl's trainer and other clients of Sync/AsyncVectorEnv use them). The sub-envs are rows of
    one env: an attribute holding one value per sub-env (a leading axis of size N) gives row i
    to sub-env i, any other value is every sub-env's."""

    num_envs: int

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """The attribute `name` (called with the arguments if it is a method), per sub-env."""
        value = getattr(self, self._public_name(name))
        return self._per_sub_env(value(*args, **kwargs) if callable(value) else value)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """The attribute `name` per sub-env (methods are not called)."""
        value = getattr(self, self._public_name(name))
        return (value,) * self.num_envs if callable(value) else self._per_sub_env(value)

    def _public_name(self, name: Any) -> str:
        if not isinstance(name, str) or name.startswith("_") or not hasattr(self, name):
            raise ValueError(f"name must be a public attribute of {type(self).__name__}, got {name!r}")
        return name

    def _per_sub_env(self, value: Any) -> tuple[Any, ...]:
        shape = getattr(value, "shape", None)
        if shape is not None and len(shape) >= 1 and shape[0] == self.num_envs:
            return tuple(value[i] for i in range(self.num_envs))
        return (value,) * self.num_envs

    def set_attr(self, name: str, values: Any) -> None:
        """Set the attribute `name`: one value, or a list/tuple of num_envs values that must all
        be equal (the sub-envs share one configuration)."""
        name = self._public_name(name)
        if isinstance(values, (list, tuple)):
            if len(values) != self.num_envs:
                raise ValueError(f"values must be one value or {self.num_envs} values, got {len(values)}")
            if any(value is not values[0] and value != values[0] for value in values[1:]):
                raise ValueError(f"values for {name!r} differ between sub-envs: the native vector env's "
                                 "sub-envs share one configuration")
            values = values[0]
        setattr(self, name, values)


def pop_reset_mask(options: dict, num_envs: int, started: bool) -> np.ndarray:
    """A vector env's ``reset_mask`` option (array or tensor), popped from `options`, as an
    (num_envs,) bool numpy array, all True when absent (a partial mask needs a `started` env)."""
    mask = options.pop("reset_mask", None)
    if mask is None:
        return np.ones(num_envs, dtype=bool)
    mask = mask.detach().cpu().numpy() if hasattr(mask, "detach") else np.asarray(mask)
    if mask.shape != (num_envs,) or mask.dtype != np.bool_:
        raise ValueError(f"reset_mask must be a bool array of shape ({num_envs},), got {mask.dtype} {mask.shape}")
    if not started and not mask.all():
        raise ValueError("the first reset must reset every sub-env (reset_mask all True)")
    return mask


class BatchedEngine(SubEnvAttributes, ConfigAccessors, VectorEnv):
    """N sub-environments of one configuration stepped as rows by :func:`functional.step`.

    Subclasses implement the row hooks named in the module docstring (the methods below that
    raise NotImplementedError). Host masks are (N,) numpy bools; an engine's masks
    (``_needs_reset``, ``done``) are its own arrays, converted by :meth:`_engine_mask` and
    :meth:`_host`.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 50,
                "autoreset_mode": AutoresetMode.NEXT_STEP}
    _tolerance = functional.manifold_tolerance()  # a given state's residual on Ω_x (the engine's dtype)

    def __init__(self, num_envs: int, max_episode_steps: int | None, render_mode: str | None,
                 render_fps: float | None, autoreset_mode: AutoresetMode | str, env_kwargs: dict[str, Any]) -> None:
        self.num_envs = _validate.integer(num_envs, "num_envs", minimum=1, maximum=_validate.MAX_NUM_ENVS)
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        self._cfg = cfg = EnvConfig.from_options(env_kwargs)
        self._check_config(cfg)
        if max_episode_steps is None:
            max_episode_steps = cfg.task.max_episode_steps
        self.max_episode_steps = _validate.integer(max_episode_steps, "max_episode_steps", minimum=1)
        low, high = observation_bounds(cfg)
        self.single_observation_space = spaces.Box(low, high, dtype=cfg.observation_dtype)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._set_render_mode(render_mode, render_fps)
        self.observation_slices = observation_slices(cfg.lagged, cfg.hybrid)
        self._has_random_kicks = cfg.disturbances.random_impulse_rate > 0.0
        self._draws = episode_start.episode_draws(cfg, self.num_envs, self._draw_device())
        self._state: functional.EpisodeState | None = None
        self._params: functional.EpisodeParams | None = None
        self._obs: Any = None
        self._needs_reset = self._engine_mask(np.zeros(self.num_envs, dtype=bool))  # ended, not yet reset
        self._all_rows = self._engine_mask(np.ones(self.num_envs, dtype=bool))
        self._info_kinds = dict(functional.info_spec(cfg))
        self._mask_keys = tuple(f"_{key}" for key in self._info_kinds)
        self._renderer = None
        self._trail: deque = deque(maxlen=TRAIL_LENGTH)

    def _check_config(self, cfg: EnvConfig) -> None:
        """Refuse a configuration this engine cannot run (a ValueError naming the option)."""

    def _draw_device(self) -> Any:
        """Where the counter-based draws run: None (numpy), or the torch engine's device."""
        return None

    # -- accessors --------------------------------------------------------------------------------
    @property
    def params(self) -> SlungLoadParams:
        """The true parameters (the per-sub-env load masses are ``load_mass``)."""
        return self._cfg.params

    @property
    def load_mass(self) -> Any:
        """The sub-envs' load masses m (N,) [kg]."""
        self._require_reset()
        return self._public(self._params.load_mass)

    @property
    def attitude_gain(self) -> Any:
        """The sub-envs' attitude gains k̄ (N,) [1/s], or None without the lag."""
        self._require_reset()
        gain = self._params.attitude_gain
        return None if gain is None else self._public(gain)

    # -- reset -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int] | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        """New episodes for every sub-env, or for those of ``options["reset_mask"]``; the other
        options are the single env's, batched ((N, ...) or one value for all)."""
        if isinstance(seed, (list, tuple)):
            raise ValueError(f"{type(self).__name__}.reset seeds one generator for the batch: pass an int seed")
        seed = _validate.seed(seed)
        super().reset(seed=seed)
        options = _validate.mapping(options, "reset options")
        mask = self._pop_reset_mask(options)
        self._draws.seed(self.np_random, seed, mask)
        given_state = options.get("state")
        if given_state is not None:
            options["state"] = _validate.host_array(given_state, "state")  # validated on the host
        overrides = episode_start.parse_options(self._cfg, options, self.num_envs, tolerance=self._tolerance)
        keep = self._engine_mask(mask)
        with self._step_context():
            if self._state is None:
                self._allocate()
            if mask.any():
                self._reset(mask, {key: value[mask] for key, value in overrides.items()}, keep)
            obs, info = self._observe_reset(mask, keep, given_state)
        self._needs_reset = self._needs_reset & ~keep
        return obs, info

    def _pop_reset_mask(self, options: dict) -> np.ndarray:
        return pop_reset_mask(options, self.num_envs, self._state is not None)

    def _reset(self, mask: np.ndarray, overrides: Mapping[str, np.ndarray], keep: Any) -> None:
        """New episodes for the rows of `mask` (at least one; `keep`: the same mask as the
        engine's), drawn by the draw source (``episode_draws``: ``np_random`` or Philox); sub-env
        0's trail restarts with it."""
        self._reset_rows(mask, overrides, keep)
        if self.render_mode is not None and mask[0]:
            self._trail.clear()
            self._trail.append(self._trail_point())

    def set_state(self, state: Any) -> Any:
        """Replace the physical states ((N, dim) or one (dim,) for all, validated like the reset
        option ``state``); times and episode parameters are kept. Returns the observations."""
        self._require_reset()
        cfg, host = self._cfg, _validate.host_array(state, "state")
        checked = episode_start.validate_state(cfg, host, self.num_envs, self._tolerance)
        with self._step_context():
            self._set_state(state, checked, episode_start.cable_taut(cfg, checked, self._tolerance))
        return self._observation()

    # -- step --------------------------------------------------------------------------------------
    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """One control period of every sub-env, with Gymnasium's autoreset (``autoreset_mode``)."""
        if self._params is None:  # (set with the state at the first reset; an engine may build _state on reading)
            raise RuntimeError("call reset() before step()")
        a = self._action_rows(actions)
        mode = self.autoreset_mode
        pending = self._needs_reset
        pending_host = self._host(pending)
        any_pending = bool(pending_host.any())
        if mode == AutoresetMode.DISABLED and any_pending:
            raise RuntimeError(f"sub-env(s) {np.flatnonzero(pending_host).tolist()} ended and autoreset is "
                               "DISABLED: call reset(options={'reset_mask': mask}) before stepping them again")
        fresh = pending if mode == AutoresetMode.NEXT_STEP and any_pending else None
        final = None
        with self._step_context():
            if fresh is not None:
                # The sub-envs that ended at the previous step start their next episode now, drawn
                # before this period's kicks (the single env's order: reset(), then step()); they
                # keep their fresh state in the step and report its first observation.
                self._reset(pending_host, {}, pending)
            kicks = self._random_kicks(None if fresh is None else ~pending_host) if self._has_random_kicks else None
            obs, reward, terminated, truncated, done, info = self._transition(a, kicks, fresh)
            if self.render_mode is not None:
                self._trail.append(self._trail_point())
            if mode != AutoresetMode.SAME_STEP:
                self._needs_reset = done
            elif bool(done.any()):
                final = self._final_info(obs, info, done)
                self._reset(self._host(done), {}, done)
                obs, info = self._observe_fresh_rows(done, obs, info)
        info = self._with_masks(self._publish_info(info), self._all_rows)
        if final is not None:
            info.update(final)
        self._obs = obs
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, info

    def _random_kicks(self, stepping: np.ndarray | None) -> tuple:
        """This period's random kicks (kicked mask, load Δv rows, quad Δv rows) in the engine's
        arrays, drawn for the rows `stepping` (None: all) by the draw source (``episode_draws``)."""
        # Only a counter-based source reads the step counters (in the numpy engine's row mode,
        # reading them writes the (N,) arrays from the float rows).
        step = self._state.step if self._draws.reads_step else None
        kicked, load_dv, quad_dv = self._draws.kicks(self.np_random, step, stepping)
        return (self._engine_mask(kicked), tuple(self._engine_rows(c) for c in load_dv.T),
                tuple(self._engine_rows(c) for c in quad_dv.T))

    def _final_info(self, obs: Any, info: dict[str, Any], done: Any) -> dict[str, Any]:
        """SAME_STEP's ``final_obs`` and ``final_info`` (the ended rows' last observation and info,
        with ``_key`` masks `done`), taken before those rows are reset."""
        masks = self._masks(done, ("_final_obs", "_final_info"))
        return {"final_obs": self._final_observations(obs, done), "_final_obs": masks["_final_obs"],
                "final_info": self._with_masks(self._publish_info(info, final=True), done),
                "_final_info": masks["_final_info"]}

    def _masks(self, mask: Any, keys: tuple[str, ...]) -> dict[str, Any]:
        """Gymnasium's ``_key`` masks: `mask` under each of `keys` (one shared array)."""
        return dict.fromkeys(keys, mask)

    def _with_masks(self, info: dict[str, Any], mask: Any) -> dict[str, Any]:
        """`info` with a ``_key`` mask for each of its keys."""
        return {**info, **dict.fromkeys(self._mask_keys, mask)}

    # -- rendering and closing ---------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """Draw sub-env 0 (see :mod:`slungload_gym.render`)."""
        if self.render_mode is None:
            return None
        self._require_reset()
        self._open_renderer()
        x = self._host(self.state[0]).astype(np.float64)
        p_ref = self._host(self.reference()[0][0])
        r = x[12:15] if self._cfg.lagged else None
        frame = self._renderer.draw(x[0:3], x[6:9], r, p_ref, np.array(self._trail), float(self.time[0]))
        return frame if self.render_mode == "rgb_array" else None

    def close_extras(self, **kwargs: Any) -> None:
        self._close_renderer()

    # -- the engine's own -------------------------------------------------------------------------
    def _allocate(self) -> None:
        """Create the state, episode parameters and observations of N sub-envs (first reset)."""
        raise NotImplementedError

    def _reset_rows(self, mask: np.ndarray, overrides: Mapping[str, np.ndarray], keep: Any) -> None:
        """Draw new episodes for the rows of `mask` (host; `keep` the engine's) and write them."""
        raise NotImplementedError

    def _observe_reset(self, mask: np.ndarray, keep: Any, given_state: Any) -> tuple[Any, dict[str, Any]]:
        """The observations and info (with ``_key`` masks `keep`) after a reset of the rows of
        `mask`; `given_state` is the ``state`` option as the caller gave it."""
        raise NotImplementedError

    def _set_state(self, given: Any, checked: np.ndarray, taut: np.ndarray | None) -> None:
        """Make `given` (validated as `checked` (N, D), cable phase `taut`) the physical state
        (after the hybrid cable's boundary jerk) and observe it."""
        raise NotImplementedError

    def _action_rows(self, actions: Any) -> Any:
        """The actions (N, 3), validated (shape, finite), as three (N,) rows of the engine."""
        raise NotImplementedError

    def _transition(self, actions: Any, kicks: tuple | None, fresh: Any) -> tuple:
        """One evaluation of ``functional.step`` on every row (the rows `fresh`, just reset, keep
        their state and report it with reward 0 and flags False): (observations, rewards,
        terminated, truncated, done, info without masks)."""
        raise NotImplementedError

    def _observe_fresh_rows(self, rows: Any, obs: Any, info: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        """`obs` and `info` with the rows `rows` (just reset) observed afresh (SAME_STEP)."""
        raise NotImplementedError

    def _publish_info(self, info: dict[str, Any], final: bool = False) -> dict[str, Any]:
        """The info of :meth:`_transition` as returned (`final`: kept as ``final_info``)."""
        raise NotImplementedError

    def _final_observations(self, obs: Any, done: Any) -> Any:
        """SAME_STEP's ``info["final_obs"]`` from the observations before the reset."""
        raise NotImplementedError

    def _observation(self) -> Any:
        """The current observations as reset, step and set_state return them."""
        raise NotImplementedError

    def _trail_point(self) -> np.ndarray:
        """Sub-env 0's load position p on the host (the rendered trail)."""
        raise NotImplementedError

    # -- the engine's own: conversions -------------------------------------------------------------
    def _engine_mask(self, mask: np.ndarray) -> Any:
        """A host bool mask (N,) as the engine's."""
        raise NotImplementedError

    def _engine_rows(self, rows: np.ndarray) -> Any:
        """Host float values (N,) as the engine's rows."""
        raise NotImplementedError

    def _host(self, value: Any) -> np.ndarray:
        """An engine array as a numpy array."""
        raise NotImplementedError

    def _public(self, rows: Any) -> Any:
        """Episode rows as an accessor returns them."""
        raise NotImplementedError

    def _step_context(self) -> Any:
        """The context every step and reset runs in."""
        raise NotImplementedError
