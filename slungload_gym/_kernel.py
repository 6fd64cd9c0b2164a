"""The component kernel, written once: the package's internal module for the physics that
every engine shares.

A state is a tuple of 12 (or 15) components, each a Python float, an ``(N,)`` numpy array or an
``(N,)`` torch tensor; forces are 3-tuples. Everything here is plain arithmetic (``+ - * /`` and
``sqrt``), so the same code runs on each. :mod:`slungload_gym.dynamics` is the public, batched
API over it; :mod:`slungload_gym.functional` steps it.

Errata applied (``docs/ERRATA.md``): the tension (6) is ``T = m/(M+m)·(uᵀn + (M/L)·|V − v|²)``
(E1), here through the cable law of :func:`cable_law`.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ._ops import namespace_of


def sqrt(v):
    """√v, correctly rounded on Python floats (math.sqrt: ``v ** 0.5`` is libm's pow, an ulp off
    in a few values in 10⁴) and numpy arrays (``** 0.5`` is np.sqrt), so that the single env and
    the numpy engine agree bitwise; ``v ** 0.5`` elsewhere (torch)."""
    return math.sqrt(v) if type(v) is float else v ** 0.5

__all__ = ["sqrt", "cable_law", "tension_components", "fx_components", "fxbar_components", "rk4_step", "rk4_components",
           "cable_inputs", "com_advance", "cable_rk4_step",
           "from_cable_coordinates", "to_cable_coordinates", "project_components", "advance_components",
           "split", "join"]


# ---------------------------------------------------------------------------------------------
# Component kernel. `s` is a tuple of 12 (or 15) components; `u` and `f_load` tuples of 3.
# Everything is plain arithmetic so that floats and arrays both work.
# ---------------------------------------------------------------------------------------------


def cable_law(qx, qy, qz, dx, dy, dz, wx, wy, wz, inv_L, on=None):
    """The cable law of (5)–(6) (E1), written once: with n = d/L for the cable vector d = P − p,
    its rate w = ḋ and q = u/M − f_load/m, the constraint |d| = L forces

        d̈ = q − c·n,   c = qᵀn + |w|²/L,   and the tension is T = μ·c, μ = M m/(M + m).

    ``on`` (hybrid cable): a multiplier of c, 1.0 where the cable is taut and 0.0 where it is
    slack (then d̈ = q, free flight); None is taut everywhere. Returns (d̈, n, c) as
    (ax, ay, az, nx, ny, nz, c), c already multiplied.
    """
    nx, ny, nz = dx * inv_L, dy * inv_L, dz * inv_L
    c = qx * nx + qy * ny + qz * nz + (wx * wx + wy * wy + wz * wz) * inv_L
    if on is not None:
        c = c * on
    return qx - c * nx, qy - c * ny, qz - c * nz, nx, ny, nz, c


def tension_components(s: Sequence[Any], u: Sequence[Any], f_load: Sequence[Any] | None,
                        M: Any, m: Any, L: Any, on: Any = None) -> tuple[Any, Any, Any, Any]:
    """Cable direction n (7) and tension T (6, corrected by E1), from :func:`cable_law`.

    With an external force ``f_load`` on the load this is ``T = [m·uᵀn − M·f_loadᵀn +
    (M m / L)|V − v|²] / (M + m)``.
    """
    if f_load is None:
        qx, qy, qz = u[0] / M, u[1] / M, u[2] / M
    else:
        qx, qy, qz = u[0] / M - f_load[0] / m, u[1] / M - f_load[1] / m, u[2] / M - f_load[2] / m
    _, _, _, nx, ny, nz, c = cable_law(qx, qy, qz, s[6] - s[0], s[7] - s[1], s[8] - s[2], s[9] - s[3], s[10] - s[4],
                                       s[11] - s[5], 1.0 / L, on)
    return nx, ny, nz, (M * m / (M + m)) * c


def fx_components(s, u, f_load, M, m, L, g, on=None):
    """The vector field (5): returns the 12 derivatives as a tuple (``on``: see :func:`cable_law`;
    0.0 gives the slack cable's free flight)."""
    nx, ny, nz, T = tension_components(s, u, f_load, M, m, L, on)
    load_acc = T / m
    quad_acc = T / M
    if f_load is None:
        lax, lay, laz = load_acc * nx, load_acc * ny, load_acc * nz - g
    else:
        lax = load_acc * nx + f_load[0] / m
        lay = load_acc * ny + f_load[1] / m
        laz = load_acc * nz + f_load[2] / m - g
    return (
        s[3], s[4], s[5],
        lax, lay, laz,
        s[9], s[10], s[11],
        u[0] / M - quad_acc * nx, u[1] / M - quad_acc * ny, u[2] / M - quad_acc * nz - g,
    )


def fxbar_components(s, u, f_load, M, m, L, g, attitude_gain, f_quad=None, on=None):
    """The augmented vector field (21): thrust (uᵀr)r (plus an external force f_quad on the
    quad, e.g. wind) and ṙ = k̄·Π(r)·u/|u|."""
    rx, ry, rz = s[12], s[13], s[14]
    along = u[0] * rx + u[1] * ry + u[2] * rz
    thrust = (along * rx, along * ry, along * rz)
    if f_quad is not None:
        thrust = (thrust[0] + f_quad[0], thrust[1] + f_quad[1], thrust[2] + f_quad[2])
    derivs = fx_components(s, thrust, f_load, M, m, L, g, on)
    gain_over_norm = attitude_gain / sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    # Π(r)u = u − (rᵀu) r
    return derivs + (
        gain_over_norm * (u[0] - along * rx),
        gain_over_norm * (u[1] - along * ry),
        gain_over_norm * (u[2] - along * rz),
    )


def rk4_step(s, h, rhs, args):
    """One classical RK4 step of length h (a float or per-row array) of ṡ = rhs(s, *args).

    List comprehensions, no closures: this loop is the single env's hot path on Python floats.
    """
    half = 0.5 * h
    sixth = h / 6.0
    k1 = rhs(s, *args)
    k2 = rhs([a + half * b for a, b in zip(s, k1)], *args)
    k3 = rhs([a + half * b for a, b in zip(s, k2)], *args)
    k4 = rhs([a + h * b for a, b in zip(s, k3)], *args)
    return tuple([a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)])


def rk4_components(s, u, f_load, M, m, L, g, attitude_gain, dt, substeps, f_quad=None):
    """Fixed-step RK4 with zero-order-hold inputs, over `substeps` steps of dt/substeps: the
    package's one generic RK4 (:func:`rk4_step`) on (5), or on (21) with the attitude loop."""
    h = dt / substeps
    if attitude_gain is None:
        rhs, args = fx_components, (u, f_load, M, m, L, g)
    else:
        rhs, args = fxbar_components, (u, f_load, M, m, L, g, attitude_gain, f_quad)
    for _ in range(substeps):
        s = rk4_step(s, h, rhs, args)
    return s


def from_cable_coordinates(c, cv, d, w, r, M, m, L, project):
    """Rebuild (p, v, P, V[, r]) from the centre of mass c, its velocity cv, the cable vector
    d = P − p and its rate w = V − v (3-tuples of components; r a 3-tuple or None).

    With ``project``, this is the closest return to Ω_x that keeps the centre of mass's position
    and momentum: d is rescaled to length L, the radial part of w removed, and r renormalised.
    """
    total = M + m
    quad_share, load_share = m / total, M / total  # the quad sits m/(M+m)·L above the centre of mass
    dx, dy, dz = d
    wx, wy, wz = w
    if project:
        # + 0·|d|²: a blown-up step whose |d|² overflows would otherwise rescale d to exactly 0,
        # a finite state off Ω_x (P = p); the NaN makes the finite guard end it as non_finite.
        squared_length = dx * dx + dy * dy + dz * dz
        inv_length = 1.0 / sqrt(squared_length) + 0.0 * squared_length
        nx, ny, nz = dx * inv_length, dy * inv_length, dz * inv_length
        radial = wx * nx + wy * ny + wz * nz
        wx, wy, wz = wx - radial * nx, wy - radial * ny, wz - radial * nz
        dx, dy, dz = L * nx, L * ny, L * nz
    cx, cy, cz = c
    mx, my, mz = cv
    out = (
        cx - load_share * dx, cy - load_share * dy, cz - load_share * dz,
        mx - load_share * wx, my - load_share * wy, mz - load_share * wz,
        cx + quad_share * dx, cy + quad_share * dy, cz + quad_share * dz,
        mx + quad_share * wx, my + quad_share * wy, mz + quad_share * wz,
    )
    if r is not None:
        rx, ry, rz = r
        if project:
            squared_norm = rx * rx + ry * ry + rz * rz
            inv_norm = 1.0 / sqrt(squared_norm) + 0.0 * squared_norm  # NaN on overflow, as above
            rx, ry, rz = rx * inv_norm, ry * inv_norm, rz * inv_norm
        out = out + (rx, ry, rz)
    return out


def to_cable_coordinates(s, M, m):
    """(c, cv, d, w) of a state: centre of mass, its velocity, cable vector P − p and its rate."""
    total = M + m
    quad_share, load_share = m / total, M / total
    c = (load_share * s[6] + quad_share * s[0], load_share * s[7] + quad_share * s[1],
         load_share * s[8] + quad_share * s[2])
    cv = (load_share * s[9] + quad_share * s[3], load_share * s[10] + quad_share * s[4],
          load_share * s[11] + quad_share * s[5])
    d = (s[6] - s[0], s[7] - s[1], s[8] - s[2])
    w = (s[9] - s[3], s[10] - s[4], s[11] - s[5])
    return c, cv, d, w


def project_components(s, M, m, L):
    """Closest return to Ω_x that keeps the centre of mass's position and momentum.

    The cable vector is rescaled to length L about the centre of mass, and the radial part of
    the relative velocity is removed while the total momentum is kept. In the augmented model r
    is renormalised.
    """
    c, cv, d, w = to_cable_coordinates(s, M, m)
    return from_cable_coordinates(c, cv, d, w, tuple(s[12:15]) if len(s) > 12 else None, M, m, L, True)


def cable_inputs(u, f_load, M, m, g, f_quad=None):
    """The no-lag split's constant inputs: q = (u + f_quad)/M − f_load/m of the cable law and the
    centre of mass's acceleration (u + f_quad + f_load)/(M + m) − g e3."""
    if f_quad is not None:
        u = (u[0] + f_quad[0], u[1] + f_quad[1], u[2] + f_quad[2])
    total = M + m
    ux, uy, uz = u[0], u[1], u[2]
    if f_load is None:
        return (ux / M, uy / M, uz / M), (ux / total, uy / total, uz / total - g)
    return ((ux / M - f_load[0] / m, uy / M - f_load[1] / m, uz / M - f_load[2] / m),
            ((ux + f_load[0]) / total, (uy + f_load[1]) / total, (uz + f_load[2]) / total - g))


def com_advance(c, cv, a, t):
    """The centre of mass after time t under the constant acceleration a (exact)."""
    half_t2 = 0.5 * t * t
    return ((c[0] + cv[0] * t + a[0] * half_t2, c[1] + cv[1] * t + a[1] * half_t2, c[2] + cv[2] * t + a[2] * half_t2),
            (cv[0] + a[0] * t, cv[1] + a[1] * t, cv[2] + a[2] * t))


def cable_rk4_step(q, z, h, inv_L, on=None, steps=1):
    """`steps` RK4 steps of length h of the cable vector z = (d, w) under d̈ = q − c·n (the cable
    law; ``on`` as in :func:`cable_law`). The same RK4 as :func:`rk4_step` on (5), written out
    for the single env's speed."""
    qx, qy, qz = q
    dx, dy, dz, wx, wy, wz = z
    half, sixth = 0.5 * h, h / 6.0
    law = cable_law
    for _ in range(steps):
        a1x, a1y, a1z, _, _, _, _ = law(qx, qy, qz, dx, dy, dz, wx, wy, wz, inv_L, on)
        w2x, w2y, w2z = wx + half * a1x, wy + half * a1y, wz + half * a1z
        a2x, a2y, a2z, _, _, _, _ = law(qx, qy, qz, dx + half * wx, dy + half * wy, dz + half * wz, w2x, w2y, w2z,
                                       inv_L, on)
        w3x, w3y, w3z = wx + half * a2x, wy + half * a2y, wz + half * a2z
        a3x, a3y, a3z, _, _, _, _ = law(qx, qy, qz, dx + half * w2x, dy + half * w2y, dz + half * w2z, w3x, w3y,
                                       w3z, inv_L, on)
        w4x, w4y, w4z = wx + h * a3x, wy + h * a3y, wz + h * a3z
        a4x, a4y, a4z, _, _, _, _ = law(qx, qy, qz, dx + h * w3x, dy + h * w3y, dz + h * w3z, w4x, w4y, w4z, inv_L,
                                       on)
        dx = dx + sixth * (wx + 2.0 * (w2x + w3x) + w4x)
        dy = dy + sixth * (wy + 2.0 * (w2y + w3y) + w4y)
        dz = dz + sixth * (wz + 2.0 * (w2z + w3z) + w4z)
        wx = wx + sixth * (a1x + 2.0 * (a2x + a3x) + a4x)
        wy = wy + sixth * (a1y + 2.0 * (a2y + a3y) + a4y)
        wz = wz + sixth * (a1z + 2.0 * (a2z + a3z) + a4z)
    return dx, dy, dz, wx, wy, wz


def advance_components(s, u, f_load, M, m, L, g, attitude_gain, dt, substeps, project=True, f_quad=None):
    """One control period under the held force: `substeps` RK4 steps, then the projection.

    Without the attitude loop the state is split, by a linear change of variables, into the
    centre of mass c and the cable vector d = P − p. RK4 commutes with linear changes of
    variables and integrates c̈ = (u + f_load)/(M + m) − g e3 (constant) exactly, so this is the
    same RK4 as on (5) up to rounding, at half the cost. From (5)–(6) (E1) the cable obeys

        d̈ = q − (qᵀn + |ḋ|²/L)·n,   q = u/M − f_load/m,   n = d/L.

    With the attitude loop (21) the thrust (uᵀr)r varies with r: the generic RK4 of
    :func:`rk4_components` on (21) runs, then the projection. The split is this module's one
    fast path (about 3× cheaper than the generic RK4 on floats).

    ``f_quad`` is an external force on the quad (wind), added to the thrust; ``f_load`` acts on
    the load.
    """
    if attitude_gain is not None:
        s = rk4_components(s, u, f_load, M, m, L, g, attitude_gain, dt, substeps, f_quad)
        return project_components(s, M, m, L) if project else s
    q, a = cable_inputs(u, f_load, M, m, g, f_quad)
    c, cv, d, w = to_cable_coordinates(s, M, m)
    c, cv = com_advance(c, cv, a, dt)  # exact under constant acceleration
    z = cable_rk4_step(q, d + w, dt / substeps, 1.0 / L, None, substeps)
    return from_cable_coordinates(c, cv, z[0:3], z[3:6], None, M, m, L, project)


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
