"""The functional core: frozen episode containers and one pure step, for every engine.

The envs are I/O shells over :func:`step` (conversion, info, autoreset, rendering):

* :class:`~slungload_gym.env.SlungLoadEnv` calls it on Python floats (``FLOAT_OPS``);
* :class:`~slungload_gym.vector_env.SlungLoadVectorEnv` on ``(N,)`` numpy rows (``ARRAY_OPS``);
* :class:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv` on ``(N,)`` torch tensors (an
  Array API namespace through ``array_api_compat``), eager or under ``torch.compile``, and
  differentiable.

The physical state is a :class:`~slungload_gym.bodies.PhysicalState` of named bodies (the
load, the quadrotor, the thrust direction with the attitude lag), each component a float or an
``(N,)`` array; actions and forces are 3-tuples of components. The shells hold it flat and
convert with :func:`~slungload_gym.bodies.flatten` / :func:`~slungload_gym.bodies.unflatten`.
``config`` is an :class:`~slungload_gym.config.EnvConfig` (every option, validated once); the
episode's :class:`~slungload_gym.bodies.Physics` bundle (:func:`physics`) is built from it and
the :class:`EpisodeParams` once per call. The physics is :mod:`slungload_gym._kernel`: RK4 of
(5) or (21) over a control period, then the projection onto Ω_x (with the hybrid cable,
:mod:`slungload_gym._hybrid`'s event-driven period and its :class:`~slungload_gym.bodies.CablePhase`).

Randomness never happens inside :func:`step`: random kicks are drawn by the shell (from the
env's ``np_random``) and passed in, so the step is a pure function of its arguments.
"""

from __future__ import annotations

import math
from operator import attrgetter
from typing import Any, NamedTuple, Sequence

from ._ops import FLOAT_OPS
from ._hybrid import MIN_LENGTH_RATIO, advance_hybrid, relative_kick
from ._kernel import advance_taut, cable_angles, project, sqrt, tension
from .bodies import Body, CablePhase, Physics, PhysicalState, flatten, unflatten

__all__ = ["EpisodeState", "EpisodeParams", "StepResult", "Transition", "step", "transition", "observe", "command",
           "physics", "advance", "kick", "scheduled_kicks", "evaluate", "info_spec", "info_values",
           "INFO_SPEC", "TERMINATION_REASONS"]

# Termination codes: index into TERMINATION_REASONS (0 = not terminated). When several hold, the
# first in the order non_finite, load_contact, out_of_chart, slack_cable, cable_angle,
# position_error wins (load_contact, hybrid cable only, was added last and keeps the old codes).
# Residual tolerance of a user-given float64 state on Ω_x (2) [m, m²/s]; see manifold_tolerance.
MANIFOLD_TOLERANCE = 1e-9

TERMINATION_REASONS = ("", "non_finite", "out_of_chart", "slack_cable", "cable_angle", "position_error",
                       "load_contact")
NON_FINITE, OUT_OF_CHART, SLACK, ANGLE, POSITION, LOAD_CONTACT = 1, 2, 3, 4, 5, 6
# The codes _termination_code's conditions stand for, in their order (one constant each).
_TAUT_CODES = (NON_FINITE, OUT_OF_CHART, SLACK, ANGLE, POSITION)
_HYBRID_CODES = (NON_FINITE, LOAD_CONTACT, OUT_OF_CHART, SLACK, ANGLE, POSITION)
SLACK_RATIO_MAX = 1.0 - 2.0 ** -24  # the observed |P − p|/L of a slack cable is at most this


class EpisodeState(NamedTuple):
    """What changes within an episode (immutable)."""

    x: PhysicalState  # the bodies (p, v; P, V; r with the lag): components floats or (N,) arrays
    step: Any  # control periods since reset, k (int or (N,) integer array)
    impulse_pointer: Any  # index of the next unapplied scheduled impulse (int or (N,) integers)
    cable_taut: Any = None  # hybrid cable: the phase (bool or (N,) bools); None for the taut model


class EpisodeParams(NamedTuple):
    """What is fixed for an episode (immutable); tensors here may carry gradients."""

    quad_mass: Any  # M [kg]
    load_mass: Any  # true m [kg] (hidden from the agent)
    cable_length: Any  # L [m]
    attitude_gain: Any  # k̄ of (21) [1/s], None without the attitude loop
    task_params: tuple  # the task's per-episode parameters (components)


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
    # Hybrid cable only (None for the taut model): the phase at t_{k+1}, and this period's
    # taut → slack transitions, jerks and the energy the jerks lost [J], kicks included.
    cable: CablePhase | None = None

    # The cable phase's entries under their info names (read by info_values; C getters, no frame).
    cable_taut = property(attrgetter("cable.taut"))
    slack_events = property(attrgetter("cable.slack_events"))
    jerks = property(attrgetter("cable.jerks"))
    jerk_energy_loss = property(attrgetter("cable.energy_loss"))


def command(config: Any, action: Sequence[Any], ops: Any) -> tuple[Any, Any, Any]:
    """Commanded force components u = offset + scale·clip(a, −1, 1) [N] from action components;
    the package's one action map (``EnvConfig.force_from_action`` batches it)."""
    off, sc = config.force_box.offset, config.force_box.scale
    ax, ay, az = action
    if ops.scalar:  # FloatOps.clip written inline (three calls fewer on the single env's hot path)
        ax = -1.0 if ax < -1.0 else 1.0 if ax > 1.0 else ax
        ay = -1.0 if ay < -1.0 else 1.0 if ay > 1.0 else ay
        az = -1.0 if az < -1.0 else 1.0 if az > 1.0 else az
    else:
        ax, ay, az = ops.clip(ax, -1.0, 1.0), ops.clip(ay, -1.0, 1.0), ops.clip(az, -1.0, 1.0)
    return off[0] + sc[0] * ax, off[1] + sc[1] * ay, off[2] + sc[2] * az


# NamedTuple construction without its Python-level __new__ (one C call; every field given): the
# single env's hot path builds a few per step.
_new = tuple.__new__

_LAST_PHYSICS: list = [None, None, None]  # (config, params, bundle) of the single env's last call


def physics(config: Any, params: EpisodeParams) -> Physics:
    """The :class:`~slungload_gym.bodies.Physics` bundle of the episode(s): `params`' masses,
    length and attitude gain (with the lag), the configuration's gravity and wind.

    On Python floats (the single env) the last bundle is kept and returned again for the same
    (immutable) config and params, so the hot path builds it once per episode, not per step."""
    last = _LAST_PHYSICS
    if params is last[1] and config is last[0]:  # only float params are kept, so a hit is floats
        return last[2]
    floats = type(params.load_mass) is float  # arrays and tensors (compiled graphs) never touch the memo
    quad_force = config.quad_force
    bundle = Physics(params.load_mass, (params.quad_mass,), (params.cable_length,), config.params.gravity,
                     (params.attitude_gain,) if config.lagged else None, config.load_force,
                     None if quad_force is None else (quad_force,))
    if floats:
        last[:] = config, params, bundle
    return bundle


def advance(config: Any, bundle: Physics, x: PhysicalState, u: Sequence[Any], eta: Any, taut: Any = None,
            ops: Any = FLOAT_OPS) -> Any:
    """One control period: RK4 of (5) (or (21) with the lag) under the held force η·u, then the
    projection onto Ω_x. With the hybrid cable (``taut`` its phase) it returns (the state, the
    period's :class:`~slungload_gym.bodies.CablePhase`) of the event-driven integration."""
    if config.disturbances.battery_drains:
        u = (eta * u[0], eta * u[1], eta * u[2])
    if config.hybrid:
        return advance_hybrid(x, u, bundle, config.dt, config.substeps, taut, config.restitution, ops)
    return advance_taut(x, u, bundle, config.dt, config.substeps)


def _add_velocity(x: PhysicalState, load_dv: Sequence[Any], quad_dv: Sequence[Any]) -> PhysicalState:
    """x with the velocity kicks Δv added to the load's and the quad's velocity."""
    load, quad = x.load, x.quads[0]
    v, V = load.velocity, quad.velocity
    return PhysicalState(Body(load.position, (v[0] + load_dv[0], v[1] + load_dv[1], v[2] + load_dv[2])),
                         (Body(quad.position, (V[0] + quad_dv[0], V[1] + quad_dv[1], V[2] + quad_dv[2])),),
                         x.thrust_directions)


def _restore(keep: Any, new: PhysicalState, old: PhysicalState, ops: Any) -> PhysicalState:
    """`new` where `keep`, else `old` (floats: one decision; arrays: component by component)."""
    if ops.scalar:
        return new if keep else old
    return unflatten(ops.restore(keep, flatten(new), flatten(old)), len(new.quads), new.thrust_directions is not None)


def _all_finite(x: PhysicalState, ops: Any) -> Any:
    """Whether every component of x is finite (floats: one sum first, the hot path)."""
    if ops.scalar:  # the named components summed directly (no joined tuple); NaN/inf propagate
        (p, v), (P, V) = x.load, x.quads[0]
        total = p[0] + p[1] + p[2] + v[0] + v[1] + v[2] + P[0] + P[1] + P[2] + V[0] + V[1] + V[2]
        if x.thrust_directions is not None:
            r = x.thrust_directions[0]
            total = total + r[0] + r[1] + r[2]
        if math.isfinite(total):
            return True  # else: non-finite, or a finite sum that overflowed: check each component
    return ops.all_finite(flatten(x))


def kick(bundle: Physics, x: PhysicalState, load_dv: Sequence[Any], quad_dv: Sequence[Any]) -> PhysicalState:
    """Velocity kicks, then the momentum-preserving projection onto Ω_x (see disturbances)."""
    return project(_add_velocity(x, load_dv, quad_dv), bundle)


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


def _apply_kicks(config: Any, bundle: Physics, x: PhysicalState, t: Any, pointer: Any, random_kicks: Any,
                 ops: Any, taut: Any = None) -> tuple[PhysicalState, Any, CablePhase | None]:
    """Kicks due at t: (x, pointer, the kicks' CablePhase or None). The taut model projects onto
    Ω_x; the hybrid cable jerks or slackens (:func:`~slungload_gym._hybrid.relative_kick`)."""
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
    if taut is None:
        if ops.scalar:
            return (kick(bundle, x, load_dv, quad_dv) if due else x), pointer, None
        return _restore(due, kick(bundle, x, load_dv, quad_dv), x, ops), pointer, None
    if ops.scalar and not due:
        return x, pointer, CablePhase(taut, 0, 0, 0.0)
    kicked_x, phase = relative_kick(_add_velocity(x, load_dv, quad_dv), taut, bundle, config.restitution, ops)
    if ops.scalar:
        return kicked_x, pointer, phase
    return (_restore(due, kicked_x, x, ops), pointer,
            CablePhase(ops.where(due, phase.taut, taut), ops.where(due, phase.slack_events, 0),
                       ops.where(due, phase.jerks, 0), ops.where(due, phase.energy_loss, 0.0)))


def _cable_direction(d: Sequence[Any], L: Any, cable: CablePhase | None, ops: Any) -> tuple[Any, Any, Any, Any, Any]:
    """The observed cable direction n = d/L (taut) or d/|d| (hybrid cable, slack) of the cable
    vector d = P − p, then (hybrid cable; None for the taut model) the length |d| and the
    observed ratio |d|/L: (n_x, n_y, n_z, length, ratio)."""
    dx, dy, dz = d
    if cable is None:
        return dx / L, dy / L, dz / L, None, None
    if cable.taut is True:  # floats, taut: as the taut model (|d| = L to rounding)
        return dx / L, dy / L, dz / L, L, 1.0
    taut = cable.taut
    length = sqrt(dx * dx + dy * dy + dz * dz)
    # n = (P − p)/|P − p|; on the taut cable d/L as in the taut model (|d| = L to rounding).
    scale = ops.where(taut, L, ops.maximum(length, 1e-300))
    # Slack: at most 1 − 2⁻²⁴ (the largest float32 below 1), so that a float32 observation keeps
    # the phase: ratio == 1 exactly when taut.
    return (dx / scale, dy / scale, dz / scale, length,
            ops.where(taut, 1.0, ops.clip(length / L, 0.0, SLACK_RATIO_MAX)))


def _delivered_force(config: Any, x: PhysicalState, u: Sequence[Any], eta: Any) -> Sequence[Any]:
    """The force the quad delivers under the held command u: η·u, along r as (uᵀr)r of (21)
    with the attitude lag, plus the wind on the quad."""
    if config.lagged:
        rx, ry, rz = x.thrust_directions[0]
        along = eta * (u[0] * rx + u[1] * ry + u[2] * rz)
        delivered = (along * rx, along * ry, along * rz)  # (uᵀr)r of (21)
    elif config.disturbances.battery_drains:
        delivered = (eta * u[0], eta * u[1], eta * u[2])
    else:
        delivered = u
    if config.quad_force is not None:
        f = config.quad_force
        delivered = (delivered[0] + f[0], delivered[1] + f[1], delivered[2] + f[2])
    return delivered


def _reward(config: Any, ep2: Any, ev2: Any, nz: Any, u: Sequence[Any], ops: Any) -> tuple[Any, tuple]:
    """The reward and its exponent's terms (position, velocity, swing, effort) from |e_p|², |e_v|²,
    n_z and the commanded force u (effort relative to the nominal hover force F̂)."""
    weights = config.reward
    position = -weights.position * ep2
    velocity = -weights.velocity * ev2
    swing = -weights.swing * (1.0 - nz)
    F = config.force_box.nominal_hover_force
    dz_force = u[2] - F
    effort = -weights.effort * (u[0] * u[0] + u[1] * u[1] + dz_force * dz_force) / (F * F)
    return weights.alive_bonus * ops.exp(position + velocity + swing + effort), (position, velocity, swing, effort)


def _termination_code(config: Any, finite: Any, nz: Any, tension: Any, ep2: Any, length: Any, L: Any,
                      cable: CablePhase | None, ops: Any) -> Any:
    """The code into TERMINATION_REASONS (0 = running); the first that holds wins."""
    limits = config.termination
    if cable is None:
        return ops.select(
            [finite == False, nz <= 0.0, tension <= 0.0, nz < limits.min_cable_cos,  # noqa: E712
             ep2 > limits.max_position_error_sq],
            _TAUT_CODES)
    went_slack = (cable.slack_events > 0) | (cable.taut == False)  # noqa: E712
    slack = went_slack if config.terminate_on_slack else went_slack & False
    return ops.select(
        [finite == False, length < MIN_LENGTH_RATIO * L, nz <= 0.0, slack,  # noqa: E712
         nz < limits.min_cable_cos, ep2 > limits.max_position_error_sq],
        _HYBRID_CODES)


def evaluate(config: Any, params: EpisodeParams, bundle: Physics, x: PhysicalState, u: Sequence[Any], eta: Any,
             t: Any, finite: Any, ops: Any, eta_next: Any = None, cable: CablePhase | None = None) -> StepResult:
    """Observation, reward and termination at state x after the held command u, delivered as η·u
    (StepResult with ``time`` = t and ``thrust_efficiency`` = eta_next, default η).

    ``cable`` (hybrid cable): the period's CablePhase.
    """
    L = params.cable_length
    p_ref, v_ref = config.task.reference(t, params.task_params, ops)
    (px, py, pz), (vx, vy, vz) = x.load
    (Px, Py, Pz), (Vx, Vy, Vz) = x.quads[0]
    epx, epy, epz = px - p_ref[0], py - p_ref[1], pz - p_ref[2]
    evx, evy, evz = vx - v_ref[0], vy - v_ref[1], vz - v_ref[2]
    d, w = (Px - px, Py - py, Pz - pz), (Vx - vx, Vy - vy, Vz - vz)
    if cable is None:  # the taut model: n = d/L (7), inline (the hot path)
        nx, ny, nz, length, ratio = d[0] / L, d[1] / L, d[2] / L, None, None
    else:
        nx, ny, nz, length, ratio = _cable_direction(d, L, cable, ops)
    wx, wy, wz = w
    obs = (epx, epy, epz, evx, evy, evz, nx, ny, nz, wx, wy, wz)
    if config.lagged:
        obs = obs + x.thrust_directions[0]
    if cable is not None:
        obs = obs + (ratio,)
    cable_tension = tension(d, w, _delivered_force(config, x, u, eta), bundle)[3]  # (6), E1
    if cable is not None:  # a cable cannot push; a slack one carries nothing
        cable_tension = ops.where(cable.taut, ops.maximum(cable_tension, 0.0), 0.0)

    ep2 = epx * epx + epy * epy + epz * epz
    ev2 = evx * evx + evy * evy + evz * evz
    w2 = wx * wx + wy * wy + wz * wz
    inside = (ep2 <= config.inside_position_sq) & (ev2 <= config.inside_velocity_sq) & (w2 <= config.inside_velocity_sq)
    reward, terms = _reward(config, ep2, ev2, nz, u, ops)
    code = _termination_code(config, finite, nz, cable_tension, ep2, length, L, cable, ops)
    # Not finite: no reward. Far outside normal operation (|w| > 50 m/s, ...) squares can overflow:
    # keep info and reward free of inf/NaN (NaN -> 0, ±inf -> ±max float). Floats test first (no
    # call when inside and finite, the hot path); arrays always clamp (no host sync).
    if not ops.scalar or not (inside and finite):
        reward = ops.where(finite, reward, 0.0)
        clamp = ops.clamp_finite
        reward, cable_tension = clamp(reward), clamp(cable_tension)
        terms = tuple(clamp(term) for term in terms)
    eta_next = eta if eta_next is None else eta_next
    return _new(StepResult, (obs, reward, terms, cable_tension, code, p_ref, v_ref, inside, finite, t, eta_next,
                             tuple(u), cable))


class Transition(NamedTuple):
    """One period's new state and what :func:`evaluate` reads of it."""

    state: EpisodeState
    force: tuple  # the held command u
    eta: Any  # η over the period
    time: Any  # t at the new state
    finite: Any
    eta_next: Any  # η at the new time
    cable: CablePhase | None  # hybrid cable: the period's phase, kicks included; None for the taut model


def step(config: Any, state: EpisodeState, params: EpisodeParams, action: Sequence[Any], ops: Any,
         random_kicks: Any = None, fresh: Any = None) -> tuple[EpisodeState, StepResult]:
    """One control period of every episode: the force map, (5)/(21) integrated over the period
    (event-driven with the hybrid cable), kicks due at its end, the finite guard, then
    observation, reward and termination.

    Args:
        action: 3 components in [−1, 1] (clipped), floats or (N,) arrays.
        random_kicks: None, or (kicked, load Δv components, quad Δv components) drawn by the
            shell for this period.
        fresh: None, or a row mask of episodes that were just reset (arrays only): those rows
            keep their state and report :func:`observe`'s values (NEXT_STEP autoreset in one
            evaluation; the caller zeroes their reward and flags).

    Returns the new state (the old physical state where the integration was not finite) and the
    :class:`StepResult`. ``result.thrust_efficiency`` is η at the new time.
    """
    bundle = physics(config, params)
    moved = transition(config, state, params, action, ops, random_kicks, bundle)
    if fresh is not None:
        rest = _at_rest(config, state, ops)
        moved = Transition(*(_pick(fresh, a, b, ops) for a, b in zip(rest, moved)))
    return moved.state, evaluate(config, params, bundle, moved.state.x, moved.force, moved.eta, moved.time,
                                 moved.finite, ops, moved.eta_next, moved.cable)


def _thrust_efficiency(config: Any, t: Any, ops: Any) -> Any:
    """η(t); a Python 1.0 without battery drain (no array work, a constant in compiled graphs)."""
    return config.disturbances.thrust_efficiency(t, ops) if config.disturbances.battery_drains else 1.0


def _pick(rows: Any, a: Any, b: Any, ops: Any) -> Any:
    """a where `rows`, else b, through tuples; equal Python numbers stay as they are."""
    if isinstance(a, tuple):
        return type(b)(*(_pick(rows, x, y, ops) for x, y in zip(a, b))) if hasattr(b, "_fields") \
            else tuple(_pick(rows, x, y, ops) for x, y in zip(a, b))
    if a is None or (isinstance(a, (int, float)) and isinstance(b, (int, float)) and a == b):
        return b
    return ops.where(rows, a, b)


def transition(config: Any, state: EpisodeState, params: EpisodeParams, action: Sequence[Any], ops: Any,
               random_kicks: Any = None, bundle: Physics | None = None) -> Transition:
    """The state part of :func:`step`: force map, integration, kicks and the finite guard
    (``bundle``: the episode's :func:`physics`, built here when not given)."""
    bundle = physics(config, params) if bundle is None else bundle
    dt = config.dt
    u = command(config, action, ops)
    disturbances = config.disturbances  # η(t) as _thrust_efficiency, inline (no call on the hot path)
    eta = disturbances.thrust_efficiency(state.step * dt, ops) if disturbances.battery_drains else 1.0
    taut = state.cable_taut
    if config.hybrid:
        x, period = advance(config, bundle, state.x, u, eta, taut, ops)
        taut = period.taut
    else:
        x = advance(config, bundle, state.x, u, eta)
    k = state.step + 1
    t = k * dt
    pointer = state.impulse_pointer
    kicks = None
    if disturbances.impulses or random_kicks is not None:
        x, pointer, kicks = _apply_kicks(config, bundle, x, t, pointer, random_kicks, ops, taut)
    finite = _all_finite(x, ops)
    if not ops.scalar:
        x = _restore(finite, x, state.x, ops)
    elif not finite:  # floats: one decision, no call (the hot path)
        x = state.x
    eta_next = disturbances.thrust_efficiency(t, ops) if disturbances.battery_drains else 1.0
    cable = None
    if config.hybrid:
        slack_events, jerks, loss = period.slack_events, period.jerks, period.energy_loss
        if kicks is not None:
            taut = kicks.taut
            slack_events, jerks, loss = slack_events + kicks.slack_events, jerks + kicks.jerks, loss + kicks.energy_loss
        taut = ops.where(finite, taut, state.cable_taut)
        cable = _new(CablePhase, (taut, slack_events, jerks, loss))
    return _new(Transition, (_new(EpisodeState, (x, k, pointer, taut)), tuple(u), eta, t, finite, eta_next, cable))


def _at_rest(config: Any, state: EpisodeState, ops: Any) -> Transition:
    """What :func:`observe` evaluates: the state itself under the nominal hover force."""
    t = state.step * config.dt
    u = (0.0 * t, 0.0 * t, config.nominal_hover_force + 0.0 * t) if not ops.scalar \
        else (0.0, 0.0, config.nominal_hover_force)
    eta = _thrust_efficiency(config, t, ops)
    finite = True if ops.scalar else ops.xp.ones_like(t, dtype=ops.xp.bool)
    cable = None if not config.hybrid else CablePhase(state.cable_taut, 0 * state.step, 0 * state.step, 0.0 * t)
    return Transition(state, u, eta, t, finite, eta, cable)


def observe(config: Any, state: EpisodeState, params: EpisodeParams, ops: Any) -> StepResult:
    """The observation and info at the current state with the nominal hover force as the held
    command (the reset-time convention); ``finite`` is taken as true."""
    at_rest = _at_rest(config, state, ops)
    return evaluate(config, params, physics(config, params), state.x, at_rest.force, at_rest.eta, at_rest.time,
                    at_rest.finite, ops, at_rest.eta_next, at_rest.cable)


def manifold_tolerance(dtype: Any = None) -> float:
    """The residual a state on Ω_x (2) may have in an engine of `dtype` [m, m²/s]:
    MANIFOLD_TOLERANCE in float64, 1024 machine epsilons in a coarser dtype (float32: 1.2e-4)."""
    if dtype is None or dtype == float:
        return MANIFOLD_TOLERANCE
    if type(dtype).__module__ == "torch":
        import torch

        eps = float(torch.finfo(dtype).eps)
    else:
        import numpy as np

        eps = float(np.finfo(dtype).eps)
    return max(MANIFOLD_TOLERANCE, 1024.0 * eps)


def release_boundary(config: Any, params: EpisodeParams, x: PhysicalState, taut: Any, ops: Any) -> tuple:
    """A hybrid cable at full length whose bodies separate (d·w beyond the tolerance; a valid
    reset state) jerks at once, as after a kick: (x, taut). One that the bodies close is slack
    already (:func:`~slungload_gym.episode_start.cable_taut`); states on Ω_x are left as they are."""
    (px, py, pz), (vx, vy, vz) = x.load
    (Px, Py, Pz), (Vx, Vy, Vz) = x.quads[0]
    d_dot_w = (Px - px) * (Vx - vx) + (Py - py) * (Vy - vy) + (Pz - pz) * (Vz - vz)
    dtype = float if ops.scalar else px.dtype
    separating = taut & (d_dot_w > manifold_tolerance(dtype))
    if not ops.any(separating):  # none separates (the common case): nothing to do
        return x, taut
    jerked, phase = relative_kick(x, separating, physics(config, params), config.restitution, ops)
    if ops.scalar:
        return jerked, phase.taut
    return _restore(separating, jerked, x, ops), ops.where(separating, phase.taut, taut)


def reset_kicks(config: Any, params: EpisodeParams, x: PhysicalState, ops: Any, taut: Any = None) -> tuple:
    """Scheduled impulses with time ≤ 0, applied at reset: (state, impulse pointer), plus the
    cable phase with the hybrid cable (``taut``, the phase of x; a separating full-length cable
    jerks first, :func:`release_boundary`)."""
    zero = 0 if ops.scalar else ops.xp.zeros_like(x.load.position[0], dtype=ops.xp.int64)
    if taut is not None:
        x, taut = release_boundary(config, params, x, taut, ops)
    if not config.disturbances.impulses:
        return (x, zero) if taut is None else (x, zero, taut)
    x, pointer, kicks = _apply_kicks(config, physics(config, params), x, 0.0 * x.load.position[0], zero, None, ops,
                                     taut)
    return (x, pointer) if taut is None else (x, pointer, kicks.taut)


# The info keys for every shell: (name, kind), kind "f" a float scalar, "i" an integer scalar,
# "v" a float vector (a tuple of components). Hybrid-cable keys come last. info_values gives
# the values in this order; each shell names them and converts them by kind.
INFO_SPEC = (("tension", "f"), ("cable_angles", "v"), ("load_mass", "f"), ("attitude_gain", "f"),
             ("thrust_efficiency", "f"), ("time", "f"), ("reference_position", "v"), ("reference_velocity", "v"),
             ("reward_alive", "f"), ("reward_position", "f"), ("reward_velocity", "f"), ("reward_swing", "f"),
             ("reward_effort", "f"), ("termination", "i"))
HYBRID_INFO_SPEC = (("cable_taut", "i"), ("slack_events", "i"), ("jerks", "i"), ("jerk_energy_loss", "f"))


def info_spec(config: Any) -> tuple[tuple[str, str], ...]:
    """The (name, kind) of every info value of an env built with `config` (see INFO_SPEC)."""
    return INFO_SPEC + HYBRID_INFO_SPEC if config.hybrid else INFO_SPEC


def info_values(config: Any, params: EpisodeParams, result: StepResult, ops: Any) -> tuple:
    """The raw info values, in :func:`info_spec`'s order (a tuple, the single env's hot path):
    numbers or the engine's (N,) rows (a value constant for the configuration, such as the alive
    bonus, stays a Python number), a vector as a tuple of components. Each shell converts them
    once, by their kind (numpy scalars, (N,) numpy rows, tensors)."""
    obs_c, terms = result.observation, result.reward_terms
    gain = params.attitude_gain
    values = (result.tension, cable_angles(obs_c[6], obs_c[7], obs_c[8], ops), params.load_mass,
              0.0 if gain is None else gain, result.thrust_efficiency, result.time, result.reference_position,
              result.reference_velocity, config.reward.alive_bonus, terms[0], terms[1], terms[2], terms[3],
              result.termination)
    if not config.hybrid:
        return values
    return values + (ops.where(result.cable_taut, 1, 0), result.slack_events, result.jerks,
                     ops.clamp_finite(0.0 * result.time + result.jerk_energy_loss))
