"""The team's pure step, for every engine (the single team env on Python floats, the vector
env on (N,) numpy rows, the torch engine on (N,) tensors), in the shape of
:mod:`slungload_gym.functional`: the force map per quadrotor, one period of
:func:`slungload_gym.team.model.advance`, the finite guard, then observation, reward and
termination.

The reward is the single env's, averaged over the quadrotors where it is per quadrotor:

    reward = alive_bonus·exp(−w_p|e_p|² − w_v|e_v|² − w_s·mean_i(1 − n_iᵀf_i)
                             − w_e·mean_i |u_i − F̂_i e3|²/F̂_i²)

with f_i the formation's cable directions and F̂_i = (M_i + m̂/n)g; for n = 1 (f = e3) it is
the single env's reward.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Sequence

from .._ops import ARRAY_OPS, FLOAT_OPS
from ..functional import ANGLE, NON_FINITE, OUT_OF_CHART, POSITION, SLACK, EpisodeState, cable_angles
from . import kicks, model

__all__ = ["TeamParams", "TeamResult", "command", "step", "observe", "evaluate", "info_values", "INFO_KEYS"]

INFO_KEYS = ("tension", "cable_angles", "load_mass", "attitude_gain", "thrust_efficiency", "time",
             "reference_position", "reference_velocity", "reward_alive", "reward_position", "reward_velocity",
             "reward_swing", "reward_effort", "termination")


class TeamParams(NamedTuple):
    """What is fixed for an episode (or a batch of rows)."""

    load_mass: Any  # true m [kg]
    attitude_gains: tuple | None  # k̄_i of (21), None without the lag
    task_params: tuple  # the task's per-episode parameters (components)
    constants: model.TeamConstants  # the model's constants for these masses and gains
    random_kicks: Any = None  # this period's random kicks, drawn by the shell (slungload_gym.team.kicks); None: none
    workspace: Any = None  # the numpy rows' CableWorkspace (slungload_gym.team.workspace); None: the component code


class TeamResult(NamedTuple):
    observation: tuple  # (e_p, e_v, [n_i, w_i[, r_i]]_i) components
    reward: Any
    reward_terms: tuple  # (position, velocity, swing, effort)
    tensions: tuple  # T_i under the delivered thrusts [N]
    termination: Any  # code into slungload_gym.TERMINATION_REASONS
    reference_position: tuple
    reference_velocity: tuple
    inside: Any  # False where the observation may lie outside its Box
    finite: Any  # False where the integration overflowed (the old state was kept)
    time: Any
    thrust_efficiency: Any  # η at time
    forces: tuple  # the commanded (clipped) forces u_i [N]


def command(config: Any, action: Sequence[Sequence[Any]], ops: Any) -> tuple:
    """The commanded forces u_i (n 3-tuples) of the actions a_i, clipped to [−1, 1]."""
    out = []
    for box, a in zip(config.force_boxes, action):
        off, sc = box.offset, box.scale
        out.append((off[0] + sc[0] * ops.clip(a[0], -1.0, 1.0), off[1] + sc[1] * ops.clip(a[1], -1.0, 1.0),
                    off[2] + sc[2] * ops.clip(a[2], -1.0, 1.0)))
    return tuple(out)


def _efficiency(config: Any, t: Any, ops: Any) -> Any:
    return config.disturbances.thrust_efficiency(t, ops) if config.disturbances.battery_drain_rate != 0.0 else 1.0


def step(config: Any, state: EpisodeState, params: TeamParams, action: Sequence[Sequence[Any]], ops: Any,
         fresh: Any = None) -> tuple[EpisodeState, TeamResult]:
    """One control period of every episode. ``fresh`` (arrays only): rows just reset, which
    keep their state and report :func:`observe`'s values."""
    u = command(config, action, ops)
    eta = _efficiency(config, state.step * config.dt, ops)
    x = model.advance(state.x, u, params.constants, config.dt, config.substeps, eta, workspace=params.workspace)
    k = state.step + 1
    if config.impulses or params.random_kicks is not None:  # the kicks due at t_{k+1}, then back onto Ω
        x = kicks.apply_due(config.impulses, params.constants, x, k, params.random_kicks, ops)
    finite = ops.all_finite(x)
    if not (ops is ARRAY_OPS and finite.all()):  # numpy rows all finite: x as it is, without 6n + 6 wheres
        x = ops.restore(finite, x, state.x)
    if fresh is not None:
        x = ops.restore(fresh, state.x, x)
        k = ops.where(fresh, state.step, k)
        finite = finite | fresh
        hover = _hover_command(config, ops, state.step)
        u = tuple(tuple(ops.where(fresh, h, a) for h, a in zip(hi, ui)) for hi, ui in zip(hover, u))
    t = k * config.dt
    eta_next = _efficiency(config, t, ops)
    if fresh is not None:
        eta = ops.where(fresh, eta_next, eta) if config.disturbances.battery_drain_rate != 0.0 else eta
    new = EpisodeState(x, k, state.impulse_pointer, None)
    return new, evaluate(config, params, x, u, eta, t, finite, ops, eta_next)


def _hover_command(config: Any, ops: Any, like: Any) -> tuple:
    """F̂_i e3, each quadrotor's nominal hover force (the reset-time held command)."""
    if ops is FLOAT_OPS:
        return tuple((0.0, 0.0, F) for F in config.hover_forces)
    zero = 0.0 * like
    return tuple((zero, zero, zero + F) for F in config.hover_forces)


def observe(config: Any, state: EpisodeState, params: TeamParams, ops: Any) -> TeamResult:
    """Observation and info at the current state under the nominal hover forces (reset time)."""
    t = state.step * config.dt
    eta = _efficiency(config, t, ops)
    finite = True if ops is FLOAT_OPS else ops.xp.ones_like(t, dtype=ops.xp.bool)
    return evaluate(config, params, state.x, _hover_command(config, ops, t), eta, t, finite, ops, eta)


def _observation(config: Any, x: Sequence[Any], e_p: tuple, e_v: tuple) -> tuple[tuple, list, list]:
    """(observation components, n_i, w_i)."""
    n = config.num_quads
    obs = e_p + e_v
    directions, rates = [], []
    o = 6 + 3 * n
    for i, L in enumerate(config.cable_lengths):
        ni = ((x[6 + 3 * i] - x[0]) / L, (x[7 + 3 * i] - x[1]) / L, (x[8 + 3 * i] - x[2]) / L)
        wi = (x[o + 3 * i] - x[3], x[o + 1 + 3 * i] - x[4], x[o + 2 + 3 * i] - x[5])
        obs = obs + ni + wi
        if config.lagged:
            obs = obs + tuple(x[6 + 6 * n + 3 * i:9 + 6 * n + 3 * i])
        directions.append(ni)
        rates.append(wi)
    return obs, directions, rates


def _reward(config: Any, ep2: Any, ev2: Any, directions: list, u: Sequence[tuple], ops: Any) -> tuple[Any, tuple]:
    weights = config.reward
    inv_n = 1.0 / config.num_quads
    alignment = 0.0
    effort = 0.0
    for ni, fi, ui, F in zip(directions, config.formation, u, config.hover_forces):
        alignment = alignment + (1.0 - (ni[0] * fi[0] + ni[1] * fi[1] + ni[2] * fi[2]))
        dz = ui[2] - F
        effort = effort + (ui[0] * ui[0] + ui[1] * ui[1] + dz * dz) / (F * F)
    terms = (-weights.position * ep2, -weights.velocity * ev2, -weights.swing * (alignment * inv_n),
             -weights.effort * (effort * inv_n))
    return weights.alive_bonus * ops.exp(terms[0] + terms[1] + terms[2] + terms[3]), terms


def evaluate(config: Any, params: TeamParams, x: Sequence[Any], u: Sequence[tuple], eta: Any, t: Any, finite: Any,
             ops: Any, eta_next: Any = None) -> TeamResult:
    """Observation, reward and termination at x after the held commands u_i (delivered as η·u_i)."""
    p_ref, v_ref = config.task.reference(t, params.task_params, ops)
    e_p = (x[0] - p_ref[0], x[1] - p_ref[1], x[2] - p_ref[2])
    e_v = (x[3] - v_ref[0], x[4] - v_ref[1], x[5] - v_ref[2])
    obs, directions, rates = _observation(config, x, e_p, e_v)
    c = params.constants
    thrusts = model.delivered_thrusts(x, u, c, eta)
    if params.workspace is None:
        T = model.tensions(x, thrusts, c)
    else:  # numpy rows: the same calls, replayed on the workspace's rows (bitwise equal, no temporaries)
        T = tuple(params.workspace.replay(model.tensions, x, thrusts, c))
    ep2 = e_p[0] * e_p[0] + e_p[1] * e_p[1] + e_p[2] * e_p[2]
    ev2 = e_v[0] * e_v[0] + e_v[1] * e_v[1] + e_v[2] * e_v[2]
    inside = (ep2 <= config.inside_position_sq) & (ev2 <= config.inside_velocity_sq)
    lowest_nz, least_tension = directions[0][2], T[0]
    for ni, wi, Ti in zip(directions, rates, T):
        inside = inside & (wi[0] * wi[0] + wi[1] * wi[1] + wi[2] * wi[2] <= config.inside_velocity_sq)
        lowest_nz = ops.minimum(lowest_nz, ni[2])
        least_tension = ops.minimum(least_tension, Ti)
    reward, terms = _reward(config, ep2, ev2, directions, u, ops)
    limits = config.termination
    code = _select(ops, [finite == False, lowest_nz <= 0.0, least_tension <= 0.0,  # noqa: E712
                         lowest_nz < limits.min_cable_cos, ep2 > limits.max_position_error_sq],
                   [NON_FINITE, OUT_OF_CHART, SLACK, ANGLE, POSITION])
    if not (ops is ARRAY_OPS and finite.all()):  # numpy rows all finite: where(True, r, 0) is r
        reward = ops.where(finite, reward, 0.0)
    if ops is not FLOAT_OPS or not (inside and finite):  # no inf/NaN in reward or info (as the single env)
        reward, T, terms = _clamp_finite(ops, reward, T, terms)
    return TeamResult(obs, reward, terms, T, code, p_ref, v_ref, inside, finite, t,
                      eta if eta_next is None else eta_next, tuple(u))


def _select(ops: Any, conditions: list, codes: list) -> Any:
    """``ops.select``; on numpy rows of which none meets a condition, its zeros without the
    chain of wheres (one ``|`` per condition on booleans instead)."""
    if ops is ARRAY_OPS:
        hit = conditions[0]
        for condition in conditions[1:]:
            hit = hit | condition
        if not hit.any():
            return ops.xp.zeros(ops.xp.shape(hit), dtype=ops.xp.int64)
    return ops.select(conditions, codes)


def _clamp_finite(ops: Any, reward: Any, T: tuple, terms: tuple) -> tuple[Any, tuple, tuple]:
    """``ops.clamp_finite`` of the reward, tensions and reward terms (NaN → 0, ±inf → ±max). On
    numpy rows whose sum is finite every value is (a NaN or an inf, or an overflow, makes the
    sum non-finite), and the clamp is the identity: skipped."""
    if ops is ARRAY_OPS:
        total = reward
        for value in T + terms:
            total = total + value
        if ops.xp.isfinite(total).all():
            return reward, T, terms
    clamp = ops.clamp_finite
    return clamp(reward), tuple(clamp(Ti) for Ti in T), tuple(clamp(term) for term in terms)


def info_values(config: Any, params: TeamParams, result: TeamResult, ops: Any, scalar: Any, vector: Any,
                integer: Any) -> dict[str, Any]:
    """The info entries (names INFO_KEYS): ``tension`` (n,), ``cable_angles`` (n, 2) [(φ_i, θ_i)
    of (8)], ``attitude_gain`` (n,) (zeros without the lag), the rest as the single env's.
    ``scalar``/``vector``/``integer`` convert values (``vector`` takes a tuple of components,
    or a tuple of such tuples for the (n, k) entries)."""
    obs = result.observation
    per, n = config.per_quad_obs, config.num_quads
    angles = tuple(cable_angles(obs[6 + per * i], obs[7 + per * i], obs[8 + per * i], ops) for i in range(n))
    gains = (0.0,) * n if params.attitude_gains is None else params.attitude_gains
    terms = result.reward_terms
    return {"tension": vector(result.tensions), "cable_angles": vector(angles), "load_mass": scalar(params.load_mass),
            "attitude_gain": vector(tuple(gains)), "thrust_efficiency": scalar(result.thrust_efficiency),
            "time": scalar(result.time), "reference_position": vector(result.reference_position),
            "reference_velocity": vector(result.reference_velocity), "reward_alive": scalar(config.reward.alive_bonus),
            "reward_position": scalar(terms[0]), "reward_velocity": scalar(terms[1]), "reward_swing": scalar(terms[2]),
            "reward_effort": scalar(terms[3]), "termination": integer(result.termination)}
