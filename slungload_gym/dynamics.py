"""Quadrotor–load dynamics of Pereira & Dimarogonas, written once over a leading batch axis.

State layouts (the paper's order):

* ``x = (p, v, P, V)``, shape ``(..., 12)``: load position, load velocity, quad position,
  quad velocity (1). It lives on the cable manifold Ω_x (2): ``|P - p| = L`` and
  ``(P - p)ᵀ(V - v) = 0``.
* ``xbar = (x, r)``, shape ``(..., 15)``: the same plus the thrust direction ``r ∈ S²`` of the
  attitude inner loop (20)–(21).
* ``z = (p, v, φ, θ, ω_φ, ω_θ)``, shape ``(..., 10)``: the minimal coordinates (11).

Every function here is pure. Internally the vector field is a *component kernel*: it takes a
tuple of state components and does arithmetic only (``+ - * /`` and ``** 0.5``), so the same
code runs on Python floats (fast for one environment) and on ``(N,)`` numpy arrays (fast for
``N`` environments). Masses, gains and forces broadcast, so each sub-environment may carry its
own load mass or attitude gain.

Errata applied (see ``docs/ERRATA.md``): the tension (6) is
``T = m/(M+m)·(uᵀn + (M/L)·|V − v|²)`` (E1); the angle chart (8) is
``φ = −arcsin(n_y)``, ``θ = atan2(n_x, n_z)`` on the upper hemisphere ``n_z > 0`` (E2); the
velocity map (12) is ``V = v + L·ω̂(θ, ω_θ)``, with ω̂ of (9) being dn̂/dt (E3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Sequence

import numpy as np

from . import _validate
from ._ops import namespace_of

__all__ = [
    "SlungLoadParams",
    "STATE_DIM",
    "AUGMENTED_STATE_DIM",
    "MINIMAL_DIM",
    "saturation",
    "cable_direction",
    "relative_velocity",
    "tension",
    "f_x",
    "f_xbar",
    "cable_angles",
    "direction_from_angles",
    "direction_rate_matrix",
    "x_to_z",
    "z_to_x",
    "hover_state",
    "project_to_manifold",
    "manifold_residuals",
    "integrate",
    "energy",
]

STATE_DIM = 12
DEFAULT_SUBSTEPS = 3  # RK4 steps per 0.02 s control period: swing-energy drift ≤ 2e-8 over 10 s (tests)
AUGMENTED_STATE_DIM = 15
MINIMAL_DIM = 10


_number = _validate.number  # the package's one number validator (kept under its old name)


@dataclass(frozen=True)
class SlungLoadParams:
    """Physical parameters of the quadrotor–load system; defaults are Section VII's."""

    quad_mass: float = 1.442  # M [kg]
    load_mass: float = 0.145  # m [kg]
    cable_length: float = 0.9  # L [m]
    gravity: float = 9.81  # g [m/s²]

    def __post_init__(self) -> None:
        limits = {"quad_mass": _validate.MASS_RANGE, "load_mass": _validate.MASS_RANGE,
                  "cable_length": _validate.CABLE_LENGTH_RANGE, "gravity": (None, _validate.MAX_GRAVITY)}
        for field in fields(self):
            low, high = limits[field.name]
            number = _number(getattr(self, field.name), f"SlungLoadParams.{field.name}", positive=True,
                             minimum=low, maximum=high)
            object.__setattr__(self, field.name, number)

    # Short names, as in the paper.
    @property
    def M(self) -> float:  # noqa: N802
        return self.quad_mass

    @property
    def m(self) -> float:
        return self.load_mass

    @property
    def L(self) -> float:  # noqa: N802
        return self.cable_length

    @property
    def g(self) -> float:
        return self.gravity

    @property
    def total_mass(self) -> float:
        """M + m [kg]."""
        return self.quad_mass + self.load_mass

    @property
    def hover_force(self) -> float:
        """(M + m)·g [N], the thrust that holds the equilibrium."""
        return self.total_mass * self.gravity

    @property
    def hover_tension(self) -> float:
        """m·g [N], the cable tension at the equilibrium."""
        return self.load_mass * self.gravity

    @property
    def pendulum_frequency_squared(self) -> float:
        """w² = (g/L)·(M + m)/M [1/s²], the swing mode of the free (u constant) system."""
        return self.gravity / self.cable_length * self.total_mass / self.quad_mass


def saturation(value: Any, bound: Any) -> Any:
    """σ(x, σ̄) = σ̄·x/√(σ̄² + x²), the smooth saturation of the paper's Notation."""
    return bound * value / (bound * bound + value * value) ** 0.5


# ---------------------------------------------------------------------------------------------
# Component kernel. `s` is a tuple of 12 (or 15) components; `u` and `f_load` tuples of 3.
# Everything is plain arithmetic so that floats and arrays both work.
# ---------------------------------------------------------------------------------------------


def _cable_law(qx, qy, qz, dx, dy, dz, wx, wy, wz, inv_L):
    """The cable law of (5)–(6) (E1), written once: with n = d/L for the cable vector d = P − p,
    its rate w = ḋ and q = u/M − f_load/m, the constraint |d| = L forces

        d̈ = q − c·n,   c = qᵀn + |w|²/L,   and the tension is T = μ·c, μ = M m/(M + m).

    Returns (n, c) as (nx, ny, nz, c).
    """
    nx, ny, nz = dx * inv_L, dy * inv_L, dz * inv_L
    return nx, ny, nz, qx * nx + qy * ny + qz * nz + (wx * wx + wy * wy + wz * wz) * inv_L


def _tension_components(s: Sequence[Any], u: Sequence[Any], f_load: Sequence[Any] | None,
                        M: Any, m: Any, L: Any) -> tuple[Any, Any, Any, Any]:
    """Cable direction n (7) and tension T (6, corrected by E1), from :func:`_cable_law`.

    With an external force ``f_load`` on the load this is ``T = [m·uᵀn − M·f_loadᵀn +
    (M m / L)|V − v|²] / (M + m)``.
    """
    if f_load is None:
        qx, qy, qz = u[0] / M, u[1] / M, u[2] / M
    else:
        qx, qy, qz = u[0] / M - f_load[0] / m, u[1] / M - f_load[1] / m, u[2] / M - f_load[2] / m
    nx, ny, nz, c = _cable_law(qx, qy, qz, s[6] - s[0], s[7] - s[1], s[8] - s[2], s[9] - s[3], s[10] - s[4],
                               s[11] - s[5], 1.0 / L)
    return nx, ny, nz, (M * m / (M + m)) * c


def _fx_components(s, u, f_load, M, m, L, g):
    """The vector field (5): returns the 12 derivatives as a tuple."""
    nx, ny, nz, T = _tension_components(s, u, f_load, M, m, L)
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


def _fxbar_components(s, u, f_load, M, m, L, g, attitude_gain, f_quad=None):
    """The augmented vector field (21): thrust (uᵀr)r (plus an external force f_quad on the
    quad, e.g. wind) and ṙ = k̄·Π(r)·u/|u|."""
    rx, ry, rz = s[12], s[13], s[14]
    along = u[0] * rx + u[1] * ry + u[2] * rz
    thrust = (along * rx, along * ry, along * rz)
    if f_quad is not None:
        thrust = (thrust[0] + f_quad[0], thrust[1] + f_quad[1], thrust[2] + f_quad[2])
    derivs = _fx_components(s, thrust, f_load, M, m, L, g)
    gain_over_norm = attitude_gain / (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) ** 0.5
    # Π(r)u = u − (rᵀu) r
    return derivs + (
        gain_over_norm * (u[0] - along * rx),
        gain_over_norm * (u[1] - along * ry),
        gain_over_norm * (u[2] - along * rz),
    )


def _rk4_components(s, u, f_load, M, m, L, g, attitude_gain, dt, substeps, f_quad=None):
    """Fixed-step RK4 with zero-order-hold inputs, over `substeps` steps of dt/substeps.

    List comprehensions, no closures: this loop is the single env's hot path on Python floats.
    """
    h = dt / substeps
    half = 0.5 * h
    sixth = h / 6.0
    if attitude_gain is None:
        rhs, extra = _fx_components, ()
    else:
        rhs, extra = _fxbar_components, (attitude_gain, f_quad)
    for _ in range(substeps):
        k1 = rhs(s, u, f_load, M, m, L, g, *extra)
        k2 = rhs([a + half * b for a, b in zip(s, k1)], u, f_load, M, m, L, g, *extra)
        k3 = rhs([a + half * b for a, b in zip(s, k2)], u, f_load, M, m, L, g, *extra)
        k4 = rhs([a + h * b for a, b in zip(s, k3)], u, f_load, M, m, L, g, *extra)
        s = tuple([a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)])
    return s


def _from_cable_coordinates(c, cv, d, w, r, M, m, L, project):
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
        inv_length = 1.0 / (dx * dx + dy * dy + dz * dz) ** 0.5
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
            inv_norm = 1.0 / (rx * rx + ry * ry + rz * rz) ** 0.5
            rx, ry, rz = rx * inv_norm, ry * inv_norm, rz * inv_norm
        out = out + (rx, ry, rz)
    return out


def _to_cable_coordinates(s, M, m):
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


def _project_components(s, M, m, L):
    """Closest return to Ω_x that keeps the centre of mass's position and momentum.

    The cable vector is rescaled to length L about the centre of mass, and the radial part of
    the relative velocity is removed while the total momentum is kept. In the augmented model r
    is renormalised.
    """
    c, cv, d, w = _to_cable_coordinates(s, M, m)
    return _from_cable_coordinates(c, cv, d, w, tuple(s[12:15]) if len(s) > 12 else None, M, m, L, True)


def _advance_components(s, u, f_load, M, m, L, g, attitude_gain, dt, substeps, project=True, f_quad=None):
    """One control period under the held force: `substeps` RK4 steps, then the projection.

    Without the attitude loop the state is split, by a linear change of variables, into the
    centre of mass c and the cable vector d = P − p. RK4 commutes with linear changes of
    variables and integrates c̈ = (u + f_load)/(M + m) − g e3 (constant) exactly, so this is the
    same RK4 as on (5) up to rounding, at half the cost. From (5)–(6) (E1) the cable obeys

        d̈ = q − (qᵀn + |ḋ|²/L)·n,   q = u/M − f_load/m,   n = d/L.

    With the attitude loop (21) the thrust (uᵀr)r varies with r: the generic RK4 of
    :func:`_rk4_components` on (21) runs, then the projection. The split is this module's one
    fast path (about 3× cheaper than the generic RK4 on floats).

    ``f_quad`` is an external force on the quad (wind), added to the thrust; ``f_load`` acts on
    the load.
    """
    if attitude_gain is not None:
        s = _rk4_components(s, u, f_load, M, m, L, g, attitude_gain, dt, substeps, f_quad)
        return _project_components(s, M, m, L) if project else s
    if f_quad is not None:
        u = (u[0] + f_quad[0], u[1] + f_quad[1], u[2] + f_quad[2])
    total = M + m
    ux, uy, uz = u[0], u[1], u[2]
    if f_load is None:
        qx, qy, qz = ux / M, uy / M, uz / M
        ax, ay, az = ux / total, uy / total, uz / total - g
    else:
        qx, qy, qz = ux / M - f_load[0] / m, uy / M - f_load[1] / m, uz / M - f_load[2] / m
        ax = (ux + f_load[0]) / total
        ay = (uy + f_load[1]) / total
        az = (uz + f_load[2]) / total - g
    (cx, cy, cz), (cvx, cvy, cvz), (dx, dy, dz), (wx, wy, wz) = _to_cable_coordinates(s, M, m)
    # Centre of mass: exact under constant acceleration.
    half_dt2 = 0.5 * dt * dt
    cx, cy, cz = cx + cvx * dt + ax * half_dt2, cy + cvy * dt + ay * half_dt2, cz + cvz * dt + az * half_dt2
    cvx, cvy, cvz = cvx + ax * dt, cvy + ay * dt, cvz + az * dt
    # Cable vector: RK4 on (d, w).
    inv_L = 1.0 / L
    h = dt / substeps
    half, sixth = 0.5 * h, h / 6.0

    def acc(dx, dy, dz, wx, wy, wz):
        nx, ny, nz, c = _cable_law(qx, qy, qz, dx, dy, dz, wx, wy, wz, inv_L)
        return qx - c * nx, qy - c * ny, qz - c * nz

    for _ in range(substeps):
        a1x, a1y, a1z = acc(dx, dy, dz, wx, wy, wz)
        w2x, w2y, w2z = wx + half * a1x, wy + half * a1y, wz + half * a1z
        a2x, a2y, a2z = acc(dx + half * wx, dy + half * wy, dz + half * wz, w2x, w2y, w2z)
        w3x, w3y, w3z = wx + half * a2x, wy + half * a2y, wz + half * a2z
        a3x, a3y, a3z = acc(dx + half * w2x, dy + half * w2y, dz + half * w2z, w3x, w3y, w3z)
        w4x, w4y, w4z = wx + h * a3x, wy + h * a3y, wz + h * a3z
        a4x, a4y, a4z = acc(dx + h * w3x, dy + h * w3y, dz + h * w3z, w4x, w4y, w4z)
        dx = dx + sixth * (wx + 2.0 * (w2x + w3x) + w4x)
        dy = dy + sixth * (wy + 2.0 * (w2y + w3y) + w4y)
        dz = dz + sixth * (wz + 2.0 * (w2z + w3z) + w4z)
        wx = wx + sixth * (a1x + 2.0 * (a2x + a3x) + a4x)
        wy = wy + sixth * (a1y + 2.0 * (a2y + a3y) + a4y)
        wz = wz + sixth * (a1z + 2.0 * (a2z + a3z) + a4z)
    return _from_cable_coordinates((cx, cy, cz), (cvx, cvy, cvz), (dx, dy, dz), (wx, wy, wz), None, M, m, L, project)


# ---------------------------------------------------------------------------------------------
# Public batched API over (..., 12) / (..., 15) arrays.
# ---------------------------------------------------------------------------------------------


def _as_state(x: Any, dims: tuple[int, ...] = (STATE_DIM, AUGMENTED_STATE_DIM)) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64) if namespace_of(x) is np else x
    if x.ndim == 0 or x.shape[-1] not in dims:
        raise ValueError(f"state must have a last axis of size {' or '.join(map(str, dims))}, got shape {x.shape}")
    return x


def _as_vec3(u: Any, name: str) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64) if namespace_of(u) is np else u
    if u.ndim == 0 or u.shape[-1] != 3:
        raise ValueError(f"{name} must have a last axis of size 3, got shape {u.shape}")
    return u


def _split(a: np.ndarray) -> tuple[np.ndarray, ...]:
    if isinstance(a, np.ndarray):
        return tuple(np.moveaxis(a, -1, 0))
    return tuple(a[..., i] for i in range(a.shape[-1]))


def _join(components: Sequence[Any], batch_shape: tuple[int, ...]) -> np.ndarray:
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


def _masses(params: SlungLoadParams, load_mass: Any = None) -> tuple[Any, Any, Any, Any]:
    m = params.load_mass if load_mass is None else (np.asarray(load_mass, dtype=np.float64)
                                                     if namespace_of(load_mass) is np else load_mass)
    return params.quad_mass, m, params.cable_length, params.gravity


def cable_direction(x: Any, params: SlungLoadParams | None = None) -> np.ndarray:
    """n = (P − p)/|P − p| (7), shape (..., 3). Equal to (P − p)/L on Ω_x."""
    x = _as_state(x)
    d = x[..., 6:9] - x[..., 0:3]
    return d / (d * d).sum(axis=-1, keepdims=True) ** 0.5


def relative_velocity(x: Any) -> np.ndarray:
    """V − v, shape (..., 3)."""
    x = _as_state(x)
    return x[..., 9:12] - x[..., 3:6]


def tension(x: Any, u: Any, params: SlungLoadParams = SlungLoadParams(), *, load_force: Any = None,
            load_mass: Any = None) -> np.ndarray:
    """Cable tension T(x, u) of (6), corrected (E1), shape (...)."""
    x = _as_state(x)
    u = _as_vec3(u, "force")
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    M, m, L, _ = _masses(params, load_mass)
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    T = _tension_components(_split(x), _split(u), f_load, M, m, L)[3]
    return np.broadcast_to(T, shape).copy()


def f_x(x: Any, u: Any, params: SlungLoadParams = SlungLoadParams(), *, load_force: Any = None,
        load_mass: Any = None) -> np.ndarray:
    """The vector field f_x(x, u) of (5) with T of (6) corrected (E1); shape (..., 12)."""
    x = _as_state(x, (STATE_DIM,))
    u = _as_vec3(u, "force")
    shape = np.broadcast_shapes(tuple(x.shape[:-1]), tuple(u.shape[:-1]))
    M, m, L, g = _masses(params, load_mass)
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    return _join(_fx_components(_split(x), _split(u), f_load, M, m, L, g), shape)


def f_xbar(xbar: Any, u: Any, attitude_gain: Any, params: SlungLoadParams = SlungLoadParams(), *,
           load_force: Any = None, load_mass: Any = None, quad_force: Any = None) -> np.ndarray:
    """The augmented vector field (21): f_x(x, (uᵀr)r + quad_force) and ṙ = k̄·Π(r)·u/|u|;
    shape (..., 15). ``quad_force`` is an external force on the quad (wind), not steered by r."""
    xbar = _as_state(xbar, (AUGMENTED_STATE_DIM,))
    u = _as_vec3(u, "force")
    shape = np.broadcast_shapes(tuple(xbar.shape[:-1]), tuple(u.shape[:-1]))
    M, m, L, g = _masses(params, load_mass)
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    if isinstance(attitude_gain, (int, float, np.generic)):
        gain = float(attitude_gain)
    else:
        gain = np.asarray(attitude_gain, dtype=np.float64) if namespace_of(attitude_gain) is np else attitude_gain
    f_quad = None if quad_force is None else _split(_as_vec3(quad_force, "quad_force"))
    return _join(_fxbar_components(_split(xbar), _split(u), f_load, M, m, L, g, gain, f_quad), shape)


def cable_angles(n: Any) -> np.ndarray:
    """The chart θ̂(n) of (8), corrected (E2): (φ, θ) = (−arcsin n_y, atan2(n_x, n_z)).

    Valid on the open upper hemisphere n_z > 0, where θ ∈ (−π/2, π/2).
    """
    n = _as_vec3(n, "direction")
    xp = namespace_of(n)
    phi = -xp.asin(xp.clip(n[..., 1], -1.0, 1.0))
    theta = xp.atan2(n[..., 0], n[..., 2])
    return xp.stack([phi, theta], axis=-1)


def direction_from_angles(angles: Any) -> np.ndarray:
    """n̂(φ, θ) = (cos φ sin θ, −sin φ, cos φ cos θ) of (8); shape (..., 3)."""
    xp = namespace_of(angles)
    angles = np.asarray(angles, dtype=np.float64) if xp is np else angles
    phi, theta = angles[..., 0], angles[..., 1]
    return xp.stack([xp.cos(phi) * xp.sin(theta), -xp.sin(phi), xp.cos(phi) * xp.cos(theta)], axis=-1)


def direction_rate_matrix(angles: Any) -> np.ndarray:
    """ω̂'s matrix in (9), i.e. the Jacobian dn̂/d(φ, θ); shape (..., 3, 2)."""
    xp = namespace_of(angles)
    angles = np.asarray(angles, dtype=np.float64) if xp is np else angles
    phi, theta = angles[..., 0], angles[..., 1]
    sp, cp, st, ct = xp.sin(phi), xp.cos(phi), xp.sin(theta), xp.cos(theta)
    zero = xp.zeros_like(phi)
    return xp.stack([
        xp.stack([-sp * st, cp * ct], axis=-1),
        xp.stack([-cp, zero], axis=-1),
        xp.stack([-sp * ct, -cp * st], axis=-1),
    ], axis=-2)


def _angle_rates(n: np.ndarray, n_dot: np.ndarray) -> np.ndarray:
    """(10): (ω_φ, ω_θ) from n and dn/dt = S(ω)n."""
    xp = namespace_of(n, n_dot)
    one_minus = 1.0 - n[..., 1] ** 2
    omega_phi = -n_dot[..., 1] / one_minus ** 0.5
    omega_theta = (n[..., 2] * n_dot[..., 0] - n[..., 0] * n_dot[..., 2]) / one_minus
    return xp.stack([omega_phi, omega_theta], axis=-1)


def x_to_z(x: Any, params: SlungLoadParams = SlungLoadParams()) -> np.ndarray:
    """g_x^z of (12): (p, v, P, V [, r]) → (p, v, φ, θ, ω_φ, ω_θ [, φ̄, θ̄]).

    For the augmented state the angles of r, by the same chart, are appended (23).
    """
    x = _as_state(x)
    xp = namespace_of(x)
    n = cable_direction(x)
    n_dot = relative_velocity(x) / params.cable_length
    parts = [x[..., 0:6], cable_angles(n), _angle_rates(n, n_dot)]
    if x.shape[-1] == AUGMENTED_STATE_DIM:
        r = x[..., 12:15] / (x[..., 12:15] ** 2).sum(axis=-1, keepdims=True) ** 0.5
        parts.append(cable_angles(r))
    return xp.concat(parts, axis=-1)


def z_to_x(z: Any, params: SlungLoadParams = SlungLoadParams()) -> np.ndarray:
    """g_z^x of (12), corrected (E3): P = p + L n̂(θ), V = v + L·(dn̂/dθ)·ω_θ.

    A 12-vector (z plus the angles of r) maps to the augmented 15-dimensional state.
    """
    xp = namespace_of(z)
    z = np.asarray(z, dtype=np.float64) if xp is np else z
    if z.ndim == 0 or z.shape[-1] not in (MINIMAL_DIM, MINIMAL_DIM + 2):
        raise ValueError(f"z must have a last axis of size 10 or 12, got shape {tuple(z.shape)}")
    p, v, angles, rates = z[..., 0:3], z[..., 3:6], z[..., 6:8], z[..., 8:10]
    L = params.cable_length
    P = p + L * direction_from_angles(angles)
    V = v + L * (direction_rate_matrix(angles) * rates[..., None, :]).sum(axis=-1)
    parts = [p, v, P, V]
    if z.shape[-1] == MINIMAL_DIM + 2:
        parts.append(direction_from_angles(z[..., 10:12]))
    return xp.concat(parts, axis=-1)


def hover_state(load_position: Any = (0.0, 0.0, 0.0), params: SlungLoadParams = SlungLoadParams(),
                augmented: bool = False) -> np.ndarray:
    """The equilibrium x* with the load at `load_position` and the cable vertical (r = e3)."""
    p = np.asarray(load_position, dtype=np.float64)
    zeros = np.zeros_like(p)
    parts = [p, zeros, p + params.cable_length * np.array([0.0, 0.0, 1.0]), zeros]
    if augmented:
        parts.append(zeros + np.array([0.0, 0.0, 1.0]))
    return np.concatenate(parts, axis=-1)


def manifold_residuals(x: Any, params: SlungLoadParams = SlungLoadParams()) -> dict[str, np.ndarray]:
    """The constraints of Ω_x (2), and |r| − 1 for the augmented state, as residual arrays."""
    x = _as_state(x)
    d = x[..., 6:9] - x[..., 0:3]
    out = {
        "cable_length": np.linalg.norm(d, axis=-1) - params.cable_length,
        "cable_velocity": np.sum(d * relative_velocity(x), axis=-1),
    }
    if x.shape[-1] == AUGMENTED_STATE_DIM:
        out["thrust_direction_norm"] = np.linalg.norm(x[..., 12:15], axis=-1) - 1.0
    return out


def project_to_manifold(x: Any, params: SlungLoadParams = SlungLoadParams(), *,
                        load_mass: Any = None) -> np.ndarray:
    """Return to Ω_x keeping the centre of mass's position and momentum; r renormalised."""
    x = _as_state(x)
    M, m, L, _ = _masses(params, load_mass)
    return _join(_project_components(_split(x), M, m, L), x.shape[:-1])


def integrate(x: Any, u: Any, dt: float, params: SlungLoadParams = SlungLoadParams(), *,
              substeps: int = DEFAULT_SUBSTEPS, attitude_gain: Any = None, load_force: Any = None,
              load_mass: Any = None, project: bool = True, quad_force: Any = None) -> np.ndarray:
    """Advance x by dt under the held force u: `substeps` RK4 steps, then the projection.

    With ``attitude_gain`` set, x must be the augmented (..., 15) state and (21) is integrated.
    ``load_force`` and ``quad_force`` are external forces (wind) on the load and on the quad.
    """
    x = _as_state(x, (STATE_DIM,) if attitude_gain is None else (AUGMENTED_STATE_DIM,))
    u = _as_vec3(u, "force")
    if int(substeps) < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    M, m, L, g = _masses(params, load_mass)
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    gain = None if attitude_gain is None else np.asarray(attitude_gain, dtype=np.float64)
    f_quad = None if quad_force is None else _split(_as_vec3(quad_force, "quad_force"))
    s = _advance_components(_split(x), _split(u), f_load, M, m, L, g, gain, float(dt), int(substeps), project,
                            f_quad)
    return _join(s, shape)


def energy(x: Any, u: Any, params: SlungLoadParams = SlungLoadParams()) -> np.ndarray:
    """E = ½M|V|² + ½m|v|² + g(M P_z + m p_z) − uᵀP, conserved under a constant force u."""
    x = _as_state(x)
    u = _as_vec3(u, "force")
    M, m, _, g = params.quad_mass, params.load_mass, params.cable_length, params.gravity
    kinetic = 0.5 * M * np.sum(x[..., 9:12] ** 2, axis=-1) + 0.5 * m * np.sum(x[..., 3:6] ** 2, axis=-1)
    potential = g * (M * x[..., 8] + m * x[..., 2]) - np.sum(u * x[..., 6:9], axis=-1)
    return kinetic + potential
