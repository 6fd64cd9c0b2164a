"""The environments' configuration: every constructor option, validated once, grouped by topic.

:class:`EnvConfig` takes the 33 keyword options of the envs and builds one topic at a time
(masses, attitude loop, cable, task, timing, disturbances, initial ranges, reward, termination,
force box, observation), each by a small builder; the grouped values are frozen dataclasses
(:class:`RewardWeights`, :class:`TerminationLimits`, :class:`ForceBox`, :class:`InitialRanges`,
:class:`~slungload_gym.disturbances.Disturbances`). It also holds the action map (the force box's
affine image of [−1, 1]³) and the termination's codes (``info["termination"]``).

The step (:mod:`slungload_gym.functional`) reads this object; the episode start
(:mod:`slungload_gym.episode_start`) and the observation layout
(:mod:`slungload_gym.observation`) are functions of it.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from . import _validate, dynamics, functional
from ._ops import ARRAY_OPS
from ._validate import CONTROL_PERIOD_RANGE, MASS_RANGE, MAX_POSITION, MAX_RATE, MAX_SPEED, MAX_SUBSTEPS, MAX_WEIGHT
from ._validate import number as _number
from .control import PaperController, PaperGains
from .disturbances import DisturbanceNumbers, Disturbances
from .dynamics import DEFAULT_SUBSTEPS, SlungLoadParams
from .functional import TERMINATION_REASONS
from .observation import parse_observation_dtype
from .tasks import Task, make_task, reference_view

__all__ = [
    "EnvConfig",
    "RewardWeights",
    "TerminationLimits",
    "ForceBox",
    "InitialRanges",
    "CABLE_MODELS",
    "EPISODE_DRAWS",
    "TERMINATION_REASONS",
    "TERMINATION_CODES",
    "termination_name",
    "StepConfig",
]

CABLE_MODELS = ("taut", "hybrid")
# Where episodes and random kicks are drawn from (:mod:`slungload_gym.episode_start`): "legacy",
# the env's np_random in one fixed order (the v1 ids); "counter", Philox4x32-10 of (key, episode,
# step) (the v2 ids; :mod:`slungload_gym.counter_rng`).
EPISODE_DRAWS = ("legacy", "counter")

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
    """Every constructor option of the environments, validated, grouped by topic, plus the
    constants derived from them (state and observation sizes, the observation box)."""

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
        episode_draws: str = "legacy",
    ) -> None:
        # One builder per topic, in this order (a bad option of an earlier topic is reported first).
        self._build_masses(params, load_mass, nominal_params)
        self._build_attitude_loop(attitude_gain)
        self._build_cable(cable_model, restitution, terminate_on_slack)
        self._build_task(task, task_kwargs)
        self._build_timing(control_period, substeps)
        self._build_disturbances(wind_force, battery_drain_rate, min_thrust_efficiency, impulses,
                                 random_impulse_rate, random_impulse_scale, quad_wind_force)
        self._build_initial_ranges(initial_position_range, initial_swing_range, initial_velocity_range)
        self.reward = RewardWeights(position_weight, velocity_weight, swing_weight, effort_weight, alive_bonus)
        self.termination = TerminationLimits(max_cable_angle, max_position_error)
        self._build_force_box(horizontal_force_ratio, vertical_force_ratio)
        self._build_observation(observation_dtype, observation_velocity_bound)
        self._build_draws(episode_draws)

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

    def _build_attitude_loop(self, attitude_gain: float | tuple[float, float] | None) -> None:
        """``attitude_gain_spec`` (k̄ of (21), a value or a range; None without the lag),
        ``lagged`` and ``state_dim`` (12, or 15 with the thrust direction r)."""
        self.attitude_gain_spec = (None if attitude_gain is None
                                   else _positive_or_range(attitude_gain, "attitude_gain", None, MAX_RATE))
        self.lagged = self.attitude_gain_spec is not None
        self.state_dim = dynamics.AUGMENTED_STATE_DIM if self.lagged else dynamics.STATE_DIM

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

    def _build_task(self, task: str | Task, task_kwargs: Mapping[str, Any] | None) -> None:
        """``task``: the reference the load follows (:mod:`slungload_gym.tasks`)."""
        self.task = make_task(task, **_validate.mapping(task_kwargs, "task_kwargs"))

    def _build_timing(self, control_period: float, substeps: int) -> None:
        """``dt`` (the control period [s]) and ``substeps`` (RK4 steps per period)."""
        self.dt = _number(control_period, "control_period", positive=True, minimum=CONTROL_PERIOD_RANGE[0],
                          maximum=CONTROL_PERIOD_RANGE[1])
        self.substeps = _validate.integer(substeps, "substeps", minimum=1, maximum=MAX_SUBSTEPS)

    def _build_disturbances(self, wind_force: Any, battery_drain_rate: float, min_thrust_efficiency: float,
                            impulses: Sequence[Mapping[str, Any]] | None, random_impulse_rate: float,
                            random_impulse_scale: float, quad_wind_force: Any) -> None:
        """``disturbances``: wind on either body, the battery's drain, scheduled and random impulses."""
        self.disturbances = Disturbances(wind_force, battery_drain_rate, min_thrust_efficiency, impulses,
                                         random_impulse_rate, random_impulse_scale, quad_wind_force)
        # Aliases of disturbances.load_force / quad_force, kept only because functional.py reads them.
        self.load_force = self.disturbances.load_force
        self.quad_force = self.disturbances.quad_force

    def _build_initial_ranges(self, position: float | None, swing: float | None, velocity: float | None) -> None:
        """``initial_ranges``: the random start's ranges, the task's defaults where not given."""
        defaults = self.task.initial_ranges
        self.initial_ranges = InitialRanges(defaults[0] if position is None else position,
                                            defaults[1] if swing is None else swing,
                                            defaults[2] if velocity is None else velocity)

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
        """``observation_dtype``, ``obs_dim`` and the observation box's bounds
        (:func:`~slungload_gym.observation.observation_bounds` builds the box from them)."""
        self.observation_dtype = parse_observation_dtype(observation_dtype)
        self.obs_dim = self.state_dim + (1 if self.hybrid else 0)  # e_p, e_v, n, w [, r] [, |P − p|/L]
        # Box bounds: e_p within ±2·max_position_error (the termination limit keeps it inside
        # except after a jump of more than max_position_error in one step), e_v and w within
        # ±observation_velocity_bound; outside values are clipped to the box.
        self.observation_position_bound = 2.0 * self.termination.max_position_error
        self.observation_velocity_bound = _number(observation_velocity_bound, "observation_velocity_bound",
                                                  positive=True, maximum=MAX_SPEED)
        self.inside_position_sq = self.observation_position_bound ** 2
        self.inside_velocity_sq = self.observation_velocity_bound ** 2

    def _build_draws(self, episode_draws: str) -> None:
        """``episode_draws``: one of :data:`EPISODE_DRAWS`."""
        if not isinstance(episode_draws, str) or episode_draws not in EPISODE_DRAWS:
            raise ValueError(f"episode_draws must be one of {EPISODE_DRAWS}, got {episode_draws!r}")
        self.episode_draws = episode_draws

    # Aliases of force_box.nominal_hover_force / reward.alive_bonus, kept only because
    # functional.py reads them.
    nominal_hover_force = property(lambda self: self.force_box.nominal_hover_force)
    alive_bonus = property(lambda self: self.reward.alive_bonus)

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

    # -- action map -----------------------------------------------------------------------------
    def force_from_action(self, action: Any) -> np.ndarray:
        """u = offset + scale·clip(a, −1, 1) [N], batched over (..., 3): the step's own map
        (:func:`~slungload_gym.functional.command`) on numpy arrays."""
        a = np.asarray(action, dtype=np.float64)
        if a.ndim == 0 or a.shape[-1] != 3:
            raise ValueError(f"action must have a last axis of size 3, got shape {a.shape}")
        return np.stack(functional.command(self, np.moveaxis(a, -1, 0), ARRAY_OPS), axis=-1)

    def action_from_force(self, force: Any) -> np.ndarray:
        """The inverse map a = (u − offset)/scale (float64, not clipped: forces outside the box give
        |a| > 1, which step() clips)."""
        u = np.asarray(force, dtype=np.float64)
        if u.ndim == 0 or u.shape[-1] != 3:
            raise ValueError(f"force must have a last axis of size 3, got shape {u.shape}")
        return (u - np.asarray(self.force_box.offset)) / np.asarray(self.force_box.scale)


# -- the step's numbers as data --------------------------------------------------------------------
class _Gravity(NamedTuple):
    gravity: Any


class _ForceBoxNumbers(NamedTuple):
    offset: tuple
    scale: tuple
    nominal_hover_force: Any


class _RewardNumbers(NamedTuple):
    position: Any
    velocity: Any
    swing: Any
    effort: Any
    alive_bonus: Any


class _LimitNumbers(NamedTuple):
    min_cable_cos: Any
    max_position_error_sq: Any


class StepConfig(NamedTuple):
    """What :func:`~slungload_gym.functional.step` reads of an :class:`EnvConfig`, with its
    numbers given as data (floats, or 0-d tensors that a compiled step takes as inputs): the
    torch engine compiles one graph per :meth:`structure`, and every env of that structure, whatever
    its numbers (dt, gains, weights, limits, wind, task sizes ...), runs it with
    :meth:`numbers` as a 1-D tensor. Python-level choices of the step (attitude loop, cable model,
    substeps, which disturbances are on, the task's kind) are the structure."""

    dt: Any
    substeps: int
    lagged: bool
    hybrid: bool
    restitution: Any
    terminate_on_slack: bool
    params: _Gravity
    force_box: _ForceBoxNumbers
    reward: _RewardNumbers
    termination: _LimitNumbers
    disturbances: DisturbanceNumbers
    load_force: tuple | None
    quad_force: tuple | None
    task: Any
    inside_position_sq: Any
    inside_velocity_sq: Any
    nominal_hover_force: Any
    alive_bonus: Any

    @staticmethod
    def structure(config: EnvConfig) -> tuple:
        """The structure of `config`'s step (hashable): two configs with equal structures differ
        only in :meth:`numbers`."""
        return (config.lagged, config.hybrid, config.substeps, config.terminate_on_slack,
                config.disturbances.step_structure(), config.task.step_structure())

    @staticmethod
    def numbers(config: EnvConfig) -> tuple[float, ...]:
        """Every number the step reads of `config`, flat, in :meth:`view`'s order."""
        box, reward, limits = config.force_box, config.reward, config.termination
        return (config.dt, config.restitution, config.params.gravity, *box.offset, *box.scale, box.nominal_hover_force,
                reward.position, reward.velocity, reward.swing, reward.effort, reward.alive_bonus,
                limits.min_cable_cos, limits.max_position_error_sq, config.inside_position_sq,
                config.inside_velocity_sq, *config.disturbances.step_numbers(), *config.task.step_numbers())

    @classmethod
    def view(cls, structure: tuple, numbers: Any) -> "StepConfig":
        """The config of `structure` (:meth:`structure`) reading its numbers from `numbers` (a 1-D
        array or tensor laid out as :meth:`numbers`)."""
        lagged, hybrid, substeps, terminate_on_slack, disturbance_structure, task_structure = structure
        box = _ForceBoxNumbers(tuple(numbers[3 + i] for i in range(3)), tuple(numbers[6 + i] for i in range(3)),
                               numbers[9])
        reward = _RewardNumbers(*(numbers[10 + i] for i in range(5)))
        at = 19 + DisturbanceNumbers.count(disturbance_structure)
        disturbances = DisturbanceNumbers.view(disturbance_structure, numbers[19:at])
        return cls(numbers[0], substeps, lagged, hybrid, numbers[1], terminate_on_slack, _Gravity(numbers[2]), box,
                   reward, _LimitNumbers(numbers[15], numbers[16]), disturbances, disturbances.load_force,
                   disturbances.quad_force, reference_view(task_structure, numbers[at:]), numbers[17], numbers[18],
                   box.nominal_hover_force, reward.alive_bonus)
