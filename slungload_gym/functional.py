"""The functional core: frozen episode containers and one pure step, for every engine.

The envs are I/O shells over :func:`step` (conversion, info, autoreset, rendering):

* :class:`~slungload_gym.env.SlungLoadEnv` calls it on Python floats (``FLOAT_OPS``);
* :class:`~slungload_gym.vector_env.SlungLoadVectorEnv` on ``(N,)`` numpy rows (``ARRAY_OPS``);
* :class:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv` on ``(N,)`` torch tensors (an
  Array API namespace through ``array_api_compat``), eager or under ``torch.compile``, and
  differentiable.

A state is a tuple of 12 (15 with the attitude lag) components, each a float or an ``(N,)``
array; actions and forces are 3-tuples of components. ``config`` is an
:class:`~slungload_gym.core.EnvConfig` (every option, validated once). The physics is
:mod:`slungload_gym.dynamics`' component kernel: RK4 of (5) or (21) over a control period, then
the projection onto Ω_x.

Randomness never happens inside :func:`step`: random kicks are drawn by the shell (from the
env's ``np_random``) and passed in, so the step is a pure function of its arguments.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Sequence

from ._ops import FLOAT_OPS
from ._kernel import advance_components, project_components, tension_components

__all__ = ["EpisodeState", "EpisodeParams", "StepResult", "step", "observe", "command", "advance", "kick",
           "scheduled_kicks", "evaluate", "cable_angles", "TERMINATION_REASONS"]

# Termination codes: index into TERMINATION_REASONS (0 = not terminated). Lower codes win.
TERMINATION_REASONS = ("", "non_finite", "out_of_chart", "slack_cable", "cable_angle", "position_error")
NON_FINITE, OUT_OF_CHART, SLACK, ANGLE, POSITION = 1, 2, 3, 4, 5


class EpisodeState(NamedTuple):
    """What changes within an episode (immutable)."""

    x: tuple  # physical state components (p, v, P, V[, r]): floats or (N,) arrays
    step: Any  # control periods since reset, k (int or (N,) integer array)
    impulse_pointer: Any  # index of the next unapplied scheduled impulse (int or (N,) integers)


class EpisodeParams(NamedTuple):
    """What is fixed for an episode (immutable); tensors here may carry gradients."""

    quad_mass: Any  # M [kg]
    load_mass: Any  # true m [kg] (hidden from the agent)
    cable_length: Any  # L [m]
    attitude_gain: Any  # k̄ of (21) [1/s], None without the attitude loop
    task_params: tuple  # q, the task's per-episode parameters (components)


class StepResult(NamedTuple):
    """Everything a step reports besides the new state."""

    observation: tuple  # (e_p, e_v, n, w[, r]) components
    reward: Any
    reward_terms: tuple  # (position, velocity, swing, effort)
    tension: Any  # T of (6) (E1) under the delivered force [N]
    termination: Any  # code into TERMINATION_REASONS (0 = running)
    reference_position: tuple
    reference_velocity: tuple
    inside: Any  # False where the observation may lie outside its Box (clip it)
    finite: Any  # False where the integration overflowed (the old state was kept)
    time: Any  # t_{k+1} [s]
    thrust_efficiency: Any  # η(t_{k+1}), which scales the next action's force
    force: tuple  # the commanded (clipped) force u_k [N]


def command(config: Any, action: Sequence[Any], ops: Any) -> tuple[Any, Any, Any]:
    """Commanded force components from action components (clipped to [−1, 1])."""
    off, sc = config.force_box.offset, config.force_box.scale
    return (off[0] + sc[0] * ops.clip(action[0], -1.0, 1.0),
            off[1] + sc[1] * ops.clip(action[1], -1.0, 1.0),
            off[2] + sc[2] * ops.clip(action[2], -1.0, 1.0))


def advance(config: Any, params: EpisodeParams, x: tuple, u: Sequence[Any], eta: Any) -> tuple:
    """One control period: RK4 of (5) (or (21) with the lag) under the held force η·u, then the
    projection onto Ω_x."""
    if config.disturbances.battery_drain_rate != 0.0:
        u = (eta * u[0], eta * u[1], eta * u[2])
    return advance_components(x, u, config.load_force, params.quad_mass, params.load_mass, params.cable_length,
                               config.params.gravity, params.attitude_gain if config.lagged else None, config.dt,
                               config.substeps, True, config.quad_force)


def kick(params: EpisodeParams, x: tuple, load_dv: Sequence[Any], quad_dv: Sequence[Any]) -> tuple:
    """Velocity kicks, then the momentum-preserving projection onto Ω_x (see disturbances)."""
    x = list(x)
    for i in range(3):
        x[3 + i] = x[3 + i] + load_dv[i]
        x[9 + i] = x[9 + i] + quad_dv[i]
    return project_components(tuple(x), params.quad_mass, params.load_mass, params.cable_length)


def scheduled_kicks(config: Any, pointer: Any, t: Any, ops: Any) -> tuple[list, list, Any, Any]:
    """The scheduled impulses due at time t, for episodes whose next unapplied impulse index is
    `pointer` (int, or (N,) integers).

    Returns (load Δv components, quad Δv components, any-due flag, advanced pointer). Works on
    floats and arrays alike; Δv of several due kicks add up.
    """
    from .disturbances import IMPULSE_TIME_TOLERANCE

    load = [0.0, 0.0, 0.0]
    quad = [0.0, 0.0, 0.0]
    any_due: Any = False
    for j, impulse in enumerate(config.disturbances.impulses):
        due = (pointer <= j) & (t >= impulse.time - IMPULSE_TIME_TOLERANCE)
        target = load if impulse.body == "load" else quad
        for i in range(3):
            target[i] = target[i] + ops.where(due, impulse.delta_velocity[i], 0.0)  # bool·float would be float32 in torch
        any_due = any_due | due
        pointer = pointer + due
    return load, quad, any_due, pointer


def _apply_kicks(config: Any, params: EpisodeParams, x: tuple, t: Any, pointer: Any, random_kicks: Any,
                 ops: Any) -> tuple[tuple, Any]:
    load_dv: list = [0.0, 0.0, 0.0]
    quad_dv: list = [0.0, 0.0, 0.0]
    due: Any = False
    if config.disturbances.impulses:
        load_dv, quad_dv, due, pointer = scheduled_kicks(config, pointer, t, ops)
    if random_kicks is not None:
        kicked, load_random, quad_random = random_kicks
        due = due | kicked
        load_dv = [load_dv[i] + load_random[i] for i in range(3)]
        quad_dv = [quad_dv[i] + quad_random[i] for i in range(3)]
    if ops is FLOAT_OPS:
        return (kick(params, x, load_dv, quad_dv) if due else x), pointer
    return ops.restore(due, kick(params, x, load_dv, quad_dv), x), pointer


def cable_angles(nx: Any, ny: Any, nz: Any, ops: Any) -> tuple[Any, Any]:
    """(φ, θ) = (−arcsin n_y, atan2(n_x, n_z)), the chart (8) as corrected by E2."""
    return -ops.asin(ny), ops.atan2(nx, nz)


def evaluate(config: Any, params: EpisodeParams, x: tuple, u: Sequence[Any], eta: Any, t: Any, finite: Any,
             ops: Any, eta_next: Any = None) -> StepResult:
    """Observation, reward and termination at state x after the held command u, delivered as η·u
    (StepResult with ``time`` = t and ``thrust_efficiency`` = eta_next, default η)."""
    M, m, L = params.quad_mass, params.load_mass, params.cable_length
    p_ref, v_ref = config.task.reference(t, params.task_params, ops)
    epx, epy, epz = x[0] - p_ref[0], x[1] - p_ref[1], x[2] - p_ref[2]
    evx, evy, evz = x[3] - v_ref[0], x[4] - v_ref[1], x[5] - v_ref[2]
    nx, ny, nz = (x[6] - x[0]) / L, (x[7] - x[1]) / L, (x[8] - x[2]) / L
    wx, wy, wz = x[9] - x[3], x[10] - x[4], x[11] - x[5]
    obs = (epx, epy, epz, evx, evy, evz, nx, ny, nz, wx, wy, wz)
    if config.lagged:
        rx, ry, rz = x[12], x[13], x[14]
        obs = obs + (rx, ry, rz)
        along = eta * (u[0] * rx + u[1] * ry + u[2] * rz)
        delivered = (along * rx, along * ry, along * rz)  # (uᵀr)r of (21)
    elif config.disturbances.battery_drain_rate != 0.0:
        delivered = (eta * u[0], eta * u[1], eta * u[2])
    else:
        delivered = u
    if config.quad_force is not None:
        f = config.quad_force
        delivered = (delivered[0] + f[0], delivered[1] + f[1], delivered[2] + f[2])
    tension = tension_components(x, delivered, config.load_force, M, m, L)[3]  # (6), E1

    ep2 = epx * epx + epy * epy + epz * epz
    ev2 = evx * evx + evy * evy + evz * evz
    w2 = wx * wx + wy * wy + wz * wz
    inside = (ep2 <= config.inside_position_sq) & (ev2 <= config.inside_velocity_sq) & (w2 <= config.inside_velocity_sq)
    weights, limits = config.reward, config.termination
    position = -weights.position * ep2
    velocity = -weights.velocity * ev2
    swing = -weights.swing * (1.0 - nz)
    F = config.force_box.nominal_hover_force
    dz = u[2] - F
    effort = -weights.effort * (u[0] * u[0] + u[1] * u[1] + dz * dz) / (F * F)
    reward = weights.alive_bonus * ops.exp(position + velocity + swing + effort)

    code = ops.select(
        [finite == False, nz <= 0.0, tension <= 0.0, nz < limits.min_cable_cos,  # noqa: E712
         ep2 > limits.max_position_error_sq],
        [NON_FINITE, OUT_OF_CHART, SLACK, ANGLE, POSITION])
    reward = ops.where(finite, reward, 0.0)
    terms = (position, velocity, swing, effort)
    # Far outside normal operation (|w| > 50 m/s, ...) squares can overflow: keep info and reward
    # free of inf/NaN (NaN -> 0, ±inf -> ±max float). Floats test first; arrays always clamp (no
    # host sync).
    if ops is not FLOAT_OPS or not (inside and finite):
        clamp = ops.clamp_finite
        reward, tension = clamp(reward), clamp(tension)
        terms = tuple(clamp(term) for term in terms)
    return StepResult(obs, reward, terms, tension, code, p_ref, v_ref, inside, finite, t,
                      eta if eta_next is None else eta_next, tuple(u))


def step(config: Any, state: EpisodeState, params: EpisodeParams, action: Sequence[Any], ops: Any,
         random_kicks: Any = None) -> tuple[EpisodeState, StepResult]:
    """One control period of every episode: the force map, (5)/(21) integrated over the period,
    kicks due at its end, the finite guard, then observation, reward and termination.

    Args:
        action: 3 components in [−1, 1] (clipped), floats or (N,) arrays.
        random_kicks: None, or (kicked, load Δv components, quad Δv components) drawn by the
            shell for this period.

    Returns the new state (the old physical state where the integration was not finite) and the
    :class:`StepResult`. ``result.thrust_efficiency`` is η at the new time.
    """
    dt = config.dt
    u = command(config, action, ops)
    drains = config.disturbances.battery_drain_rate != 0.0
    eta = config.disturbances.thrust_efficiency(state.step * dt, ops) if drains else 1.0
    x = advance(config, params, state.x, u, eta)
    k = state.step + 1
    t = k * dt
    pointer = state.impulse_pointer
    if config.disturbances.impulses or random_kicks is not None:
        x, pointer = _apply_kicks(config, params, x, t, pointer, random_kicks, ops)
    finite = ops.all_finite(x)
    x = ops.restore(finite, x, state.x)
    eta_next = config.disturbances.thrust_efficiency(t, ops) if drains else 1.0
    return EpisodeState(x, k, pointer), evaluate(config, params, x, u, eta, t, finite, ops, eta_next)


def observe(config: Any, state: EpisodeState, params: EpisodeParams, ops: Any) -> StepResult:
    """The observation and info at the current state with the nominal hover force as the held
    command (the reset-time convention); ``finite`` is taken as true."""
    t = state.step * config.dt
    u = (0.0 * t, 0.0 * t, config.nominal_hover_force + 0.0 * t) if ops is not FLOAT_OPS \
        else (0.0, 0.0, config.nominal_hover_force)
    eta = config.disturbances.thrust_efficiency(t, ops)
    finite = True if ops is FLOAT_OPS else ops.xp.ones_like(t, dtype=ops.xp.bool)
    return evaluate(config, params, state.x, u, eta, t, finite, ops)


def reset_kicks(config: Any, params: EpisodeParams, x: tuple, ops: Any) -> tuple[tuple, Any]:
    """Scheduled impulses with time ≤ 0, applied at reset; returns (state, impulse pointer)."""
    zero = 0 if ops is FLOAT_OPS else ops.xp.zeros_like(x[0], dtype=ops.xp.int64)
    if not config.disturbances.impulses:
        return x, zero
    return _apply_kicks(config, params, x, 0.0 * x[0], zero, None, ops)
