"""The hybrid slack–taut cable: event-driven integration of one control period, for every engine.

Phases (``cable_model="hybrid"``):

* **taut**: (5)–(6) with the E1 tension, T = μ·k, the tension factor k = aᵀn + |w|²/L
  (a the relative acceleration the forces give d = P − p; the cable law of
  :func:`slungload_gym._kernel.cable_law`);
* **slack**: the cable carries nothing. The load is ballistic (gravity plus the wind on the
  load), the quad moves under its thrust (and the attitude loop (21) when it is on), so the
  cable vector obeys d̈ = a.

**Integrator.** Both phases step the taut model's split (:func:`slungload_gym._kernel.advance_taut`):
RK4 on the cable vector d and its rate w (:func:`~slungload_gym._kernel.cable_rk4_step`), with
the attitude loop on (d, w, r) (:func:`~slungload_gym._kernel.lag_rk4_step`), the slack phase
with the tension multiplied by 0; the centre of mass, on which the cable's tension does not act,
in closed form (with the loop, less the withheld thrust's integrals). A period without events is
the taut model's period, bit for bit.

Events, located inside each RK4 substep:

* **taut → slack** when k (so T) falls to 0;
* **the jerk** when |d| = |P − p| reaches L while separating (w_r = nᵀ(V − v) > 0): an impulse
  J = (1 + e)·μ·w_r along n, v += (J/m)·n and V −= (J/M)·n. It keeps the total momentum,
  leaves the radial velocity −e·w_r and loses ½μ(1 − e²)w_r². Afterwards the cable is taut if
  the radial velocity is 0 and k > 0, else slack.

**Location.** Per substep of length h the event function G (k when taut, 1 − |d|²/L² when
slack) is known with its time derivative at both ends. An event is a crossing G ≤ 0 at the end
or an interior minimum of the cubic Hermite interpolant of G that falls below 0 (for the slack
phase without the attitude loop, below the interpolant's exact error bound |a|²h⁴/(64 L²),
since G is then a quartic); a dip is confirmed on the integrator itself. The root is then found
by Illinois iterations on the length σ of one RK4 step from the substep's start, to
``TIME_TOLERANCE``; without the attitude loop the slack step is exact (constant d̈), so this is
the ballistic quartic's root. The substep then goes on from the event with what remains of it,
so rows without events follow exactly the taut model's substep grid and arithmetic. On a batch,
only the rows where an event is possible (a crossing, or a Hermite dip) are located and resolved:
gathered, one by one on Python floats up to ``FLOAT_ROWS`` of them (times the model's
``float_rows_scale``: 16 without the attitude loop, whose rows cost a few RK4s of 6 scalars; the
single env's IEEE arithmetic) or as arrays, and scattered back. Each row's arithmetic is
independent of the other rows, so this gives the whole batch's results (bit for bit on numpy).

**Stick rule.** A rebound slower than ``STICK_SPEED`` (e·w_r < 1 mm/s, shorter than about
0.2 ms under gravity) is absorbed: the jerk is made perfectly inelastic. This ends the Zeno
sequence of ever smaller bounces of e > 0 in finite time. At most ``MAX_EVENTS_PER_SUBSTEP``
events are resolved per substep; beyond that (never seen in practice) the substep ends with a
perfectly inelastic catch where |d| > L.

The projection onto Ω_x applies only where the cable is taut (at the end of each period, and
when it goes slack); a slack state keeps |P − p| ≤ L to rounding.
"""

from __future__ import annotations

from operator import itemgetter
from typing import Any

import numpy as np

from ._kernel import (advance_centre_of_mass, advance_lagged_centre_of_mass, bodies_from_cable, cable_coordinates,
                      cable_inputs_of, cable_of_bodies, cable_rk4_step, from_cable_coordinates, lag_inputs,
                      lag_rk4_step, sqrt)
from ._ops import FLOAT_OPS
from .bodies import CablePhase, Physics, PhysicalState, flatten, unflatten

__all__ = ["advance_hybrid", "relative_kick", "STICK_SPEED", "TIME_TOLERANCE", "MAX_EVENTS_PER_SUBSTEP",
           "MIN_LENGTH_RATIO"]

STICK_SPEED = 1e-3  # [m/s] a rebound e·w_r below this is absorbed (perfectly inelastic jerk)
TIME_TOLERANCE = 1e-12  # [s] width of the final root bracket of an event time
MAX_ROOT_ITERATIONS = 80
MAX_EVENTS_PER_SUBSTEP = 8
MIN_LENGTH_RATIO = 0.05  # |P − p| < 0.05·L: the load reaches the quad (outside the model; terminates)
# A slack phase starts |d| = L(1 − SLACK_INSET) inside the sphere, so that the event function
# starts positive (1e-13·L = 1e-13 m at L = 1 m; far below the integration error) and a root
# finder never mistakes the starting point for the next jerk.
SLACK_INSET = 1e-13
_HERMITE_BOUND = 4.0 / 27.0  # max |h10|, |h11| of the cubic Hermite basis on [0, 1]
_TAUT_PERIOD = CablePhase(True, 0, 0, 0.0)  # a period of a taut cable without events (floats)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _not(x):
    return (not x) if isinstance(x, bool) else ~x


def _select(ops, condition, a, b):
    if isinstance(condition, bool):
        return tuple(a) if condition else tuple(b)
    return tuple(ops.where(condition, x, y) for x, y in zip(a, b))


def _select_state(ops, condition, a: PhysicalState, b: PhysicalState) -> PhysicalState:
    """a where `condition`, else b, body by body."""
    if isinstance(condition, bool):
        return a if condition else b
    return unflatten(_select(ops, condition, flatten(a), flatten(b)), len(a.quads), a.thrust_directions is not None)


class _CableModel:
    """Without the attitude loop: z = (d, w), the cable vector and its rate; the relative
    acceleration a of the cable law is constant over the period (the centre of mass is advanced
    in closed form outside)."""

    exact_slack = True  # d̈ = a is constant when slack: RK4 is exact and G a quartic
    float_rows_scale = 16  # rows resolved on floats: up to FLOAT_ROWS times this (a row's RK4 is cheap)

    def __init__(self, cable_acceleration, L):
        self.acceleration, self.L, self.inv_L = cable_acceleration, L, 1.0 / L
        self._margin_key = self._margin = self._margin_inv_L = None  # slack_margin's last (key, value, inv_L)

    def inputs(self):
        """What the model is built from (:meth:`rebuilt` takes it back), per row or shared."""
        return self.acceleration, self.L

    def slack_margin(self, remaining, inv_L):
        """The error bound |a|²·remaining⁴/(64 L²) of the slack G's cubic Hermite interpolant
        (G a quartic), kept for the substep length h of every substep of the period."""
        if type(remaining) is float and self._margin_key == (remaining, id(inv_L)):
            return self._margin
        margin = _dot(self.acceleration, self.acceleration) * (remaining * remaining) ** 2 * (inv_L * inv_L) / 64.0
        if type(remaining) is float:
            self._margin_key, self._margin, self._margin_inv_L = (remaining, id(inv_L)), margin, inv_L
        return margin

    @classmethod
    def rebuilt(cls, inputs):
        return cls(*inputs)

    def step(self, z, h, on):
        return self.stepper(z, h, on)(z, h, on)

    def stepper(self, z, h_max, on):
        """A function (z, h, on) equal to :meth:`step` from this z for every 0 ≤ h ≤ h_max: on one
        slack row of floats, :func:`_slack_rk4_step`."""
        ax, ay, az = self.acceleration
        if type(on) is float and on == 0.0 and type(h_max) is type(ax) is type(z[0]) is float:  # one slack row
            if ax and ay and az and max(abs(ax), abs(ay), abs(az), abs(h_max), *map(abs, z)) < _FLOAT_SAFE:
                return self._slack_step
        return self._general_step

    def _slack_step(self, z, h, on):
        ax, ay, az = self.acceleration
        return _slack_rk4_step(ax, ay, az, z, h)

    def _general_step(self, z, h, on):
        return cable_rk4_step(self.acceleration, z, h, self.inv_L, on)

    def parts(self, z):
        """(d, w): the cable vector P − p and its rate V − v."""
        return z[0:3], z[3:6]

    def with_parts(self, z, d, w):
        return (d[0], d[1], d[2], w[0], w[1], w[2])

    def taut_values(self, z):
        """(k, k̇) on the taut cable: the tension factor k = aᵀn + |w|²/L (T = μk); with
        ẇ = a − k·d/L, k̇ = (3aᵀw − 2k·dᵀw/L)/L."""
        ax, ay, az = self.acceleration
        dx, dy, dz, wx, wy, wz = z
        inv_L = self.inv_L
        k = (ax * dx + ay * dy + az * dz + wx * wx + wy * wy + wz * wz) * inv_L
        return k, (3.0 * (ax * wx + ay * wy + az * wz) - 2.0 * k * (dx * wx + dy * wy + dz * wz) * inv_L) * inv_L

    def centre_of_mass(self, start, centre_acceleration, t, z, inv_total):
        """The centre of mass and its velocity at time t of the period: exact under constant
        acceleration from `start` (z, the state then, does not enter)."""
        return advance_centre_of_mass(start[0], start[1], centre_acceleration, t)

    def direction(self, z):
        """The thrust direction r: none without the attitude loop."""
        return None


def _slack_rk4_step(ax, ay, az, z, h):
    """:func:`~slungload_gym._kernel.cable_rk4_step` with ``on = 0`` (slack, d̈ = a) on Python
    floats, bit for bit: there each stage's cable law returns a − (0·k)·n = a exactly (each
    component of a ≠ 0; k finite, every value below _FLOAT_SAFE), so the stages' accelerations
    are a and their positions unused."""
    dx, dy, dz, wx, wy, wz = z
    half, sixth = 0.5 * h, h / 6.0
    w2x, w2y, w2z = wx + half * ax, wy + half * ay, wz + half * az
    w4x, w4y, w4z = wx + h * ax, wy + h * ay, wz + h * az
    return (dx + sixth * (wx + 2.0 * (w2x + w2x) + w4x), dy + sixth * (wy + 2.0 * (w2y + w2y) + w4y),
            dz + sixth * (wz + 2.0 * (w2z + w2z) + w4z), wx + sixth * (ax + 2.0 * (ax + ax) + ax),
            wy + sixth * (ay + 2.0 * (ay + ay) + ay), wz + sixth * (az + 2.0 * (az + az) + az))


class _LagModel:
    """With the attitude loop (21): z = (d, w, r, ρ, Δ), the cable vector, its rate, the thrust
    direction and the withheld thrust's integrals of :func:`~slungload_gym._kernel.lag_rk4_step`
    since the period's start (r = r₀ + g·Δ, r₀ the period's first r). The taut model's split:
    the centre of mass is advanced in closed form outside, less ρ/(M + m) and Δ/(M + m), in both
    phases (the cable's tension is internal; the slack phase steps the same RK4 with ``on = 0``)."""

    exact_slack = False  # ḋ's acceleration (uᵀr)r/M turns with r: G is no quartic
    float_rows_scale = 1  # rows resolved on floats: up to FLOAT_ROWS times this (4 and 16 measured no faster)

    def __init__(self, command, gain_over_norm, inv_M, offset, L, start_direction):
        self.command, self.gain_over_norm, self.inv_M, self.offset = command, gain_over_norm, inv_M, offset
        self.L, self.inv_L, self.start_direction = L, 1.0 / L, start_direction

    def inputs(self):
        """What the model is built from (:meth:`rebuilt` takes it back), per row or shared."""
        return self.command, self.gain_over_norm, self.inv_M, self.offset, self.L, self.start_direction

    @classmethod
    def rebuilt(cls, inputs):
        return cls(*inputs)

    def step(self, z, h, on):
        """One RK4 step of length h: the taut model's :func:`~slungload_gym._kernel.lag_rk4_step`
        from (d, w, r), its (ρ, Δ) of the step added to z's as its own later steps add them
        (ρ ← ρ + h·Δ + ρ_step, Δ ← Δ + Δ_step, r = r₀ + g·Δ): the taut model's substeps, bit for bit."""
        g = self.gain_over_norm
        cable, (Px, Py, Pz, Dx, Dy, Dz) = lag_rk4_step(self.command, z[0:9], h, g, self.inv_M, self.offset,
                                                       self.inv_L, 1, None if type(on) is float and on == 1.0
                                                       else on)
        rho_x, rho_y, rho_z, delta_x, delta_y, delta_z = z[9:15]
        delta_x, delta_y, delta_z = delta_x + Dx, delta_y + Dy, delta_z + Dz
        r0x, r0y, r0z = self.start_direction
        return (*cable[0:6], r0x + g * delta_x, r0y + g * delta_y, r0z + g * delta_z,
                rho_x + h * z[12] + Px, rho_y + h * z[13] + Py, rho_z + h * z[14] + Pz, delta_x, delta_y, delta_z)

    def stepper(self, z, h_max, on):
        """:meth:`step` (one function for every h: see :meth:`_CableModel.stepper`)."""
        return self.step

    def parts(self, z):
        """(d, w): the cable vector P − p and its rate V − v."""
        return z[0:3], z[3:6]

    def with_parts(self, z, d, w):
        return (d[0], d[1], d[2], w[0], w[1], w[2], *z[6:15])

    def taut_values(self, z):
        """(k, k̇) on the taut cable, as :meth:`_CableModel.taut_values` plus ȧᵀd/L: the relative
        acceleration a = (uᵀr)r/M + f_quad/M − f_load/m turns with ṙ = g·Π(r)u of (21)."""
        ux, uy, uz = self.command
        inv_M, inv_L, g, offset = self.inv_M, self.inv_L, self.gain_over_norm, self.offset
        dx, dy, dz, wx, wy, wz, rx, ry, rz = z[0:9]
        along = ux * rx + uy * ry + uz * rz
        alpha = along * inv_M
        ax, ay, az = alpha * rx, alpha * ry, alpha * rz
        if offset is not None:
            ax, ay, az = ax + offset[0], ay + offset[1], az + offset[2]
        rdx, rdy, rdz = g * (ux - along * rx), g * (uy - along * ry), g * (uz - along * rz)
        along_dot = ux * rdx + uy * rdy + uz * rdz
        a_dot_d = ((along_dot * rx + along * rdx) * dx + (along_dot * ry + along * rdy) * dy
                   + (along_dot * rz + along * rdz) * dz) * inv_M
        k = (ax * dx + ay * dy + az * dz + wx * wx + wy * wy + wz * wz) * inv_L
        return k, (3.0 * (ax * wx + ay * wy + az * wz) - 2.0 * k * (dx * wx + dy * wy + dz * wz) * inv_L
                   + a_dot_d) * inv_L

    def centre_of_mass(self, start, centre_acceleration, t, z, inv_total):
        """The centre of mass and its velocity at time t of the period (z the state then)."""
        return advance_lagged_centre_of_mass(start[0], start[1], centre_acceleration, t, z[9:15], inv_total)

    def direction(self, z):
        return z[6:9]


class _StateModel:
    """The whole state as the flat components z = (p, v, P, V[, r]) of
    :func:`~slungload_gym.bodies.flatten`, for the instant kicks of :func:`relative_kick`."""

    def __init__(self, physics: Physics, lagged: bool):
        self.physics, self.lagged = physics, lagged
        self.L = physics.cable_lengths[0]

    def parts(self, z):
        px, py, pz, vx, vy, vz, Px, Py, Pz, Vx, Vy, Vz = z[0:12]
        return (Px - px, Py - py, Pz - pz), (Vx - vx, Vy - vy, Vz - vz)

    def with_parts(self, z, d, w):
        state = unflatten(z, 1, self.lagged)
        centre_of_mass, centre_velocity, _, _ = cable_coordinates(state, self.physics)
        r = state.thrust_directions[0] if self.lagged else None
        return flatten(from_cable_coordinates(centre_of_mass, centre_velocity, d, w, r, self.physics, False))


def _event_values(model, z, taut, inv_L, ops):
    """(G, Ġ): the taut phase's tension factor k (T = μk, :meth:`taut_values`) and the slack phase's 1 − |d|²/L²."""
    if taut is True:
        return model.taut_values(z)
    return _mixed_values(model, z, taut, inv_L, ops, None if taut is False else model.taut_values(z))


def _mixed_values(model, z, taut, inv_L, ops, taut_values):
    """:func:`_event_values` with the taut rows' (k, k̇) given (`taut_values`, None where no row is taut)."""
    d, w = model.parts(z)
    dx, dy, dz = d
    inv_L2 = inv_L * inv_L
    slack_g = 1.0 - (dx * dx + dy * dy + dz * dz) * inv_L2
    slack_g_dot = -2.0 * (dx * w[0] + dy * w[1] + dz * w[2]) * inv_L2
    if taut_values is None:
        return slack_g, slack_g_dot
    tension_factor, rate = taut_values
    return ops.where(taut, tension_factor, slack_g), ops.where(taut, rate, slack_g_dot)


def _hermite_dip(G0, dG0, G1, dG1, h, margin, ops):
    """Where the cubic Hermite interpolant of G on [0, h] has an interior minimum below
    `margin`: (dip, its location in (0, 1))."""
    slope0 = h * dG0
    b = 3.0 * (G1 - G0) - h * (2.0 * dG0 + dG1)
    a = 2.0 * (G0 - G1) + h * (dG0 + dG1)
    disc = b * b - 3.0 * a * slope0
    den = b + sqrt(ops.maximum(disc, 0.0))
    ok = den > 0.0
    s = -slope0 / ops.where(ok, den, 1.0)  # the local minimum (−b + √disc)/(3a), written stably
    inside = ok & (disc > 0.0) & (s > 0.0) & (s < 1.0)
    p = ((a * s + b) * s + slope0) * s + G0
    return inside & (p < margin), ops.where(inside, s, 0.5)


def _jerk(model, z, e, mu, ops):
    """The jerk at |d| = L (d rescaled to exactly L first): J = (1 + e)μw_r along n. Returns
    (z, rebounds, energy lost ½μ(1 − e²)w_r²); e is 0 (perfectly inelastic) where
    e·w_r < STICK_SPEED."""
    d, w = model.parts(z)
    length = sqrt(_dot(d, d))
    length = length + 0.0 * length  # NaN, not d = 0, where |d|² overflowed (see _kernel.from_cable_coordinates)
    n = [d[i] / length for i in range(3)]
    d = [model.L * n[i] for i in range(3)]
    w_r = ops.maximum(_dot(n, w), 0.0)
    rebounds = e * w_r >= STICK_SPEED
    e_used = ops.where(rebounds, e, 0.0)
    delta = (1.0 + e_used) * w_r
    w = [w[i] - delta * n[i] for i in range(3)]
    residual = ops.where(rebounds, 0.0, _dot(n, w))  # inelastic: no radial velocity left, exactly
    w = [w[i] - residual * n[i] for i in range(3)]
    return model.with_parts(z, d, w), rebounds, 0.5 * mu * (1.0 - e_used * e_used) * w_r * w_r


def _inset(model, z):
    """The same state with d scaled to (1 − SLACK_INSET)·d: where a slack phase starts."""
    d, w = model.parts(z)
    return model.with_parts(z, [(1.0 - SLACK_INSET) * d[i] for i in range(3)], w)


def _go_slack(model, z):
    """Taut → slack: project onto Ω_x (no radial velocity) at the event, |d| = L(1 − SLACK_INSET)."""
    d, w = model.parts(z)
    length = sqrt(_dot(d, d))
    length = length + 0.0 * length  # NaN, not d = 0, where |d|² overflowed (see _kernel.from_cable_coordinates)
    n = [d[i] / length for i in range(3)]
    radial = _dot(n, w)
    inside = model.L * (1.0 - SLACK_INSET)
    return model.with_parts(z, [inside * n[i] for i in range(3)], [w[i] - radial * n[i] for i in range(3)])


class _Tally:
    """Per-row event counts and the energy lost, plus the optional event log (floats)."""

    def __init__(self, log, slack_events=0, jerks=0, energy_loss=0.0):
        self.slack_events, self.jerks, self.energy_loss, self.log = slack_events, jerks, energy_loss, log

    def add(self, ops, slack, jerk, loss):
        self.slack_events = self.slack_events + ops.where(slack, 1, 0)
        self.jerks = self.jerks + ops.where(jerk, 1, 0)
        self.energy_loss = self.energy_loss + ops.where(jerk, loss, 0.0)


def _catch(model, z, e, mu, inv_L, ops):
    """A jerk whose cable ends taut where there is no rebound and k > 0: (z, taut, loss); a
    cable left slack starts SLACK_INSET inside."""
    z, rebounds, loss = _jerk(model, z, e, mu, ops)
    G, _ = _event_values(model, z, True, inv_L, ops)
    taut = _not(rebounds) & (G > 0.0)
    if isinstance(taut, bool):  # one row (floats): only the state it keeps
        return (z if taut else _inset(model, z)), taut, loss
    return _select(ops, taut, z, _inset(model, z)), taut, loss


def _confirmed_dip(model, z, taut, remaining, on, maybe, G0, dG0, G1, dG1, margin, inv_L, ops):
    """The rows of `maybe` whose cubic Hermite interpolant of G dips below `margin` inside the step
    of length `remaining` from z, confirmed on the integrator (G ≤ 0 at the dip): (dip, σ there,
    G there, the state there)."""
    dip, s_min = _hermite_dip(G0, dG0, G1, dG1, remaining, margin, ops)
    dip = maybe & dip
    if not ops.any(dip):
        return dip, None, None, None
    sigma = s_min * remaining
    z_mid = model.step(z, sigma, on)
    G_mid, _ = _event_values(model, z_mid, taut, inv_L, ops)
    return dip & (G_mid <= 0.0), sigma, G_mid, z_mid


def _event_time(model, z, taut, on, candidate, bracket_end, z_end, G0, G_end, G1, inv_L, ops):
    """The event's step length σ from z, to TIME_TOLERANCE: Illinois iterations on [0, bracket_end]
    (G0 and G_end at its ends, G1 at the step's end; z_end the state at bracket_end), vectorised
    over the rows with an event (`candidate`). Returns (σ, the state at σ: the RK4 step of
    length σ from z, kept from the iteration that found it)."""
    if type(G1) is float:
        return _event_time_floats(model, z, taut, on, bracket_end, z_end, G0, G_end, G1, inv_L)
    a, b = 0.0 * G1, ops.where(candidate, bracket_end, 0.0 * G1)
    z_b = z_end
    Ga, Gb = ops.maximum(G0, 0.0), G_end
    last_left = last_right = False
    for _ in range(MAX_ROOT_ITERATIONS):
        # A row stops as soon as its own bracket is narrow enough, so its event time does not
        # depend on the other rows of the batch (the engines agree bitwise).
        open_rows = candidate & (b - a > TIME_TOLERANCE)
        if not ops.any(open_rows):
            break
        sigma = b - Gb * (b - a) / ops.where(Gb - Ga < 0.0, Gb - Ga, -1.0)
        sigma = ops.where((sigma > a) & (sigma < b), sigma, 0.5 * (a + b))
        z_sigma = model.step(z, sigma, on)
        G_sigma, _ = _event_values(model, z_sigma, taut, inv_L, ops)
        left = open_rows & (G_sigma > 0.0)
        right = open_rows & _not(G_sigma > 0.0)
        z_b = _select(ops, right, z_sigma, z_b)
        Ga = ops.where(right & last_right, 0.5 * Ga, Ga)
        Gb = ops.where(left & last_left, 0.5 * Gb, Gb)
        a, Ga = ops.where(left, sigma, a), ops.where(left, G_sigma, Ga)
        b, Gb = ops.where(right, sigma, b), ops.where(right, G_sigma, Gb)
        last_left, last_right = left, right
    return b, z_b


def _event_time_floats(model, z, taut, on, b, z_b, G0, Gb, G1, inv_L):
    """:func:`_event_time` of one row on Python floats (`taut` a bool): the same iterates, bit
    for bit, without the per-row selections."""
    step = model.stepper(z, b, on)  # every σ tried lies in (0, b)
    a, Ga = 0.0 * G1, (G0 if G0 > 0.0 else 0.0)
    last_left = last_right = False
    for _ in range(MAX_ROOT_ITERATIONS):
        if not b - a > TIME_TOLERANCE:
            break
        slope = Gb - Ga
        sigma = b - Gb * (b - a) / (slope if slope < 0.0 else -1.0)
        if not (sigma > a and sigma < b):
            sigma = 0.5 * (a + b)
        z_sigma = step(z, sigma, on)
        if taut:
            G_sigma = model.taut_values(z_sigma)[0]
        else:
            (dx, dy, dz), _ = model.parts(z_sigma)
            G_sigma = 1.0 - (dx * dx + dy * dy + dz * dz) * (inv_L * inv_L)
        if G_sigma > 0.0:
            if last_left:
                Gb = 0.5 * Gb
            a, Ga, last_left, last_right = sigma, G_sigma, True, False
        else:
            if last_right:
                Ga = 0.5 * Ga
            b, Gb, z_b, last_left, last_right = sigma, G_sigma, z_sigma, False, True
    return b, z_b


def _apply_event(model, z, z1, taut, active, candidate, sigma, z_event, e, mu, inv_L, tally, ops, time):
    """The events σ into the step from z (rows in `candidate`, the state there z_event; the others
    of `active` end at z1): a taut cable goes slack, a slack one jerks (:func:`_catch`). Counts
    them in `tally` (logged at `time` + σ) and returns (z, taut) just after them."""
    to_slack, to_jerk = candidate & taut, candidate & _not(taut)
    # One phase for every row (a bool): only its own transition is computed (the other's rows are none).
    z_slack = _go_slack(model, z_event) if taut is not False else z1
    z_jerk, caught, loss = _catch(model, z_event, e, mu, inv_L, ops) if taut is not True else (z1, False, 0.0)
    if tally.log is not None:
        tally.log.append({"time": time + sigma, "kind": "slack" if taut else "jerk", "before": z_event,
                          "after": z_slack if taut else z_jerk, "energy_loss": 0.0 if taut else loss})
    tally.add(ops, to_slack, to_jerk, loss)
    z = _select(ops, active, _select(ops, to_slack, z_slack, _select(ops, to_jerk, z_jerk, z1)), z)
    return z, (taut & _not(to_slack)) | (to_jerk & caught)


def _phase_on(taut, ops):
    """The tension multiplier of :func:`~slungload_gym._kernel.cable_law`: 1.0 taut, 0.0 slack."""
    return 1.0 if taut is True else 0.0 if taut is False else ops.where(taut, 1.0, 0.0)


def _possible_events(model, taut, remaining, active, G0, dG0, G1, dG1, inv_L, ops):
    """(crossed, maybe, margin) of a step of length `remaining`: the rows whose G ≤ 0 at its end,
    and those (not crossed) where G's cubic Hermite interpolant may dip below `margin` inside it."""
    crossed = active & (G1 <= 0.0)
    margin = 0.0
    if model.exact_slack and taut is not True:
        margin = ops.where(taut, 0.0, model.slack_margin(remaining, inv_L))
    maybe = active & _not(crossed) & (ops.minimum(G0, G1) <= _HERMITE_BOUND * remaining * (abs(dG0) + abs(dG1))
                                      + margin)
    return crossed, maybe, margin


def _substep(model, z, taut, h, e, mu, inv_L, tally, ops, t0, start):
    """One RK4 substep of length h with event location. `start` is (G, Ġ) at z when known.
    Returns (z, taut, (G, Ġ) at the end or None). On arrays, the events are located and resolved
    only on the rows where one is possible (:func:`_events_on_rows`)."""
    G0, dG0 = _event_values(model, z, taut, inv_L, ops) if start is None else start
    z1 = model.step(z, h, _phase_on(taut, ops))
    G1, dG1 = _event_values(model, z1, taut, inv_L, ops)
    first = (G0, dG0, z1, G1, dG1)
    if isinstance(G1, float):  # Python floats (the single env)
        return _resolve_events(model, z, taut, h, first, e, mu, inv_L, tally, ops, t0)
    crossed, maybe, margin = _possible_events(model, taut, h, True, G0, dG0, G1, dG1, inv_L, ops)
    rows = crossed
    if ops.any(maybe):  # only an interpolant that dips can hide an event (see _confirmed_dip)
        rows = crossed | _dips_of(maybe, (G0, dG0, G1, dG1, margin), h, ops)
    if not ops.any(rows):
        return z1, taut, (G1, dG1)
    return _events_on_rows(model, z, taut, h, first, rows, e, mu, inv_L, tally, ops, t0)


def _dips_of(maybe, values, h, ops):
    """The rows of `maybe` whose cubic Hermite interpolant of G dips (:func:`_hermite_dip` of
    `values` = (G0, Ġ0, G1, Ġ1, margin)), evaluated on those rows only."""
    xp = ops.xp
    n = maybe.shape[0]
    index = xp.nonzero(maybe)[0]
    gathered = [_rows_of(v, index) if getattr(v, "shape", None) == (n,) else v for v in values]
    return _with_rows(maybe, index, _hermite_dip(*gathered[:4], h, gathered[4], ops)[0])  # False off `maybe`


def _resolve_events(model, z, taut, h, first, e, mu, inv_L, tally, ops, t0):
    """The events of one RK4 substep of length h from z, located and resolved in turn; `first` is
    (G0, Ġ0, z1, G1, Ġ1): the step's end z1 and G, Ġ at both ends. Returns (z, taut, (G, Ġ) at
    the end or None)."""
    remaining, active, elapsed = h, True, 0.0
    for _ in range(MAX_EVENTS_PER_SUBSTEP):
        on = _phase_on(taut, ops)
        if first is None:
            G0, dG0 = _event_values(model, z, taut, inv_L, ops)
            z1 = model.step(z, remaining, on)
            G1, dG1 = _event_values(model, z1, taut, inv_L, ops)
        else:
            (G0, dG0, z1, G1, dG1), first = first, None
        # Locate: a crossing G ≤ 0 at the step's end, or a dip of G's Hermite interpolant.
        crossed, maybe, margin = _possible_events(model, taut, remaining, active, G0, dG0, G1, dG1, inv_L, ops)
        candidate, bracket_end, G_end, z_end = crossed, remaining, G1, z1
        if ops.any(maybe):
            dip, sigma, G_mid, z_mid = _confirmed_dip(model, z, taut, remaining, on, maybe, G0, dG0, G1, dG1, margin,
                                                      inv_L, ops)
            if sigma is not None:
                bracket_end, G_end = ops.where(dip, sigma, bracket_end), ops.where(dip, G_mid, G_end)
                z_end = _select(ops, dip, z_mid, z1)
                candidate = candidate | dip
        if not ops.any(candidate):
            return _select(ops, active, z1, z), taut, (G1, dG1) if active is True else None
        b, z_b = _event_time(model, z, taut, on, candidate, bracket_end, z_end, G0, G_end, G1, inv_L, ops)
        z, taut = _apply_event(model, z, z1, taut, active, candidate, b, z_b, e, mu, inv_L, tally, ops,
                               t0 + elapsed)
        elapsed = elapsed + ops.where(candidate, b, 0.0)
        remaining = ops.where(candidate, remaining - b, 0.0)
        active = candidate & (remaining > 0.0)
        if not ops.any(active):
            return z, taut, None
    z, taut = _budget_spent(model, z, taut, remaining, active, mu, inv_L, tally, ops)
    return z, taut, None


def _budget_spent(model, z, taut, remaining, active, mu, inv_L, tally, ops):
    """The event budget of a substep spent (never seen in practice): end the substep, catching
    any overshoot |d| > L with a perfectly inelastic jerk. Returns (z, taut)."""
    z1 = model.step(z, remaining, ops.where(taut, 1.0, 0.0))
    G1, _ = _event_values(model, z1, taut, inv_L, ops)
    over = active & _not(taut) & (G1 < 0.0)
    z_jerk, caught, loss = _catch(model, z1, 0.0, mu, inv_L, ops)
    tally.add(ops, False, over, loss)
    taut = (taut & _not(over)) | (over & caught)
    return _select(ops, active, _select(ops, over, z_jerk, z1), z), taut


# --- The rows with an event, apart ---------------------------------------------------------
# Each row's arithmetic does not depend on the other rows of the batch, so resolving the events
# of the few rows that have one, gathered (as arrays, or one by one on Python floats: IEEE
# double arithmetic, the single env's path), and scattering them back gives the same rows as
# resolving them in the whole batch, at the cost of those rows only.

FLOAT_ROWS = 64  # at most this many rows (times the model's float_rows_scale) with a possible event go on floats
_FLOAT_SAFE = 1e30  # larger values keep to arrays (NaN and overflow handling differ on floats)


def _columns(ops, values, k):
    """A (len(values), k) float64 table of `values` (numbers, bools or (k,) rows)."""
    xp = ops.xp
    return xp.stack([xp.broadcast_to(xp.asarray(v, dtype=xp.float64, device=ops.device), (k,)) for v in values])


def _events_on_rows(model, z, taut, h, first, rows, e, mu, inv_L, tally, ops, t0):
    """:func:`_resolve_events` on the rows of `rows` only, gathered and scattered back; the others
    end at the step's end first[2]. Returns (z, taut, (G, Ġ) at the end); the tally's rows are
    updated."""
    xp = ops.xp
    n = rows.shape[0]
    index = xp.nonzero(rows)[0]
    packed = (model.inputs(), z, taut, first, mu, inv_L, (tally.slack_events, tally.jerks, tally.energy_loss))
    leaves = []
    spec = _leaf_spec(packed, n, leaves)
    table = _float_rows(type(model), spec, leaves, index, h, e, t0, ops) \
        if index.shape[0] <= FLOAT_ROWS * model.float_rows_scale else None
    if table is None:
        inputs, z_rows, taut_rows, first_rows, mu_rows, inv_L_rows, counts = _filler(spec)(
            tuple(_rows_of(leaf, index) for leaf in leaves))
        if not isinstance(taut_rows, bool):  # one phase for every gathered row: the cheaper branches
            taut_rows = True if ops.every(taut_rows) else False if not ops.any(taut_rows) else taut_rows
        row_tally = _Tally(None, *counts)
        model_rows = type(model).rebuilt(inputs)
        z_rows, taut_rows, _ = _resolve_events(model_rows, z_rows, taut_rows, h, first_rows, e, mu_rows, inv_L_rows,
                                               row_tally, ops, t0)
        table = _columns(ops, [*z_rows, taut_rows, row_tally.slack_events, row_tally.jerks, row_tally.energy_loss,
                               *_event_values(model_rows, z_rows, taut_rows, inv_L_rows, ops)], index.shape[0])
    size = len(z)
    merged = _scattered(ops, rows, index, table, [*first[2], taut, tally.slack_events, tally.jerks,
                                                  tally.energy_loss, first[3], first[4]])
    tally.slack_events, tally.jerks, tally.energy_loss = merged[size + 1:size + 4]
    return tuple(merged[:size]), merged[size], (merged[size + 4], merged[size + 5])


def _scattered(ops, rows, index, table, fulls):
    """Each of `fulls` ((n,) rows or numbers) with its rows `index` (where `rows` holds) taken
    from the matching row of `table` (float64, converted to the kind of each: bool, int or float)."""
    xp, n = ops.xp, rows.shape[0]
    out = []
    for value, column in zip(fulls, table):
        if isinstance(value, (bool, int, float)):  # a number for every row: its (n,) row
            kind = xp.bool if isinstance(value, bool) else xp.int64 if isinstance(value, int) else table.dtype
            value = xp.full((n,), value, dtype=kind, device=ops.device)
        elif not isinstance(value, np.ndarray) and value.dtype not in (xp.bool, xp.int64):  # numpy keeps its dtype
            value = xp.astype(value, xp.result_type(value.dtype, table.dtype))  # as a where of the two would
        out.append(_with_rows(value, index, column if value.dtype == table.dtype else (column != 0.0)
                              if value.dtype == xp.bool else xp.astype(column, value.dtype)))
    return out


def _rows_of(values, index):
    """values[index] of an (n,) array (torch: index_select, cheaper than its indexing)."""
    return values[index] if isinstance(values, np.ndarray) else values.index_select(0, index)


def _with_rows(values, index, new):
    """A copy of the (n,) array `values` with values[index] = new (torch: index_copy, one call)."""
    if isinstance(values, np.ndarray):
        out = values.copy()
        out[index] = new
        return out
    return values.index_copy(0, index, new)


def _float_rows(model_type, spec, leaves, index, h, e, t0, ops):
    """The rows `index` of the packed values of :func:`_events_on_rows` (`spec` and its `leaves`,
    :func:`_leaf_spec`) resolved one by one on Python floats: their (C, k) table, or None where a
    value needs autograd or is beyond _FLOAT_SAFE."""
    if any(getattr(leaf, "requires_grad", False) for leaf in leaves):
        return None
    rows = [_rows_of(leaf, index).tolist() for leaf in leaves]  # bools, ints and floats, as in the single env
    for row in rows:  # a NaN makes the sum NaN (no overflow below _FLOAT_SAFE)
        total = sum(row)
        if not (total == total and -_FLOAT_SAFE < min(row) and max(row) < _FLOAT_SAFE):
            return None
    fill, results = _filler(spec), []
    for column in zip(*rows):
        inputs, z, taut, first, mu, inv_L, counts = fill(column)
        row_tally = _Tally(None, *counts)
        model = model_type.rebuilt(inputs)
        z, taut, _ = _resolve_events(model, z, taut, h, first, e, mu, inv_L, row_tally, FLOAT_OPS, t0)
        results.append([*z, float(taut), row_tally.slack_events, row_tally.jerks, row_tally.energy_loss,
                        *_event_values(model, z, taut, inv_L, FLOAT_OPS)])
    return ops.xp.asarray(results, dtype=ops.xp.float64, device=ops.device).T


class _Slot(int):
    """A leaf's place in the columns of :func:`_float_rows`."""


class _Run:
    """A sequence of leaves in consecutive slots [start, stop), built from their slice."""

    __slots__ = ("build", "start", "stop")

    def __init__(self, build, start, stop):
        self.build, self.start, self.stop = build, start, stop


def _leaf_spec(value, n, leaves):
    """`value`'s structure with each (n,) array replaced by its slot in `leaves` (appended), each
    part without one kept as it is (wrapped in a 1-tuple), each sequence of leaves only as a
    _Run and each other sequence as (its constructor from a list, its items), for :func:`_filler`."""
    if isinstance(value, (tuple, list)):
        items = [_leaf_spec(item, n, leaves) for item in value]
        if all(type(item) is tuple and len(item) == 1 for item in items):
            return (value,)
        build = getattr(type(value), "_make", type(value))
        if all(type(item) is _Slot for item in items) and items == list(range(items[0], items[0] + len(items))):
            return _Run(build, items[0], items[0] + len(items))  # a state's components: one slice
        return build, items
    shape = getattr(value, "shape", None)
    if shape is not None and tuple(shape) == (n,):
        leaves.append(value)
        return _Slot(len(leaves) - 1)
    return (value,)


def _filler(spec):
    """A function of a column (a tuple, one value per slot) that builds the structure of `spec`
    (:func:`_leaf_spec`) with each slot's value from it; built once per spec, called per row."""
    kind = type(spec)
    if kind is _Slot:
        return itemgetter(spec)
    if kind is _Run:
        build, part = spec.build, slice(spec.start, spec.stop)
        if build is tuple:
            return itemgetter(part)
        return lambda column: build(column[part])
    if len(spec) == 1:
        value = spec[0]
        return lambda column: value
    build, items = spec
    fillers = [_filler(item) for item in items]
    return lambda column: build([fill(column) for fill in fillers])


def _start_transitions(model, z, taut, e, mu, inv_L, tally, ops):
    """Instant events at the period's start: a slack cable at full length that separates jerks;
    a taut cable whose k ≤ 0 under the new force goes slack."""
    if taut is not True:
        d, w = model.parts(z)
        at_length = _not(taut) & (1.0 - _dot(d, d) * inv_L * inv_L <= 0.0) & (_dot(d, w) > 0.0)
        if ops.any(at_length):
            z_jerk, caught, loss = _catch(model, z, e, mu, inv_L, ops)
            if tally.log is not None:
                tally.log.append({"time": 0.0, "kind": "jerk", "before": z, "after": z_jerk, "energy_loss": loss})
            tally.add(ops, False, at_length, loss)
            z = _select(ops, at_length, z_jerk, z)
            taut = taut | (at_length & caught)
    if taut is False:
        return z, taut, None
    G, G_dot = _event_values(model, z, True, inv_L, ops)
    release = taut & (G <= 0.0)
    if taut is True and not ops.any(release):
        return z, taut, (G, G_dot)  # the first substep starts from these
    if ops.any(release):
        if tally.log is not None:
            tally.log.append({"time": 0.0, "kind": "slack", "before": z, "after": z, "energy_loss": 0.0})
        tally.add(ops, release, False, 0.0)
        z = _select(ops, release, _go_slack(model, z), z)
        taut = taut & _not(release)
    if isinstance(taut, bool):
        return z, taut, None
    # (G, Ġ) at the first substep's start: the rows still taut kept their state, so their k, k̇.
    return z, taut, _mixed_values(model, z, taut, inv_L, ops, (G, G_dot))


def _taut_floats(model, z, step, substeps, h):
    """The single env's common case (Python floats, every substep of a taut cable free of any
    possible event): the general path's arithmetic without its bookkeeping. Returns the final z,
    or None where an event is possible (the general path then runs the period from its start)."""
    G0, dG0 = model.taut_values(z)
    if not G0 > 0.0:
        return None
    bound = _HERMITE_BOUND * h
    for _ in range(substeps):
        z = step(z, h, 1.0)
        G1, dG1 = model.taut_values(z)
        if not (G1 > 0.0 and (G0 if G0 < G1 else G1) > bound * (abs(dG0) + abs(dG1))):
            return None
        G0, dG0 = G1, dG1
    return z


def _named(model, physics, z, t, start, centre_acceleration, projected, unit_direction=False):
    """The named state of z at time t of the period: the centre of mass from `start` (its position
    and velocity) by the model's closed form, the cable vector and thrust direction from z;
    ``projected`` onto Ω_x, else r renormalised where ``unit_direction``."""
    M, m = physics.quad_masses[0], physics.load_mass
    total = M + m
    centre_of_mass, centre_velocity = model.centre_of_mass(start, centre_acceleration, t, z, 1.0 / total)
    r = model.direction(z)
    if r is not None and unit_direction and not projected:
        r_norm = sqrt(_dot(r, r))
        r = tuple(r[i] / r_norm for i in range(3))
    return bodies_from_cable(centre_of_mass, centre_velocity, z[0:3], z[3:6], r, m / total, M / total,
                             physics.cable_lengths[0], projected)


def _period_end(model, physics, z, taut, start, centre_acceleration, dt, log):
    """The state at the period's end (projected where taut; r renormalised where slack), and the
    event log with named states (the centre of mass in closed form at each event, too)."""
    projected = _named(model, physics, z, dt, start, centre_acceleration, True) if taut is not False else None
    free = _named(model, physics, z, dt, start, centre_acceleration, False, True) if taut is not True else None
    events = [dict(event, **{key: _named(model, physics, event[key], event["time"], start, centre_acceleration, False)
                             for key in ("before", "after")}) for event in log or []]
    return projected, free, events


def _model_of(state, force, physics):
    """The period's model (:class:`_LagModel` with the attitude loop, else :class:`_CableModel`),
    its z at the start, the centre of mass's (position, velocity) and its acceleration under the
    held force alone (the taut model's split, :func:`~slungload_gym._kernel.advance_taut`)."""
    M, m, L = physics.quad_masses[0], physics.load_mass, physics.cable_lengths[0]
    total = M + m
    cable_acceleration, centre_acceleration = cable_inputs_of(force, M, m, total, physics)
    centre_of_mass, centre_velocity, d, w = cable_of_bodies(state.load, state.quads[0], m / total, M / total)
    if physics.attitude_gains is None:
        return _CableModel(cable_acceleration, L), d + w, (centre_of_mass, centre_velocity), centre_acceleration
    r = state.thrust_directions[0]
    zero = 0.0 if type(d[0]) is float else d[0] * 0.0 + 0.0  # +0.0 (ρ, Δ at the start; NaN where d is)
    model = _LagModel(force, *lag_inputs(force, physics, M, m, total), L, r)
    return model, d + w + tuple(r) + (zero,) * 6, (centre_of_mass, centre_velocity), centre_acceleration


def advance_hybrid(state: PhysicalState, force: Any, physics: Physics, dt: Any, substeps: int, taut: Any,
                   restitution: float, ops: Any, log: list | None = None) -> tuple:
    """One control period of the hybrid cable under the held force: the taut model's substep
    grid and RK4, with events located inside the substeps (see the module docstring). Returns the
    state at the period's end and the period's :class:`~slungload_gym.bodies.CablePhase`.

    ``taut`` is the cable's phase at the start (a bool or (N,) bools); ``restitution`` is e.
    ``log`` (Python floats only): a list that receives one dict per event: ``time`` within the
    period, ``kind`` ("slack" or "jerk"), the states ``before`` and ``after`` (PhysicalState),
    ``energy_loss`` [J].
    """
    inv_L = 1.0 / physics.cable_lengths[0]
    h = dt / substeps
    model, z, start, centre_acceleration = _model_of(state, force, physics)
    if taut is True and log is None and isinstance(z[0], float):
        end = _taut_floats(model, z, model.step, substeps, h)
        if end is not None:
            return _named(model, physics, end, dt, start, centre_acceleration, True), _TAUT_PERIOD
    M, m = physics.quad_masses[0], physics.load_mass
    mu = M * m / (M + m)
    if not isinstance(taut, bool):  # one phase for every row: the cheaper Python-level branches
        taut = True if ops.every(taut) else False if not ops.any(taut) else taut
    tally = _Tally(None if log is None else [])
    z, taut, cached = _start_transitions(model, z, taut, restitution, mu, inv_L, tally, ops)
    first = 0
    if taut is True:  # every row taut: substeps where no event is possible, inline
        step, bound, every = model.step, _HERMITE_BOUND * h, ops.every
        G0, dG0 = cached
        while first < substeps:
            z1 = step(z, h, 1.0)
            G1, dG1 = _event_values(model, z1, True, inv_L, ops)
            if not every((G1 > 0.0) & (ops.minimum(G0, G1) > bound * (abs(dG0) + abs(dG1)))):
                break
            z, G0, dG0, first = z1, G1, dG1, first + 1
        cached = (G0, dG0)
    for i in range(first, substeps):
        z, taut, cached = _substep(model, z, taut, h, restitution, mu, inv_L, tally, ops, i * h, cached)
    projected, free, events = _period_end(model, physics, z, taut, start, centre_acceleration, dt, tally.log)
    if log is not None:
        log.extend(events)
    return (_select_state(ops, taut, projected, free),
            CablePhase(taut, tally.slack_events, tally.jerks, tally.energy_loss))


def relative_kick(state: PhysicalState, taut, physics: Physics, restitution, ops) -> tuple[PhysicalState, CablePhase]:
    """After velocity kicks (Fig. 5) on a hybrid cable: where the cable is taut, a kick that
    separates the bodies jerks (restitution e: the cable stays taut unless it rebounds) and one
    that brings them together slackens it; a slack cable is left free (it jerks when |d| reaches
    L). Returns the state and the CablePhase of the kick (taut after it, slack transitions, jerks,
    energy loss)."""
    M, m, L = physics.quad_masses[0], physics.load_mass, physics.cable_lengths[0]
    mu = M * m / (M + m)
    lagged = state.thrust_directions is not None
    model = _StateModel(physics, lagged)
    s = flatten(state)
    d, w = model.parts(s)
    w_r = _dot(d, w) / L
    separating = taut & (w_r > 0.0)
    approaching = taut & (w_r < 0.0)
    z_jerk, rebounds, loss = _jerk(model, s, restitution, mu, ops)
    x = _select(ops, separating, z_jerk, s)
    released = approaching | (separating & rebounds)
    x = _select(ops, released, _inset(model, x), x)
    return unflatten(x, 1, lagged), CablePhase(taut & _not(released), ops.where(released, 1, 0),
                                               ops.where(separating, 1, 0), ops.where(separating, loss, 0.0))
