"""Quadrotor–load dynamics of Pereira & Dimarogonas, written once over a leading batch axis.

State layouts (the paper's order):

* ``x = (p, v, P, V)``, shape ``(..., 12)``: load position, load velocity, quad position,
  quad velocity (1). It lives on the cable manifold Ω_x (2): ``|P - p| = L`` and
  ``(P - p)ᵀ(V - v) = 0``.
* ``xbar = (x, r)``, shape ``(..., 15)``: the same plus the thrust direction ``r ∈ S²`` of the
  attitude inner loop (20)–(21).
* ``z = (p, v, φ, θ, ω_φ, ω_θ)``, shape ``(..., 10)``: the minimal coordinates (11).

Every function here is pure. Internally the physics is the *component kernel*
(:mod:`slungload_gym._kernel`): it takes the state as named bodies
(:func:`~slungload_gym.bodies.unflatten` of the last axis's components) with a
:class:`~slungload_gym.bodies.Physics` bundle, and does arithmetic only (``+ - * /`` and
``** 0.5``), so the same code runs on Python floats (fast for one environment) and on ``(N,)``
numpy arrays (fast for ``N`` environments). Masses, gains and forces broadcast, so each
sub-environment may carry its own load mass or attitude gain.

Errata applied (see ``docs/ERRATA.md``): the tension (6) is
``T = m/(M+m)·(uᵀn + (M/L)·|V − v|²)`` (E1); the angle chart (8) is
``φ = −arcsin(n_y)``, ``θ = atan2(n_x, n_z)`` on the upper hemisphere ``n_z > 0`` (E2); the
velocity map (12) is ``V = v + L·ω̂(θ, ω_θ)``, with ω̂ of (9) being dn̂/dt (E3).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from operator import attrgetter
from typing import Any

import numpy as np

from . import _validate
from ._ops import ARRAY_OPS, ArrayOps, namespace_of
from ._kernel import advance_taut as _advance_taut
from ._kernel import cable_angles as _cable_angles
from ._kernel import cable_vector as _cable_vector
from ._kernel import fx_components as _fx_components
from ._kernel import fxbar_components as _fxbar_components
from ._kernel import join as _join
from ._kernel import project_components as _project_components
from ._kernel import rk4_components as _rk4_components  # noqa: F401  (tests compare the split to it)
from ._kernel import split as _split
from ._kernel import tension as _tension
from .bodies import Physics, flatten, unflatten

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
    "integrate_hybrid",
    "CableEvent",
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

    # Short names, as in the paper (read-only aliases of the fields).
    M = property(attrgetter("quad_mass"), doc="M, the quadrotor mass [kg].")
    m = property(attrgetter("load_mass"), doc="m, the load mass [kg].")
    L = property(attrgetter("cable_length"), doc="L, the cable length [m].")
    g = property(attrgetter("gravity"), doc="g, the gravitational acceleration [m/s²].")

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


def _masses(params: SlungLoadParams, load_mass: Any = None) -> tuple[Any, Any, Any, Any]:
    m = params.load_mass if load_mass is None else (np.asarray(load_mass, dtype=np.float64)
                                                     if namespace_of(load_mass) is np else load_mass)
    return params.quad_mass, m, params.cable_length, params.gravity


def _physics(params: SlungLoadParams, load_mass: Any = None, attitude_gain: Any = None, load_force: Any = None,
             quad_force: Any = None) -> Physics:
    """The kernel's Physics bundle (one quadrotor) of `params` with the given mass, gain and forces."""
    M, m, L, g = _masses(params, load_mass)
    return Physics(m, (M,), (L,), g, None if attitude_gain is None else (attitude_gain,), load_force,
                   None if quad_force is None else (quad_force,))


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
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    d, w = _cable_vector(unflatten(_split(x)))
    T = _tension(d, w, _split(u), _physics(params, load_mass, load_force=f_load))[3]
    return np.broadcast_to(T, shape).copy()


def f_x(x: Any, u: Any, params: SlungLoadParams = SlungLoadParams(), *, load_force: Any = None,
        load_mass: Any = None) -> np.ndarray:
    """The vector field f_x(x, u) of (5) with T of (6) corrected (E1); shape (..., 12)."""
    x = _as_state(x, (STATE_DIM,))
    u = _as_vec3(u, "force")
    shape = np.broadcast_shapes(tuple(x.shape[:-1]), tuple(u.shape[:-1]))
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    return _join(_fx_components(_split(x), _split(u), _physics(params, load_mass, load_force=f_load)), shape)


def f_xbar(xbar: Any, u: Any, attitude_gain: Any, params: SlungLoadParams = SlungLoadParams(), *,
           load_force: Any = None, load_mass: Any = None, quad_force: Any = None) -> np.ndarray:
    """The augmented vector field (21): f_x(x, (uᵀr)r + quad_force) and ṙ = k̄·Π(r)·u/|u|;
    shape (..., 15). ``quad_force`` is an external force on the quad (wind), not steered by r."""
    xbar = _as_state(xbar, (AUGMENTED_STATE_DIM,))
    u = _as_vec3(u, "force")
    shape = np.broadcast_shapes(tuple(xbar.shape[:-1]), tuple(u.shape[:-1]))
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    if isinstance(attitude_gain, (int, float, np.generic)):
        gain = float(attitude_gain)
    else:
        gain = np.asarray(attitude_gain, dtype=np.float64) if namespace_of(attitude_gain) is np else attitude_gain
    f_quad = None if quad_force is None else _split(_as_vec3(quad_force, "quad_force"))
    physics = _physics(params, load_mass, gain, f_load, f_quad)
    return _join(_fxbar_components(_split(xbar), _split(u), physics), shape)


def cable_angles(n: Any) -> np.ndarray:
    """The chart θ̂(n) of (8), corrected (E2): (φ, θ) = (−arcsin n_y, atan2(n_x, n_z)).

    Valid on the open upper hemisphere n_z > 0, where θ ∈ (−π/2, π/2).
    """
    n = _as_vec3(n, "direction")
    xp = namespace_of(n)
    phi, theta = _cable_angles(n[..., 0], n[..., 1], n[..., 2], ARRAY_OPS if xp is np else ArrayOps(xp))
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
    f_load = None if load_force is None else _split(_as_vec3(load_force, "load_force"))
    gain = None if attitude_gain is None else np.asarray(attitude_gain, dtype=np.float64)
    if gain is not None and not np.all(gain > 0.0):  # (21) is stepped through u − ṙ/k̄·|u| (the lag split)
        raise ValueError(f"attitude_gain must be positive, got {attitude_gain!r}")
    f_quad = None if quad_force is None else _split(_as_vec3(quad_force, "quad_force"))
    physics = _physics(params, load_mass, gain, f_load, f_quad)
    state = _advance_taut(unflatten(_split(x)), _split(u), physics, float(dt), int(substeps), project)
    return _join(flatten(state), shape)


@dataclass(frozen=True)
class CableEvent:
    """One event of the hybrid cable (:func:`integrate_hybrid`)."""

    time: float  # within the period [s]
    kind: str  # "slack" (the tension fell to 0) or "jerk" (|P − p| reached L while separating)
    before: np.ndarray  # the state just before (12 or 15)
    after: np.ndarray  # just after (the jerk's impulse applied, or projected onto Ω_x when going slack)
    energy_loss: float  # [J], ½μ(1 − e²)w_r² for a jerk


def integrate_hybrid(x: Any, u: Any, dt: float, params: SlungLoadParams = SlungLoadParams(), *,
                     taut: bool | None = None, restitution: float = 0.0, substeps: int = DEFAULT_SUBSTEPS,
                     attitude_gain: float | None = None, load_force: Any = None,
                     quad_force: Any = None) -> tuple[np.ndarray, bool, list[CableEvent]]:
    """Advance one state by dt under the held force u with the hybrid slack–taut cable (see
    :mod:`slungload_gym._hybrid`): the load may go slack (T = 0) and jerk taut again
    (|P − p| = L) with restitution e, events located inside the RK4 substeps.

    ``taut`` is the cable's phase at the start (default: taut where |P − p| = L to 1e-9 m).
    Returns (the new state, its phase, the events of the period in time order). The state is
    one (12,) or, with ``attitude_gain``, (15,) vector; Python floats run it (the single env's
    engine).
    """
    from ._hybrid import advance_hybrid
    from ._ops import FLOAT_OPS

    x = _as_state(x, (STATE_DIM,) if attitude_gain is None else (AUGMENTED_STATE_DIM,))
    if x.ndim != 1:
        raise ValueError(f"integrate_hybrid takes one state, got shape {x.shape}")
    u = [float(c) for c in _as_vec3(u, "force")]
    restitution = _number(restitution, "restitution", nonneg=True, maximum=1.0)
    L = float(params.cable_length)
    if taut is None:
        taut = bool(np.linalg.norm(x[6:9] - x[0:3]) >= L - 1e-9)
    f_load = None if load_force is None else [float(c) for c in _as_vec3(load_force, "load_force")]
    f_quad = None if quad_force is None else [float(c) for c in _as_vec3(quad_force, "quad_force")]
    gain = None if attitude_gain is None else _number(attitude_gain, "attitude_gain", positive=True)
    physics = Physics(float(params.load_mass), (float(params.quad_mass),), (L,), float(params.gravity),
                      None if gain is None else (gain,), f_load, None if f_quad is None else (f_quad,))
    log: list = []
    state, phase = advance_hybrid(unflatten(tuple(x.tolist())), u, physics, float(dt), int(substeps), bool(taut),
                                  restitution, FLOAT_OPS, log)
    events = [CableEvent(float(e["time"]), e["kind"], np.array(flatten(e["before"])), np.array(flatten(e["after"])),
                         float(e["energy_loss"])) for e in log]
    return np.array(flatten(state)), bool(phase.taut), events


def energy(x: Any, u: Any, params: SlungLoadParams = SlungLoadParams()) -> np.ndarray:
    """E = ½M|V|² + ½m|v|² + g(M P_z + m p_z) − uᵀP, conserved under a constant force u."""
    x = _as_state(x)
    u = _as_vec3(u, "force")
    M, m, _, g = params.quad_mass, params.load_mass, params.cable_length, params.gravity
    kinetic = 0.5 * M * np.sum(x[..., 9:12] ** 2, axis=-1) + 0.5 * m * np.sum(x[..., 3:6] ** 2, axis=-1)
    potential = g * (M * x[..., 8] + m * x[..., 2]) - np.sum(u * x[..., 6:9], axis=-1)
    return kinetic + potential
