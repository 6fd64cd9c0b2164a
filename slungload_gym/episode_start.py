"""The episode start: reset options, a user-given state's validation, the hybrid cable's phase
at reset, and the random draw of each episode.

Every function takes the :class:`~slungload_gym.config.EnvConfig` and works on batched numpy
with n rows (the single environment calls it with n = 1, so a vector env of one sub-env seeded
like a single env draws the same episode). The engines turn the result into their own
:class:`~slungload_gym.functional.EpisodeParams` and :class:`~slungload_gym.functional.EpisodeState`.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from . import _validate, dynamics
from ._hybrid import MIN_LENGTH_RATIO
from ._kernel import join, project_components
from ._ops import ARRAY_OPS
from ._validate import MASS_RANGE, MAX_POSITION, MAX_RATE, MAX_SPEED, real_array
from .functional import MANIFOLD_TOLERANCE

__all__ = ["RESET_OPTION_KEYS", "parse_options", "known_options_and_mass", "option_rows", "validate_state", "cable_taut",
           "sample_episodes", "draw_parameters", "target_rows"]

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

    # Random start about the reference at t = 0.
    ranges = config.initial_ranges
    offset = rng.uniform(-1.0, 1.0, size=(n, 3)) * ranges.position
    angles = rng.uniform(-1.0, 1.0, size=(n, 2)) * ranges.swing
    load_velocity = rng.uniform(-1.0, 1.0, size=(n, 3)) * ranges.velocity
    swing_velocity = rng.uniform(-1.0, 1.0, size=(n, 3)) * ranges.velocity
    if "state" in overrides:
        x = overrides["state"].copy()
    else:
        x = _start_state(config, task_params, mass, offset, angles, load_velocity, swing_velocity)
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


def _start_state(config: Any, task_params: np.ndarray, mass: np.ndarray, offset: np.ndarray, angles: np.ndarray,
                 load_velocity: np.ndarray, swing_velocity: np.ndarray) -> np.ndarray:
    """The initial states (n, state_dim): the load at the reference plus `offset`, moving with
    the reference plus `load_velocity`; the cable at the swing `angles` (φ, θ) of (8), the quad
    moving relative to the load with `swing_velocity`'s component across the cable; r = e3
    under the lag; projected onto Ω_x with the episode's load `mass`."""
    # Component arithmetic (this runs at every autoreset of the vector env).
    n = len(mass)
    p_ref, v_ref = config.task.reference(np.zeros(n), tuple(np.asarray(task_params, dtype=np.float64).T), ARRAY_OPS)
    phi, theta = angles[:, 0], angles[:, 1]
    cos_phi = np.cos(phi)
    direction = (cos_phi * np.sin(theta), -np.sin(phi), cos_phi * np.cos(theta))  # n̂ of (8)
    sv = swing_velocity.T
    radial = sv[0] * direction[0] + sv[1] * direction[1] + sv[2] * direction[2]
    L = config.params.cable_length
    load_pos = [p_ref[i] + offset[:, i] for i in range(3)]
    v = [v_ref[i] + load_velocity[:, i] for i in range(3)]
    components = (*load_pos, *v, *[load_pos[i] + L * direction[i] for i in range(3)],
                  *[v[i] + (sv[i] - radial * direction[i]) for i in range(3)])
    if config.lagged:
        components += (0.0, 0.0, 1.0)  # r starts at e3, the hover thrust direction
    return join(project_components(components, config.params.quad_mass, mass, L), (n,))
