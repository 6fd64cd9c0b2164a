"""The environments' configuration, written once: every constructor option validated, the
action map, the observation bounds, reset-option parsing and episode sampling.

The step itself is :mod:`slungload_gym.functional` (pure, for every engine); reset-time work
(validation, sampling) is batched numpy with n rows. The single environment calls it with
n = 1, so a vector env of one sub-env seeded like a single env draws the same episode.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode

from . import _validate, dynamics
from ._validate import (CONTROL_PERIOD_RANGE, MASS_RANGE, MAX_POSITION, MAX_RATE, MAX_SPEED, MAX_SUBSTEPS,
                        MAX_WEIGHT, real_array)
from .control import PaperController, PaperGains
from .disturbances import Disturbances
from ._kernel import join, project_components
from ._validate import number as _number
from .dynamics import DEFAULT_SUBSTEPS, SlungLoadParams
from .functional import MANIFOLD_TOLERANCE, TERMINATION_REASONS, command
from ._hybrid import MIN_LENGTH_RATIO
from ._ops import ARRAY_OPS
from .tasks import Task, make_task

__all__ = [
    "EnvConfig",
    "RewardWeights",
    "TerminationLimits",
    "ForceBox",
    "InitialRanges",
    "TERMINATION_REASONS",
    "TERMINATION_CODES",
    "termination_name",
    "RESET_OPTION_KEYS",
    "OBSERVATION_SLICES",
    "OBSERVATION_SLICES_LAG",
    "observation_slices",
    "split_observation",
    "controller_force",
    "controller_integral_rate",
    "ConfigAccessors",
    "SubEnvAttributes",
    "parse_autoreset_mode",
]

# name -> code; info["termination"] holds the code (an integer, 0 = not terminated).
TERMINATION_CODES = {name or "none": code for code, name in enumerate(TERMINATION_REASONS)}


def termination_name(code: Any) -> str:
    """The reason's name ("" for 0) for a code from ``info["termination"]`` (an int or integer
    scalar); a name passes through unchanged."""
    if isinstance(code, str):
        return code
    value = int(code)
    if not 0 <= value < len(TERMINATION_REASONS):
        raise ValueError(f"termination code must lie in [0, {len(TERMINATION_REASONS)}), got {code!r}")
    return TERMINATION_REASONS[value]

RESET_OPTION_KEYS = ("state", "target", "load_mass", "attitude_gain")

OBSERVATION_SLICES = {
    "position_error": slice(0, 3),
    "velocity_error": slice(3, 6),
    "cable_direction": slice(6, 9),
    "relative_velocity": slice(9, 12),
}
OBSERVATION_SLICES_LAG = dict(OBSERVATION_SLICES, thrust_direction=slice(12, 15))
CABLE_MODELS = ("taut", "hybrid")

REWARD_TERMS = ("alive", "position", "velocity", "swing", "effort")



def controller_force(controller: PaperController, observation: Any, integral: Any) -> np.ndarray:
    """The paper's force (15) [N] from observations (..., 12|15) and ξ (...): the observation is
    enough for the law, given the controller's nominal parameters."""
    obs = np.asarray(observation, dtype=np.float64)
    s = OBSERVATION_SLICES
    return controller.force(obs[..., s["position_error"]], obs[..., s["velocity_error"]],
                            obs[..., s["cable_direction"]], obs[..., s["relative_velocity"]], integral)


def controller_integral_rate(controller: PaperController, observation: Any, integral: Any) -> np.ndarray:
    """ξ̇ of (15) (E6: −e_z) from observations (..., 12|15)."""
    obs = np.asarray(observation, dtype=np.float64)
    return controller.integral_rate(obs[..., OBSERVATION_SLICES["position_error"]], integral)


def observation_slices(lagged: bool, hybrid: bool = False) -> dict[str, slice]:
    """OBSERVATION_SLICES, with ``thrust_direction`` when the attitude lag is on and
    ``cable_length_ratio`` (|P − p|/L, last) with the hybrid cable."""
    slices = dict(OBSERVATION_SLICES_LAG if lagged else OBSERVATION_SLICES)
    if hybrid:
        end = 15 if lagged else 12
        slices["cable_length_ratio"] = slice(end, end + 1)
    return slices


def split_observation(obs: Any) -> dict[str, np.ndarray]:
    """Name the parts of an observation (..., 12), (..., 15) with the attitude lag, (..., 13)
    or (..., 16) with the hybrid cable; views into `obs`."""
    obs = np.asarray(obs)
    if obs.ndim == 0 or obs.shape[-1] not in (12, 13, 15, 16):
        raise ValueError(f"observation must have a last axis of size 12, 13, 15 or 16, got shape {obs.shape}")
    size = obs.shape[-1]
    return {name: obs[..., s] for name, s in observation_slices(size >= 15, size in (13, 16)).items()}


# ---------------------------------------------------------------------------------------------
# Constructor validation
# ---------------------------------------------------------------------------------------------


def _positive_or_range(value: Any, name: str, minimum: float | None, maximum: float
                       ) -> float | tuple[float, float]:
    """A positive number (a 0-d array too), or a (low, high) range with 0 < low <= high, within
    [minimum, maximum]."""
    if isinstance(value, (tuple, list)) or (isinstance(value, np.ndarray) and value.ndim > 0):
        if len(value) != 2:
            raise ValueError(f"{name} range must be (low, high), got {value!r}")
        low = _number(value[0], f"{name} low", positive=True, minimum=minimum, maximum=maximum)
        high = _number(value[1], f"{name} high", positive=True, minimum=minimum, maximum=maximum)
        if low > high:
            raise ValueError(f"{name} range must have low <= high, got {value!r}")
        return (low, high)
    return _number(value, name, positive=True, minimum=minimum, maximum=maximum)


def _pair(value: Any, name: str) -> tuple[Any, Any]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)) or np.ndim(value) == 0 \
            or len(value) != 2:
        raise ValueError(f"{name} must be a (low, high) pair, got {value!r}")
    return value[0], value[1]


@dataclass(frozen=True)
class RewardWeights:
    """The reward's weights: reward = alive_bonus·exp(−position·|e_p|² − velocity·|e_v|² −
    swing·(1 − n_z) − effort·|u − F̂e3|²/F̂²)."""

    position: float = 1.0
    velocity: float = 0.1
    swing: float = 1.0
    effort: float = 0.1
    alive_bonus: float = 1.0

    def __post_init__(self) -> None:
        for name, option in (("position", "position_weight"), ("velocity", "velocity_weight"),
                             ("swing", "swing_weight"), ("effort", "effort_weight")):
            object.__setattr__(self, name, _number(getattr(self, name), option, nonneg=True, maximum=MAX_WEIGHT))
        object.__setattr__(self, "alive_bonus", _number(self.alive_bonus, "alive_bonus", positive=True,
                                                        maximum=MAX_WEIGHT))


@dataclass(frozen=True)
class TerminationLimits:
    """The cable-angle and position-error limits of the termination."""

    max_cable_angle: float = math.radians(60.0)  # [rad]
    max_position_error: float = 3.0  # [m]

    def __post_init__(self) -> None:
        angle = _number(self.max_cable_angle, "max_cable_angle", positive=True)
        if angle > math.pi:
            raise ValueError(f"max_cable_angle must lie in (0, pi], got {self.max_cable_angle!r}")
        object.__setattr__(self, "max_cable_angle", angle)
        object.__setattr__(self, "max_position_error", _number(self.max_position_error, "max_position_error",
                                                               positive=True, maximum=MAX_POSITION))
        object.__setattr__(self, "min_cable_cos", math.cos(angle))
        object.__setattr__(self, "max_position_error_sq", self.max_position_error ** 2)


@dataclass(frozen=True)
class ForceBox:
    """The action map's box (the affine image of [−1, 1]³) in units of the nominal hover force F̂."""

    nominal_hover_force: float  # F̂ = (M + m̂)g [N]
    horizontal_ratio: float = 0.75
    vertical_ratio: tuple[float, float] = (0.05, 2.0)

    def __post_init__(self) -> None:
        horizontal = _number(self.horizontal_ratio, "horizontal_force_ratio", positive=True, maximum=1e3)
        low_value, high_value = _pair(self.vertical_ratio, "vertical_force_ratio")
        low = _number(low_value, "vertical_force_ratio low", positive=True, maximum=1e3)
        high = _number(high_value, "vertical_force_ratio high", positive=True, maximum=1e3)
        if low >= high:
            raise ValueError(f"vertical_force_ratio must have low < high, got {self.vertical_ratio!r}")
        F = float(self.nominal_hover_force)
        h = horizontal * F
        box_low, box_high = (-h, -h, low * F), (h, h, high * F)
        for name, value in (("horizontal_ratio", horizontal), ("vertical_ratio", (low, high)), ("low", box_low),
                            ("high", box_high),
                            ("offset", tuple(0.5 * (lo + hi) for lo, hi in zip(box_low, box_high))),
                            ("scale", tuple(0.5 * (hi - lo) for lo, hi in zip(box_low, box_high)))):
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class InitialRanges:
    """The random start: uniform ±position [m] per axis, ±swing [rad] per angle, ±velocity [m/s]."""

    position: float
    swing: float
    velocity: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _number(self.position, "initial_position_range", nonneg=True,
                                                     maximum=MAX_POSITION))
        swing = _number(self.swing, "initial_swing_range", nonneg=True)
        if swing >= 0.5 * math.pi:
            raise ValueError(f"initial_swing_range must be < pi/2 (angle chart), got {self.swing!r}")
        object.__setattr__(self, "swing", swing)
        object.__setattr__(self, "velocity", _number(self.velocity, "initial_velocity_range", nonneg=True,
                                                     maximum=MAX_SPEED))


class EnvConfig:
    """Every constructor option of the environments, validated, plus derived constants."""

    def __init__(
        self,
        *,
        params: SlungLoadParams | None = None,
        load_mass: float | tuple[float, float] | None = None,
        nominal_params: SlungLoadParams | None = None,
        attitude_gain: float | tuple[float, float] | None = None,
        task: str | Task = "hover",
        task_kwargs: Mapping[str, Any] | None = None,
        control_period: float = 0.02,
        substeps: int = DEFAULT_SUBSTEPS,
        battery_drain_rate: float = 0.0,
        min_thrust_efficiency: float = 0.0,
        wind_force: Any = (0.0, 0.0, 0.0),
        quad_wind_force: Any = (0.0, 0.0, 0.0),
        impulses: Sequence[Mapping[str, Any]] | None = None,
        random_impulse_rate: float = 0.0,
        random_impulse_scale: float = 0.5,
        initial_position_range: float | None = None,
        initial_swing_range: float | None = None,
        initial_velocity_range: float | None = None,
        position_weight: float = 1.0,
        velocity_weight: float = 0.1,
        swing_weight: float = 1.0,
        effort_weight: float = 0.1,
        alive_bonus: float = 1.0,
        max_cable_angle: float = math.radians(60.0),
        max_position_error: float = 3.0,
        horizontal_force_ratio: float = 0.75,
        vertical_force_ratio: tuple[float, float] = (0.05, 2.0),
        observation_dtype: Any = np.float32,
        observation_velocity_bound: float = 50.0,
        cable_model: str = "taut",
        restitution: float = 0.0,
        terminate_on_slack: bool | None = None,
    ) -> None:
        self._build_masses(params, load_mass, nominal_params)
        self.attitude_gain_spec = (None if attitude_gain is None
                                   else _positive_or_range(attitude_gain, "attitude_gain", None, MAX_RATE))
        self.lagged = self.attitude_gain_spec is not None
        self.state_dim = dynamics.AUGMENTED_STATE_DIM if self.lagged else dynamics.STATE_DIM
        self._build_cable(cable_model, restitution, terminate_on_slack)

        self.task = make_task(task, **_validate.mapping(task_kwargs, "task_kwargs"))
        self.dt = _number(control_period, "control_period", positive=True, minimum=CONTROL_PERIOD_RANGE[0],
                          maximum=CONTROL_PERIOD_RANGE[1])
        self.substeps = _validate.integer(substeps, "substeps", minimum=1, maximum=MAX_SUBSTEPS)

        self.disturbances = Disturbances(wind_force, battery_drain_rate, min_thrust_efficiency, impulses,
                                         random_impulse_rate, random_impulse_scale, quad_wind_force)
        self.load_force = self.disturbances.load_force
        self.quad_force = self.disturbances.quad_force

        defaults = self.task.initial_ranges
        self.initial_ranges = InitialRanges(
            defaults[0] if initial_position_range is None else initial_position_range,
            defaults[1] if initial_swing_range is None else initial_swing_range,
            defaults[2] if initial_velocity_range is None else initial_velocity_range)
        self.reward = RewardWeights(position_weight, velocity_weight, swing_weight, effort_weight, alive_bonus)
        self.termination = TerminationLimits(max_cable_angle, max_position_error)
        self._build_force_box(horizontal_force_ratio, vertical_force_ratio)
        self._build_observation(observation_dtype, observation_velocity_bound)

    def _build_masses(self, params: SlungLoadParams | None, load_mass: float | tuple[float, float] | None,
                      nominal_params: SlungLoadParams | None) -> None:
        """``params`` (the true M, m, L, g), ``load_mass_spec`` and ``nominal_params``."""
        params = SlungLoadParams() if params is None else params
        if not isinstance(params, SlungLoadParams):
            raise ValueError(f"params must be a SlungLoadParams, got {type(params).__name__}")
        self.load_mass_spec = None if load_mass is None else _positive_or_range(load_mass, "load_mass", *MASS_RANGE)
        # What the controller and the force box assume (Remark 2, E8): ``params`` as given, whatever
        # the true load mass (``load_mass``) is. v0 used the true mass or the range's midpoint here.
        if nominal_params is None:
            nominal_params = params
        if isinstance(self.load_mass_spec, float):
            params = SlungLoadParams(params.quad_mass, self.load_mass_spec, params.cable_length, params.gravity)
        self.params = params
        if not isinstance(nominal_params, SlungLoadParams):
            raise ValueError(f"nominal_params must be a SlungLoadParams, got {type(nominal_params).__name__}")
        self.nominal_params = nominal_params

    def _build_cable(self, cable_model: str, restitution: float, terminate_on_slack: bool | None) -> None:
        """``cable_model`` and ``hybrid``, ``restitution`` and ``terminate_on_slack``."""
        if not isinstance(cable_model, str) or cable_model not in CABLE_MODELS:
            raise ValueError(f"cable_model must be one of {CABLE_MODELS}, got {cable_model!r}")
        self.cable_model = cable_model
        self.hybrid = cable_model == "hybrid"
        self.restitution = _number(restitution, "restitution", nonneg=True, maximum=1.0)
        if not self.hybrid and self.restitution != 0.0:
            raise ValueError(f"restitution={restitution!r} needs cable_model='hybrid' (the taut cable never jerks)")
        if terminate_on_slack is None:
            terminate_on_slack = not self.hybrid
        if not isinstance(terminate_on_slack, (bool, np.bool_)):
            raise ValueError(f"terminate_on_slack must be None or a bool, got {terminate_on_slack!r}")
        if not self.hybrid and not terminate_on_slack:
            raise ValueError("terminate_on_slack=False needs cable_model='hybrid' (the taut model (5)–(6) is "
                             "invalid once the tension vanishes)")
        self.terminate_on_slack = bool(terminate_on_slack)

    def _build_force_box(self, horizontal_force_ratio: float, vertical_force_ratio: tuple[float, float]) -> None:
        """``force_box``, scaled by the nominal hover force; it must contain the paper
        controller's force range."""
        nominal_params = self.nominal_params
        self.force_box = ForceBox(nominal_params.hover_force, horizontal_force_ratio, vertical_force_ratio)
        ctrl_low, ctrl_high = PaperController(PaperGains(), nominal_params).force_bounds()
        box = self.force_box
        if np.any(ctrl_low < np.array(box.low)) or np.any(ctrl_high > np.array(box.high)):
            raise ValueError(
                f"the force box [{box.low}, {box.high}] N must contain the paper controller's "
                f"range [{tuple(ctrl_low)}, {tuple(ctrl_high)}] N; enlarge horizontal_force_ratio/vertical_force_ratio "
                f"(the box scales with nominal_params, which defaults to params: F̂ = (M + m̂)g = "
                f"{nominal_params.hover_force:g} N)")

    def _build_observation(self, observation_dtype: Any, observation_velocity_bound: float) -> None:
        """``observation_dtype``, ``obs_dim`` and the observation box's bounds."""
        try:
            if type(observation_dtype).__module__ == "torch" and str(observation_dtype) in ("torch.float32",
                                                                                           "torch.float64"):
                observation_dtype = str(observation_dtype)[len("torch."):]  # torch.float32 -> "float32"
            dtype = None if observation_dtype is None else np.dtype(observation_dtype)
        except TypeError:
            dtype = None
        if dtype not in (np.float32, np.float64):
            raise ValueError(f"observation_dtype must be float32 or float64, got {observation_dtype!r}")
        self.observation_dtype = dtype
        self.obs_dim = self.state_dim + (1 if self.hybrid else 0)  # e_p, e_v, n, w [, r] [, |P − p|/L]
        # Box bounds: e_p within ±2·max_position_error (the termination limit keeps it inside
        # except after a jump of more than max_position_error in one step), e_v and w within
        # ±observation_velocity_bound; outside values are clipped to the box.
        self.observation_position_bound = 2.0 * self.termination.max_position_error
        self.observation_velocity_bound = _number(observation_velocity_bound, "observation_velocity_bound",
                                                  positive=True, maximum=MAX_SPEED)
        self.inside_position_sq = self.observation_position_bound ** 2
        self.inside_velocity_sq = self.observation_velocity_bound ** 2

    # The topics' values under their option names (read-only; the step reads the topic objects).
    nominal_hover_force = property(lambda self: self.force_box.nominal_hover_force)
    force_low = property(lambda self: self.force_box.low)
    force_high = property(lambda self: self.force_box.high)
    force_offset = property(lambda self: self.force_box.offset)
    force_scale = property(lambda self: self.force_box.scale)
    alive_bonus = property(lambda self: self.reward.alive_bonus)
    max_cable_angle = property(lambda self: self.termination.max_cable_angle)
    max_position_error = property(lambda self: self.termination.max_position_error)
    min_cable_cos = property(lambda self: self.termination.min_cable_cos)

    @classmethod
    def from_options(cls, options: Mapping[str, Any]) -> "EnvConfig":
        """Build from the envs' keyword options; an unknown name is a ValueError naming it."""
        names = cls.option_names()
        unknown = sorted(set(options) - set(names))
        if unknown:
            raise _validate.UnknownOptionError(
                f"unexpected keyword argument {unknown[0]!r}: unknown option(s) {unknown}; the options are "
                f"{list(names)} (see help(slungload_gym.SlungLoadEnv))")
        return cls(**options)

    @classmethod
    def option_names(cls) -> tuple[str, ...]:
        return tuple(name for name in inspect.signature(cls.__init__).parameters if name != "self")

    @classmethod
    def signature(cls, first: Sequence[inspect.Parameter] = (), last: Sequence[inspect.Parameter] = ()
                  ) -> inspect.Signature:
        """The options as an ``inspect.Signature`` (keyword-only), between `first` and `last`."""
        options = [p for name, p in inspect.signature(cls.__init__).parameters.items() if name != "self"]
        return inspect.Signature([*first, *options, *last], return_annotation=None)

    # -- spaces ---------------------------------------------------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        high = np.ones(self.obs_dim)
        high[0:3] = self.observation_position_bound
        high[3:6] = self.observation_velocity_bound
        high[9:12] = self.observation_velocity_bound
        low = -high
        if self.hybrid:
            low[-1] = 0.0  # |P − p|/L in [0, 1]
        return low.astype(self.observation_dtype), high.astype(self.observation_dtype)

    # -- action map -----------------------------------------------------------------------------
    def force_from_action(self, action: Any) -> np.ndarray:
        """u = offset + scale·clip(a, −1, 1) [N], batched over (..., 3)."""
        a = np.asarray(action, dtype=np.float64)
        if a.ndim == 0 or a.shape[-1] != 3:
            raise ValueError(f"action must have a last axis of size 3, got shape {a.shape}")
        return np.stack(command(self, tuple(np.moveaxis(a, -1, 0)), ARRAY_OPS), axis=-1)  # functional's one map

    def action_from_force(self, force: Any) -> np.ndarray:
        """The inverse map a = (u − offset)/scale (float64, not clipped: forces outside the box give
        |a| > 1, which step() clips)."""
        u = np.asarray(force, dtype=np.float64)
        if u.ndim == 0 or u.shape[-1] != 3:
            raise ValueError(f"force must have a last axis of size 3, got shape {u.shape}")
        return (u - np.asarray(self.force_box.offset)) / np.asarray(self.force_box.scale)

    # -- reset-time work (batched numpy, n rows) -----------------------------------------------
    def parse_options(self, options: Mapping[str, Any] | None, n: int, extra_keys: Sequence[str] = (),
                      tolerance: float = MANIFOLD_TOLERANCE) -> dict[str, np.ndarray]:
        """Validate reset options for n environments; each value broadcast to n rows (a state on
        Ω_x within `tolerance`, the engine dtype's)."""
        options = _validate.mapping(options, "reset options")
        allowed = RESET_OPTION_KEYS + tuple(extra_keys)
        unknown = [key for key in options if key not in allowed]
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; allowed keys are {list(allowed)}")
        out: dict[str, np.ndarray] = {}
        if options.get("load_mass") is not None:
            mass = self._batch(options["load_mass"], n, (), "load_mass")
            if not np.all((mass >= MASS_RANGE[0]) & (mass <= MASS_RANGE[1])):
                raise ValueError(f"reset option load_mass must lie in [{MASS_RANGE[0]:g}, {MASS_RANGE[1]:g}] kg, "
                                 f"got {options['load_mass']!r}")
            out["load_mass"] = mass
        if options.get("attitude_gain") is not None:
            if not self.lagged:
                raise ValueError("reset option attitude_gain needs an environment built with attitude_gain "
                                 "(the observation size is fixed at construction)")
            gain = self._batch(options["attitude_gain"], n, (), "attitude_gain")
            if not np.all((gain > 0.0) & (gain <= MAX_RATE)):
                raise ValueError(f"reset option attitude_gain must lie in (0, {MAX_RATE:g}], "
                                 f"got {options['attitude_gain']!r}")
            out["attitude_gain"] = gain
        if options.get("target") is not None:
            if not self.task.supports_target:
                raise ValueError(f"reset option 'target' is not supported by the {self.task.name!r} task")
            out["target"] = self._batch(options["target"], n, (3,), "target")
            if np.any(np.abs(out["target"]) > MAX_POSITION):
                raise ValueError(f"reset option target must lie within ±{MAX_POSITION:g} m, got {options['target']!r}")
        if options.get("state") is not None:
            out["state"] = self.validate_state(options["state"], n, tolerance)
        return out

    @staticmethod
    def _batch(value: Any, n: int, shape: tuple[int, ...], name: str) -> np.ndarray:
        arr = real_array(value, f"reset option {name}")
        if arr.shape == shape:
            arr = np.broadcast_to(arr, (n,) + shape)
        elif arr.shape != (n,) + shape:
            raise ValueError(f"reset option {name} must have shape {shape} or {(n,) + shape}, got {arr.shape}")
        return np.array(arr)

    def validate_state(self, state: Any, n: int, tolerance: float = MANIFOLD_TOLERANCE) -> np.ndarray:
        """A user-given physical state (dim,) or (n, dim) -> (n, state_dim), checked on Ω_x
        within `tolerance` (:func:`~slungload_gym.functional.manifold_tolerance` of the engine's dtype).

        With the attitude lag a 12-dimensional state gets r = e3 appended. With the hybrid cable a
        full-length cable may move radially: its bodies separate (it jerks at reset) or close (it
        is slack), so only its length is checked.
        """
        x = real_array(state, "state")
        allowed = (12, 15) if self.lagged else (12,)
        if x.ndim not in (1, 2) or x.shape[-1] not in allowed or (x.ndim == 2 and x.shape[0] != n):
            raise ValueError(f"state must have shape ({' or '.join(map(str, allowed))},) or (num_envs={n}, dim), "
                             f"got {x.shape}")
        x = np.array(np.broadcast_to(x, (n, x.shape[-1])))
        if np.any(np.abs(x[:, [0, 1, 2, 6, 7, 8]]) > MAX_POSITION):
            raise ValueError(f"state positions must lie within ±{MAX_POSITION:g} m")
        if np.any(np.abs(x[:, [3, 4, 5, 9, 10, 11]]) > MAX_SPEED):
            raise ValueError(f"state velocities must lie within ±{MAX_SPEED:g} m/s")
        if self.lagged and x.shape[-1] == 12:
            x = np.concatenate([x, np.tile([0.0, 0.0, 1.0], (n, 1))], axis=1)
        residuals = dynamics.manifold_residuals(x, self.params)
        length = np.abs(residuals["cable_length"])
        if self.hybrid:
            # A slack cable (|P − p| < L) may have any relative velocity; a taut one lies on Ω_x.
            slack = residuals["cable_length"] < -tolerance
            length = np.where(slack, 0.0, length)
            residuals = dict(residuals, cable_velocity=np.zeros(n))
            d = x[:, 6:9] - x[:, 0:3]
            if np.any(np.linalg.norm(d, axis=1) < MIN_LENGTH_RATIO * self.params.cable_length):
                raise ValueError(f"state has |P - p| < {MIN_LENGTH_RATIO}·L: the load touches the quad")
        if np.any(length > tolerance):
            raise ValueError(f"state violates the cable length constraint |P - p| = L = {self.params.cable_length} "
                             f"(residual {length.max():.3g} m > {tolerance:.3g})")
        speed = np.abs(residuals["cable_velocity"])
        if np.any(speed > tolerance):
            raise ValueError(f"state violates the cable velocity constraint (P - p)ᵀ(V - v) = 0 "
                             f"(residual {speed.max():.3g} m²/s > {tolerance:.3g})")
        if self.lagged and np.any(np.abs(residuals["thrust_direction_norm"]) > tolerance):
            raise ValueError("state violates the thrust direction constraint |r| = 1")
        n_z = (x[:, 8] - x[:, 2]) / self.params.cable_length
        if self.hybrid:
            n_z = (x[:, 8] - x[:, 2]) / np.linalg.norm(x[:, 6:9] - x[:, 0:3], axis=1)
        if np.any(n_z <= 0.0):
            raise ValueError("state has the load at or above the quad: n_z <= 0 is outside the angle chart (E2)")
        return x

    def cable_taut(self, x: np.ndarray, tolerance: float = MANIFOLD_TOLERANCE) -> np.ndarray | None:
        """The hybrid cable's phase of states (n, dim): taut where |P − p| = L (within
        `tolerance`) unless the bodies close ((P − p)ᵀ(V − v) < −tolerance: slack at once), slack
        where shorter; None for the taut model."""
        if not self.hybrid:
            return None
        x = np.asarray(x)
        d, w = x[:, 6:9] - x[:, 0:3], x[:, 9:12] - x[:, 3:6]
        closing = np.sum(d * w, axis=1) < -tolerance
        return (np.linalg.norm(d, axis=1) >= self.params.cable_length - tolerance) & ~closing

    def sample_episodes(self, rng: np.random.Generator, n: int, overrides: Mapping[str, np.ndarray]
                        ) -> dict[str, Any]:
        """Draw n episodes: load mass, attitude gain, task parameters and the initial state.

        The draws happen in this order whatever the overrides, so options never shift the random
        stream. Returns numpy arrays with n rows (attitude_gain None without the lag).
        """
        p = self.params
        spec = self.load_mass_spec
        mass = rng.uniform(spec[0], spec[1], size=n) if isinstance(spec, tuple) else np.full(n, p.load_mass)
        if "load_mass" in overrides:
            mass = overrides["load_mass"].copy()
        gain = None
        if self.lagged:
            gspec = self.attitude_gain_spec
            gain = rng.uniform(gspec[0], gspec[1], size=n) if isinstance(gspec, tuple) else np.full(n, gspec)
            if "attitude_gain" in overrides:
                gain = overrides["attitude_gain"].copy()
        q = self.task.sample_params(rng, n)
        if "target" in overrides:
            q = self.task.with_target(q, overrides["target"])

        # Random start about the reference at t = 0.
        ranges = self.initial_ranges
        offset = rng.uniform(-1.0, 1.0, size=(n, 3)) * ranges.position
        angles = rng.uniform(-1.0, 1.0, size=(n, 2)) * ranges.swing
        load_velocity = rng.uniform(-1.0, 1.0, size=(n, 3)) * ranges.velocity
        swing_velocity = rng.uniform(-1.0, 1.0, size=(n, 3)) * ranges.velocity
        if "state" in overrides:
            x = overrides["state"].copy()
        else:
            # Component arithmetic (this runs at every autoreset of the vector env).
            p_ref, v_ref = self.task.reference(np.zeros(n), tuple(np.asarray(q, dtype=np.float64).T), ARRAY_OPS)
            phi, theta = angles[:, 0], angles[:, 1]
            cos_phi = np.cos(phi)
            direction = (cos_phi * np.sin(theta), -np.sin(phi), cos_phi * np.cos(theta))  # n̂ of (8)
            sv = swing_velocity.T
            radial = sv[0] * direction[0] + sv[1] * direction[1] + sv[2] * direction[2]
            L = p.cable_length
            load_pos = [p_ref[i] + offset[:, i] for i in range(3)]
            v = [v_ref[i] + load_velocity[:, i] for i in range(3)]
            components = (*load_pos, *v, *[load_pos[i] + L * direction[i] for i in range(3)],
                          *[v[i] + (sv[i] - radial * direction[i]) for i in range(3)])
            if self.lagged:
                components += (0.0, 0.0, 1.0)  # r starts at e3, the hover thrust direction
            x = join(project_components(components, p.quad_mass, mass, L), (n,))
        return {"load_mass": mass, "attitude_gain": gain, "task_params": q, "state": x}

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


class ConfigAccessors:
    """The accessors that the single and the vector env share; both keep an ``EnvConfig`` in ``_cfg``."""

    _cfg: EnvConfig
    metadata: dict[str, Any]
    render_mode: str | None

    @property
    def config(self) -> EnvConfig:
        return self._cfg

    @property
    def episode_state(self) -> Any:
        """The frozen :class:`~slungload_gym.functional.EpisodeState` of the current episode(s):
        Python floats, (N,) numpy rows, or (N,) tensors (whose step counter is a float tensor of
        the engine's dtype, so that k·dt keeps that precision)."""
        self._require_reset()
        return self._state

    @property
    def episode_params(self) -> Any:
        """The frozen :class:`~slungload_gym.functional.EpisodeParams` of the current episode(s)."""
        self._require_reset()
        return self._params

    def _open_renderer(self) -> None:
        """Create the pygame renderer on first use (imported lazily: the ``render`` extra)."""
        if self._renderer is None:
            from .render import SlungLoadRenderer

            self._renderer = SlungLoadRenderer(self._cfg.params.cable_length, human=self.render_mode == "human",
                                               fps=self.metadata["render_fps"])

    def _require_reset(self) -> None:
        if self._state is None:
            raise RuntimeError("call reset() before using the environment's state")

    @property
    def time(self) -> Any:
        """t = k·dt of the current episode(s) [s] (the single env overrides it: 0 before reset)."""
        self._require_reset()
        return self._state.step * self._cfg.dt

    def _pop_reset_mask(self, options: dict) -> np.ndarray:
        """A vector env's ``reset_mask`` option (array or tensor) as an (N,) bool numpy array,
        all True when absent."""
        n = self.num_envs
        mask = options.pop("reset_mask", None)
        if mask is None:
            return np.ones(n, dtype=bool)
        mask = mask.detach().cpu().numpy() if hasattr(mask, "detach") else np.asarray(mask)
        if mask.shape != (n,) or mask.dtype != np.bool_:
            raise ValueError(f"reset_mask must be a bool array of shape ({n},), got {mask.dtype} {mask.shape}")
        if self._state is None and not mask.all():
            raise ValueError("the first reset must reset every sub-env (reset_mask all True)")
        return mask

    @property
    def task(self) -> Task:
        return self._cfg.task

    @property
    def dt(self) -> float:
        """The control period [s]."""
        return self._cfg.dt

    @property
    def nominal_params(self) -> SlungLoadParams:
        """The parameters the force box (and, by default, the reference controller) assume."""
        return self._cfg.nominal_params

    def force_from_action(self, action: Any) -> np.ndarray:
        return self._cfg.force_from_action(action)

    def action_from_force(self, force: Any) -> np.ndarray:
        return self._cfg.action_from_force(force)

    force_from_action.__doc__ = EnvConfig.force_from_action.__doc__
    action_from_force.__doc__ = EnvConfig.action_from_force.__doc__

    def _set_render_mode(self, render_mode: str | None, render_fps: float | None) -> None:
        """Validate and store the render mode; the frame rate defaults to one frame per control period."""
        modes = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
        self.render_mode = render_mode
        fps = (1.0 / self._cfg.dt if render_fps is None
               else _number(render_fps, "render_fps", positive=True, maximum=_validate.MAX_FPS))
        self.metadata = dict(self.metadata, render_fps=fps)
