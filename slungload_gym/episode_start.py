"""The episode start: reset options, a user-given state's validation, the hybrid cable's phase
at reset, and the random draw of each episode and of the random kicks.

Every function takes the :class:`~slungload_gym.config.EnvConfig` and works on batched rows,
n of them (the single environment calls it with n = 1, so a vector env of one sub-env seeded
like a single env draws the same episode). The engines turn the result into their own
:class:`~slungload_gym.functional.EpisodeParams` and :class:`~slungload_gym.functional.EpisodeState`.

The draws come from a draw source chosen by ``episode_draws`` (:func:`episode_draws`):
:class:`LegacyDraws` (v1) draws from the env's ``np_random`` in one fixed order on the host
(:func:`sample_episodes`, numpy); :class:`CounterDraws` (v2) draws with Philox4x32-10
(:mod:`.counter_rng`), episode k of a row a pure function of (its key, k) computed on the
engine's namespace (numpy, or torch on its device) by :func:`counter_episodes` and
:func:`counter_kicks`, with v1's distributions.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from . import _validate, counter_rng, dynamics
from ._hybrid import MIN_LENGTH_RATIO
from ._kernel import join, project_components
from ._ops import ARRAY_OPS, torch_ops
from ._validate import MASS_RANGE, MAX_POSITION, MAX_RATE, MAX_SPEED, real_array
from .functional import MANIFOLD_TOLERANCE

__all__ = ["RESET_OPTION_KEYS", "parse_options", "known_options_and_mass", "option_rows", "validate_state", "cable_taut",
           "sample_episodes", "draw_parameters", "target_rows", "counter_episodes", "counter_kicks", "LegacyDraws",
           "CounterDraws", "episode_draws", "EPISODE_UNIFORMS", "KICK_BLOCKS"]

RESET_OPTION_KEYS = ("state", "target", "load_mass", "attitude_gain")


def parse_options(config: Any, options: Mapping[str, Any] | None, n: int, extra_keys: Sequence[str] = (),
                  tolerance: float = MANIFOLD_TOLERANCE) -> dict[str, np.ndarray]:
    """Validate reset options for n environments; each value broadcast to n rows (a state on
    Ω_x within `tolerance`, the engine dtype's)."""
    options, out = known_options_and_mass(options, n, RESET_OPTION_KEYS + tuple(extra_keys))
    if options.get("attitude_gain") is not None:
        if not config.lagged:
            raise ValueError("reset option attitude_gain needs an environment built with attitude_gain "
                             "(the observation size is fixed at construction)")
        gain = option_rows(options["attitude_gain"], n, (), "attitude_gain")
        if not np.all((gain > 0.0) & (gain <= MAX_RATE)):
            raise ValueError(f"reset option attitude_gain must lie in (0, {MAX_RATE:g}], "
                             f"got {options['attitude_gain']!r}")
        out["attitude_gain"] = gain
    if options.get("target") is not None:
        out["target"] = target_rows(config.task, options["target"], n)
    if options.get("state") is not None:
        out["state"] = validate_state(config, options["state"], n, tolerance)
    return out


def known_options_and_mass(options: Mapping[str, Any] | None, n: int, allowed: Sequence[str]
                           ) -> tuple[Mapping[str, Any], dict[str, np.ndarray]]:
    """The reset options checked to be a mapping of `allowed` keys, and the rows parsed so far:
    ``load_mass`` (n,) within ``MASS_RANGE`` where given (shared by the single and team envs)."""
    options = _validate.mapping(options, "reset options")
    unknown = [key for key in options if key not in allowed]
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; allowed keys are {list(allowed)}")
    out: dict[str, np.ndarray] = {}
    if options.get("load_mass") is not None:
        mass = option_rows(options["load_mass"], n, (), "load_mass")
        if not np.all((mass >= MASS_RANGE[0]) & (mass <= MASS_RANGE[1])):
            raise ValueError(f"reset option load_mass must lie in [{MASS_RANGE[0]:g}, {MASS_RANGE[1]:g}] kg, "
                             f"got {options['load_mass']!r}")
        out["load_mass"] = mass
    return options, out


def target_rows(task: Any, target: Any, n: int) -> np.ndarray:
    """The reset option ``target`` as (n, 3) rows within ±MAX_POSITION, for a task that has one."""
    if not task.supports_target:
        raise ValueError(f"reset option 'target' is not supported by the {task.name!r} task")
    rows = option_rows(target, n, (3,), "target")
    if np.any(np.abs(rows) > MAX_POSITION):
        raise ValueError(f"reset option target must lie within ±{MAX_POSITION:g} m, got {target!r}")
    return rows


def option_rows(value: Any, n: int, shape: tuple[int, ...], name: str) -> np.ndarray:
    """The reset option `name`, of one row's `shape` or n rows of it, as a fresh (n, *shape) array."""
    arr = real_array(value, f"reset option {name}")
    if arr.shape == shape:
        arr = np.broadcast_to(arr, (n,) + shape)
    elif arr.shape != (n,) + shape:
        raise ValueError(f"reset option {name} must have shape {shape} or {(n,) + shape}, got {arr.shape}")
    return np.array(arr)


def validate_state(config: Any, state: Any, n: int, tolerance: float = MANIFOLD_TOLERANCE) -> np.ndarray:
    """A user-given physical state (dim,) or (n, dim) -> (n, state_dim), checked on Ω_x
    within `tolerance` (:func:`~slungload_gym.functional.manifold_tolerance` of the engine's dtype).

    With the attitude lag a 12-dimensional state gets r = e3 appended. With the hybrid cable a
    full-length cable may move radially: its bodies separate (it jerks at reset) or close (it
    is slack), so only its length is checked.
    """
    x = _state_rows(config, state, n)
    params = config.params
    residuals = dynamics.manifold_residuals(x, params)
    length = np.abs(residuals["cable_length"])
    if config.hybrid:
        # A slack cable (|P − p| < L) may have any relative velocity; a taut one lies on Ω_x.
        slack = residuals["cable_length"] < -tolerance
        length = np.where(slack, 0.0, length)
        residuals = dict(residuals, cable_velocity=np.zeros(n))
        d = x[:, 6:9] - x[:, 0:3]
        if np.any(np.linalg.norm(d, axis=1) < MIN_LENGTH_RATIO * params.cable_length):
            raise ValueError(f"state has |P - p| < {MIN_LENGTH_RATIO}·L: the load touches the quad")
    if np.any(length > tolerance):
        raise ValueError(f"state violates the cable length constraint |P - p| = L = {params.cable_length} "
                         f"(residual {length.max():.3g} m > {tolerance:.3g})")
    speed = np.abs(residuals["cable_velocity"])
    if np.any(speed > tolerance):
        raise ValueError(f"state violates the cable velocity constraint (P - p)ᵀ(V - v) = 0 "
                         f"(residual {speed.max():.3g} m²/s > {tolerance:.3g})")
    if config.lagged and np.any(np.abs(residuals["thrust_direction_norm"]) > tolerance):
        raise ValueError("state violates the thrust direction constraint |r| = 1")
    n_z = (x[:, 8] - x[:, 2]) / params.cable_length
    if config.hybrid:
        n_z = (x[:, 8] - x[:, 2]) / np.linalg.norm(x[:, 6:9] - x[:, 0:3], axis=1)
    if np.any(n_z <= 0.0):
        raise ValueError("state has the load at or above the quad: n_z <= 0 is outside the angle chart (E2)")
    return x


def _state_rows(config: Any, state: Any, n: int) -> np.ndarray:
    """A user-given state as n fresh rows of (p, v, P, V[, r]), its shape and its positions and
    velocities checked, r = e3 appended to a 12-dimensional state under the attitude lag."""
    x = real_array(state, "state")
    allowed = (12, 15) if config.lagged else (12,)
    if x.ndim not in (1, 2) or x.shape[-1] not in allowed or (x.ndim == 2 and x.shape[0] != n):
        raise ValueError(f"state must have shape ({' or '.join(map(str, allowed))},) or (num_envs={n}, dim), "
                         f"got {x.shape}")
    x = np.array(np.broadcast_to(x, (n, x.shape[-1])))
    if np.any(np.abs(x[:, [0, 1, 2, 6, 7, 8]]) > MAX_POSITION):
        raise ValueError(f"state positions must lie within ±{MAX_POSITION:g} m")
    if np.any(np.abs(x[:, [3, 4, 5, 9, 10, 11]]) > MAX_SPEED):
        raise ValueError(f"state velocities must lie within ±{MAX_SPEED:g} m/s")
    if config.lagged and x.shape[-1] == 12:
        x = np.concatenate([x, np.tile([0.0, 0.0, 1.0], (n, 1))], axis=1)
    return x


def cable_taut(config: Any, x: np.ndarray, tolerance: float = MANIFOLD_TOLERANCE) -> np.ndarray | None:
    """The hybrid cable's phase of states (n, dim): taut where |P − p| = L (within
    `tolerance`) unless the bodies close ((P − p)ᵀ(V − v) < −tolerance: slack at once), slack
    where shorter; None for the taut model."""
    if not config.hybrid:
        return None
    x = np.asarray(x)
    d, w = x[:, 6:9] - x[:, 0:3], x[:, 9:12] - x[:, 3:6]
    closing = np.sum(d * w, axis=1) < -tolerance
    return (np.linalg.norm(d, axis=1) >= config.params.cable_length - tolerance) & ~closing


def sample_episodes(config: Any, rng: np.random.Generator, n: int, overrides: Mapping[str, np.ndarray]
                    ) -> dict[str, Any]:
    """Draw n episodes: load mass, attitude gain, task parameters and the initial state.

    The draws happen in this order whatever the overrides, so options never shift the random
    stream. Returns numpy arrays with n rows (attitude_gain None without the lag).
    """
    mass, gain, task_params = draw_parameters(config, rng, (n,), config.params.load_mass, overrides)

    # Random start about the reference at t = 0: per episode U(−1, 1) for the offset (3), the
    # swing angles (2), the load velocity (3) and the swing velocity (3), in this order. One draw
    # of 11·n values gives the same stream as a draw of each (n, k) block in turn (row-major).
    ranges = config.initial_ranges
    unit = rng.uniform(-1.0, 1.0, size=11 * n)
    offset = unit[:3 * n].reshape(n, 3) * ranges.position
    angles = unit[3 * n:5 * n].reshape(n, 2) * ranges.swing
    load_velocity = unit[5 * n:8 * n].reshape(n, 3) * ranges.velocity
    swing_velocity = unit[8 * n:].reshape(n, 3) * ranges.velocity
    if "state" in overrides:
        x = overrides["state"].copy()
    else:
        x = _start_state(config, tuple(np.asarray(task_params, dtype=np.float64).T), mass, tuple(offset.T),
                         tuple(angles.T), tuple(load_velocity.T), tuple(swing_velocity.T), ARRAY_OPS)
    return {"load_mass": mass, "attitude_gain": gain, "task_params": task_params, "state": x}


def draw_parameters(config: Any, rng: np.random.Generator, gain_shape: tuple[int, ...], fixed_mass: float,
                    overrides: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The episodes' load masses (n,), attitude gains (`gain_shape`, whose first axis is n;
    None without the lag) and task parameters, drawn in this order whatever the overrides (each
    override replaces its draw), for the single and the team envs alike; `fixed_mass` is the
    load mass when ``config.load_mass_spec`` is no (low, high) range."""
    n = gain_shape[0]
    mass = _draw(rng, config.load_mass_spec, fixed_mass, (n,))
    if "load_mass" in overrides:
        mass = overrides["load_mass"].copy()
    gain = None
    if config.lagged:
        gain = _draw(rng, config.attitude_gain_spec, config.attitude_gain_spec, gain_shape)
        if "attitude_gain" in overrides:
            gain = overrides["attitude_gain"].copy()
    task_params = config.task.sample_params(rng, n)
    if "target" in overrides:
        task_params = config.task.with_target(task_params, overrides["target"])
    return mass, gain, task_params


def _draw(rng: np.random.Generator, spec: Any, fixed: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Values of `shape`: uniform over a (low, high) `spec`, else `fixed` repeated."""
    return rng.uniform(spec[0], spec[1], size=shape) if isinstance(spec, tuple) else np.full(shape, fixed)


def _start_state(config: Any, q: tuple, mass: Any, offset: tuple, angles: tuple, load_velocity: tuple,
                 swing_velocity: tuple, ops: Any) -> Any:
    """The initial states (n, state_dim) on ``ops``' namespace, from components ((n,) rows):
    the load at the reference (task parameters `q`) plus `offset`, moving with the reference
    plus `load_velocity`; the cable at the swing `angles` (φ, θ) of (8), the quad moving
    relative to the load with `swing_velocity`'s component across the cable; r = e3 under the
    lag; projected onto Ω_x with the episode's load `mass`."""
    # Component arithmetic (this runs at every autoreset of the vector env).
    n = mass.shape[0]
    p_ref, v_ref = config.task.reference(0.0 * mass, q, ops)  # t = 0 (mass > 0: +0.0), rows like mass's
    phi, theta = angles
    cos_phi = ops.cos(phi)
    direction = (cos_phi * ops.sin(theta), -ops.sin(phi), cos_phi * ops.cos(theta))  # n̂ of (8)
    sv = swing_velocity
    radial = sv[0] * direction[0] + sv[1] * direction[1] + sv[2] * direction[2]
    L = config.params.cable_length
    load_pos = [p_ref[i] + offset[i] for i in range(3)]
    v = [v_ref[i] + load_velocity[i] for i in range(3)]
    components = (*load_pos, *v, *[load_pos[i] + L * direction[i] for i in range(3)],
                  *[v[i] + (sv[i] - radial * direction[i]) for i in range(3)])
    if config.lagged:
        components += (0.0, 0.0, 1.0)  # r starts at e3, the hover thrust direction
    return join(project_components(components, config.params.quad_mass, mass, L), (n,))


# -- where the draws come from (``episode_draws``) ----------------------------------------------
# The counter-based episode start: one uniform draw of EPISODE_UNIFORMS values per episode
# (stream STREAM_INITIAL_STATE), each quantity in its fixed slots whatever the configuration
# (the task's: tasks.TASK_UNIFORMS of them), so that no option shifts another quantity's draw.
_SLOTS = {"load_mass": (0,), "attitude_gain": (1,), "task": (2, 3, 4), "offset": (5, 6, 7), "angles": (8, 9),
          "load_velocity": (10, 11, 12), "swing_velocity": (13, 14, 15)}
EPISODE_UNIFORMS = 16
# Philox blocks per control period of the random kicks (stream STREAM_KICKS, from block
# KICK_BLOCKS·step): one of 2 uniforms (kick or not, load or quad), two of normals (Δv).
KICK_BLOCKS = 3
KICK_WINDOW = 64  # control periods of kicks the single env draws at once


def counter_episodes(config: Any, key: tuple[Any, Any], sub_env: Any, episode: Any,
                     overrides: Mapping[str, np.ndarray], words: Any, ops: Any) -> dict[str, Any]:
    """The episodes of rows with Philox `key` (two word rows), `sub_env` and `episode` indices:
    a pure function of them, computed on ``ops``' namespace (`words` its
    :class:`~slungload_gym.counter_rng.WordBackend`), in float64, with the distributions of
    :func:`sample_episodes`; `overrides` (host rows) replace their draws. Same dict as
    :func:`sample_episodes`, arrays of ``ops``' namespace."""
    unit = counter_rng.uniform(key, sub_env, episode, EPISODE_UNIFORMS, stream=counter_rng.STREAM_INITIAL_STATE,
                               backend=words)

    def signed(name: str, scale: float) -> tuple:  # U(−1, 1)·scale per slot, as sample_episodes draws it
        return tuple((-1.0 + 2.0 * unit[:, slot]) * scale for slot in _SLOTS[name])

    def given(name: str) -> Any:
        return ops.xp.asarray(overrides[name], dtype=ops.xp.float64, device=ops.device)

    n = unit.shape[0]
    mass = given("load_mass") if "load_mass" in overrides else \
        _from_unit(config.load_mass_spec, config.params.load_mass, unit[:, 0])
    gain = None
    if config.lagged:
        gain = given("attitude_gain") if "attitude_gain" in overrides else \
            _from_unit(config.attitude_gain_spec, config.attitude_gain_spec, unit[:, 1])
    q = config.task.params_from_unit(tuple(unit[:, slot] for slot in _SLOTS["task"]), ops)
    if "target" in overrides:
        target = given("target")
        q = (target[:, 0], target[:, 1], target[:, 2]) + q[3:]
    ranges = config.initial_ranges
    if "state" in overrides:
        x = given("state")
    else:
        x = _start_state(config, q, mass, signed("offset", ranges.position), signed("angles", ranges.swing),
                         signed("load_velocity", ranges.velocity), signed("swing_velocity", ranges.velocity), ops)
    task_params = join(q, (n,)) if q else ops.xp.zeros((n, 0), dtype=ops.xp.float64, device=ops.device)
    return {"load_mass": mass, "attitude_gain": gain, "task_params": task_params, "state": x}


def _from_unit(spec: Any, fixed: Any, unit: Any) -> Any:
    """U(low, high) from unit values over a (low, high) `spec` (numpy's formula), else `fixed`."""
    return spec[0] + (spec[1] - spec[0]) * unit if isinstance(spec, tuple) else fixed + 0.0 * unit


def counter_kicks(config: Any, key: tuple[Any, Any], sub_env: Any, episode: Any, step: Any, words: Any,
                  ops: Any, stepping: Any = None, compact: bool = False) -> tuple[Any, Any, Any]:
    """The random kicks of the control period `step` (integer rows) of rows with Philox `key`,
    `sub_env` and `episode`: (kicked (n,), load Δv (n, 3), quad Δv (n, 3)), a pure function of
    them with the distribution of :meth:`~slungload_gym.disturbances.Disturbances.sample_random_kicks`
    (a kick with probability 1 − exp(−rate·dt), on the load or the quad with probability ½,
    Δv ~ N(0, scale² I)); none where the row mask `stepping` is False.

    ``compact=False``: one Philox call for every row, no host decision (what a compiled step
    can include). ``compact=True`` (eager engines): the normals only of the kicked rows, gathered
    by index (the same values; a third of the words when few rows are kicked).
    """
    disturbances = config.disturbances
    xp, first = ops.xp, step * KICK_BLOCKS
    probability, scale = disturbances.random_kick_probability(config.dt), disturbances.random_impulse_scale
    if compact:
        unit = counter_rng.uniform(key, sub_env, episode, 2, stream=counter_rng.STREAM_KICKS, first_block=first,
                                   backend=words)
        kicked = unit[:, 0] < probability
        kicked = kicked if stepping is None else kicked & stepping
        index = xp.nonzero(kicked)[0]
        dv = xp.zeros((kicked.shape[0], 3), dtype=xp.float64, device=ops.device)
        if index.shape[0]:
            def rows(values: Any) -> Any:
                return xp.take(xp.broadcast_to(values, kicked.shape), index, axis=0)

            dv[index] = counter_rng.normal(tuple(rows(word) for word in key), rows(sub_env), rows(episode), 3,
                                           stream=counter_rng.STREAM_KICKS, first_block=rows(first) + 1,
                                           backend=words) * scale
    else:
        unit, normal = counter_rng.uniform_and_normal(key, sub_env, episode, 2, 3, stream=counter_rng.STREAM_KICKS,
                                                      first_block=first, backend=words)
        kicked = unit[:, 0] < probability
        kicked = kicked if stepping is None else kicked & stepping
        dv = xp.where(kicked[:, None], normal * scale, 0.0)
    on_load = unit[:, 1:2] < 0.5
    return kicked, xp.where(on_load, dv, 0.0), xp.where(on_load, 0.0, dv)


class LegacyDraws:
    """``episode_draws="legacy"`` (the v1 ids): episodes and kicks drawn from the env's
    ``np_random`` in one fixed order, on the host (a vector env's rows share one stream)."""

    reads_step = False  # kicks() ignores the step counters

    def __init__(self, config: Any, n: int) -> None:
        self.config, self.n = config, n

    def seed(self, np_random: np.random.Generator, seed: int | None, mask: np.ndarray) -> None:
        """Nothing to do: Gymnasium has seeded ``np_random``."""

    def episodes(self, np_random: np.random.Generator, mask: np.ndarray, overrides: Mapping[str, np.ndarray]
                 ) -> dict[str, Any]:
        """New episodes for the rows of the host mask `mask` (:func:`sample_episodes`)."""
        return sample_episodes(self.config, np_random, int(np.count_nonzero(mask)), overrides)

    def kicks(self, np_random: np.random.Generator, step: Any, stepping: np.ndarray | None) -> tuple | None:
        """This period's random kicks of every row (only the host mask `stepping` draws)."""
        return self.config.disturbances.sample_random_kicks(np_random, self.n, self.config.dt, stepping)


class CounterDraws:
    """``episode_draws="counter"`` (the v2 ids): Philox4x32-10 draws (:mod:`.counter_rng`).

    Row i holds a key, a sub-env index and its episode index k; episode k of row i and the kicks
    of its control period t are pure functions of (key, sub-env, k[, t]), computed with integer
    array operations on the engine's namespace (numpy, or torch on `device`), so they do not
    depend on N, on the other rows or on when each resets. ``reset(seed=s)`` gives row i the key
    of seed s + i (:func:`~slungload_gym.counter_rng.keys_from_seeds`; a single env seeded s + i
    gets the same from its ``np_random``: :func:`~slungload_gym.counter_rng.key_from_generator`)
    and episode 0; a first reset without a seed gives every row the key of ``np_random``
    (Gymnasium's fresh entropy) and sub-env index i; every further reset of a row is its next
    episode.
    """

    reads_step = True  # kicks() draws from each row's step counter

    def __init__(self, config: Any, n: int, device: Any = None) -> None:
        self.config, self.n, self.device = config, n, device
        self._bind()
        xp = self.ops.xp
        zeros = xp.zeros(n, dtype=xp.int64, device=device)
        self.key, self.sub_env, self.episode, self.seeded = (zeros, zeros), zeros, zeros - 1, False
        self._window: tuple | None = None  # (first step, kicks) of the single env's current window
        self._word_table: Any = None  # word_table()'s

    def _bind(self) -> None:
        if self.device is None:
            self.words, self.ops = counter_rng.NUMPY_WORDS, ARRAY_OPS
        else:  # no range checks: they would synchronise with the device at every draw
            self.words, self.ops = counter_rng.torch_words(self.device, check_values=False), torch_ops(self.device)

    def __getstate__(self) -> dict[str, Any]:
        return {key: value for key, value in self.__dict__.items() if key not in ("words", "ops")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind()

    def _mask(self, mask: np.ndarray) -> Any:
        return self.ops.xp.asarray(mask, device=self.device)

    def _take(self, values: Any, index: Any) -> Any:
        return self.ops.xp.take(values, index, axis=0)

    def seed(self, np_random: np.random.Generator, seed: int | None, mask: np.ndarray) -> None:
        """New keys for the rows of the host mask `mask` at a reset with `seed` (or the first)."""
        if seed is None and self.seeded:
            return
        xp = self.ops.xp
        if seed is None:  # one key (the generator's entropy), rows told apart by their sub-env index
            key = tuple(xp.full(self.n, word, dtype=xp.int64, device=self.device)
                        for word in counter_rng.key_from_generator(np_random))
            sub_env = xp.arange(self.n, dtype=xp.int64, device=self.device)
        else:
            key = tuple(xp.astype(word, xp.int64) for word in counter_rng.keys_from_seeds(seed, self.n,
                                                                                          backend=self.words))
            sub_env = xp.zeros(self.n, dtype=xp.int64, device=self.device)
        rows = self._mask(mask)
        self.key = tuple(xp.where(rows, new, old) for new, old in zip(key, self.key))
        self.sub_env = xp.where(rows, sub_env, self.sub_env)
        self.episode = xp.where(rows, -1, self.episode)  # the reset that follows draws episode 0
        self.seeded, self._window, self._word_table = True, None, None

    def word_table(self) -> Any:
        """The rows' key words and sub-env indices as one (3, n) int64 table (kept until the next
        seeding): what a compiled one-graph step takes (:mod:`slungload_gym.torch_program`)."""
        if self._word_table is None:
            self._word_table = self.ops.xp.stack([*self.key, self.sub_env])
        return self._word_table

    def advance(self, episode: Any) -> None:
        """Make `episode` (n,) the rows' episode indices (a one-graph step drew the next episodes)."""
        self.episode, self._window = episode, None

    def episodes(self, np_random: np.random.Generator, mask: np.ndarray, overrides: Mapping[str, np.ndarray]
                 ) -> dict[str, Any]:
        """The next episode of each row of the host mask `mask` (:func:`counter_episodes`)."""
        xp = self.ops.xp
        self.episode = xp.where(self._mask(mask), self.episode + 1, self.episode)
        self._window = None
        index = xp.asarray(np.flatnonzero(mask), device=self.device)
        key = tuple(self._take(word, index) for word in self.key)
        return counter_episodes(self.config, key, self._take(self.sub_env, index), self._take(self.episode, index),
                                overrides, self.words, self.ops)

    def kicks(self, np_random: np.random.Generator, step: Any, stepping: np.ndarray | None) -> tuple:
        """The kicks of every row's control period `step` (its step counter; an int for one row),
        none where the host mask `stepping` is False (:func:`counter_kicks`)."""
        xp = self.ops.xp
        if self.n == 1 and stepping is None and isinstance(step, int):  # the single env: a window at a time
            return self._window_kicks(step)
        step = xp.astype(xp.asarray(step, device=self.device), xp.int64)
        return counter_kicks(self.config, self.key, self.sub_env, self.episode, step, self.words, self.ops,
                             None if stepping is None else self._mask(stepping), compact=True)

    def _window_kicks(self, step: int) -> tuple:
        """One row's kicks of period `step`, drawn for KICK_WINDOW periods at once (the same
        values: each period's draw is a pure function of its counter)."""
        start = step - step % KICK_WINDOW
        if self._window is None or self._window[0] != start:
            steps = self.ops.xp.arange(start, start + KICK_WINDOW, dtype=self.ops.xp.int64, device=self.device)
            self._window = (start, counter_kicks(self.config, self.key, self.sub_env, self.episode, steps, self.words,
                                                 self.ops, compact=True))
        row = step - start
        return tuple(values[row:row + 1] for values in self._window[1])


def episode_draws(config: Any, n: int, device: Any = None) -> LegacyDraws | CounterDraws:
    """The draw source of ``config.episode_draws`` for n rows (`device`: a torch device for the
    counter-based draws on torch; None: numpy)."""
    return CounterDraws(config, n, device) if config.episode_draws == "counter" else LegacyDraws(config, n)
