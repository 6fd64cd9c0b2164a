"""The single Gymnasium environment :class:`SlungLoadEnv`."""

from __future__ import annotations

import inspect
import math
from collections import deque
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import EnvConfig
from .observation import (OBSERVATION_SLICES, OBSERVATION_SLICES_LAG, observation_bounds, observation_slices,
                          split_observation)
from . import _validate, episode_start
from ._shell import TRAIL_LENGTH, ConfigAccessors, SingleReference
from ._validate import HOST_FLOAT_DTYPES, real_array
from .dynamics import SlungLoadParams
from .bodies import flatten, unflatten
from .functional import EpisodeParams, EpisodeState, StepResult
from . import functional
from ._ops import FLOAT_OPS

_ONE_ROW = np.ones(1, dtype=bool)  # the single env's reset mask for its draw source

__all__ = ["SlungLoadEnv", "OBSERVATION_SLICES", "OBSERVATION_SLICES_LAG", "split_observation",
           "observation_slices"]


# HOST_FLOAT_DTYPES as a set: a float64 action's dtype is found by its hash (34 ns) where the
# tuple compared it with float32 first (128 ns); other dtypes take the validating path as before.
_FAST_ACTION_DTYPES = frozenset(HOST_FLOAT_DTYPES)


def _info_converter(spec: tuple[tuple[str, str], ...]) -> Any:
    """The single env's info from :func:`functional.info_values`' raw values: each named by
    `spec` and converted by its kind (f: np.float64, v: np.array, i: np.int64), written as one
    dict display generated from `spec` (a loop over the entries cost 5 % more instructions per
    step under callgrind; this display about 1 %)."""
    entries = ", ".join(f"{key!r}: {kind}(raw[{i}])" for i, (key, kind) in enumerate(spec))
    return eval(f"lambda raw: {{{entries}}}", {"f": np.float64, "v": np.array, "i": _int64})  # noqa: S307


# np.int64 of the small integers (termination codes, cable phase, event counts): np.int64(int)
# costs 161 ns, a lookup about 60 (the same immutable values).
_SMALL_INT64 = {i: np.int64(i) for i in range(64)}


def _int64(value: Any, _small: dict = _SMALL_INT64) -> np.int64:
    """np.int64(value), from the table for 0 … 63."""
    found = _small.get(value)
    return np.int64(value) if found is None else found


class SlungLoadEnv(SingleReference, ConfigAccessors, gym.Env):
    r"""A quadrotor lifting a point-mass load on a rigid cable (Pereira & Dimarogonas).

    ## Description

    The state is the paper's ``x = (p, v, P, V)`` (load position/velocity, quad position/velocity,
    world frame, z up) on the cable manifold Ω_x (2); with an attitude lag it is the augmented
    ``(x, r)`` of (20)–(21), r the thrust direction. The agent commands the total non-gravity
    force u on the quad (the paper's input of (5)), held constant over each control period of
    ``control_period`` s and integrated with ``substeps`` RK4 steps of (5) (or (21)), then
    projected back onto Ω_x (E1: corrected tension). The task is to make the load track a
    reference p_ref(t), v_ref(t) (``task``): hover at a set point (the paper's problem), the
    Fig. 6 square, a circle, or constant-velocity tracking (Remark 1). Optional disturbances:
    unknown load mass (Remark 2), attitude-control lag (Section VI), battery drain (Fig. 7),
    wind on the load and on the quad, scheduled/random velocity kicks (Fig. 5).

    ## Action Space

    ``Box(-1, 1, (3,), float32)``, mapped affinely to the force box (per axis, from the nominal
    parameters, F̂ = (M + m̂)·g): ``u_x, u_y ∈ ±horizontal_force_ratio·F̂`` (default ±0.75·F̂ =
    ±11.68 N) and ``u_z ∈ [0.05, 2]·F̂`` (default [0.78, 31.1] N), which contains the range of the
    paper's controller (14)–(15) (±9.08 N, [13.03, 18.11] N) with margin and keeps |u| > 0 so (21)
    is defined. ``force_from_action(a)`` / ``action_from_force(u)`` are the map and its inverse
    (batched, float64; step accepts float64 actions too). Actions outside [−1, 1] are clipped;
    non-finite actions or a wrong shape raise ValueError.

    ## Observation Space

    ``Box`` of ``observation_dtype`` (float32 by default), 12 entries, or 15 with the attitude lag:

    | index | name (``OBSERVATION_SLICES``) | quantity                    | unit | bounds                         |
    |-------|-------------------------------|-----------------------------|------|--------------------------------|
    | 0–2   | ``position_error``            | e_p = p − p_ref(t)          | m    | ±2·max_position_error (±6)     |
    | 3–5   | ``velocity_error``            | e_v = v − v_ref(t)          | m/s  | ±observation_velocity_bound (±50) |
    | 6–8   | ``cable_direction``           | n = (P − p)/L  (7)          | –    | [−1, 1]                        |
    | 9–11  | ``relative_velocity``         | w = V − v                   | m/s  | ±observation_velocity_bound (±50) |
    | 12–14 | ``thrust_direction`` (lag)    | r, thrust direction (21)    | –    | [−1, 1]                        |

    With ``cable_model="hybrid"`` one more entry comes last (index 12, or 15 with the lag):
    ``cable_length_ratio`` = |P − p|/L ∈ [0, 1], exactly 1 while the cable is taut and below 1
    while it is slack (at most 1 − 2⁻²⁴, so float32 keeps the phase); n is then
    (P − p)/|P − p|, so the slack phase is observable.

    Values are clipped to these bounds; that is only active far outside normal operation (the
    position-error termination keeps |e_p| ≤ max_position_error until the final step).

    ``split_observation(obs)`` names the parts (batched). The load mass, the attitude gain and
    the time are never observed. The quad's position error is ``e_p + L·n`` and its velocity
    error ``e_v + w``, so the paper's controller (14)–(15) is a function of the observation (and
    its own integral ξ).

    ## Rewards

    ``reward = alive_bonus · exp(reward_position + reward_velocity + reward_swing + reward_effort)``
    with the (non-positive) terms, all in ``info``:

    * ``reward_position = −position_weight·|e_p|²``
    * ``reward_velocity = −velocity_weight·|e_v|²``
    * ``reward_swing = −swing_weight·(1 − n_z)`` (≈ ½·swing_weight·angle²)
    * ``reward_effort = −effort_weight·|u − F̂ e3|²/F̂²`` (u the commanded, clipped force)
    * ``reward_alive = alive_bonus``

    So each step pays in (0, alive_bonus] and ending an episode early never pays. The step
    that ends on a non-finite state pays 0.

    ## Starting State

    The load starts at p_ref(0) plus a uniform offset in ±``initial_position_range`` per axis,
    the cable at angles (φ, θ) uniform in ±``initial_swing_range``, the load velocity v_ref(0)
    plus a uniform ±``initial_velocity_range`` per axis and the quad with a random relative
    velocity (uniform ±``initial_velocity_range`` per axis, its radial part removed), then
    projected onto Ω_x. Defaults: hover and velocity 0.5 m / 0.3 rad / 0.1 m/s; square and
    circle 0 (at rest at p_ref(0), hovering). With the attitude lag r starts at e3, the hover
    thrust direction. The load mass (and attitude gain) is drawn per episode when given as a
    range. Reset options: ``state`` (physical state, 12 or 15 values on Ω_x within 1e-9, n_z >
    0), ``target`` (hover/velocity/circle: set point/origin/centre), ``load_mass``,
    ``attitude_gain``. Scheduled impulses with time ≤ 0 are applied at reset.

    ## Episode End

    Termination (``info["termination"]`` is the code of the first that holds, else 0; the names
    are ``slungload_gym.TERMINATION_REASONS[code]``, the codes ``TERMINATION_CODES[name]``):

    * 1 ``"non_finite"``: the integrated state is not finite; the last finite observation and
      state are kept and the reward is 0.
    * 2 ``"out_of_chart"``: n_z ≤ 0, the load at or above the quad (outside the chart (8), E2).
    * 3 ``"slack_cable"``: the tension T(x_{k+1}, η u_k) of (6) (E1) is ≤ 0. With the hybrid
      cable only if ``terminate_on_slack=True``: the cable went slack during the period or is
      slack at its end.
    * 4 ``"cable_angle"``: the angle of n from vertical exceeds ``max_cable_angle``.
    * 5 ``"position_error"``: |e_p| > ``max_position_error``.
    * 6 ``"load_contact"`` (hybrid cable): |P − p| < 0.05·L, the slack load reaches the quad
      (outside the point-mass model); it takes precedence over codes 2–5.

    Truncation: by ``gym.make``'s ``TimeLimit`` at the registered ``max_episode_steps``
    (SlungLoad-v1 500 = 10 s, Square 3000 = 60 s, Circle 1500 = 30 s, Velocity 1000 = 20 s; the
    v2 ids alike).
    The unwrapped env never truncates.

    ## Info

    Every value is a numpy scalar or array (float64, or int64 for ``termination``), never
    NaN or inf: ``tension`` [N] (as above; at reset under the nominal hover force F̂ e3),
    ``cable_angles`` (φ, θ) of (8) [rad], ``load_mass`` [kg], ``attitude_gain`` [1/s] (0.0 =
    instant force, no lag), ``thrust_efficiency`` η at ``time`` (it scales the next action's
    force), ``time`` [s], ``reference_position``, ``reference_velocity``, the ``reward_*`` terms
    (at reset with u = F̂ e3), ``termination`` (the reason's code, 0 while running). With the
    hybrid cable also ``cable_taut`` (int64 1/0 at ``time``; ``tension`` is 0 while slack),
    ``slack_events`` and ``jerks`` (int64 counts in the period, kicks included) and
    ``jerk_energy_loss`` [J] (the energy the jerks dissipated in the period).
    Reset and step infos have the same keys.

    ## Hybrid cable

    ``cable_model="hybrid"`` lets the load fly free when the tension vanishes and jerks the cable
    taut again (``slungload_gym._hybrid``): taut phase (5)–(6) as above; slack phase with the
    load ballistic (gravity and the load's wind) and the quad under its thrust (and (21)); the
    jerk at |P − p| = L while separating (w_r = nᵀ(V − v) > 0) is the impulse
    J = (1 + e)·μ·w_r along n, μ = Mm/(M + m), v += (J/m)n, V −= (J/M)n: momentum is kept,
    ½μ(1 − e²)w_r² is lost, and the radial velocity after it is −e·w_r. The times of T = 0 and
    of |P − p| = L are located inside the RK4 substeps to 1e-12 s (a tension dip shorter than a
    substep is found too). A rebound slower than 1 mm/s is absorbed (the stick rule; it ends
    the Zeno sequence of ever smaller bounces). The projection onto Ω_x applies only while
    taut. Kicks that separate a taut cable jerk it; kicks that bring the bodies together
    slacken it. ``reset(options={"state": x})`` also accepts slack states (|P − p| < L, any
    relative velocity). The paper's controller (14)–(15) assumes a taut cable; after a slack
    phase it keeps flying on the observed n and w, and recovers from Fig. 5-sized kicks
    (``slungload demo --cable-model hybrid``).

    ## Arguments

    * ``params`` (SlungLoadParams): true physics (M, m, L, g); default Section VII.
    * ``load_mass`` (float | (low, high) | None): the true load mass [kg]; a range is drawn
      uniformly per episode; None = ``params.load_mass``.
    * ``nominal_params`` (SlungLoadParams | None): what the controller and the force box assume
      (Remark 2); default ``params`` as given, whatever ``load_mass`` draws, so an unknown load
      mass is a real model mismatch (E8).
    * ``attitude_gain`` (None | float | (low, high)): k̄ of (21) [1/s]; None = force acts at once
      (5); a range is drawn per episode. With a gain the state and observation have 15 entries.
    * ``task`` (str | Task): "hover", "square", "circle" or "velocity"; ``task_kwargs`` its options
      (see :mod:`slungload_gym.tasks`, e.g. ``target``, ``radius``, ``period``, ``velocity``).
    * ``control_period`` (float, 0.02 s), ``substeps`` (int, 3): RK4 steps per period (energy drift ≤ 2e-8 of the swing energy and error vs DOP853 ~1e-7 m over 10 s).
    * ``battery_drain_rate`` (float, 0 1/s) and ``min_thrust_efficiency`` (float, 0): η(t) =
      max(exp(−rate·t), floor); the delivered force over a period is η(t_k)·u_k.
    * ``wind_force`` (3-vector, 0 N): constant external force on the load; ``quad_wind_force``
      (3-vector, 0 N): on the quad (added to the thrust, not steered by the attitude loop).
    * ``impulses`` (list of dict(time, body="load"|"quad", delta_velocity)): scheduled kicks,
      applied at the first control instant ≥ time, then projected onto Ω_x (momentum kept,
      radial relative velocity removed); ``random_impulse_rate`` (1/s, Poisson, 0) with
      ``random_impulse_scale`` (m/s, per-axis std of Δv, 0.5), body load or quad at random.
    * ``initial_position_range`` [m], ``initial_swing_range`` [rad], ``initial_velocity_range``
      [m/s]: the random start (None = the task's default).
    * ``position_weight`` (1.0 1/m²), ``velocity_weight`` (0.1 s²/m²), ``swing_weight`` (1.0),
      ``effort_weight`` (0.1), ``alive_bonus`` (1.0): the reward.
    * ``max_cable_angle`` (rad, 60°), ``max_position_error`` (m, 3.0): termination limits.
    * ``horizontal_force_ratio`` (0.75), ``vertical_force_ratio`` ((0.05, 2.0)): the force box in
      units of F̂; it must contain the paper controller's range.
    * ``observation_dtype`` (float32 | float64); ``observation_velocity_bound`` (m/s, 50): the
      observation box of e_v and w.
    * Every value is validated at construction (a ValueError names the argument); magnitudes are
      bounded so that no derived quantity overflows (``slungload_gym._validate``: positions
      ≤ 1e4 m, speeds ≤ 1e3 m/s, forces ≤ 1e5 N, masses in [1e-4, 1e4] kg, L in [1e-3, 1e3] m,
      rates and gains ≤ 1e6 1/s, weights ≤ 1e6).
    * ``cable_model`` ("taut" | "hybrid", "taut"): the paper's rigid cable (5)–(6), or the hybrid
      slack–taut cable above; ``restitution`` (e ∈ [0, 1], 0 = inelastic; hybrid only);
      ``terminate_on_slack`` (None = True for "taut", the only valid value there, and False for
      "hybrid").
    * ``episode_draws`` ("legacy" | "counter", "legacy"; the v2 ids set "counter"): where the
      episodes and random kicks are drawn from: the env's ``np_random`` in one fixed order (v1,
      the stream of the shipped checkpoints), or Philox4x32-10 of (key, episode, step) (v2, see
      the Version History).
    * ``render_mode`` (None | "rgb_array" | "human"), ``render_fps`` (default 1/control_period):
      a 640×480 RGB frame, side (x–z) and top (x–y) views, drawn with pygame (the ``render`` extra).

    ## Version History

    * v2: every episode (initial state, load mass, attitude gain, task parameters) and every
      random kick is drawn by a counter-based generator (Philox4x32-10,
      ``episode_draws="counter"``): episode k of a sub-env is a pure function of its key (from
      ``np_random`` at ``reset(seed=...)``) and k, so the single env, the numpy vector env and
      the torch engine (on its device) draw the same episodes, whatever N and whenever the other
      sub-envs reset, and sub-env i of a vector env seeded s equals the single env seeded s + i.
      The distributions are v1's; the random stream is new. Dynamics, observations, rewards and
      every other argument are v1's.
    * v1: ``nominal_params`` defaults to ``params`` whatever ``load_mass`` draws (v0 used the
      fixed true mass or the range's midpoint, so the controller and the force box "knew" the
      unknown mass); every ``info`` value is a numpy scalar or array, and ``info["termination"]``
      an int64 code (names in ``TERMINATION_REASONS``; v0: a str); the native vector env's
      default autoreset is NEXT_STEP, with SAME_STEP and DISABLED selectable (v0: SAME_STEP
      only); bad constructor values, options and actions (bools, strings, complex, masked
      entries, magnitudes whose derived quantities overflow) raise a ValueError naming them.
      Dynamics, observations and rewards are unchanged for every v0 argument set except
      ``load_mass`` without ``nominal_params``.
    * v1, later addition (no behaviour change for existing arguments): ``cable_model="hybrid"``
      with ``restitution`` and ``terminate_on_slack``, the ``load_contact`` termination code 6
      and the hybrid info keys; the default ``cable_model="taut"`` is unchanged.
    * v0: initial version (no longer registered; ``gym.make`` of a v0 id raises
      ``DeprecatedEnv`` naming the v1 id).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 50}

    def __init__(self, *, render_mode: str | None = None, render_fps: float | None = None, **options: Any) -> None:
        # Every option is declared once, by EnvConfig (the signature below is built from it).
        self._cfg = EnvConfig.from_options(options)
        cfg = self._cfg
        low, high = observation_bounds(cfg)
        self.observation_space = spaces.Box(low, high, dtype=cfg.observation_dtype)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._set_render_mode(render_mode, render_fps)
        self.observation_slices = observation_slices(cfg.lagged, cfg.hybrid)

        # float64 observations can exceed |n_i| <= 1 by rounding; float32 casting cannot.
        self._clip_always = cfg.observation_dtype == np.float64
        self._has_random_kicks = cfg.disturbances.random_impulse_rate > 0.0
        self._draws = episode_start.episode_draws(cfg, 1)  # episodes and kicks: np_random or Philox
        self._info_of = _info_converter(functional.info_spec(cfg))
        self._state: EpisodeState | None = None
        self._params: EpisodeParams | None = None
        self._renderer = None
        self._trail: deque = deque(maxlen=TRAIL_LENGTH)
        self._drawn_force: tuple[float, float, float] | None = None  # last commanded force, for render

    # ------------------------------------------------------------------------------------------
    @property
    def params(self) -> SlungLoadParams:
        """The true physical parameters, with this episode's load mass once reset."""
        p = self._cfg.params
        if self._state is None:
            return p
        return SlungLoadParams(p.quad_mass, self._params.load_mass, p.cable_length, p.gravity)

    @property
    def time(self) -> float:
        return self._state.step * self._cfg.dt if self._state is not None else 0.0

    @property
    def load_mass(self) -> float:
        return self._params.load_mass if self._state is not None else self._cfg.params.load_mass

    @property
    def attitude_gain(self) -> float | None:
        """k̄ of this episode, or None without the lag."""
        if not self._cfg.lagged:
            return None
        if self._state is None:
            spec = self._cfg.attitude_gain_spec
            return spec if isinstance(spec, float) else None
        return self._params.attitude_gain

    @property
    def thrust_efficiency(self) -> float:
        return self._cfg.disturbances.thrust_efficiency(self.time, FLOAT_OPS)

    @property
    def state(self) -> np.ndarray:
        """The physical state (p, v, P, V[, r]), a float64 copy."""
        self._require_reset()
        return np.array(flatten(self._state.x), dtype=np.float64)

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        seed = _validate.seed(seed)
        super().reset(seed=seed)
        cfg = self._cfg
        overrides = episode_start.parse_options(cfg, options, 1)
        self._draws.seed(self.np_random, seed, _ONE_ROW)
        episode = self._draws.episodes(self.np_random, _ONE_ROW, overrides)
        p = cfg.params
        gain = episode["attitude_gain"]
        self._params = EpisodeParams(p.quad_mass, float(episode["load_mass"][0]), p.cable_length,
                                     None if gain is None else float(gain[0]),
                                     tuple(float(c) for c in episode["task_params"][0]))
        x = unflatten(episode["state"][0].tolist())
        if cfg.hybrid:
            x, pointer, taut = functional.reset_kicks(cfg, self._params, x, FLOAT_OPS,
                                                      bool(episode_start.cable_taut(cfg, episode["state"])[0]))
        else:
            (x, pointer), taut = functional.reset_kicks(cfg, self._params, x, FLOAT_OPS), None
        self._state = EpisodeState(x, 0, pointer, taut)
        return self._observe()

    def set_state(self, state: Any) -> np.ndarray:
        """Replace the physical state (validated like reset's "state" option); time and episode
        parameters are kept. Returns the new observation."""
        self._require_reset()
        checked = episode_start.validate_state(self._cfg, state, 1)
        x, taut = unflatten(checked[0].tolist()), None
        if self._cfg.hybrid:
            x, taut = functional.release_boundary(self._cfg, self._params, x,
                                                  bool(episode_start.cable_taut(self._cfg, checked)[0]), FLOAT_OPS)
        self._state = self._state._replace(x=x, cable_taut=taut)
        obs, _ = self._observe()
        return obs

    def _observe(self) -> tuple[np.ndarray, dict[str, Any]]:
        """Observation and info at the current state, with the nominal hover force as the held
        command (reset-time convention)."""
        result = functional.observe(self._cfg, self._state, self._params, FLOAT_OPS)
        obs = self._make_obs(result.observation, result.inside)
        self._last_obs = obs
        self._trail.clear()
        self._drawn_force = None
        if self.render_mode is not None:
            self._trail.append(self._state.x.load.position)
        info = self._info(result)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _info(self, result: StepResult) -> dict[str, Any]:
        """The info values of `result` as numpy scalars and arrays, by their kind."""
        return self._info_of(functional.info_values(self._cfg, self._params, result, FLOAT_OPS))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if type(action) is np.ndarray and action.shape == (3,) and action.dtype in _FAST_ACTION_DTYPES:
            a = action.tolist()  # fast path; float32 -> float is exact
        else:
            a = real_array(action, "action")  # float64; refuses bools, strings, complex, masked entries
            if a.shape != (3,):
                raise ValueError(f"action must have shape (3,), got shape {a.shape}")
            a = a.tolist()
        # a finite sum has finite terms (one call); else (also a sum that overflowed) test each
        if not math.isfinite(a[0] + a[1] + a[2]) and not (math.isfinite(a[0]) and math.isfinite(a[1])
                                                          and math.isfinite(a[2])):
            raise ValueError(f"action must be finite, got {a} (NaN or inf)")
        cfg = self._cfg
        random_kicks = None
        if self._has_random_kicks:
            kicked, load_dv, quad_dv = self._draws.kicks(self.np_random, self._state.step, None)
            random_kicks = (bool(kicked[0]), load_dv[0].tolist(), quad_dv[0].tolist())
        self._state, result = functional.step(cfg, self._state, self._params, a, FLOAT_OPS, random_kicks)
        if result.finite:
            obs = self._make_obs(result.observation, result.inside)
            self._last_obs = obs
        else:
            obs = self._last_obs.copy()
        info = self._info_of(functional.info_values(cfg, self._params, result, FLOAT_OPS))  # as _info, inline
        if self.render_mode is not None:
            self._trail.append(self._state.x.load.position)
            self._drawn_force = result.force
            if self.render_mode == "human":
                self.render()
        return obs, float(result.reward), result.termination != 0, False, info

    # ------------------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if not self._render_ready():
            return None
        self._open_renderer()
        p_ref, _ = self.reference()
        x = flatten(self._state.x)
        if self._cfg.lagged:
            r = x[12:15]
        elif self._drawn_force is not None:  # without the lag the quad points along the force
            r = np.asarray(self._drawn_force) / np.linalg.norm(self._drawn_force)
        else:
            r = None
        frame = self._renderer.draw(np.array(x[0:3]), np.array(x[6:9]), r, p_ref,
                                    np.array(self._trail), self.time)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self._close_renderer()

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        del state["_info_of"]  # generated code: rebuilt on load
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._info_of = _info_converter(functional.info_spec(self._cfg))


SlungLoadEnv.__init__.__signature__ = EnvConfig.signature(  # type: ignore[attr-defined]
    first=[inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)],
    last=[inspect.Parameter("render_mode", inspect.Parameter.KEYWORD_ONLY, default=None, annotation="str | None"),
          inspect.Parameter("render_fps", inspect.Parameter.KEYWORD_ONLY, default=None, annotation="float | None")])
