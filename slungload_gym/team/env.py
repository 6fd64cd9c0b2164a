"""The single team Gymnasium environment :class:`SlungLoadTeamEnv`
(``slungload_gym/SlungLoadTeam-v0``)."""

from __future__ import annotations

import inspect
import math
from collections import deque
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .. import _validate
from .._ops import FLOAT_OPS
from .._shell import ConfigAccessors, SingleReference
from ..functional import EpisodeState
from . import kicks, model, step as team_step
from .config import TeamConfig

__all__ = ["SlungLoadTeamEnv", "make_params"]

_TRAIL_LENGTH = 250


def make_params(cfg: TeamConfig, load_mass: Any, gains: Any, task_params: tuple) -> team_step.TeamParams:
    """The :class:`~slungload_gym.team.step.TeamParams` of episodes (floats or (N,) rows)."""
    gains = None if gains is None else tuple(gains)
    return team_step.TeamParams(load_mass, gains, task_params, model.constants(cfg.physics(load_mass, gains)))


class SlungLoadTeamEnv(SingleReference, ConfigAccessors, gym.Env):
    r"""n quadrotors carry one point load on taut cables (issue 22), the single env's task.

    ## Description

    Load of mass m at p, quadrotor i of mass M_i at P_i on a massless cable of length L_i
    (:mod:`slungload_gym.team.model`: the tensions solve A T = b, RK4 over the control period,
    then the momentum-keeping projection onto the n-cable manifold). Each agent commands the
    total non-gravity force u_i of its quadrotor; with ``attitude_gain`` the force turns with
    the first-order attitude loop (21) per quadrotor. The load tracks the task's reference
    (hover, square, circle, velocity) as in ``SlungLoad-v1``. With ``num_quads=1`` and the
    default parameters this env equals ``SlungLoad-v1`` (state, observation, reward,
    termination) under the same actions (tests/test_team_env.py, 1e-12).

    ## Action Space

    ``Box(-1, 1, (n, 3), float32)``: row i maps affinely to quadrotor i's force box, the single
    env's ratios on F̂_i = (M_i + m̂/n)·g: u_x, u_y ∈ ±horizontal_force_ratio·F̂_i, u_z ∈
    vertical_force_ratio·F̂_i. ``force_from_action`` / ``action_from_force`` map (…, n, 3).

    ## Observation Space

    ``Box`` of ``observation_dtype``, 6 + 6n entries (6 + 9n with the attitude loop): the load's
    position error e_p = p − p_ref(t) and velocity error e_v = v − v_ref(t), then for each
    quadrotor i its cable direction n_i = (P_i − p)/L_i, its relative velocity w_i = V_i − v
    (and its thrust direction r_i with the loop). Bounds as the single env's.

    ## Rewards

    The single env's reward with its per-quadrotor terms averaged (see
    :mod:`slungload_gym.team.step`): the swing term measures 1 − n_iᵀf_i from the formation's
    cable directions f_i, the effort term |u_i − F̂_i e3|²/F̂_i².

    ## Starting State

    The load at p_ref(0) plus a uniform ±``initial_position_range`` offset, cable i at the chart
    angles of its formation direction (``formation_angle`` from the vertical, default 30° for
    n ≥ 2, azimuths 2πi/n) plus uniform ±``initial_swing_range``, random velocities as the
    single env's, then projected onto the manifold. Reset options: ``state`` (the flat
    (p, v, P_1…P_n, V_1…V_n[, r_1…r_n]) layout, every cable checked), ``target``, ``load_mass``,
    ``attitude_gain`` (one value or n).

    ## Episode End

    ``info["termination"]`` codes as ``slungload_gym.TERMINATION_REASONS``: 1 non_finite, 2
    out_of_chart (any n_z,i ≤ 0), 3 slack_cable (any T_i ≤ 0: the taut model no longer holds),
    4 cable_angle (any cable beyond ``max_cable_angle`` from the vertical), 5 position_error.

    ## Info

    ``tension`` (n,) [N], ``cable_angles`` (n, 2), ``load_mass``, ``attitude_gain`` (n,),
    ``thrust_efficiency``, ``time``, ``reference_position``, ``reference_velocity``, the
    ``reward_*`` terms, ``termination``.

    ## Arguments

    ``num_quads`` (3), ``quad_masses`` (one number or n; 1.442 kg), ``cable_lengths`` (one or n;
    0.9 m), ``load_mass`` (float or (low, high); 0.145 kg), ``nominal_load_mass`` (what the
    force boxes assume; default the mass or the range's midpoint), ``gravity``,
    ``formation_angle``, and the single env's ``attitude_gain``, ``task``, ``task_kwargs``,
    ``control_period``, ``substeps``, ``battery_drain_rate``, ``min_thrust_efficiency``,
    ``wind_force`` (on the load), ``quad_wind_force`` (a (3,) force on every quadrotor, or
    (n, 3), row i on quadrotor i), the initial ranges, the reward weights, ``max_cable_angle``,
    ``max_position_error``, the force-box ratios, ``observation_dtype``,
    ``observation_velocity_bound``, ``render_mode``, ``render_fps``, and the kicks
    (:mod:`slungload_gym.team.kicks`):

    * ``impulses``: the single env's list of dicts ``time``, ``body`` (``"load"``, default, or
      ``"quad"``), ``delta_velocity``, plus ``index`` (0 … n−1, the kicked quadrotor) for
      ``"quad"``: required when n > 1, 0 by default when n = 1, so a ``SlungLoad-v1`` schedule
      carries over. Applied at the first control instant k·dt ≥ time − 1e-9 s (at reset if
      time ≤ 0), then the state is projected back onto the n-cable manifold keeping the centre
      of mass and the total momentum: the momentum jumps by exactly m·Δv or M_i·Δv.
    * ``random_impulse_rate`` [1/s] and ``random_impulse_scale`` [m/s]: Poisson kicks checked
      once per period, on one body drawn uniformly from the load and the n quadrotors, Δv ~
      N(0, scale² I); the draws are the single env's, in its order (n = 1 equals ``SlungLoad-v1``).

    Not (yet) for the team: the hybrid cable.

    ## Version History

    * v0: the team lift (issue 22). Added since, without changing the other options'
      behaviour: ``impulses``, ``random_impulse_rate``/``random_impulse_scale``, per-quadrotor
      ``quad_wind_force`` rows, and SAME_STEP autoreset on the torch engine.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 50}

    def __init__(self, *, render_mode: str | None = None, render_fps: float | None = None, **options: Any) -> None:
        self._cfg = cfg = TeamConfig.from_options(options)
        low, high = cfg.observation_bounds()
        self.observation_space = spaces.Box(low, high, dtype=cfg.observation_dtype)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(cfg.num_quads, 3), dtype=np.float32)
        self._set_render_mode(render_mode, render_fps)
        self._clip_always = cfg.observation_dtype == np.float64
        self._state: EpisodeState | None = None
        self._params: team_step.TeamParams | None = None
        self._renderer = None
        self._trail: deque = deque(maxlen=_TRAIL_LENGTH)
        self._drawn_forces: tuple | None = None

    # ------------------------------------------------------------------------------------------
    @property
    def num_quads(self) -> int:
        return self._cfg.num_quads

    @property
    def formation(self) -> np.ndarray:
        """The formation's cable directions f_i, (n, 3)."""
        return np.array(self._cfg.formation)

    @property
    def time(self) -> float:
        return self._state.step * self._cfg.dt if self._state is not None else 0.0

    @property
    def load_mass(self) -> float:
        return self._params.load_mass if self._state is not None else self._cfg.nominal_load_mass

    @property
    def state(self) -> np.ndarray:
        """The flat physical state (p, v, P_1…P_n, V_1…V_n[, r_1…r_n]), a float64 copy."""
        self._require_reset()
        return np.array(self._state.x, dtype=np.float64)

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=_validate.seed(seed))
        cfg = self._cfg
        episode = cfg.sample_episodes(self.np_random, 1, cfg.parse_options(options, 1))
        gains = episode["attitude_gain"]
        self._params = make_params(cfg, float(episode["load_mass"][0]),
                                   None if gains is None else tuple(float(g) for g in gains[0]),
                                   tuple(float(c) for c in episode["task_params"][0]))
        self._state = EpisodeState(tuple(episode["state"][0].tolist()), 0, 0, None)
        result = team_step.observe(cfg, self._state, self._params, FLOAT_OPS)
        self._last_obs = self._make_obs(result.observation, result.inside)
        self._trail.clear()
        self._drawn_forces = None
        if self.render_mode is not None:
            self._trail.append(self._state.x[0:3])
        if self.render_mode == "human":
            self.render()
        return self._last_obs, self._info(result)

    def _info(self, result: team_step.TeamResult) -> dict[str, Any]:
        return team_step.info_values(self._cfg, self._params, result, FLOAT_OPS, np.float64, np.array, np.int64)

    def _actions(self, action: Any) -> list:
        n = self._cfg.num_quads
        a = _validate.real_array(action, "action")
        if a.shape != (n, 3):
            raise ValueError(f"action must have shape ({n}, 3) (num_quads={n}), got shape {a.shape}")
        rows = a.tolist()
        if not all(math.isfinite(v) for row in rows for v in row):
            raise ValueError(f"action must be finite, got {rows} (NaN or inf)")
        return rows

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = self._actions(action)
        cfg, params = self._cfg, self._params
        if cfg.random_kicks:  # this period's draws, before the step (the single env's order)
            kicked, load_dv, quad_dv = kicks.sample_random_kicks(cfg, self.np_random, 1)
            params = params._replace(random_kicks=(bool(kicked[0]), load_dv[0].tolist(), quad_dv[0].tolist()))
        self._state, result = team_step.step(cfg, self._state, params, a, FLOAT_OPS)
        if result.finite:
            self._last_obs = self._make_obs(result.observation, result.inside)
            obs = self._last_obs
        else:
            obs = self._last_obs.copy()
        if self.render_mode is not None:
            self._trail.append(self._state.x[0:3])
            self._drawn_forces = result.forces
            if self.render_mode == "human":
                self.render()
        return obs, float(result.reward), result.termination != 0, False, self._info(result)

    # ------------------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if not self._render_ready():
            return None
        if self._renderer is None:
            from ..render import TeamRenderer

            self._renderer = TeamRenderer(max(self._cfg.cable_lengths), human=self.render_mode == "human",
                                          fps=self.metadata["render_fps"])
        n, x = self._cfg.num_quads, self.state
        quads = x[6:6 + 3 * n].reshape(n, 3)
        if self._cfg.lagged:
            directions = x[6 + 6 * n:].reshape(n, 3)
        elif self._drawn_forces is not None:
            forces = np.array(self._drawn_forces)
            directions = forces / np.linalg.norm(forces, axis=1, keepdims=True)
        else:
            directions = None
        frame = self._renderer.draw_team(x[0:3], quads, directions, self.reference()[0], np.array(self._trail),
                                         self.time)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self._close_renderer()


SlungLoadTeamEnv.__init__.__signature__ = TeamConfig.signature(  # type: ignore[attr-defined]
    first=[inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)],
    last=[inspect.Parameter("render_mode", inspect.Parameter.KEYWORD_ONLY, default=None, annotation="str | None"),
          inspect.Parameter("render_fps", inspect.Parameter.KEYWORD_ONLY, default=None, annotation="float | None")])
