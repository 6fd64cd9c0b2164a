"""Physics of the team model (slungload_gym.team.model), each checked against an independent
computation: a KKT solve of Newton's laws with the cables as holonomic constraints, integrated
by scipy's DOP853 at rtol 1e-12."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slungload_gym import _kernel as K
from slungload_gym.bodies import Physics, flatten, unflatten
from slungload_gym.team import model
from slungload_gym.team.workspace import CableWorkspace

G = 9.81
E3 = np.array([0.0, 0.0, 1.0])
# Unequal masses and lengths per team size (kg, m).
TEAMS = {
    1: ((1.442,), (0.9,), 0.145),
    2: ((1.2, 1.6), (0.8, 1.1), 0.5),
    3: ((1.0, 1.4, 1.8), (0.7, 0.9, 1.2), 0.6),
    4: ((0.9, 1.1, 1.3, 1.7), (0.6, 0.8, 1.0, 1.3), 0.8),
}


def physics(n, gains=None, load_force=None, quad_forces=None):
    masses, lengths, m = TEAMS[n]
    return Physics(m, masses, lengths, G, gains, load_force, quad_forces)


def kkt_accelerations(p, v, P, V, thrusts, masses, m, load_force, quad_forces):
    """Independent model: unknowns p̈, P̈_1…P̈_n, T_1…T_n; m p̈ − Σ T_j n_j = f_load − m g e3,
    M_i P̈_i + T_i n_i = u_i + f_i − M_i g e3, n_iᵀ(P̈_i − p̈) = −|V_i − v|²/|P_i − p|."""
    n = len(masses)
    size = 3 + 3 * n + n
    A = np.zeros((size, size))
    b = np.zeros(size)
    A[0:3, 0:3] = m * np.eye(3)
    b[0:3] = load_force - m * G * E3
    for i in range(n):
        d = P[i] - p
        length = np.linalg.norm(d)
        ni = d / length
        rows = slice(3 + 3 * i, 6 + 3 * i)
        t = 3 + 3 * n + i
        A[0:3, t] = -ni
        A[rows, rows] = masses[i] * np.eye(3)
        A[rows, t] = ni
        b[rows] = thrusts[i] + quad_forces[i] - masses[i] * G * E3
        A[t, 0:3] = -ni
        A[t, rows] = ni
        w = V[i] - v
        b[t] = -np.dot(w, w) / length
    sol = np.linalg.solve(A, b)
    return sol[0:3], sol[3:3 + 3 * n].reshape(n, 3), sol[3 + 3 * n:]


def reference_rhs(masses, m, u, gains, load_force, quad_forces):
    n = len(masses)
    lagged = gains is not None

    def rhs(_t, x):
        p, v = x[0:3], x[3:6]
        P = x[6:6 + 3 * n].reshape(n, 3)
        V = x[6 + 3 * n:6 + 6 * n].reshape(n, 3)
        if lagged:
            r = x[6 + 6 * n:].reshape(n, 3)
            thrusts = np.array([np.dot(u[i], r[i]) * r[i] for i in range(n)])  # (21): (uᵀr)r
        else:
            thrusts = u
        a, A, _ = kkt_accelerations(p, v, P, V, thrusts, masses, m, load_force, quad_forces)
        out = [v, a, V.ravel(), A.ravel()]
        if lagged:
            rdot = [gains[i] * (u[i] - np.dot(u[i], r[i]) * r[i]) / np.linalg.norm(u[i]) for i in range(n)]
            out.append(np.ravel(rdot))
        return np.concatenate(out)

    return rhs


def start_state(rng, n, lagged=False):
    """A state on the n-cable manifold: cables within 35° of the vertical, random velocities
    with the radial parts removed."""
    masses, lengths, m = TEAMS[n]
    p = rng.normal(size=3)
    v = 0.5 * rng.normal(size=3)
    P, V = [], []
    for i in range(n):
        tilt = rng.uniform(0.1, 0.6)
        azimuth = 2 * np.pi * i / n + rng.uniform(-0.3, 0.3)
        ni = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])
        w = 0.5 * rng.normal(size=3)
        w -= np.dot(w, ni) * ni
        P.append(p + lengths[i] * ni)
        V.append(v + w)
    parts = [p, v, np.ravel(P), np.ravel(V)]
    if lagged:
        r = rng.normal(size=(n, 3)) * 0.1 + E3
        parts.append((r / np.linalg.norm(r, axis=1, keepdims=True)).ravel())
    return np.concatenate(parts)


def hover_forces(rng, n, k):
    """Held forces for k periods: each quadrotor's weight share plus a varying part (N)."""
    masses, _, m = TEAMS[n]
    base = np.array([(M + m / n) * G * E3 for M in masses])
    t = np.arange(k)[:, None, None] * 0.02
    return base + 1.5 * np.sin(3.0 * t + rng.uniform(0, 6, size=(1, n, 3))) + 0.3 * rng.normal(size=(k, n, 3))


def as_components(u):
    return tuple(tuple(float(c) for c in ui) for ui in u)


def cable_residuals(x, n):
    lengths = TEAMS[n][1]
    p, v = x[0:3], x[3:6]
    out_len, out_vel = [], []
    for i in range(n):
        d = x[6 + 3 * i:9 + 3 * i] - p
        w = x[6 + 3 * n + 3 * i:9 + 3 * n + 3 * i] - v
        out_len.append(np.linalg.norm(d) - lengths[i])
        out_vel.append(np.dot(d, w))
    return np.array(out_len), np.array(out_vel)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_matches_dop853_with_unequal_masses_and_varying_forces(n):
    rng = np.random.default_rng(n)
    masses, _, m = TEAMS[n]
    wind = np.array([0.3, -0.2, 0.1])
    quad_wind = [rng.normal(size=3) * 0.2 for _ in range(n)]
    c = model.constants(physics(n, load_force=tuple(wind), quad_forces=tuple(tuple(f) for f in quad_wind)))
    x = start_state(rng, n)
    forces = hover_forces(rng, n, 25)
    state = tuple(x.tolist())
    worst = 0.0
    for u in forces:
        sol = solve_ivp(reference_rhs(masses, m, u, None, wind, quad_wind), (0.0, 0.02), x, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        state = model.advance(state, as_components(u), c, 0.02, 3)
        worst = max(worst, np.max(np.abs(np.array(state) - x)))
        lengths, velocities = cable_residuals(np.array(state), n)
        assert np.max(np.abs(lengths)) <= 1e-12 and np.max(np.abs(velocities)) <= 1e-12
    assert worst <= 1e-6


def test_matches_dop853_with_attitude_loop():
    n = 3
    rng = np.random.default_rng(7)
    masses, _, m = TEAMS[n]
    gains = (4.0, 6.0, 9.0)
    c = model.constants(physics(n, gains=gains))
    x = start_state(rng, n, lagged=True)
    state = tuple(x.tolist())
    for u in hover_forces(rng, n, 20):
        sol = solve_ivp(reference_rhs(masses, m, u, gains, np.zeros(3), np.zeros((n, 3))), (0.0, 0.02), x,
                        method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        state = model.advance(state, as_components(u), c, 0.02, 3)
        assert np.max(np.abs(np.array(state) - x)) <= 1e-6
        assert np.allclose(np.linalg.norm(np.array(state[6 + 6 * n:]).reshape(n, 3), axis=1), 1.0, atol=1e-14)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_tensions_solve_the_kkt_system(n):
    rng = np.random.default_rng(10 + n)
    masses, _, m = TEAMS[n]
    c = model.constants(physics(n))
    x = start_state(rng, n)
    u = hover_forces(rng, n, 1)[0]
    p, v = x[0:3], x[3:6]
    P, V = x[6:6 + 3 * n].reshape(n, 3), x[6 + 3 * n:].reshape(n, 3)
    a, A, T = kkt_accelerations(p, v, P, V, u, masses, m, np.zeros(3), np.zeros((n, 3)))
    assert np.allclose(model.tensions(tuple(x), as_components(u), c), T, rtol=1e-12, atol=1e-12)
    derivative = np.array(model.field(tuple(x), as_components(u), c))
    assert np.allclose(derivative[3:6], a, atol=1e-12) and np.allclose(derivative[6 + 3 * n:], A.ravel(), atol=1e-12)


def test_one_quadrotor_is_the_single_env_kernel():
    """n = 1: the E1 tension and the period (split, lag) of the single env's kernel."""
    rng = np.random.default_rng(3)
    M, L, m = 1.442, 0.9, 0.145
    wind, quad_wind = (0.2, -0.1, 0.05), (0.1, 0.3, -0.2)
    c = model.constants(Physics(m, (M,), (L,), G, None, wind, (quad_wind,)))
    x = start_state(rng, 1)
    u = tuple(hover_forces(rng, 1, 1)[0, 0].tolist())
    single_physics = Physics(m, (M,), (L,), G, None, wind, (quad_wind,))
    T_single = K.tension(tuple(x[6:9] - x[0:3]), tuple(x[9:12] - x[3:6]),
                         (u[0] + quad_wind[0], u[1] + quad_wind[1], u[2] + quad_wind[2]), single_physics)[3]
    assert abs(model.tensions(tuple(x), (u,), c)[0] - T_single) <= 1e-12 * abs(T_single)
    single, team = tuple(x.tolist()), tuple(x.tolist())
    for _ in range(200):
        single = flatten(K.advance_taut(unflatten(single), u, single_physics, 0.02, 3))
        team = model.advance(team, (u,), c, 0.02, 3)
    assert np.max(np.abs(np.array(single) - np.array(team))) <= 1e-12
    c_lag = model.constants(Physics(m, (M,), (L,), G, (5.0,), wind, (quad_wind,)))
    x = start_state(rng, 1, lagged=True)
    single, team = tuple(x.tolist()), tuple(x.tolist())
    for _ in range(200):
        single = flatten(K.advance_taut(unflatten(single), u, single_physics._replace(attitude_gains=(5.0,)), 0.02, 3))
        team = model.advance(team, (u,), c_lag, 0.02, 3)
    assert np.max(np.abs(np.array(single) - np.array(team))) <= 1e-12


def total_momentum(x, n):
    masses, _, m = TEAMS[n]
    V = x[6 + 3 * n:6 + 6 * n].reshape(n, 3)
    return m * x[3:6] + np.sum(np.array(masses)[:, None] * V, axis=0)


def total_energy(x, n):
    masses, _, m = TEAMS[n]
    P = x[6:6 + 3 * n].reshape(n, 3)
    V = x[6 + 3 * n:6 + 6 * n].reshape(n, 3)
    Ms = np.array(masses)
    return (0.5 * m * x[3:6] @ x[3:6] + 0.5 * np.sum(Ms * np.sum(V * V, axis=1)) + G * (m * x[2] + Ms @ P[:, 2]))


@pytest.mark.parametrize("n", [2, 3, 4])
def test_momentum_and_energy_follow_the_inputs(n):
    """No external force: the momentum changes by exactly Σ(u_i − M_i g e3) − m g e3 per unit
    time, and the energy by the input work Σ u_iᵀ∫V_i dt = Σ u_iᵀ(P_i(t_{k+1}) − P_i(t_k)) (held
    forces)."""
    rng = np.random.default_rng(20 + n)
    masses, _, m = TEAMS[n]
    total = m + sum(masses)
    c = model.constants(physics(n))
    x = start_state(rng, n)
    state = tuple(x.tolist())
    momentum = total_momentum(x, n)
    energy0 = total_energy(x, n)
    work = 0.0
    for u in hover_forces(rng, n, 100):
        new = model.advance(state, as_components(u), c, 0.02, 3)
        dP = (np.array(new[6:6 + 3 * n]) - np.array(state[6:6 + 3 * n])).reshape(n, 3)
        work += float(np.sum(u * dP))
        momentum = momentum + (u.sum(axis=0) - total * G * E3) * 0.02
        state = new
    x = np.array(state)
    assert np.max(np.abs(total_momentum(x, n) - momentum)) <= 1e-12 * max(1.0, np.max(np.abs(momentum)))
    change = total_energy(x, n) - energy0
    assert abs(change - work) <= 1e-9 * abs(work)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_projection_keeps_momentum_and_reaches_the_manifold(n):
    rng = np.random.default_rng(30 + n)
    masses, _, m = TEAMS[n]
    c = model.constants(physics(n))
    x = start_state(rng, n) + 1e-4 * rng.normal(size=6 + 6 * n)  # off Ω by about 1e-4
    y = np.array(model.project(tuple(x), c))
    lengths, velocities = cable_residuals(y, n)
    assert np.max(np.abs(lengths)) <= 1e-7 and np.max(np.abs(velocities)) <= 1e-12  # Gauss–Newton: O(gap²)
    twice = np.array(model.project(tuple(y), c))  # quadratic convergence: the second step reaches rounding
    assert np.max(np.abs(cable_residuals(twice, n)[0])) <= 1e-14
    assert np.allclose(total_momentum(y, n), total_momentum(x, n), atol=1e-13)
    Ms = np.array(masses)
    com = lambda s: (m * s[0:3] + Ms @ s[6:6 + 3 * n].reshape(n, 3)) / (m + Ms.sum())  # noqa: E731
    assert np.allclose(com(y), com(x), atol=1e-14)
    z = start_state(rng, n)  # a state on Ω is a fixed point
    assert np.max(np.abs(np.array(model.project(tuple(z), c)) - z)) <= 1e-14


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("per_row_mass", [False, True])
def test_numpy_workspace_replays_the_component_code_bitwise(n, per_row_mass):
    """The vector env's recorded calls (team.workspace.CableWorkspace: the RK4, the projection,
    the tensions) are the component code's operations in its order: the periods and tensions
    agree bit for bit, with wind, per-row load masses (rows of constants) and states off Ω."""
    rng = np.random.default_rng(60 + n)
    rows = 7
    masses, lengths, m = TEAMS[n]
    load_mass = m * (1.0 + 0.5 * rng.uniform(size=rows)) if per_row_mass else m
    c = model.constants(Physics(load_mass, masses, lengths, G, None, (0.2, -0.1, 0.05),
                                tuple((0.1 * i, 0.0, -0.05) for i in range(n))))
    x = np.stack([start_state(rng, n) + 1e-3 * rng.normal(size=6 + 6 * n) for _ in range(rows)], axis=1)
    u = hover_forces(rng, n, rows).transpose(1, 2, 0)  # (n, 3, rows)
    forces = tuple(tuple(u[i, k] for k in range(3)) for i in range(n))
    workspace = CableWorkspace(n, rows)
    for substeps in (3, 1, 3):  # a second recorded program, then the first one replayed
        expected = np.array(model.advance(tuple(x), forces, c, 0.02, substeps))
        got = np.array(model.advance(tuple(x), forces, c, 0.02, substeps, workspace=workspace))
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(workspace.replay(model.tensions, tuple(x), forces, c),
                                      model.tensions(tuple(x), forces, c))  # the observation's tensions
        x = expected


def test_solve_spd_matches_numpy():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 5):
        B = rng.normal(size=(n, n))
        A = B @ B.T + n * np.eye(n)
        b = rng.normal(size=n)
        x = model.solve_spd(A.tolist(), b.tolist())
        assert np.allclose(x, np.linalg.solve(A, b), rtol=1e-13, atol=1e-14)


def test_bad_physics_names_the_mismatch():
    with pytest.raises(ValueError, match="quad_masses and cable_lengths"):
        model.constants(Physics(0.1, (1.0, 1.0), (1.0,), G, None, None, None))
