"""The component kernel, written once: the package's internal module for the physics that
every engine shares.

States come in and go out as :class:`~slungload_gym.bodies.PhysicalState` (named bodies: the
load, the quadrotor and its thrust direction) with a :class:`~slungload_gym.bodies.Physics`
bundle (masses, cable length, gravity, attitude gain, external forces). Each component is a
Python float, an ``(N,)`` numpy array or an ``(N,)`` torch tensor; forces are 3-tuples.
Everything here is plain arithmetic (``+ - * /`` and ``sqrt``), so the same code runs on each.
Inside, the integrators work on local scalars (the cable split: centre of mass and cable
vector, with the thrust direction under the attitude lag) or on the flat components of :func:`~slungload_gym.bodies.flatten` (the generic RK4 of
(5)/(21)). :mod:`slungload_gym.dynamics` is the public, batched API over it;
:mod:`slungload_gym.functional` steps it.

Errata applied (``docs/ERRATA.md``): the tension (6) is ``T = m/(M+m)·(uᵀn + (M/L)·|V − v|²)``
(E1), here through the cable law of :func:`cable_law`.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ._ops import namespace_of
from .bodies import Body, Physics, PhysicalState, flatten, state_size, unflatten


def sqrt(v):
    """√v, correctly rounded on Python floats (math.sqrt: ``v ** 0.5`` is libm's pow, an ulp off
    in a few values in 10⁴) and numpy arrays (``** 0.5`` is np.sqrt), so that the single env and
    the numpy engine agree bitwise; ``v ** 0.5`` elsewhere (torch)."""
    return math.sqrt(v) if type(v) is float else v ** 0.5

__all__ = ["sqrt", "cable_law", "tension", "cable_angles", "fx_components",
           "fxbar_components", "rk4_step", "rk4_components", "cable_inputs", "advance_centre_of_mass", "cable_rk4_step",
           "from_cable_coordinates", "bodies_from_cable", "cable_coordinates", "cable_of_bodies", "cable_inputs_of",
           "cable_vector", "project", "project_components", "external_relative_acceleration", "lag_stage",
           "lag_inputs", "lag_rk4_step", "advance_lagged_centre_of_mass", "advance_taut",
           "split", "join"]


# ---------------------------------------------------------------------------------------------
# Named states in and out (bodies.PhysicalState, bodies.Physics; n = 1 quadrotor here). The
# integrators inside work on local scalars (the cable split) or on flat component tuples (the
# generic RK4 of (5)/(21), converted at its boundary). Everything is plain arithmetic so that
# floats and arrays both work.
# ---------------------------------------------------------------------------------------------


def cable_law(ax, ay, az, dx, dy, dz, wx, wy, wz, inv_L, on=None):
    """The cable law of (5)–(6) (E1) on scalar components (the tension (6) reads it;
    :func:`cable_rk4_step` writes the same operations out at each RK4 stage): with
    n = d/L for the cable vector d = P − p, its rate w = ḋ and the relative acceleration
    a = u/M − f_load/m that the forces alone give d, the constraint |d| = L forces

        d̈ = a − k·n,   k = aᵀn + |w|²/L,   and the tension is T = μ·k, μ = M m/(M + m).

    ``on`` (hybrid cable): a multiplier of the tension factor k, 1.0 where the cable is taut and
    0.0 where it is slack (then d̈ = a, free flight); None is taut everywhere. Returns (d̈, n, k)
    as (ax, ay, az, nx, ny, nz, k), k already multiplied.
    """
    nx, ny, nz = dx * inv_L, dy * inv_L, dz * inv_L
    tension_factor = ax * nx + ay * ny + az * nz + (wx * wx + wy * wy + wz * wz) * inv_L
    if on is not None:
        tension_factor = tension_factor * on
    return (ax - tension_factor * nx, ay - tension_factor * ny, az - tension_factor * nz, nx, ny, nz,
            tension_factor)


# NamedTuple construction without its Python-level __new__ (one C call): the single env's hot
# path builds a state per period, and Body(...) costs a Python call each.
_new = tuple.__new__


def tension(d: Sequence[Any], w: Sequence[Any], force: Sequence[Any], physics: Physics,
            on: Any = None) -> tuple[Any, Any, Any, Any]:
    """Cable direction n (7) and tension T (6, corrected by E1) of the cable vector d = P − p and
    its rate w = V − v under the force u on the quad, from :func:`cable_law`.

    With an external force ``f_load`` on the load this is ``T = [m·uᵀn − M·f_loadᵀn +
    (M m / L)|V − v|²] / (M + m)``.
    """
    M, m, load_force = physics.quad_masses[0], physics.load_mass, physics.load_force
    if load_force is None:  # the relative acceleration a = u/M − f_load/m
        ax, ay, az = force[0] / M, force[1] / M, force[2] / M
    else:
        ax, ay, az = force[0] / M - load_force[0] / m, force[1] / M - load_force[1] / m, force[2] / M - load_force[2] / m
    _, _, _, nx, ny, nz, tension_factor = cable_law(ax, ay, az, d[0], d[1], d[2], w[0], w[1], w[2],
                                                    1.0 / physics.cable_lengths[0], on)
    return nx, ny, nz, (M * m / (M + m)) * tension_factor


def cable_angles(nx: Any, ny: Any, nz: Any, ops: Any) -> tuple[Any, Any]:
    """(φ, θ) = (−arcsin n_y, atan2(n_x, n_z)), the chart (8) as corrected by E2 (``ops.asin``
    clips to [−1, 1])."""
    return -ops.asin(ny), ops.atan2(nx, nz)


def _field(s, quad_force, physics, on):
    """(5) on the flat components s = (p, v, P, V[, r]) under the total force on the quad: the 12
    derivatives."""
    px, py, pz, vx, vy, vz, Px, Py, Pz, Vx, Vy, Vz = s[0:12]
    nx, ny, nz, T = tension((Px - px, Py - py, Pz - pz), (Vx - vx, Vy - vy, Vz - vz), quad_force, physics, on)
    M, m, g, load_force = physics.quad_masses[0], physics.load_mass, physics.gravity, physics.load_force
    load_acc = T / m
    quad_acc = T / M
    if load_force is None:
        lax, lay, laz = load_acc * nx, load_acc * ny, load_acc * nz - g
    else:
        lax = load_acc * nx + load_force[0] / m
        lay = load_acc * ny + load_force[1] / m
        laz = load_acc * nz + load_force[2] / m - g
    return (
        vx, vy, vz,
        lax, lay, laz,
        Vx, Vy, Vz,
        quad_force[0] / M - quad_acc * nx, quad_force[1] / M - quad_acc * ny, quad_force[2] / M - quad_acc * nz - g,
    )


def fx_components(s, u, physics, on=None):
    """The vector field (5) on flat components (the generic RK4's right-hand side): the 12
    derivatives (``on``: see :func:`cable_law`; 0.0 gives the slack cable's free flight); the
    force on the quad is u plus its external force."""
    if physics.quad_forces is not None:
        f_quad = physics.quad_forces[0]
        u = (u[0] + f_quad[0], u[1] + f_quad[1], u[2] + f_quad[2])
    return _field(s, u, physics, on)


def fxbar_components(s, u, physics, on=None):
    """The augmented vector field (21) on flat components: thrust (uᵀr)r (plus the external force
    on the quad, e.g. wind) and ṙ = k̄·Π(r)·u/|u|."""
    rx, ry, rz = s[12], s[13], s[14]
    along = u[0] * rx + u[1] * ry + u[2] * rz
    thrust = (along * rx, along * ry, along * rz)
    if physics.quad_forces is not None:
        f_quad = physics.quad_forces[0]
        thrust = (thrust[0] + f_quad[0], thrust[1] + f_quad[1], thrust[2] + f_quad[2])
    derivs = _field(s, thrust, physics, on)
    gain_over_norm = physics.attitude_gains[0] / sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    # Π(r)u = u − (rᵀu) r
    return derivs + (
        gain_over_norm * (u[0] - along * rx),
        gain_over_norm * (u[1] - along * ry),
        gain_over_norm * (u[2] - along * rz),
    )


def rk4_step(s, h, rhs, args):
    """One classical RK4 step of length h (a float or per-row array) of ṡ = rhs(s, *args), on flat
    components.

    List comprehensions, no closures: this loop is the single env's hot path on Python floats.
    """
    half = 0.5 * h
    sixth = h / 6.0
    k1 = rhs(s, *args)
    k2 = rhs([a + half * b for a, b in zip(s, k1)], *args)
    k3 = rhs([a + half * b for a, b in zip(s, k2)], *args)
    k4 = rhs([a + h * b for a, b in zip(s, k3)], *args)
    return tuple([a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)])


def rk4_components(s, u, physics, dt, substeps):
    """Fixed-step RK4 with zero-order-hold inputs on flat components, over `substeps` steps of
    dt/substeps: the package's one generic RK4 (:func:`rk4_step`) on (5), or on (21) with the
    attitude loop (``physics.attitude_gains`` set)."""
    h = dt / substeps
    rhs = fx_components if physics.attitude_gains is None else fxbar_components
    args = (u, physics)
    for _ in range(substeps):
        s = rk4_step(s, h, rhs, args)
    return s


def from_cable_coordinates(centre_of_mass, centre_velocity, d, w, thrust_direction, physics, projected):
    """The state rebuilt from the centre of mass, its velocity, the cable vector d = P − p and its
    rate w = V − v (3-tuples of components; ``thrust_direction`` r a 3-tuple or None).

    ``projected``: the closest return to Ω_x that keeps the centre of mass's position and
    momentum: d is rescaled to length L, the radial part of w removed, and r renormalised.
    """
    M, m = physics.quad_masses[0], physics.load_mass
    total = M + m
    return bodies_from_cable(centre_of_mass, centre_velocity, d, w, thrust_direction, m / total, M / total,
                       physics.cable_lengths[0], projected)


def bodies_from_cable(centre_of_mass, centre_velocity, d, w, thrust_direction, quad_share, load_share, L, projected):
    """:func:`from_cable_coordinates` on the shares m/(M+m), M/(M+m) and the length L (the quad
    sits m/(M+m)·L above the centre of mass): the hot path reads the bundle once."""
    dx, dy, dz = d
    wx, wy, wz = w
    if projected:
        # + 0·|d|²: a blown-up step whose |d|² overflows would otherwise rescale d to exactly 0,
        # a finite state off Ω_x (P = p); the NaN makes the finite guard end it as non_finite.
        squared_length = dx * dx + dy * dy + dz * dz
        inv_length = 1.0 / sqrt(squared_length) + 0.0 * squared_length
        nx, ny, nz = dx * inv_length, dy * inv_length, dz * inv_length
        radial = wx * nx + wy * ny + wz * nz
        wx, wy, wz = wx - radial * nx, wy - radial * ny, wz - radial * nz
        dx, dy, dz = L * nx, L * ny, L * nz
    cx, cy, cz = centre_of_mass
    mx, my, mz = centre_velocity
    load = _new(Body, ((cx - load_share * dx, cy - load_share * dy, cz - load_share * dz),
                       (mx - load_share * wx, my - load_share * wy, mz - load_share * wz)))
    quad = _new(Body, ((cx + quad_share * dx, cy + quad_share * dy, cz + quad_share * dz),
                       (mx + quad_share * wx, my + quad_share * wy, mz + quad_share * wz)))
    directions = None
    if thrust_direction is not None:
        rx, ry, rz = thrust_direction
        if projected:
            squared_norm = rx * rx + ry * ry + rz * rz
            inv_norm = 1.0 / sqrt(squared_norm) + 0.0 * squared_norm  # NaN on overflow, as above
            rx, ry, rz = rx * inv_norm, ry * inv_norm, rz * inv_norm
        directions = ((rx, ry, rz),)
    return _new(PhysicalState, (load, (quad,), directions))


def cable_coordinates(state: PhysicalState, physics: Physics) -> tuple[tuple, tuple, tuple, tuple]:
    """(centre of mass, its velocity, cable vector d = P − p, its rate w = V − v) of a state."""
    M, m = physics.quad_masses[0], physics.load_mass
    total = M + m
    return cable_of_bodies(state.load, state.quads[0], m / total, M / total)


def cable_of_bodies(load: Body, quad: Body, quad_share: Any, load_share: Any) -> tuple[tuple, tuple, tuple, tuple]:
    """:func:`cable_coordinates` of the two bodies on the shares m/(M+m), M/(M+m)."""
    (px, py, pz), (vx, vy, vz) = load
    (Px, Py, Pz), (Vx, Vy, Vz) = quad
    centre_of_mass = (load_share * Px + quad_share * px, load_share * Py + quad_share * py,
                      load_share * Pz + quad_share * pz)
    centre_velocity = (load_share * Vx + quad_share * vx, load_share * Vy + quad_share * vy,
                       load_share * Vz + quad_share * vz)
    return centre_of_mass, centre_velocity, (Px - px, Py - py, Pz - pz), (Vx - vx, Vy - vy, Vz - vz)


def cable_vector(state: PhysicalState) -> tuple[tuple, tuple]:
    """(d, w): the cable vector P − p and its rate V − v."""
    (px, py, pz), (vx, vy, vz) = state.load
    (Px, Py, Pz), (Vx, Vy, Vz) = state.quads[0]
    return (Px - px, Py - py, Pz - pz), (Vx - vx, Vy - vy, Vz - vz)


def project(state: PhysicalState, physics: Physics) -> PhysicalState:
    """Closest return to Ω_x that keeps the centre of mass's position and momentum.

    The cable vector is rescaled to length L about the centre of mass, and the radial part of
    the relative velocity is removed while the total momentum is kept. In the augmented model r
    is renormalised.
    """
    centre_of_mass, centre_velocity, d, w = cable_coordinates(state, physics)
    directions = state.thrust_directions
    return from_cable_coordinates(centre_of_mass, centre_velocity, d, w, None if directions is None else directions[0],
                                  physics, True)


def project_components(s, M, m, L):
    """:func:`project` on flat components (p, v, P, V[, r]) with masses M, m and length L (the
    shells' flat tables and the public batched API)."""
    lagged = len(s) == state_size(1, True)
    return flatten(project(unflatten(s, 1, lagged), Physics(m, (M,), (L,), None, None, None, None)))


def cable_inputs(force, physics):
    """The no-lag split's constant inputs: the relative acceleration a = (u + f_quad)/M − f_load/m
    of the cable law and the centre of mass's acceleration (u + f_quad + f_load)/(M + m) − g e3."""
    M, m = physics.quad_masses[0], physics.load_mass
    return cable_inputs_of(force, M, m, M + m, physics)


def cable_inputs_of(force, M, m, total, physics):
    """:func:`cable_inputs` with the masses M, m and their sum already read."""
    if physics.quad_forces is not None:
        f_quad = physics.quad_forces[0]
        force = (force[0] + f_quad[0], force[1] + f_quad[1], force[2] + f_quad[2])
    g, load_force = physics.gravity, physics.load_force
    ux, uy, uz = force
    if load_force is None:
        return (ux / M, uy / M, uz / M), (ux / total, uy / total, uz / total - g)
    return ((ux / M - load_force[0] / m, uy / M - load_force[1] / m, uz / M - load_force[2] / m),
            ((ux + load_force[0]) / total, (uy + load_force[1]) / total, (uz + load_force[2]) / total - g))


def advance_centre_of_mass(centre, velocity, acceleration, t):
    """The centre of mass and its velocity after time t under the constant acceleration (exact)."""
    a = acceleration
    half_t2 = 0.5 * t * t
    return ((centre[0] + velocity[0] * t + a[0] * half_t2, centre[1] + velocity[1] * t + a[1] * half_t2,
             centre[2] + velocity[2] * t + a[2] * half_t2),
            (velocity[0] + a[0] * t, velocity[1] + a[1] * t, velocity[2] + a[2] * t))


def cable_rk4_step(cable_acceleration, z, h, inv_L, on=None, steps=1):
    """`steps` RK4 steps of length h of the cable vector z = (d, w) under d̈ = a − k·n (the cable
    law, a = ``cable_acceleration`` the relative acceleration; ``on`` as in :func:`cable_law`). The
    same RK4 as :func:`rk4_step` on (5), written out on local scalars for the single env's speed:
    each stage evaluates :func:`cable_law` inline (n = e/L at the stage's cable vector e, k =
    aᵀn + |w|²/L [·on], d̈ = a − k·n), the same operations in the same order, so the result is
    bitwise that of calling it (a call per stage cost about 60 ns, 12 per default step)."""
    ax, ay, az = cable_acceleration
    dx, dy, dz, wx, wy, wz = z
    half, sixth = 0.5 * h, h / 6.0
    for _ in range(steps):
        nx, ny, nz = dx * inv_L, dy * inv_L, dz * inv_L  # stage 1 at (d, w)
        k = ax * nx + ay * ny + az * nz + (wx * wx + wy * wy + wz * wz) * inv_L
        if on is not None:
            k = k * on
        a1x, a1y, a1z = ax - k * nx, ay - k * ny, az - k * nz
        w2x, w2y, w2z = wx + half * a1x, wy + half * a1y, wz + half * a1z
        nx, ny, nz = (dx + half * wx) * inv_L, (dy + half * wy) * inv_L, (dz + half * wz) * inv_L  # stage 2
        k = ax * nx + ay * ny + az * nz + (w2x * w2x + w2y * w2y + w2z * w2z) * inv_L
        if on is not None:
            k = k * on
        a2x, a2y, a2z = ax - k * nx, ay - k * ny, az - k * nz
        w3x, w3y, w3z = wx + half * a2x, wy + half * a2y, wz + half * a2z
        nx, ny, nz = (dx + half * w2x) * inv_L, (dy + half * w2y) * inv_L, (dz + half * w2z) * inv_L  # stage 3
        k = ax * nx + ay * ny + az * nz + (w3x * w3x + w3y * w3y + w3z * w3z) * inv_L
        if on is not None:
            k = k * on
        a3x, a3y, a3z = ax - k * nx, ay - k * ny, az - k * nz
        w4x, w4y, w4z = wx + h * a3x, wy + h * a3y, wz + h * a3z
        nx, ny, nz = (dx + h * w3x) * inv_L, (dy + h * w3y) * inv_L, (dz + h * w3z) * inv_L  # stage 4
        k = ax * nx + ay * ny + az * nz + (w4x * w4x + w4y * w4y + w4z * w4z) * inv_L
        if on is not None:
            k = k * on
        a4x, a4y, a4z = ax - k * nx, ay - k * ny, az - k * nz
        dx = dx + sixth * (wx + 2.0 * (w2x + w3x) + w4x)
        dy = dy + sixth * (wy + 2.0 * (w2y + w3y) + w4y)
        dz = dz + sixth * (wz + 2.0 * (w2z + w3z) + w4z)
        wx = wx + sixth * (a1x + 2.0 * (a2x + a3x) + a4x)
        wy = wy + sixth * (a1y + 2.0 * (a2y + a3y) + a4y)
        wz = wz + sixth * (a1z + 2.0 * (a2z + a3z) + a4z)
    return dx, dy, dz, wx, wy, wz


def external_relative_acceleration(physics, M, m, total):
    """The part of the cable law's relative acceleration that the external forces give,
    f_quad/M − f_load/m; None without external forces."""
    if physics.quad_forces is None and physics.load_force is None:
        return None
    return cable_inputs_of((0.0, 0.0, 0.0), M, m, total, physics)[0]


def lag_stage(dx, dy, dz, wx, wy, wz, rx, ry, rz, ux, uy, uz, inv_M, offset, inv_L2, on=None):
    """(21) on the lag split's state (d, w, r) under the held command u: d̈ and the withheld
    thrust W = u − (uᵀr)r = Π(r)u, 6 components (ṙ = k̄·Π(r)·u/|u| = g·W, g = k̄/|u|).

    The cable law (:func:`cable_law`, E1) runs under the relative acceleration a = (uᵀr)r/M +
    ``offset`` (f_quad/M − f_load/m; None for 0), written with d in place of n = d/L (one fewer
    product): d̈ = a − k·n = a − ((aᵀd + |w|²)/L²)·d (``inv_L2`` = 1/L²). ``on`` (hybrid cable)
    multiplies k as in :func:`cable_law` (0.0: slack, d̈ = a)."""
    along = ux * rx + uy * ry + uz * rz
    alpha = along * inv_M
    ax, ay, az = alpha * rx, alpha * ry, alpha * rz
    if offset is not None:
        ax, ay, az = ax + offset[0], ay + offset[1], az + offset[2]
    k = (ax * dx + ay * dy + az * dz + wx * wx + wy * wy + wz * wz) * inv_L2
    if on is not None:
        k = k * on
    return ax - k * dx, ay - k * dy, az - k * dz, ux - along * rx, uy - along * ry, uz - along * rz


def lag_inputs(command, physics, M, m, total):
    """The held command's constants of :func:`lag_rk4_step` (after ``command`` and the state):
    (g = k̄/|u| of ṙ = g·Π(r)u (21), 1/M, f_quad/M − f_load/m or None)."""
    ux, uy, uz = command
    return (physics.attitude_gains[0] / sqrt(ux * ux + uy * uy + uz * uz), 1.0 / M,
            external_relative_acceleration(physics, M, m, total))


def advance_lagged_centre_of_mass(centre, velocity, acceleration, t, integrals, inv_total):
    """:func:`advance_centre_of_mass` with the attitude loop (21): the delivered thrust is u − W,
    so the centre of mass lags the one under u by the withheld thrust's integrals
    (ρ, Δ) = ``integrals`` (:func:`lag_rk4_step`) over the total mass (``inv_total`` = 1/(M + m))."""
    (cx, cy, cz), (vx, vy, vz) = advance_centre_of_mass(centre, velocity, acceleration, t)
    Px, Py, Pz, Dx, Dy, Dz = integrals
    return ((cx - Px * inv_total, cy - Py * inv_total, cz - Pz * inv_total),
            (vx - Dx * inv_total, vy - Dy * inv_total, vz - Dz * inv_total))


def lag_rk4_step(command, z, h, gain_over_norm, inv_M, offset, inv_L, steps=1, on=None):
    """`steps` RK4 steps of length h of the lag split's z = (d, w, r) under the held command u
    (:func:`lag_stage`; ṙ = g·W, g = ``gain_over_norm``; ``on`` as in :func:`cable_law`). Returns z and (ρ, Δ): Δ, RK4's integral
    of the withheld thrust W over the steps (so r = r₀ + g·Δ), and ρ, RK4's double integral of
    W (ρ += h·Δ + h²/6·(W₁ + W₂ + W₃), the same update as a position under the accelerations
    Wᵢ), each 3 components. The same RK4 as :func:`rk4_step` on (21), to rounding, written out on
    local scalars; no division by g, so any k̄ ≥ 0 (also one that underflows g to 0) is exact."""
    ux, uy, uz = command
    g = gain_over_norm
    inv_L2 = inv_L * inv_L
    dx, dy, dz, wx, wy, wz, r0x, r0y, r0z = z
    rx, ry, rz = r0x, r0y, r0z
    Dx = Dy = Dz = Px = Py = Pz = 0.0
    half, sixth, h2_sixth = 0.5 * h, h / 6.0, h * h / 6.0
    half_g, h_g = half * g, h * g  # r's stage offsets: (h/2)·ṙ = (h/2)·g·W
    constants = (ux, uy, uz, inv_M, offset, inv_L2, on)
    stage = lag_stage
    for _ in range(steps):
        a1x, a1y, a1z, q1x, q1y, q1z = stage(dx, dy, dz, wx, wy, wz, rx, ry, rz, *constants)
        w2x, w2y, w2z = wx + half * a1x, wy + half * a1y, wz + half * a1z
        a2x, a2y, a2z, q2x, q2y, q2z = stage(dx + half * wx, dy + half * wy, dz + half * wz, w2x, w2y, w2z,
                                             rx + half_g * q1x, ry + half_g * q1y, rz + half_g * q1z, *constants)
        w3x, w3y, w3z = wx + half * a2x, wy + half * a2y, wz + half * a2z
        a3x, a3y, a3z, q3x, q3y, q3z = stage(dx + half * w2x, dy + half * w2y, dz + half * w2z, w3x, w3y, w3z,
                                             rx + half_g * q2x, ry + half_g * q2y, rz + half_g * q2z, *constants)
        w4x, w4y, w4z = wx + h * a3x, wy + h * a3y, wz + h * a3z
        a4x, a4y, a4z, q4x, q4y, q4z = stage(dx + h * w3x, dy + h * w3y, dz + h * w3z, w4x, w4y, w4z,
                                             rx + h_g * q3x, ry + h_g * q3y, rz + h_g * q3z, *constants)
        # per axis: (d, w) as in rk4_step, then (ρ, Δ), a position and velocity under W
        dx, wx = dx + sixth * (wx + 2.0 * (w2x + w3x) + w4x), wx + sixth * (a1x + 2.0 * (a2x + a3x) + a4x)
        dy, wy = dy + sixth * (wy + 2.0 * (w2y + w3y) + w4y), wy + sixth * (a1y + 2.0 * (a2y + a3y) + a4y)
        dz, wz = dz + sixth * (wz + 2.0 * (w2z + w3z) + w4z), wz + sixth * (a1z + 2.0 * (a2z + a3z) + a4z)
        sx, sy, sz = q2x + q3x, q2y + q3y, q2z + q3z
        Px, Dx = Px + h * Dx + h2_sixth * (q1x + sx), Dx + sixth * (q1x + 2.0 * sx + q4x)
        Py, Dy = Py + h * Dy + h2_sixth * (q1y + sy), Dy + sixth * (q1y + 2.0 * sy + q4y)
        Pz, Dz = Pz + h * Dz + h2_sixth * (q1z + sz), Dz + sixth * (q1z + 2.0 * sz + q4z)
        rx, ry, rz = r0x + g * Dx, r0y + g * Dy, r0z + g * Dz
    return (dx, dy, dz, wx, wy, wz, rx, ry, rz), (Px, Py, Pz, Dx, Dy, Dz)


def advance_taut(state: PhysicalState, force: Sequence[Any], physics: Physics, dt: Any, substeps: int,
                 projected: bool = True) -> PhysicalState:
    """One control period of the taut cable under the held force: `substeps` RK4 steps, then the
    projection.

    The state is split, by a linear change of variables, into the centre of mass and the cable
    vector d = P − p. RK4 commutes with linear changes of variables, so this is the same RK4 as
    on (5) (or (21)) up to rounding, at a fraction of the cost. From (5)–(6) (E1) the cable obeys

        d̈ = a − (aᵀn + |ḋ|²/L)·n,   a = u/M − f_load/m,   n = d/L,

    and the centre of mass is a double integrator under the delivered force: without the
    attitude loop its acceleration (u + f_load)/(M + m) − g e3 is constant and integrated exactly.
    With the attitude loop (21) the delivered thrust (uᵀr)r depends only on r, and ṙ =
    k̄·Π(r)·u/|u| only on r: RK4 runs on (d, w, r) (:func:`lag_rk4_step`) and the centre of mass
    takes the stage thrusts (as u − W, the withheld thrust, :func:`_advance_lagged`). This split is this
    module's one fast path (2–3× cheaper than the generic RK4 of :func:`rk4_components` on
    floats, which stays the reference the tests compare it to).

    The external force on the quad (wind) is added to the thrust; the load's acts on the load.
    """
    M, m, L = physics.quad_masses[0], physics.load_mass, physics.cable_lengths[0]  # read once
    total = M + m
    quad_share, load_share = m / total, M / total
    centre_of_mass, centre_velocity, d, w = cable_of_bodies(state.load, state.quads[0], quad_share, load_share)
    if physics.attitude_gains is not None:
        return _advance_lagged(state, force, physics, dt, substeps, projected, centre_of_mass, centre_velocity,
                               d + w, (M, m, L, total, quad_share, load_share))
    cable_acceleration, centre_acceleration = cable_inputs_of(force, M, m, total, physics)
    centre_of_mass, centre_velocity = advance_centre_of_mass(centre_of_mass, centre_velocity, centre_acceleration,
                                                             dt)  # exact under constant acceleration
    dx, dy, dz, wx, wy, wz = cable_rk4_step(cable_acceleration, d + w, dt / substeps, 1.0 / L, None, substeps)
    return bodies_from_cable(centre_of_mass, centre_velocity, (dx, dy, dz), (wx, wy, wz), None, quad_share, load_share, L,
                       projected)


def _advance_lagged(state, command, physics, dt, substeps, projected, centre_of_mass, centre_velocity, cable, sizes):
    """:func:`advance_taut` with the attitude loop (21). The delivered thrust is (uᵀr)r =
    u − W (W = Π(r)u, the withheld thrust), so the centre of mass moves as without the lag
    (exactly, under (u + f_quad + f_load)/(M + m) − g e3) less the withheld thrust's part: its
    velocity less Δ/(M + m) and its position less ρ/(M + m), with Δ, ρ from :func:`lag_rk4_step`
    (RK4 is linear in the stages' W, so this is its centre of mass update to rounding)."""
    M, m, L, total, quad_share, load_share = sizes
    _, centre_acceleration = cable_inputs_of(command, M, m, total, physics)
    gain_over_norm, inv_M, offset = lag_inputs(command, physics, M, m, total)
    z, integrals = lag_rk4_step(command, cable + state.thrust_directions[0], dt / substeps, gain_over_norm, inv_M,
                                offset, 1.0 / L, substeps)
    centre_of_mass, centre_velocity = advance_lagged_centre_of_mass(centre_of_mass, centre_velocity,
                                                                    centre_acceleration, dt, integrals, 1.0 / total)
    return bodies_from_cable(centre_of_mass, centre_velocity, z[0:3], z[3:6], z[6:9], quad_share, load_share, L,
                             projected)


def split(a: np.ndarray) -> tuple[np.ndarray, ...]:
    if isinstance(a, np.ndarray):
        return tuple(np.moveaxis(a, -1, 0))
    return tuple(a[..., i] for i in range(a.shape[-1]))


def join(components: Sequence[Any], batch_shape: tuple[int, ...]) -> np.ndarray:
    """Stack components (floats or arrays broadcastable to batch_shape) on a new last axis."""
    xp = namespace_of(*components)
    if xp is not np:  # e.g. torch: stack (keeps autograd), no in-place writes
        like = next(c for c in components if namespace_of(c) is xp)
        return xp.stack([xp.broadcast_to(c if namespace_of(c) is xp else xp.asarray(c, dtype=like.dtype,
                                                                                    device=like.device),
                                         tuple(batch_shape)) for c in components], axis=-1)
    out = np.empty(tuple(batch_shape) + (len(components),))
    for i, c in enumerate(components):
        out[..., i] = c
    return out
