"""The team environments' configuration: every constructor option validated once, the per-
quadrotor force boxes, the observation bounds, reset-option parsing and episode sampling
(batched numpy with N rows; the single team env calls it with N = 1, so that it draws what a
vector env of one sub-env draws, and with ``num_quads=1`` what ``SlungLoad-v1`` draws)."""

from __future__ import annotations

import inspect
import math
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from .. import _validate
from .._kernel import join
from .._ops import ARRAY_OPS
from .._validate import CABLE_LENGTH_RANGE, CONTROL_PERIOD_RANGE, MASS_RANGE, MAX_FORCE, MAX_GRAVITY, \
    MAX_POSITION, MAX_RATE, MAX_SPEED, MAX_SUBSTEPS, real_array, vector3
from .._validate import number as _number
from ..bodies import Physics, state_size
from ..config import EnvConfig, ForceBox, InitialRanges, RewardWeights, TerminationLimits
from ..disturbances import Disturbances
from ..episode_start import RESET_OPTION_KEYS, draw_parameters, known_options_and_mass, option_rows, \
    target_rows
from ..dynamics import SlungLoadParams
from ..functional import MANIFOLD_TOLERANCE
from ..tasks import make_task
from . import kicks, model

__all__ = ["TeamConfig", "RESET_OPTION_KEYS", "MAX_QUADS", "configure_vector_env"]

MAX_QUADS = 64
_PAPER = SlungLoadParams()  # Section VII: the defaults of every quadrotor and the load


# The single env's options a team env takes too (not its masses or cable models), with
# EnvConfig's defaults: declared once there.
_SINGLE_ONLY = ("params", "load_mass", "nominal_params", "cable_model", "restitution", "terminate_on_slack",
                "episode_draws")
_SHARED_PARAMETERS = tuple(p for p in EnvConfig.signature().parameters.values() if p.name not in _SINGLE_ONLY)
_SHARED_DEFAULTS = {p.name: p.default for p in _SHARED_PARAMETERS}
_REWARD_OPTIONS = ("position_weight", "velocity_weight", "swing_weight", "effort_weight", "alive_bonus")


def _per_quad(value: Any, name: str, n: int, default: float, limits: tuple[float, float]) -> tuple:
    """A tuple of n positive numbers within `limits` (one number is every quadrotor's)."""
    if value is None:
        return (default,) * n
    if isinstance(value, (str, bytes)) or np.ndim(value) > 1:
        raise ValueError(f"{name} must be a number or a sequence of num_quads={n} numbers, got {value!r}")
    if np.ndim(value) == 0:
        return (_number(value, name, positive=True, minimum=limits[0], maximum=limits[1]),) * n
    if len(value) != n:
        raise ValueError(f"{name} must have num_quads={n} entries, got {len(value)}: {value!r}")
    return tuple(_number(v, f"{name}[{i}]", positive=True, minimum=limits[0], maximum=limits[1])
                 for i, v in enumerate(value))


def _ndim(value: Any) -> int:
    """np.ndim of an option, 0 where numpy cannot tell (ragged lists: the validator names them)."""
    try:
        return np.ndim(value)
    except ValueError:
        return 0


def _mass_or_range(value: Any, name: str) -> float | tuple[float, float]:
    if isinstance(value, (tuple, list)) or (isinstance(value, np.ndarray) and value.ndim > 0):
        if len(value) != 2:
            raise ValueError(f"{name} range must be (low, high), got {value!r}")
        low = _number(value[0], f"{name} low", positive=True, minimum=MASS_RANGE[0], maximum=MASS_RANGE[1])
        high = _number(value[1], f"{name} high", positive=True, minimum=MASS_RANGE[0], maximum=MASS_RANGE[1])
        if low > high:
            raise ValueError(f"{name} range must have low <= high, got {value!r}")
        return (low, high)
    return _number(value, name, positive=True, minimum=MASS_RANGE[0], maximum=MASS_RANGE[1])


class TeamConfig:
    """Every constructor option of the team environments, validated, plus derived constants."""

    def __init__(
        self,
        *,
        num_quads: int = 3,
        quad_masses: Any = None,
        cable_lengths: Any = None,
        load_mass: float | tuple[float, float] = _PAPER.load_mass,
        nominal_load_mass: float | None = None,
        gravity: float = _PAPER.gravity,
        formation_angle: float | None = None,
        **shared: Any,
    ) -> None:
        # The options shared with the single env: declared once (EnvConfig), their defaults read there.
        unknown = sorted(set(shared) - set(_SHARED_DEFAULTS))
        if unknown:
            raise TypeError(f"TeamConfig.__init__() got an unexpected keyword argument {unknown[0]!r}")
        o = {**_SHARED_DEFAULTS, **shared}
        self._build_team(num_quads, quad_masses, cable_lengths, load_mass, nominal_load_mass, gravity)
        self.attitude_gain_spec = None if o["attitude_gain"] is None else _gain_spec(o["attitude_gain"])
        self.lagged = self.attitude_gain_spec is not None
        self.state_dim = state_size(self.num_quads, self.lagged)
        self.task = make_task(o["task"], **_validate.mapping(o["task_kwargs"], "task_kwargs"))
        self.dt = _number(o["control_period"], "control_period", positive=True, minimum=CONTROL_PERIOD_RANGE[0],
                          maximum=CONTROL_PERIOD_RANGE[1])
        self.substeps = _validate.integer(o["substeps"], "substeps", minimum=1, maximum=MAX_SUBSTEPS)
        self._build_disturbances(o)
        self.initial_ranges = InitialRanges(*(
            default if o[name] is None else o[name] for name, default in
            zip(("initial_position_range", "initial_swing_range", "initial_velocity_range"),
                self.task.initial_ranges)))
        self.reward = RewardWeights(*(o[name] for name in _REWARD_OPTIONS))
        self.termination = TerminationLimits(o["max_cable_angle"], o["max_position_error"])
        self._build_formation(formation_angle)
        self.force_boxes = tuple(ForceBox((M + self.nominal_load_mass / self.num_quads) * self.gravity,
                                          o["horizontal_force_ratio"], o["vertical_force_ratio"])
                                 for M in self.quad_masses)
        self._build_observation(o["observation_dtype"], o["observation_velocity_bound"])

    def _build_team(self, num_quads: Any, quad_masses: Any, cable_lengths: Any, load_mass: Any,
                    nominal_load_mass: Any, gravity: Any) -> None:
        n = self.num_quads = _validate.integer(num_quads, "num_quads", minimum=1, maximum=MAX_QUADS)
        self.quad_masses = _per_quad(quad_masses, "quad_masses", n, _PAPER.quad_mass, MASS_RANGE)
        self.cable_lengths = _per_quad(cable_lengths, "cable_lengths", n, _PAPER.cable_length, CABLE_LENGTH_RANGE)
        self.load_mass_spec = _mass_or_range(load_mass, "load_mass")
        spec = self.load_mass_spec
        if nominal_load_mass is None:  # what the force boxes assume: the mass, or the range's midpoint
            nominal_load_mass = spec if isinstance(spec, float) else 0.5 * (spec[0] + spec[1])
        self.nominal_load_mass = _number(nominal_load_mass, "nominal_load_mass", positive=True,
                                         minimum=MASS_RANGE[0], maximum=MASS_RANGE[1])
        self.gravity = _number(gravity, "gravity", positive=True, maximum=MAX_GRAVITY)

    def _build_disturbances(self, o: Mapping[str, Any]) -> None:
        """Wind on every body, the battery's drain, scheduled and random kicks
        (:mod:`slungload_gym.team.kicks`). ``quad_wind_force`` is one (3,) force for every
        quadrotor or (n, 3), one row each; ``quad_wind_forces`` holds the n rows (the
        ``Disturbances`` bundle keeps the (3,) one, zero for (n, 3))."""
        n = self.num_quads
        per_quad = _ndim(o["quad_wind_force"]) == 2
        self.disturbances = Disturbances(o["wind_force"], o["battery_drain_rate"], o["min_thrust_efficiency"], None,
                                         o["random_impulse_rate"], o["random_impulse_scale"],
                                         (0.0, 0.0, 0.0) if per_quad else o["quad_wind_force"])
        self.load_force = self.disturbances.load_force
        if per_quad:
            rows = real_array(o["quad_wind_force"], "quad_wind_force")
            if rows.shape != (n, 3):
                raise ValueError(f"quad_wind_force must have shape (3,) (every quadrotor) or (num_quads={n}, 3), "
                                 f"got shape {rows.shape}")
            self.quad_wind_forces = tuple(tuple(float(f) for f in vector3(row, f"quad_wind_force[{i}]", MAX_FORCE))
                                          for i, row in enumerate(rows))
        else:
            self.quad_wind_forces = (self.disturbances.quad_wind_force,) * n
        windless = all(f == (0.0, 0.0, 0.0) for f in self.quad_wind_forces)
        self.quad_forces = None if windless else self.quad_wind_forces
        self.impulses = kicks.parse_team_impulses(o["impulses"], n, self.dt)
        self.random_kicks = self.disturbances.random_impulse_rate > 0.0

    def _build_formation(self, formation_angle: Any) -> None:
        """The formation's cable directions (the reset's swing is about them, the swing reward
        measures from them): ``formation_angle`` from the vertical, default 30° (0 for n = 1)."""
        default = 0.0 if self.num_quads == 1 else math.radians(30.0)
        angle = default if formation_angle is None else _number(formation_angle, "formation_angle", nonneg=True)
        if angle >= self.termination.max_cable_angle or angle >= 0.5 * math.pi:
            raise ValueError(f"formation_angle must be below max_cable_angle={self.termination.max_cable_angle:g} "
                             f"rad (and pi/2), got {formation_angle!r}")
        self.formation_angle = angle
        self.formation = model.formation_directions(self.num_quads, angle)
        self.formation_chart = model.formation_angles(self.formation)

    def _build_observation(self, observation_dtype: Any, observation_velocity_bound: Any) -> None:
        try:
            dtype = None if observation_dtype is None else np.dtype(observation_dtype)
        except TypeError:
            dtype = None
        if dtype not in (np.float32, np.float64):
            raise ValueError(f"observation_dtype must be float32 or float64, got {observation_dtype!r}")
        self.observation_dtype = dtype
        self.per_quad_obs = 9 if self.lagged else 6  # n_i, w_i[, r_i]
        self.obs_dim = 6 + self.per_quad_obs * self.num_quads
        self.observation_position_bound = 2.0 * self.termination.max_position_error
        self.observation_velocity_bound = _number(observation_velocity_bound, "observation_velocity_bound",
                                                  positive=True, maximum=MAX_SPEED)
        self.inside_position_sq = self.observation_position_bound ** 2
        self.inside_velocity_sq = self.observation_velocity_bound ** 2

    # The options come from the signature, each declared once (EnvConfig's own helpers).
    from_options = classmethod(EnvConfig.from_options.__func__)
    option_names = classmethod(EnvConfig.option_names.__func__)
    signature = classmethod(EnvConfig.signature.__func__)

    # -- derived --------------------------------------------------------------------------------
    @property
    def hover_forces(self) -> tuple:
        """F̂_i = (M_i + m̂/n)·g [N], each quadrotor's share of the nominal weight."""
        return tuple(box.nominal_hover_force for box in self.force_boxes)

    def physics(self, load_mass: Any, gains: Any) -> Physics:
        """The :class:`~slungload_gym.bodies.Physics` of episodes with these load masses and gains.
        Numpy rows that all hold one mass give it as a float: the constants are then numbers, and
        the rows' arithmetic on them is bitwise that on the rows of equal values, with fewer
        array operations."""
        if isinstance(load_mass, np.ndarray) and load_mass.size and np.all(load_mass == load_mass.flat[0]):
            load_mass = float(load_mass.flat[0])
        return Physics(load_mass, self.quad_masses, self.cable_lengths, self.gravity, gains, self.load_force,
                       self.quad_forces)

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        high = np.ones(self.obs_dim)
        high[0:3] = self.observation_position_bound
        high[3:6] = self.observation_velocity_bound
        for i in range(self.num_quads):
            start = 6 + self.per_quad_obs * i
            high[start + 3:start + 6] = self.observation_velocity_bound
        return (-high).astype(self.observation_dtype), high.astype(self.observation_dtype)

    def force_from_action(self, action: Any) -> np.ndarray:
        """u_i = offset_i + scale_i·clip(a_i, −1, 1) [N], batched over (..., n, 3)."""
        a = np.asarray(action, dtype=np.float64)
        if a.ndim < 2 or a.shape[-2:] != (self.num_quads, 3):
            raise ValueError(f"action must have trailing shape ({self.num_quads}, 3), got shape {a.shape}")
        offset, scale = self._box_arrays()
        return offset + scale * np.clip(a, -1.0, 1.0)

    def action_from_force(self, force: Any) -> np.ndarray:
        """a_i = (u_i − offset_i)/scale_i (not clipped), batched over (..., n, 3)."""
        u = np.asarray(force, dtype=np.float64)
        if u.ndim < 2 or u.shape[-2:] != (self.num_quads, 3):
            raise ValueError(f"force must have trailing shape ({self.num_quads}, 3), got shape {u.shape}")
        offset, scale = self._box_arrays()
        return (u - offset) / scale

    def _box_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([box.offset for box in self.force_boxes]), np.array([box.scale for box in self.force_boxes]))

    # -- reset-time work (batched numpy, N rows) ------------------------------------------------
    def parse_options(self, options: Mapping[str, Any] | None, rows: int,
                      tolerance: float = MANIFOLD_TOLERANCE) -> dict[str, np.ndarray]:
        """Validate reset options for N sub-envs, each broadcast to N rows."""
        options, out = known_options_and_mass(options, rows, RESET_OPTION_KEYS)
        if options.get("attitude_gain") is not None:
            if not self.lagged:
                raise ValueError("reset option attitude_gain needs an environment built with attitude_gain")
            gain = np.asarray(option_rows(options["attitude_gain"], rows, (), "attitude_gain")) if \
                np.ndim(options["attitude_gain"]) == 0 else option_rows(options["attitude_gain"], rows,
                                                                   (self.num_quads,), "attitude_gain")
            if not np.all((gain > 0.0) & (gain <= MAX_RATE)):
                raise ValueError(f"reset option attitude_gain must lie in (0, {MAX_RATE:g}]")
            out["attitude_gain"] = np.array(np.broadcast_to(gain.reshape(rows, -1), (rows, self.num_quads)))
        if options.get("target") is not None:
            out["target"] = target_rows(self.task, options["target"], rows)
        if options.get("state") is not None:
            out["state"] = self.validate_state(options["state"], rows, out.get("load_mass"), tolerance)
        return out

    def validate_state(self, state: Any, rows: int, load_mass: Any = None,
                       tolerance: float = MANIFOLD_TOLERANCE) -> np.ndarray:
        """A user-given flat state (dim,) or (N, dim) -> (N, dim), every cable checked: at its
        length and its relative velocity tangent (within `tolerance`), n_z > 0, |r_i| = 1."""
        n = self.num_quads
        x = real_array(state, "state")
        plain, dims = state_size(n, False), (state_size(n, False), state_size(n, True)) if self.lagged \
            else (state_size(n, False),)
        if x.ndim not in (1, 2) or x.shape[-1] not in dims or (x.ndim == 2 and x.shape[0] != rows):
            raise ValueError(f"state must have shape ({' or '.join(map(str, dims))},) or (num_envs={rows}, dim) "
                             f"for num_quads={n} (layout p, v, P_1..P_n, V_1..V_n[, r_1..r_n]), got {x.shape}")
        x = np.array(np.broadcast_to(x, (rows, x.shape[-1])))
        positions = np.concatenate([x[:, 0:3], x[:, 6:6 + 3 * n]], axis=1)
        if np.any(np.abs(positions) > MAX_POSITION):
            raise ValueError(f"state positions must lie within ±{MAX_POSITION:g} m")
        if np.any(np.abs(np.concatenate([x[:, 3:6], x[:, 6 + 3 * n:plain]], axis=1)) > MAX_SPEED):
            raise ValueError(f"state velocities must lie within ±{MAX_SPEED:g} m/s")
        if self.lagged and x.shape[-1] == plain:
            x = np.concatenate([x, np.tile([0.0, 0.0, 1.0], (rows, n))], axis=1)
        for i, L in enumerate(self.cable_lengths):
            d = x[:, 6 + 3 * i:9 + 3 * i] - x[:, 0:3]
            w = x[:, 6 + 3 * n + 3 * i:9 + 3 * n + 3 * i] - x[:, 3:6]
            length = np.abs(np.linalg.norm(d, axis=1) - L)
            if np.any(length > tolerance):
                raise ValueError(f"state violates cable {i}'s length constraint |P_{i} - p| = L_{i} = {L} "
                                 f"(residual {length.max():.3g} m > {tolerance:.3g})")
            radial = np.abs(np.sum(d * w, axis=1))
            if np.any(radial > tolerance):
                raise ValueError(f"state violates cable {i}'s velocity constraint (P_{i} - p)ᵀ(V_{i} - v) = 0 "
                                 f"(residual {radial.max():.3g} m²/s > {tolerance:.3g})")
            if np.any(d[:, 2] <= 0.0):
                raise ValueError(f"state has the load at or above quadrotor {i}: n_z <= 0 is outside the chart (E2)")
            if self.lagged and np.any(np.abs(np.linalg.norm(x[:, plain + 3 * i:plain + 3 * i + 3], axis=1) - 1.0)
                                      > tolerance):
                raise ValueError(f"state violates quadrotor {i}'s thrust direction constraint |r_{i}| = 1")
        return x

    def sample_episodes(self, rng: np.random.Generator, rows: int, overrides: Mapping[str, np.ndarray]
                        ) -> dict[str, Any]:
        """Draw N episodes in the single env's order (load mass, attitude gains, task parameters,
        load offset, swing angles (N, n, 2), load velocity, relative velocities (N, n, 3)), so
        that n = 1 draws what ``SlungLoad-v1`` draws; then the impulses due at reset."""
        n = self.num_quads
        mass, gains, q = draw_parameters(self, rng, (rows, n), self.load_mass_spec, overrides)
        ranges = self.initial_ranges
        offset = rng.uniform(-1.0, 1.0, size=(rows, 3)) * ranges.position
        angles = rng.uniform(-1.0, 1.0, size=(rows, n, 2)) * ranges.swing
        load_velocity = rng.uniform(-1.0, 1.0, size=(rows, 3)) * ranges.velocity
        swing_velocity = rng.uniform(-1.0, 1.0, size=(rows, n, 3)) * ranges.velocity
        if "state" in overrides:
            x = overrides["state"].copy()
        else:
            x = self._start_states(q, mass, gains, offset, angles, load_velocity, swing_velocity)
        if self.impulses:  # the scheduled kicks with time ≤ 0 act at reset, as in the single env
            c = model.constants(self.physics(mass, None if gains is None else tuple(gains.T)))
            x = join(kicks.apply_due(self.impulses, c, tuple(x.T), 0, None, ARRAY_OPS), (rows,))
        return {"load_mass": mass, "attitude_gain": gains, "task_params": q, "state": x}

    def _start_states(self, q: np.ndarray, mass: np.ndarray, gains: Any, offset: np.ndarray, angles: np.ndarray,
                      load_velocity: np.ndarray, swing_velocity: np.ndarray) -> np.ndarray:
        """The random starts about p_ref(0): cable i at the chart angles (φ_i, θ_i) of its
        formation direction plus the drawn ones, then projected onto the n-cable manifold."""
        rows, n = offset.shape[0], self.num_quads
        p_ref, v_ref = self.task.reference(np.zeros(rows), tuple(np.asarray(q, dtype=np.float64).T), ARRAY_OPS)
        p = [p_ref[k] + offset[:, k] for k in range(3)]
        v = [v_ref[k] + load_velocity[:, k] for k in range(3)]
        P, V = [], []
        for i, L in enumerate(self.cable_lengths):
            phi = self.formation_chart[i][0] + angles[:, i, 0]
            theta = self.formation_chart[i][1] + angles[:, i, 1]
            cos_phi = np.cos(phi)
            direction = (cos_phi * np.sin(theta), -np.sin(phi), cos_phi * np.cos(theta))  # n̂ of (8)
            sv = swing_velocity[:, i, :].T
            radial = sv[0] * direction[0] + sv[1] * direction[1] + sv[2] * direction[2]
            P += [p[k] + L * direction[k] for k in range(3)]
            V += [v[k] + (sv[k] - radial * direction[k]) for k in range(3)]
        components = (*p, *v, *P, *V)
        if self.lagged:
            components += (0.0, 0.0, 1.0) * n  # r_i start at e3, the hover thrust direction
        c = model.constants(self.physics(mass, None if gains is None else tuple(gains.T)))
        return join(model.project(components, c), (rows,))


# The signature help() and option_names() show: the team's own options, then the shared ones.
TeamConfig.__init__.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    [p for p in inspect.signature(TeamConfig.__init__).parameters.values() if p.kind != p.VAR_KEYWORD]
    + list(_SHARED_PARAMETERS), return_annotation="None")


def configure_vector_env(env: Any, env_kwargs: Mapping[str, Any], max_episode_steps: Any
                         ) -> tuple[TeamConfig, np.ndarray, np.ndarray]:
    """A team vector env's (numpy or torch) ``_cfg``, ``max_episode_steps`` (default: the task's)
    and spaces (one sub-env's, batched over ``env.num_envs``); returns the config and the
    observation bounds (low, high)."""
    env._cfg = cfg = TeamConfig.from_options(env_kwargs)
    env.max_episode_steps = _validate.integer(cfg.task.max_episode_steps if max_episode_steps is None
                                              else max_episode_steps, "max_episode_steps", minimum=1)
    low, high = cfg.observation_bounds()
    env.single_observation_space = spaces.Box(low, high, dtype=cfg.observation_dtype)
    env.single_action_space = spaces.Box(-1.0, 1.0, shape=(cfg.num_quads, 3), dtype=np.float32)
    env.observation_space = batch_space(env.single_observation_space, env.num_envs)
    env.action_space = batch_space(env.single_action_space, env.num_envs)
    return cfg, low, high


def _gain_spec(value: Any) -> float | tuple[float, float]:
    if isinstance(value, (tuple, list)) or (isinstance(value, np.ndarray) and value.ndim > 0):
        if len(value) != 2:
            raise ValueError(f"attitude_gain range must be (low, high), got {value!r}")
        low = _number(value[0], "attitude_gain low", positive=True, maximum=MAX_RATE)
        high = _number(value[1], "attitude_gain high", positive=True, maximum=MAX_RATE)
        if low > high:
            raise ValueError(f"attitude_gain range must have low <= high, got {value!r}")
        return (low, high)
    return _number(value, "attitude_gain", positive=True, maximum=MAX_RATE)

