r"""The team's static equilibrium (hover) and the closed-loop Jacobian there.

**Hover** (the paper's ref [20]): for a formation of unit cable directions n_i^d, the load at p*
at rest, quadrotor i at ``P_i* = p* + L_i n_i^d`` at rest, the tensions ``T_i* = g τ_i`` with
τ the minimum-norm solution of ``Σ_i τ_i n_i^d = m e3``
(:func:`slungload_gym.team.control.formation_tensions`), and the forces
``u_i* = T_i* n_i^d + M_i g e3``. Then every body is in balance:
``Σ T_i* n_i^d − m g e3 = 0`` for the load and ``u_i* − T_i* n_i^d − M_i g e3 = 0`` for each
quadrotor, and the tensions of the constrained model (A T = b with w_i = 0) are T*.

**Jacobian.** The closed loop is ``z = (x, ξ)`` with x the flat state
(p, v, P_1…P_n, V_1…V_n) and ξ the integral of (15). Its states live on the cable manifold
``|P_i − p| = L_i, (P_i − p)ᵀ(V_i − v) = 0``, of dimension ``6 + 6n − 2n``; with ξ, the minimal
closed loop has ``7 + 4n`` states (11 for n = 1, as :mod:`slungload_gym.analysis`). The Jacobian
is taken by central differences of a closed-loop map (a vector field ż = F(z), or one control
period of a sampled step) along an orthonormal basis B of the manifold's tangent space at the
equilibrium, ``J = Bᵀ ∂F/∂z B``: the flow keeps the manifold, so the tangent space is invariant
and its eigenvalues are those of the closed loop. For a sampled map the continuous-time
equivalents ``s = log(μ)/dt`` are returned.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from ..bodies import Physics
from . import model
from .control import TeamController, formation_tensions, symmetric_formation

__all__ = ["HoverEquilibrium", "hover_equilibrium", "constraint_jacobian", "tangent_basis",
           "closed_loop_field", "sampled_closed_loop", "closed_loop_jacobian", "continuous_eigenvalues",
           "package_closed_loop"]

# Central-difference step along the unit tangent directions [m, m/s, m·s]: truncation ≈ h²·|F'''|
# ≈ 1e-10·10², round-off ≈ ε·|F|/h ≈ 2e-16·20/1e-5 ≈ 4e-10; far below what an eigenvalue test needs.
_FD_STEP = 1e-5


class HoverEquilibrium(NamedTuple):
    """The team at rest at its formation (module docstring)."""

    state: np.ndarray  # flat (p, v, P_1…P_n, V_1…V_n), (6 + 6n,)
    tensions: np.ndarray  # T_i* [N], (n,)
    forces: np.ndarray  # u_i* [N], (n, 3)
    directions: np.ndarray  # n_i^d, (n, 3)


def hover_equilibrium(quad_masses: Sequence[float], cable_lengths: Sequence[float], load_mass: float,
                      gravity: float = 9.81, formation: Any = None,
                      load_position: Sequence[float] = (0.0, 0.0, 0.0)) -> HoverEquilibrium:
    """The hover equilibrium of a formation (default: :func:`symmetric_formation`)."""
    masses = np.asarray(quad_masses, dtype=np.float64).reshape(-1)
    lengths = np.asarray(cable_lengths, dtype=np.float64).reshape(-1)
    if masses.shape != lengths.shape:
        raise ValueError(f"quad_masses and cable_lengths must have one entry per quadrotor, got "
                         f"{masses.size} and {lengths.size}")
    if np.any(~np.isfinite(masses) | (masses <= 0)) or np.any(~np.isfinite(lengths) | (lengths <= 0)):
        raise ValueError("quad_masses and cable_lengths must be finite and positive")
    if not np.isfinite(load_mass) or load_mass <= 0.0:
        raise ValueError(f"load_mass must be finite and > 0, got {load_mass!r}")
    directions = symmetric_formation(masses.size) if formation is None else np.asarray(formation, dtype=np.float64)
    tensions = gravity * formation_tensions(directions, load_mass)
    p = np.asarray(load_position, dtype=np.float64)
    quads = p + lengths[:, None] * directions
    state = np.concatenate([p, np.zeros(3), quads.ravel(), np.zeros(3 * masses.size)])
    forces = tensions[:, None] * directions + (masses * gravity)[:, None] * np.array([0.0, 0.0, 1.0])
    return HoverEquilibrium(state, tensions, forces, directions)


def constraint_jacobian(state: Any, num_quads: int) -> np.ndarray:
    """∂c/∂x (2n, 6 + 6n) of the cable constraints c_i = |d_i|² − L_i², c_{n+i} = d_iᵀ w_i; with
    the attitude loop's r_i in the state (6 + 9n), also (3n rows, 6 + 9n) c_{2n+i} = |r_i|² − 1."""
    x = np.asarray(state, dtype=np.float64)
    k = num_quads
    lagged = x.size == 6 + 9 * k
    p, v = x[0:3], x[3:6]
    d = x[6:6 + 3 * k].reshape(k, 3) - p
    w = x[6 + 3 * k:6 + 6 * k].reshape(k, 3) - v
    jac = np.zeros(((3 if lagged else 2) * k, x.size))
    for i in range(k):
        if lagged:
            jac[2 * k + i, 6 + 6 * k + 3 * i:9 + 6 * k + 3 * i] = 2.0 * x[6 + 6 * k + 3 * i:9 + 6 * k + 3 * i]
        quad, quad_vel = slice(6 + 3 * i, 9 + 3 * i), slice(6 + 3 * k + 3 * i, 9 + 3 * k + 3 * i)
        jac[i, quad], jac[i, 0:3] = 2.0 * d[i], -2.0 * d[i]
        jac[k + i, quad], jac[k + i, 0:3] = w[i], -w[i]
        jac[k + i, quad_vel], jac[k + i, 3:6] = d[i], -d[i]
    return jac


def tangent_basis(state: Any, num_quads: int, extra: int = 1) -> np.ndarray:
    """Orthonormal basis (6 + 6n + extra, 4 + 4n + extra) of the manifold's tangent space at
    ``state`` (with the attitude loop: (6 + 9n + extra, 4 + 6n + extra)), with ``extra`` free
    coordinates (the integral ξ) appended."""
    jac = constraint_jacobian(state, num_quads)
    _, singular, vt = np.linalg.svd(jac)
    rank = int(np.sum(singular > 1e-10 * singular[0]))
    null = vt[rank:].T
    size = null.shape[0]
    basis = np.zeros((size + extra, null.shape[1] + extra))
    basis[:size, :null.shape[1]] = null
    basis[size:, null.shape[1]:] = np.eye(extra)
    return basis


def closed_loop_field(vector_field: Callable[[np.ndarray, np.ndarray], np.ndarray], controller: TeamController,
                      target: Sequence[float] = (0.0, 0.0, 0.0)) -> Callable[[np.ndarray], np.ndarray]:
    """ż = (f(x, u(x, ξ)), ξ̇) for z = (x, ξ): ``vector_field(x, forces)`` with forces (n, 3)
    returns ẋ (flat), the controller's ξ̇ = −(p_z − p_ref,z) (E6)."""
    target = np.asarray(target, dtype=np.float64)

    def field(z: np.ndarray) -> np.ndarray:
        x, xi = z[:-1], z[-1]
        forces = controller.force_from_state(x, target, integral=xi)
        return np.concatenate([vector_field(x, forces), [float(controller.integral_rate(x[0:3] - target))]])

    return field


def sampled_closed_loop(step: Callable[[np.ndarray, np.ndarray], np.ndarray], controller: TeamController,
                        dt: float, target: Sequence[float] = (0.0, 0.0, 0.0)) -> Callable[[np.ndarray], np.ndarray]:
    """One control period z_k → z_{k+1}: ``step(x, forces)`` holds the forces over dt; ξ is
    integrated by forward Euler at the period, as the reference policies do."""
    target = np.asarray(target, dtype=np.float64)

    def period(z: np.ndarray) -> np.ndarray:
        x, xi = z[:-1], z[-1]
        forces = controller.force_from_state(x, target, integral=xi)
        return np.concatenate([step(x, forces), [xi + dt * float(controller.integral_rate(x[0:3] - target))]])

    return period


def closed_loop_jacobian(closed_loop: Callable[[np.ndarray], np.ndarray], equilibrium: Any, num_quads: int,
                         step: float = _FD_STEP) -> np.ndarray:
    """Bᵀ ∂F/∂z B at ``equilibrium`` (z = (x, ξ)), (7 + 4n, 7 + 4n) (with the attitude loop's r_i
    in x, 7 + 6n), by central differences."""
    z = np.asarray(equilibrium, dtype=np.float64)
    basis = tangent_basis(z[:-1], num_quads, extra=1)
    columns = [(closed_loop(z + step * b) - closed_loop(z - step * b)) / (2.0 * step) for b in basis.T]
    return basis.T @ np.stack(columns, axis=1)


def continuous_eigenvalues(jacobian: np.ndarray, dt: float | None = None) -> np.ndarray:
    """Eigenvalues sorted by real part: of J itself (dt None), or ``log(μ)/dt`` of a sampled
    map's Jacobian ∂z_{k+1}/∂z_k (dt its period)."""
    mu = np.linalg.eigvals(jacobian)
    s = mu if dt is None else np.log(mu.astype(complex)) / dt
    return s[np.lexsort((s.imag, s.real))]


def package_closed_loop(controller: TeamController, load_mass: float | None = None, dt: float | None = None,
                        substeps: int = 10, attitude_gains: Sequence[float] | None = None
                        ) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray]:
    """(closed-loop map, its equilibrium z*) of the package's own team model
    (:mod:`slungload_gym.team.model`) under ``controller``, for the true ``load_mass`` (default the
    controller's m̂): its vector field ``model.field`` (dt None), or one control period of
    ``model.advance`` (RK4 with ``substeps``, then the projection), forces held over the period.
    With ``attitude_gains`` (k̄_i of (21)) the state carries the thrust directions r_i, at the
    equilibrium along u_i*.

    With m ≠ m̂ the equilibrium's integral is ξ* with σ(k_i,z ξ*) = ĝ(m − m̂)/(Σ M̂_i + m̂) (E8 for
    the team); a ValueError says when that is beyond the integral's authority."""
    true_mass = controller.load_mass if load_mass is None else float(load_mass)
    gains = None if attitude_gains is None else tuple(float(k) for k in attitude_gains)
    physics = Physics(true_mass, tuple(controller.quad_masses), tuple(controller.cable_lengths), controller.gravity,
                      gains, None, None)
    constants = model.constants(physics)
    equilibrium = hover_equilibrium(controller.quad_masses, controller.cable_lengths, true_mass, controller.gravity,
                                    controller.formation)
    thrust_directions = equilibrium.forces / np.linalg.norm(equilibrium.forces, axis=1, keepdims=True)
    state = equilibrium.state if gains is None else np.concatenate([equilibrium.state, thrust_directions.ravel()])
    z_star = np.append(state, _equilibrium_integral(controller, true_mass))

    def forces(u: np.ndarray) -> list:
        return [tuple(row) for row in u]

    if dt is None:
        return closed_loop_field(lambda x, u: np.array(model.field(tuple(x), forces(u), constants)), controller), z_star
    return sampled_closed_loop(lambda x, u: np.array(model.advance(tuple(x), forces(u), constants, dt, substeps)),
                               controller, dt), z_star


def _equilibrium_integral(controller: TeamController, true_mass: float) -> float:
    gains = controller.gains
    needed = controller.gravity * (true_mass - controller.load_mass) / controller.total_mass
    if abs(needed) >= gains.sigma_i_z:
        raise ValueError(f"no equilibrium with the load at the target: the integral must supply {needed:+.4f} m/s², "
                         f"beyond its authority σ_i,z = {gains.sigma_i_z} m/s² (E8)")
    bound = gains.sigma_i_z
    return float(bound * needed / np.sqrt(bound * bound - needed * needed) / gains.ki_z)  # σ⁻¹, as E8
