"""The team model (issue 22): n quadrotors carry one point load on taut massless cables.

Load of mass m at p (velocity v); quadrotor i = 1…n of mass M_i at P_i (velocity V_i), on a
cable of length L_i; d_i = P_i − p, n_i = d_i/L_i, w_i = V_i − v. With u_i the thrust of
quadrotor i, f_i the external force on it (wind) and f_load the one on the load:

    m v̇ = Σ_j T_j n_j − m g e3 + f_load,        M_i V̇_i = u_i − T_i n_i − M_i g e3 + f_i.

Differentiating |d_i|² = L_i² twice gives d_iᵀw_i = 0 and |w_i|² + d_iᵀẇ_i = 0, with
ẇ_i = q_i − T_i n_i/M_i − (Σ_j T_j n_j)/m and q_i = (u_i + f_i)/M_i − f_load/m. So the tensions
solve the symmetric positive definite system

    A T = b,   A_ij = δ_ij/M_i + n_iᵀn_j/m,   b_i = n_iᵀq_i + |w_i|²/L_i,

(on Ω the diagonal is 1/M_i + 1/m, written so). With n = 1 this is T = M m/(M + m)·(qᵀn +
|w|²/L), the single env's (6) as corrected by E1. The solve is an LDLᵀ factorisation written
with plain arithmetic (:func:`solve_spd`), so the same code runs on Python floats, (N,) numpy
rows and (N,) torch tensors (differentiable, compilable).

A state is the flat tuple of :func:`slungload_gym.bodies.flatten`'s layout
(p, v, P_1 … P_n, V_1 … V_n[, r_1 … r_n]) of components; forces are tuples of n 3-tuples.

One control period (:func:`advance`): without the attitude loop the state is split, by a linear
change of variables, into the centre of mass (its acceleration (Σ(u_i + f_i) + f_load)/(m + ΣM_i)
− g e3 is constant over the period, advanced exactly) and the cable vectors (d_i, w_i), which
RK4 integrates (the same RK4 as on the full state up to rounding, as in the single env). With
the attitude loop (21) per quadrotor the thrust is (u_iᵀr_i)r_i and ṙ_i = k̄_i Π(r_i)u_i/|u_i|:
the package's generic RK4 runs on the full state. Then :func:`project` returns to the
n-cable manifold Ω (|d_i| = L_i, d_iᵀw_i = 0), keeping the centre of mass and the total
momentum.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

from .._kernel import advance_centre_of_mass, rk4_step, sqrt
from ..bodies import Physics, state_size
from .linalg import solve_spd

__all__ = ["TeamConstants", "constants", "solve_spd", "tensions", "cable_accelerations", "field", "advance",
           "project", "to_relative", "from_relative", "delivered_thrusts", "formation_directions",
           "formation_angles", "advance_array"]


class TeamConstants(NamedTuple):
    """What the step reads of :class:`~slungload_gym.bodies.Physics`, with the reciprocals
    precomputed (components: floats, or (N,) rows where a parameter varies per episode)."""

    num_quads: int
    quad_masses: tuple  # M_i [kg]
    load_mass: Any  # m [kg]
    cable_lengths: tuple  # L_i [m]
    inv_quad_masses: tuple  # 1/M_i
    inv_load_mass: Any  # 1/m
    inv_lengths: tuple  # 1/L_i
    total_mass: Any  # m + ΣM_i
    quad_shares: tuple  # M_i/(m + ΣM_i): where the centre of mass sits along the cables
    mass_ratios: tuple  # m/M_i
    unit_diagonal: tuple  # m/M_i + 1, the diagonal of m·A on Ω (the projection's system)
    scaled_diagonal: tuple  # L_i²(m/M_i + 1), the diagonal of the tension system in σ = T/(m L)
    tension_scales: tuple  # m L_i: T_i = m L_i σ_i
    gravity: float
    attitude_gains: tuple | None  # k̄_i of (21), None without the lag
    load_force: tuple | None  # f_load, None for none
    quad_forces: tuple | None  # (f_1, …), None for none


def constants(physics: Physics) -> TeamConstants:
    """The :class:`TeamConstants` of a :class:`~slungload_gym.bodies.Physics` bundle."""
    masses = tuple(physics.quad_masses)
    lengths = tuple(physics.cable_lengths)
    if len(masses) != len(lengths) or not masses:
        raise ValueError(f"quad_masses and cable_lengths must have the same length n >= 1, got {len(masses)} "
                         f"and {len(lengths)}")
    m = physics.load_mass
    total = m + sum(masses)
    gains = None if physics.attitude_gains is None else tuple(physics.attitude_gains)
    inv_m = 1.0 / m
    ratios = tuple(m / M for M in masses)
    return TeamConstants(len(masses), masses, m, lengths, tuple(1.0 / M for M in masses), inv_m,
                         tuple(1.0 / L for L in lengths), total, tuple(M / total for M in masses), ratios,
                         tuple(r + 1.0 for r in ratios), tuple(L * L * (r + 1.0) for r, L in zip(ratios, lengths)),
                         tuple(m * L for L in lengths),
                         physics.gravity, gains, physics.load_force,
                         None if physics.quad_forces is None else tuple(physics.quad_forces))


def _coupling_matrix(directions: Sequence[tuple], c: TeamConstants) -> list:
    """m·A, A_ij = δ_ij/M_i + n_iᵀn_j/m: n_iᵀn_j (lower triangle; the diagonal as on Ω: m/M_i + 1)."""
    rows = []
    for i, ni in enumerate(directions):
        rows.append([ni[0] * nj[0] + ni[1] * nj[1] + ni[2] * nj[2] for nj in directions[:i]] + [c.unit_diagonal[i]])
    return rows


def _scaled_tensions(q: Sequence[tuple], d: Sequence[tuple], w: Sequence[tuple], c: TeamConstants) -> tuple:
    """The scaled tensions σ_i = T_i/(m L_i) (T_i = ``c.tension_scales[i]``·σ_i) at the cable
    vectors d_i, w_i under the inputs q_i.

    Solved for σ (so that d_i serves for n_i·L_i and no 1/m enters the matrix: fewer
    operations): the system A T = b multiplied by m L_i on both sides reads Σ_j (δ_ij L_i² m/M_i
    + d_iᵀd_j) σ_j = d_iᵀq_i + |w_i|² (its diagonal as on Ω: L_i²(m/M_i + 1))."""
    b = [qi[0] * di[0] + qi[1] * di[1] + qi[2] * di[2] + (wi[0] * wi[0] + wi[1] * wi[1] + wi[2] * wi[2])
         for qi, di, wi in zip(q, d, w)]
    rows = []
    for i, di in enumerate(d):
        rows.append([di[0] * dj[0] + di[1] * dj[1] + di[2] * dj[2] for dj in d[:i]] + [c.scaled_diagonal[i]])
    return solve_spd(rows, b)


def _accelerations(q: Sequence[tuple], d: Sequence[tuple], w: Sequence[tuple], c: TeamConstants
                   ) -> tuple[list, tuple, tuple]:
    """(ẇ_i, σ, F/m): the cable vectors' accelerations ẇ_i = q_i − T_i n_i/M_i − F/m, the
    scaled tensions σ_i of :func:`_scaled_tensions` and the cables' pull on the load over its
    mass F/m = Σ_j σ_j d_j."""
    sigma = _scaled_tensions(q, d, w, c)
    Fm = [sigma[0] * d[0][0], sigma[0] * d[0][1], sigma[0] * d[0][2]]
    for si, di in zip(sigma[1:], d[1:]):
        Fm = [Fm[0] + si * di[0], Fm[1] + si * di[1], Fm[2] + si * di[2]]
    acc = []
    for qi, di, si, ratio in zip(q, d, sigma, c.mass_ratios):
        s = si * ratio  # T_i/(M_i L_i)
        acc.append((qi[0] - s * di[0] - Fm[0], qi[1] - s * di[1] - Fm[1], qi[2] - s * di[2] - Fm[2]))
    return acc, sigma, tuple(Fm)


def _tensions_of(sigma: Sequence[Any], c: TeamConstants) -> tuple:
    return tuple(si * scale for si, scale in zip(sigma, c.tension_scales))


def _cable_inputs(thrusts: Sequence[tuple], c: TeamConstants) -> list:
    """q_i = (u_i + f_i)/M_i − f_load/m, the cable law's input."""
    if c.quad_forces is not None:
        thrusts = [(u[0] + f[0], u[1] + f[1], u[2] + f[2]) for u, f in zip(thrusts, c.quad_forces)]
    q = [(u[0] * inv_M, u[1] * inv_M, u[2] * inv_M) for u, inv_M in zip(thrusts, c.inv_quad_masses)]
    if c.load_force is not None:
        fm = [f * c.inv_load_mass for f in c.load_force]
        q = [(qi[0] - fm[0], qi[1] - fm[1], qi[2] - fm[2]) for qi in q]
    return q


def _cable_vectors(x: Sequence[Any], n: int) -> tuple[list, list]:
    d = [(x[6 + 3 * i] - x[0], x[7 + 3 * i] - x[1], x[8 + 3 * i] - x[2]) for i in range(n)]
    o = 6 + 3 * n
    w = [(x[o + 3 * i] - x[3], x[o + 1 + 3 * i] - x[4], x[o + 2 + 3 * i] - x[5]) for i in range(n)]
    return d, w


def tensions(x: Sequence[Any], thrusts: Sequence[tuple], c: TeamConstants) -> tuple:
    """The cable tensions T_i (A T = b above) at state x under the delivered thrusts u_i (the
    wind of ``c`` added) [N]."""
    d, w = _cable_vectors(x, c.num_quads)
    return _tensions_of(_scaled_tensions(_cable_inputs(thrusts, c), d, w, c), c)


def cable_accelerations(x: Sequence[Any], thrusts: Sequence[tuple], c: TeamConstants) -> tuple[list, tuple]:
    """(ẇ_i, T): the relative accelerations V̇_i − v̇ and the tensions at x."""
    d, w = _cable_vectors(x, c.num_quads)
    acc, sigma, _ = _accelerations(_cable_inputs(thrusts, c), d, w, c)
    return acc, _tensions_of(sigma, c)


def _is_one(eta: Any) -> bool:
    """Whether η is the Python 1.0 of no battery drain (rows and tensors are never tested)."""
    return isinstance(eta, float) and eta == 1.0


def delivered_thrusts(x: Sequence[Any], u: Sequence[tuple], c: TeamConstants, eta: Any = 1.0) -> list:
    """The thrusts the quadrotors deliver under the held commands u_i: η·u_i, along r_i as
    (η u_iᵀr_i)r_i of (21) with the attitude loop (the wind is not included)."""
    n = c.num_quads
    if c.attitude_gains is None:
        return list(u) if _is_one(eta) else [(eta * ui[0], eta * ui[1], eta * ui[2]) for ui in u]
    o = 6 + 6 * n
    out = []
    for i, ui in enumerate(u):
        rx, ry, rz = x[o + 3 * i], x[o + 1 + 3 * i], x[o + 2 + 3 * i]
        along = eta * (ui[0] * rx + ui[1] * ry + ui[2] * rz)
        out.append((along * rx, along * ry, along * rz))
    return out


def _relative_field(z: Sequence[Any], q: Sequence[tuple], c: TeamConstants) -> tuple:
    """ż of the cable vectors z = (d_1 … d_n, w_1 … w_n) under the constant inputs q_i."""
    acc = _accelerations(q, *_split_cables(z, c.num_quads), c)[0]
    return tuple(z[3 * c.num_quads:]) + tuple(a for ai in acc for a in ai)


def field(x: Sequence[Any], u: Sequence[tuple], c: TeamConstants) -> tuple:
    """The full vector field ẋ (the layout of x), under the held commands u_i: the equations
    above, and (21) per quadrotor with the attitude loop (thrust (u_iᵀr_i)r_i)."""
    n, g = c.num_quads, c.gravity
    thrusts = delivered_thrusts(x, u, c)
    d, w = _cable_vectors(x, n)
    acc, _, load_acc = _accelerations(_cable_inputs(thrusts, c), d, w, c)
    load_acc = list(load_acc)
    if c.load_force is not None:
        load_acc = [load_acc[k] + c.load_force[k] * c.inv_load_mass for k in range(3)]
    load_acc[2] = load_acc[2] - g
    out = tuple(x[3:6]) + tuple(load_acc) + tuple(x[6 + 3 * n:6 + 6 * n])
    out = out + tuple(load_acc[k] + ai[k] for ai in acc for k in range(3))  # V̇_i = v̇ + ẇ_i
    if c.attitude_gains is None:
        return out
    o = 6 + 6 * n
    for i, ui in enumerate(u):
        r = x[o + 3 * i:o + 3 * i + 3]
        along = ui[0] * r[0] + ui[1] * r[1] + ui[2] * r[2]
        gain = c.attitude_gains[i] / sqrt(ui[0] * ui[0] + ui[1] * ui[1] + ui[2] * ui[2])
        out = out + tuple(gain * (ui[k] - along * r[k]) for k in range(3))  # k̄ Π(r)u/|u| of (21)
    return out


def to_relative(x: Sequence[Any], c: TeamConstants) -> tuple[tuple, tuple, list, list]:
    """(centre of mass, its velocity, d_i, w_i) of a state."""
    n = c.num_quads
    d, w = _cable_vectors(x, n)
    com = [x[k] for k in range(3)]
    com_v = [x[3 + k] for k in range(3)]
    for share, di, wi in zip(c.quad_shares, d, w):
        com = [com[k] + share * di[k] for k in range(3)]
        com_v = [com_v[k] + share * wi[k] for k in range(3)]
    return tuple(com), tuple(com_v), d, w


def from_relative(com: Sequence[Any], com_v: Sequence[Any], d: Sequence[tuple], w: Sequence[tuple],
                  c: TeamConstants) -> tuple:
    """The state (p, v, P_i, V_i) of the centre of mass, its velocity and the cable vectors:
    p = c − Σ M_i d_i/(m + ΣM_i), P_i = p + d_i."""
    p, v = list(com), list(com_v)
    for share, di, wi in zip(c.quad_shares, d, w):
        p = [p[k] - share * di[k] for k in range(3)]
        v = [v[k] - share * wi[k] for k in range(3)]
    P = tuple(p[k] + di[k] for di in d for k in range(3))
    V = tuple(v[k] + wi[k] for wi in w for k in range(3))
    return tuple(p) + tuple(v) + P + V


def _mass_weighted_move(directions: Sequence[tuple], residuals: Sequence[Any], c: TeamConstants) -> list:
    """The change of the cable vectors δd_i = λ_i n_i/M_i + Σ_j λ_j n_j/m with A λ = residuals:
    the mass-weighted (M⁻¹Jᵀλ) move that makes n_iᵀδd_i = residual_i and keeps the momentum
    (Σ M_i δP_i + m δp = 0). Solved for μ = λ/m (m·A μ = residuals): δd_i = μ_i (m/M_i) n_i + Σ_j μ_j n_j."""
    mu = solve_spd(_coupling_matrix(directions, c), residuals)
    pull = [mu[0] * directions[0][0], mu[0] * directions[0][1], mu[0] * directions[0][2]]
    for mi, ni in zip(mu[1:], directions[1:]):
        pull = [pull[0] + mi * ni[0], pull[1] + mi * ni[1], pull[2] + mi * ni[2]]
    out = []
    for mi, ni, ratio in zip(mu, directions, c.mass_ratios):
        s = mi * ratio
        out.append((s * ni[0] + pull[0], s * ni[1] + pull[1], s * ni[2] + pull[2]))
    return out


def _unit(v: Sequence[Any]) -> tuple:
    squared = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    inv = 1.0 / sqrt(squared) + 0.0 * squared  # NaN, not 0, where |v|² overflows (the finite guard ends it)
    return (v[0] * inv, v[1] * inv, v[2] * inv)


def _project_relative(d: Sequence[tuple], w: Sequence[tuple], c: TeamConstants) -> tuple[list, list]:
    """The cable vectors returned to Ω (see :func:`project`)."""
    unit, gaps = [], []
    for di, L in zip(d, c.cable_lengths):
        # + 0·|d|²: a blown-up step whose |d|² overflows gives NaN (the finite guard ends it)
        squared = di[0] * di[0] + di[1] * di[1] + di[2] * di[2]
        length = sqrt(squared)
        inv = 1.0 / length + 0.0 * squared
        unit.append((di[0] * inv, di[1] * inv, di[2] * inv))
        gaps.append(L - length)
    if c.num_quads == 1:  # the single env's projection: d rescaled to length L (exact)
        L = c.cable_lengths[0]
        d = [(L * unit[0][0], L * unit[0][1], L * unit[0][2])]
    else:  # one Gauss–Newton step of the mass-weighted closest point (residual O(gap²/L))
        move = _mass_weighted_move(unit, gaps, c)
        d = [(di[0] + mi[0], di[1] + mi[1], di[2] + mi[2]) for di, mi in zip(d, move)]
    if c.num_quads == 1:
        directions = [(di[0] * inv_L, di[1] * inv_L, di[2] * inv_L) for di, inv_L in zip(d, c.inv_lengths)]
    else:  # unit vectors: the matrix of the move is then exactly A, and d_iᵀw_i = 0 to rounding
        directions = [_unit(di) for di in d]
    radial = [-(ni[0] * wi[0] + ni[1] * wi[1] + ni[2] * wi[2]) for ni, wi in zip(directions, w)]
    if c.num_quads == 1:
        n0 = directions[0]
        w = [(w[0][0] + radial[0] * n0[0], w[0][1] + radial[0] * n0[1], w[0][2] + radial[0] * n0[2])]
    else:
        move = _mass_weighted_move(directions, radial, c)
        w = [(wi[0] + mi[0], wi[1] + mi[1], wi[2] + mi[2]) for wi, mi in zip(w, move)]
    return d, w


def _normalised_directions(x: Sequence[Any], n: int) -> tuple:
    o = 6 + 6 * n
    out = ()
    for i in range(n):
        rx, ry, rz = x[o + 3 * i], x[o + 1 + 3 * i], x[o + 2 + 3 * i]
        squared = rx * rx + ry * ry + rz * rz
        inv = 1.0 / sqrt(squared) + 0.0 * squared  # NaN on overflow, as above
        out = out + (rx * inv, ry * inv, rz * inv)
    return out


def project(x: Sequence[Any], c: TeamConstants) -> tuple:
    """The return to the n-cable manifold Ω that keeps the centre of mass and the total
    momentum: the mass-weighted (kinetic-metric) closest point, M⁻¹Jᵀλ for the constraints
    |d_i| = L_i and then d_iᵀw_i = 0 (linear in the velocities: exact). For n = 1 it is the
    single env's projection (d rescaled to L about the centre of mass, the radial part of w
    removed); r_i are renormalised."""
    com, com_v, d, w = to_relative(x, c)
    d, w = _project_relative(d, w, c)
    out = from_relative(com, com_v, d, w, c)
    if c.attitude_gains is not None:
        out = out + _normalised_directions(x, c.num_quads)
    return out


def advance(x: Sequence[Any], u: Sequence[tuple], c: TeamConstants, dt: float, substeps: int, eta: Any = 1.0,
            project_back: bool = True, workspace: Any = None) -> tuple:
    """One control period under the held commands u_i (delivered as η·u_i): ``substeps`` RK4
    steps, then :func:`project` (see the module docstring). ``workspace``: a
    :class:`~slungload_gym.team.workspace.CableWorkspace` of the rows' shape (numpy rows only),
    which replays the cable vectors' RK4 and the projection as recorded calls on its buffers."""
    n = c.num_quads
    if len(x) != state_size(n, c.attitude_gains is not None):
        raise ValueError(f"state must have {state_size(n, c.attitude_gains is not None)} components, got {len(x)}")
    h = dt / substeps
    if c.attitude_gains is not None:
        u_eta = u if _is_one(eta) else [(eta * ui[0], eta * ui[1], eta * ui[2]) for ui in u]
        for _ in range(substeps):
            x = rk4_step(x, h, field, (u_eta, c))
        return project(x, c) if project_back else tuple(x)
    thrusts = delivered_thrusts(x, u, c, eta)
    q = _cable_inputs(thrusts, c)
    total_force = [0.0, 0.0, 0.0] if c.load_force is None else list(c.load_force)
    forces = thrusts if c.quad_forces is None else [(t[0] + f[0], t[1] + f[1], t[2] + f[2])
                                                   for t, f in zip(thrusts, c.quad_forces)]
    for fi in forces:
        total_force = [total_force[k] + fi[k] for k in range(3)]
    inv_total = 1.0 / c.total_mass
    com_acc = (total_force[0] * inv_total, total_force[1] * inv_total, total_force[2] * inv_total - c.gravity)
    com, com_v, d, w = to_relative(x, c)
    com, com_v = advance_centre_of_mass(com, com_v, com_acc, dt)  # exact under constant acceleration
    if workspace is not None:  # the numpy engine: the same calls, replayed on its buffers (bitwise equal)
        d, w = workspace.rk4(d, w, q, c, h, substeps)
        if project_back:  # the projection's calls replayed too (no temporaries)
            d, w = _split_cables(workspace.replay(_project_relative, d, w, c), n)
        return from_relative(com, com_v, d, w, c)
    z = tuple(a for di in d for a in di) + tuple(a for wi in w for a in wi)
    for _ in range(substeps):
        z = rk4_step(z, h, _relative_field, (q, c))
    d, w = _split_cables(z, n)
    if project_back:
        d, w = _project_relative(d, w, c)
    return from_relative(com, com_v, d, w, c)


def _split_cables(z: Sequence[Any], n: int) -> tuple[list, list]:
    """(d_i, w_i) of the flat cable vectors z = (d_1 … d_n, w_1 … w_n)."""
    return ([tuple(z[3 * i:3 * i + 3]) for i in range(n)], [tuple(z[3 * n + 3 * i:3 * n + 3 * i + 3])
                                                             for i in range(n)])


def formation_directions(num_quads: int, angle: float) -> tuple:
    """The symmetric formation's cable directions n_i: at ``angle`` [rad] from the vertical,
    azimuths 2πi/n (quadrotor 1 in the x–z plane); n = 1 hangs vertically."""
    if num_quads == 1:
        return ((0.0, 0.0, 1.0),)
    s, co = math.sin(angle), math.cos(angle)
    return tuple((s * math.cos(2.0 * math.pi * i / num_quads), s * math.sin(2.0 * math.pi * i / num_quads), co)
                 for i in range(num_quads))


def formation_angles(directions: Sequence[Sequence[float]]) -> tuple:
    """(φ_i, θ_i) of the chart (8) (E2: φ = −arcsin n_y, θ = atan2(n_x, n_z)) of each direction."""
    return tuple((-math.asin(n[1]), math.atan2(n[0], n[2])) for n in directions)


def advance_array(x: Any, u: Any, physics: Physics, dt: float, substeps: int = 3, eta: float = 1.0) -> Any:
    """Batched numpy convenience over :func:`advance`: states (..., dim) in the flat layout and
    held commands (..., n, 3) [N] -> the states after one period (..., dim)."""
    import numpy as np

    c = constants(physics)
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    if u.shape[-2:] != (c.num_quads, 3):
        raise ValueError(f"forces must have trailing shape ({c.num_quads}, 3), got {u.shape}")
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-2])
    x = np.broadcast_to(x, shape + x.shape[-1:]).reshape(-1, x.shape[-1])
    u = np.broadcast_to(u, shape + u.shape[-2:]).reshape(-1, c.num_quads, 3)
    forces = tuple(tuple(u[:, i, k] for k in range(3)) for i in range(c.num_quads))
    out = advance(tuple(x.T), forces, c, dt, substeps, eta)
    return np.stack(np.broadcast_arrays(*out), axis=-1).reshape(shape + (len(out),))
