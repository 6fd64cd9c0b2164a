"""The reference team controller (issue 22) and its analysis, against an independent model.

The team model is written here from the equations of issue 22, not from the package:

    m v̇ = Σ T_j n_j − m g e3,   M_i V̇_i = u_i − T_i n_i − M_i g e3,
    A T = b,  A_ij = δ_ij/M_i + n_iᵀn_j/m,  b_i = n_iᵀ u_i/M_i + |w_i|²/L_i

(from differentiating |P_i − p|² = L_i² twice), and the closed loops are integrated with scipy's
solve_ivp (DOP853). Every closed-loop target is a property of the physics (the load reaches the
target, every tension stays positive, every cable keeps its length), not a number copied from
a run.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slungload_gym.analysis import eigenvalues as single_eigenvalues
from slungload_gym.control import PaperController, PaperGains
from slungload_gym.dynamics import SlungLoadParams
from slungload_gym.tasks import SQUARE_WAYPOINTS
from slungload_gym.bodies import Physics
from slungload_gym.team import model
from slungload_gym.team.analysis import (closed_loop_field, closed_loop_jacobian, continuous_eigenvalues,
                                         hover_equilibrium, sampled_closed_loop, tangent_basis)
from slungload_gym.team.control import TeamController, formation_tensions, symmetric_formation

G = 9.81
E3 = np.array([0.0, 0.0, 1.0])
# Unequal teams: masses M_i [kg], lengths L_i [m], load m [kg].
TEAMS = {
    2: ((1.2, 1.6), (0.8, 1.1), 0.30),
    3: ((1.2, 1.6, 1.0), (0.8, 1.1, 0.95), 0.45),
    4: ((1.2, 1.6, 1.0, 1.4), (0.8, 1.1, 0.95, 1.0), 0.60),
}


def team_field(x, forces, masses, lengths, load_mass, gravity=G):
    """ẋ of the flat state (p, v, P_1…P_n, V_1…V_n) under forces (n, 3); also the tensions."""
    k = len(masses)
    masses, lengths = np.asarray(masses), np.asarray(lengths)
    p, v = x[0:3], x[3:6]
    P, V = x[6:6 + 3 * k].reshape(k, 3), x[6 + 3 * k:].reshape(k, 3)
    n = (P - p) / lengths[:, None]
    w = V - v
    A = np.diag(1.0 / masses) + (n @ n.T) / load_mass
    b = np.einsum("ij,ij->i", n, forces) / masses + np.einsum("ij,ij->i", w, w) / lengths
    T = np.linalg.solve(A, b)
    load_acc = (T @ n) / load_mass - gravity * E3
    quad_acc = (forces - T[:, None] * n) / masses[:, None] - gravity * E3
    return np.concatenate([v, load_acc, V.ravel(), quad_acc.ravel()]), T


def controller_for(k, load_mass=None, gains=PaperGains()):
    masses, lengths, m = TEAMS[k]
    return TeamController(gains, masses, lengths, m if load_mass is None else load_mass)


def simulate(controller, masses, lengths, load_mass, x0, segments, rtol=1e-10):
    """Closed loop z = (x, ξ) through each (duration, target) segment; returns times, states, tensions."""
    def rhs(t, z):
        x, xi = z[:-1], z[-1]
        forces = controller.force_from_state(x, target, integral=xi)
        dx, _ = team_field(x, forces, masses, lengths, load_mass)
        return np.append(dx, controller.integral_rate(x[0:3] - target))

    z, t0, times, states, targets = np.append(x0, 0.0), 0.0, [], [], []
    for duration, target in segments:
        target = np.asarray(target, dtype=float)
        sol = solve_ivp(rhs, (t0, t0 + duration), z, method="DOP853", rtol=rtol, atol=1e-10,
                        t_eval=np.linspace(t0, t0 + duration, int(duration * 20) + 1))
        assert sol.success, sol.message
        times.append(sol.t), states.append(sol.y.T), targets.append(np.tile(target, (sol.t.size, 1)))
        z, t0 = sol.y[:, -1], t0 + duration
    states = np.concatenate(states)
    tensions = np.array([team_field(s[:-1], controller.force_from_state(s[:-1], tg, integral=s[-1]),
                                    masses, lengths, load_mass)[1] for s, tg in zip(states, np.concatenate(targets))])
    return np.concatenate(times), states, tensions, np.concatenate(targets)


def offset_start(k, rng, offset=0.4, swing=0.15):
    """The hover formation moved by a random offset, each cable turned by a random small angle."""
    masses, lengths, m = TEAMS[k]
    eq = hover_equilibrium(masses, lengths, m)
    p = rng.uniform(-offset, offset, 3)
    directions = eq.directions + rng.uniform(-swing, swing, (k, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    P = p + np.asarray(lengths)[:, None] * directions
    return np.concatenate([p, np.zeros(3), P.ravel(), np.zeros(3 * k)])


def cable_lengths_of(states, k):
    p = states[:, 0:3]
    P = states[:, 6:6 + 3 * k].reshape(-1, k, 3)
    return np.linalg.norm(P - p[:, None, :], axis=-1)


# --- the law ---------------------------------------------------------------------------------------


def test_one_quadrotor_is_the_paper_controller():
    rng = np.random.default_rng(0)
    for nominal in (SlungLoadParams(), SlungLoadParams(1.1, 0.3, 1.2, 9.7)):
        for load_mass in (nominal.load_mass, 0.0):
            paper = PaperController(PaperGains(), nominal, nominal_load_mass=load_mass)
            team = TeamController(PaperGains(), (nominal.quad_mass,), (nominal.cable_length,), load_mass,
                                  nominal.gravity)
            e_p, e_v, w = rng.normal(size=(3, 200, 3))
            n = rng.normal(size=(200, 3))
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            xi = 4.0 * rng.normal(size=200)
            expected = paper.force(e_p, e_v, n, w, xi)
            got = team.force(e_p, e_v, n[:, None, :], w[:, None, :], xi)
            assert got.shape == (200, 1, 3)
            np.testing.assert_array_equal(got[:, 0, :2], expected[:, :2])  # horizontal: bitwise
            np.testing.assert_allclose(got[:, 0, 2], expected[:, 2], rtol=1e-13, atol=0.0)
            np.testing.assert_array_equal(team.integral_rate(e_p), paper.integral_rate(e_p))


def test_team_total_force_is_the_paper_vertical_law_at_the_formation():
    # At the formation with the quadrotors at their slots, the team's total vertical force is
    # (Σ M̂_i + m̂)(ĝ + u_z + σ(k_i ξ)) and the horizontal cable pulls cancel: (14)–(15) for the team.
    gains = PaperGains()
    for k, (masses, lengths, m) in TEAMS.items():
        controller = controller_for(k)
        e_p, e_v, xi = np.array([0.0, 0.0, -0.3]), np.array([0.0, 0.0, 0.1]), 0.7
        forces = controller.force(e_p, e_v, controller.formation, np.zeros((k, 3)), xi)
        u_z = -gains.kp_z * (0.5 * -0.3 / math.hypot(0.5, 0.3)) - gains.kv_z * (0.5 * 0.1 / math.hypot(0.5, 0.1))
        sigma = 0.5 * 0.25 * xi / math.hypot(0.5, 0.25 * xi)
        np.testing.assert_allclose(forces.sum(axis=0), (sum(masses) + m) * (G + u_z + sigma) * E3, rtol=1e-14, atol=1e-13)
        # Each quadrotor carries its own weight's part and τ_i of the load force along its direction.
        a_z, load_force = controller.load_force(e_p, e_v, xi)
        shares = forces - np.asarray(masses)[:, None] * a_z * E3
        np.testing.assert_allclose(shares, load_force * controller.shares[:, None] * controller.formation, atol=1e-13)


def test_formation_tensions_are_the_minimum_norm_static_solution():
    rng = np.random.default_rng(1)
    for k in (2, 3, 4, 6):
        directions = symmetric_formation(k, tilt=0.4) + 0.05 * rng.normal(size=(k, 3))
        if k == 2:  # keep e3 in the plane of the two cables
            directions[:, 1] = 0.0
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        tau = formation_tensions(directions, 0.7)
        np.testing.assert_allclose(directions.T @ tau, 0.7 * E3, atol=1e-13)
        # Minimum norm: τ is in the row space of Nᵀ, so orthogonal to every null vector of N.
        null = np.linalg.svd(directions.T)[2][np.linalg.matrix_rank(directions.T):]
        np.testing.assert_allclose(null @ tau, 0.0, atol=1e-12)
        assert np.all(tau > 0)


@pytest.mark.parametrize("directions, match", [
    ([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]], "positive e3"),
    ([[math.sin(0.3), 0.0, math.cos(0.3)], [0.0, math.sin(0.3), math.cos(0.3)]], "span e3"),
    ([[0.0, 0.0, 2.0]], "unit"),
    ([[0.1, 0.0, math.sqrt(0.99)], [0.9, 0.0, math.sqrt(0.19)], [0.8, 0.0, 0.6]], "non-positive"),
])
def test_bad_formations_are_refused(directions, match):
    with pytest.raises(ValueError, match=match):
        formation_tensions(directions)


def test_bad_controller_arguments_name_the_parameter():
    with pytest.raises(ValueError, match="quad_masses"):
        TeamController(PaperGains(), (1.0, -1.0), (1.0, 1.0), 0.2)
    with pytest.raises(ValueError, match="cable_lengths"):
        TeamController(PaperGains(), (1.0, 1.0), (1.0, 1.0, 1.0), 0.2)
    with pytest.raises(ValueError, match="formation"):
        TeamController(PaperGains(), (1.0, 1.0), (1.0, 1.0), 0.2, formation=symmetric_formation(3))
    with pytest.raises(ValueError, match="load_mass"):
        TeamController(PaperGains(), (1.0,), (1.0,), -0.1)
    with pytest.raises(ValueError, match="num_quads"):
        symmetric_formation(0)


def test_torch_tensors_give_the_numpy_force_and_its_gradient():
    torch = pytest.importorskip("torch")
    controller = controller_for(3)
    rng = np.random.default_rng(5)
    e_p, e_v = 0.4 * rng.normal(size=(2, 4, 3))
    n = controller.formation + 0.1 * rng.normal(size=(4, 3, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    w, xi = 0.3 * rng.normal(size=(4, 3, 3)), rng.normal(size=4)
    expected = controller.force(e_p, e_v, n, w, xi)
    tensors = [torch.tensor(a, dtype=torch.float64, requires_grad=True) for a in (e_p, e_v, n, w, xi)]
    got = controller.force(*tensors)
    np.testing.assert_allclose(got.detach().numpy(), expected, rtol=1e-14, atol=1e-13)
    got[:, :, 2].sum().backward()  # d(Σ vertical forces)/d e_p against central differences of the numpy law
    h, fd = 1e-6, np.zeros((4, 3))
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        fd[:, axis] = (controller.force(e_p + step, e_v, n, w, xi)[:, :, 2].sum(axis=1)
                       - controller.force(e_p - step, e_v, n, w, xi)[:, :, 2].sum(axis=1)) / (2 * h)
    np.testing.assert_allclose(tensors[0].grad.numpy(), fd, rtol=1e-6, atol=1e-8)


# --- static equilibrium ----------------------------------------------------------------------------


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_hover_equilibrium_balances_every_body(k):
    masses, lengths, m = TEAMS[k]
    eq = hover_equilibrium(masses, lengths, m, G, load_position=(0.3, -0.2, 0.5))
    # Net force on every body, from the forces and tensions themselves.
    np.testing.assert_allclose(eq.tensions @ eq.directions - m * G * E3, 0.0, atol=1e-13)
    net_quad = eq.forces - eq.tensions[:, None] * eq.directions - (np.asarray(masses) * G)[:, None] * E3
    np.testing.assert_allclose(net_quad, 0.0, atol=1e-13)
    # The constrained model's own tensions (A T = b) at that state are the equilibrium's, and ẋ = 0.
    dx, tensions = team_field(eq.state, eq.forces, masses, lengths, m)
    np.testing.assert_allclose(tensions, eq.tensions, rtol=1e-12)
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)
    np.testing.assert_allclose(cable_lengths_of(eq.state[None], k)[0], lengths, rtol=1e-15)
    # The controller with ξ = 0 holds exactly these forces at the target.
    forces = controller_for(k).force_from_state(eq.state, (0.3, -0.2, 0.5))
    np.testing.assert_allclose(forces, eq.forces, atol=1e-12)


# --- closed-loop Jacobian ----------------------------------------------------------------------------


def team_jacobian(k, controller=None):
    masses, lengths, m = TEAMS[k]
    controller = controller or controller_for(k)
    eq = hover_equilibrium(masses, lengths, m, G, controller.formation)
    field = closed_loop_field(lambda x, u: team_field(x, u, masses, lengths, m)[0], controller)
    return closed_loop_jacobian(field, np.append(eq.state, 0.0), k)


def test_one_quadrotor_jacobian_has_the_single_analysis_eigenvalues():
    params = SlungLoadParams()
    TEAMS[1] = ((params.quad_mass,), (params.cable_length,), params.load_mass)
    try:
        team = continuous_eigenvalues(team_jacobian(1))
    finally:
        del TEAMS[1]
    single = single_eigenvalues(params, PaperGains())  # the package's analysis, in the chart (8)
    assert team.shape == single.shape == (11,)
    distance = np.abs(team[:, None] - single[None, :])
    assert distance.min(axis=1).max() < 1e-6 and distance.min(axis=0).max() < 1e-6, (team, single)


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_team_jacobian_is_hurwitz_on_the_manifold(k):
    jacobian = team_jacobian(k)
    assert jacobian.shape == (7 + 4 * k, 7 + 4 * k)
    eigenvalues = continuous_eigenvalues(jacobian)
    assert eigenvalues.real.max() < -0.2, eigenvalues
    # The basis really spans the tangent space: the field at the equilibrium maps it into itself.
    masses, lengths, m = TEAMS[k]
    eq = hover_equilibrium(masses, lengths, m)
    basis = tangent_basis(eq.state, k)
    assert basis.shape == (6 + 6 * k + 1, 7 + 4 * k)
    np.testing.assert_allclose(basis.T @ basis, np.eye(7 + 4 * k), atol=1e-12)


# --- closed loops ------------------------------------------------------------------------------------


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_hover_from_random_offsets(k):
    masses, lengths, m = TEAMS[k]
    controller = controller_for(k)
    rng = np.random.default_rng(10 + k)
    for _ in range(2):
        x0 = offset_start(k, rng)
        t, states, tensions, _ = simulate(controller, masses, lengths, m, x0, [(40.0, (0.0, 0.0, 0.0))])
        assert tensions.min() > 0.0
        np.testing.assert_allclose(cable_lengths_of(states, k), np.broadcast_to(lengths, (t.size, k)), rtol=1e-7)
        error = np.linalg.norm(states[:, 0:3], axis=1)
        assert error[-1] < 1e-4, error[-1]
        settled = t[np.nonzero(error > 0.05)[0].max() + 1]  # the last time beyond 5 cm
        assert settled < 12.0, settled


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_square_task(k):
    masses, lengths, m = TEAMS[k]
    controller = controller_for(k)
    eq = hover_equilibrium(masses, lengths, m, G, load_position=SQUARE_WAYPOINTS[0])
    segments = [(20.0, waypoint) for waypoint in SQUARE_WAYPOINTS[1:]]
    t, states, tensions, targets = simulate(controller, masses, lengths, m, eq.state, segments, rtol=1e-9)
    assert tensions.min() > 0.0
    error = np.linalg.norm(states[:, 0:3] - targets, axis=1)
    ends = np.append(np.nonzero(np.any(np.diff(targets, axis=0) != 0.0, axis=1))[0], t.size - 1)
    assert ends.size == len(segments)
    assert error[ends].max() < 1e-3, error[ends]  # at each waypoint's end (20 s after its jump)


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_unknown_load_mass_within_the_integral_authority(k):
    masses, lengths, m = TEAMS[k]
    nominal = 0.7 * m
    controller = controller_for(k, load_mass=nominal)
    assert controller.integral_authority(m) < 1.0
    rng = np.random.default_rng(20 + k)
    t, states, tensions, _ = simulate(controller, masses, lengths, m, offset_start(k, rng), [(80.0, (0.0, 0.0, 0.0))])
    assert tensions.min() > 0.0
    error = np.linalg.norm(states[:, 0:3], axis=1)
    assert error[-1] < 1e-4, error[-1]
    # The integral settles at the value that makes up the missing weight (E8's equation for the team),
    # and every body is at its slot: the tensions are the true load's hover tensions m g τ.
    needed = G * (m - nominal) / controller.total_mass
    gains = controller.gains
    xi_star = gains.sigma_i_z * needed / math.sqrt(gains.sigma_i_z ** 2 - needed ** 2) / gains.ki_z
    assert states[-1, -1] == pytest.approx(xi_star, rel=5e-3)  # still converging at 80 s
    np.testing.assert_allclose(tensions[-1], hover_equilibrium(masses, lengths, m).tensions, rtol=5e-3)


# --- the package's own model and env -------------------------------------------------------------------


def package_constants(k, load_mass=None):
    masses, lengths, m = TEAMS[k]
    return model.constants(Physics(m if load_mass is None else load_mass, masses, lengths, G, None, None, None))


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_package_field_and_step_linearize_as_the_independent_model(k):
    masses, lengths, m = TEAMS[k]
    controller = controller_for(k)
    c = package_constants(k)
    z_eq = np.append(hover_equilibrium(masses, lengths, m).state, 0.0)

    def package_field(x, u):
        return np.array(model.field(tuple(x), [tuple(row) for row in u], c))

    independent = closed_loop_jacobian(closed_loop_field(lambda x, u: team_field(x, u, masses, lengths, m)[0],
                                                         controller), z_eq, k)
    package = closed_loop_jacobian(closed_loop_field(package_field, controller), z_eq, k)
    np.testing.assert_allclose(package, independent, atol=1e-6)
    # One control period of the package's step (RK4 + projection), forces held, ξ by Euler, against
    # the exact zero-order-hold discretization of the independent model's linearization.
    dt = 0.02

    def step(x, u):
        return np.array(model.advance(tuple(x), [tuple(row) for row in u], c, dt, 10))

    sampled = closed_loop_jacobian(sampled_closed_loop(step, controller, dt), z_eq, k)
    np.testing.assert_allclose(sampled, zero_order_hold_jacobian(k, controller, z_eq, dt), atol=1e-6)
    assert np.abs(np.linalg.eigvals(sampled)).max() < 1.0
    assert continuous_eigenvalues(sampled, dt).real.max() < -0.2


def zero_order_hold_jacobian(k, controller, z_eq, dt, h=1e-6):
    """Bᵀ Φ B of z_{k+1} = Φ z_k: x' = e^{A dt} x + Γ u, u = K z, ξ' = ξ − dt e3ᵀp (independent model)."""
    from scipy.linalg import expm

    masses, lengths, m = TEAMS[k]
    x_eq, size = z_eq[:-1], z_eq.size - 1
    u_eq = controller.force_from_state(x_eq).ravel()

    def f(x, u):
        return team_field(x, u.reshape(k, 3), masses, lengths, m)[0]

    def central(func, at):
        return np.stack([(func(at + h * e) - func(at - h * e)) / (2 * h) for e in np.eye(at.size)], axis=1)

    A = central(lambda x: f(x, u_eq), x_eq)
    B = central(lambda u: f(x_eq, u), u_eq)
    K = central(lambda z: controller.force_from_state(z[:-1], integral=z[-1]).ravel(), z_eq)
    block = np.zeros((size + 3 * k, size + 3 * k))
    block[:size, :size], block[:size, size:] = A * dt, B * dt
    held = expm(block)  # [[e^{A dt}, Γ], [0, I]]
    phi = np.zeros((size + 1, size + 1))
    phi[:size, :size] = held[:size, :size]
    phi[:size] += held[:size, size:] @ K
    phi[size, size], phi[size, 2] = 1.0, -dt
    basis = tangent_basis(x_eq, k)
    return basis.T @ phi @ basis


def test_attitude_loop_jacobian_one_quadrotor_is_section_vi_and_teams_are_hurwitz():
    from slungload_gym.team.analysis import package_closed_loop

    # n = 1 with (21): the package team model's 13 eigenvalues are slungload_gym.analysis's Section VI ones.
    field, z_star = package_closed_loop(TeamController(), attitude_gains=(10.0,))
    team = continuous_eigenvalues(closed_loop_jacobian(field, z_star, 1))
    single = single_eigenvalues(SlungLoadParams(), PaperGains(), 10.0)
    distance = np.abs(team[:, None] - single[None, :])
    assert team.shape == single.shape == (13,)
    assert distance.min(axis=1).max() < 1e-6 and distance.min(axis=0).max() < 1e-6, (team, single)
    for k in sorted(TEAMS):
        controller = controller_for(k)
        field, z_star = package_closed_loop(controller, attitude_gains=(10.0,) * k)
        assert np.abs(field(z_star)).max() < 1e-12  # r_i* along u_i*: an equilibrium of (21) too
        eigenvalues = continuous_eigenvalues(closed_loop_jacobian(field, z_star, k))
        assert eigenvalues.shape == (7 + 6 * k,) and eigenvalues.real.max() < -0.2, eigenvalues


def test_fully_unknown_paper_load_is_within_a_paper_team_s_integral_authority():
    from slungload_gym.team.analysis import package_closed_loop

    # E8: one quadrotor cannot absorb m̂ = 0 (g m/(M) = 0.99 m/s² > σ_i,z); three paper quadrotors can,
    # g m/(3M) = 0.33 m/s², and the closed loop at ξ* is an equilibrium of the package's model and Hurwitz.
    params = SlungLoadParams()
    single = TeamController(load_mass=0.0)
    assert single.integral_authority(params.load_mass) > 1.0
    with pytest.raises(ValueError, match="authority"):
        package_closed_loop(single, load_mass=params.load_mass)
    team = TeamController(PaperGains(), (params.quad_mass,) * 3, (params.cable_length,) * 3, 0.0)
    assert team.integral_authority(params.load_mass) < 1.0
    field, z_star = package_closed_loop(team, load_mass=params.load_mass)
    assert np.abs(field(z_star)).max() < 1e-12 and z_star[-1] > 0.0
    assert continuous_eigenvalues(closed_loop_jacobian(field, z_star, 3)).real.max() < -0.1


def run_env(env, controller, seed, steps):
    """The controller on the env through its observations (ξ by Euler at the period); the load's
    error norms, the smallest tension and the termination code."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    xi, errors, tension = 0.0, [], np.inf
    for _ in range(steps):
        forces = controller.force_from_observation(obs, xi)
        xi += base.config.dt * float(controller.integral_rate(np.asarray(obs[0:3], dtype=np.float64)))
        obs, _, terminated, truncated, info = env.step(base.action_from_force(forces))
        errors.append(np.linalg.norm(base.state[0:3] - info["reference_position"]))
        tension = min(tension, float(np.min(info["tension"])))
        if terminated or truncated:
            break
    return np.array(errors), tension, int(info["termination"]), xi


def make_team_env(k, steps, **options):
    masses, lengths, m = TEAMS[k]
    options = {"load_mass": m, **options}
    return gym.make("slungload_gym/SlungLoadTeam-v0", num_quads=k, quad_masses=masses, cable_lengths=lengths,
                    observation_dtype=np.float64, max_episode_steps=steps, **options)


def test_one_quadrotor_env_observation_gives_the_paper_force():
    env = gym.make("slungload_gym/SlungLoadTeam-v0", num_quads=1, observation_dtype=np.float64)
    obs, _ = env.reset(seed=3)
    team = TeamController.from_env(env)
    paper = PaperController(PaperGains(), SlungLoadParams())
    expected = paper.force(obs[0:3], obs[3:6], obs[6:9], obs[9:12], 0.4)
    np.testing.assert_allclose(team.force_from_observation(obs, 0.4)[0], expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_env_hover_from_its_random_starts(k):
    env = make_team_env(k, 2000, task="hover")
    controller = TeamController.from_env(env)
    # Seeds 0, 1 with the force acting at once; seed 2 through the attitude loop (21), k̄ = 10 1/s
    # (the observation then carries r_i, which the law reads past).
    runs = [(env, 0), (env, 1), (make_team_env(k, 2000, task="hover", attitude_gain=10.0), 2)]
    for env, seed in runs:
        errors, tension, code, _ = run_env(env, controller, seed, 2000)  # 40 s
        assert code == 0 and errors.size == 2000  # no termination in 40 s
        assert tension > 0.0
        assert errors[-1] < 1e-4, errors[-1]
        assert 0.02 * (np.nonzero(errors > 0.05)[0].max() + 2) < 12.0  # settled within 5 cm


@pytest.mark.parametrize("k", sorted(TEAMS))
def test_env_square_and_unknown_mass(k):
    masses, lengths, m = TEAMS[k]
    env = make_team_env(k, 6000, task="square", task_kwargs={"segment_duration": 20.0})
    errors, tension, code, _ = run_env(env, TeamController.from_env(env), 0, 6000)
    assert code == 0 and tension > 0.0
    at_waypoint_ends = errors[998::1000]  # each waypoint's last period (t = 19.98 s after its jump)
    assert at_waypoint_ends.max() < 1e-3, at_waypoint_ends
    env = make_team_env(k, 4000, task="hover")
    controller = TeamController.from_env(env, load_mass=0.7 * m)
    errors, tension, code, xi = run_env(env, controller, 1, 4000)  # 80 s
    assert code == 0 and tension > 0.0
    assert errors[-1] < 1e-4, errors[-1]


# --- the commands ------------------------------------------------------------------------------------


def test_analyze_team_command_prints_the_package_eigenvalues(tmp_path, capsys):
    import json

    from slungload_gym.cli import main

    masses, lengths, m = TEAMS[3]
    argv = ["analyze", "--team", "3", "--quad-masses", ",".join(map(str, masses)), "--cable-lengths",
            ",".join(map(str, lengths)), "--load-mass", str(m), "--nominal-load-mass", str(0.8 * m), "--out", str(tmp_path)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    report = json.loads((tmp_path / "team_analysis.json").read_text())
    assert "max Re" in printed and report["num_quads"] == 3 and len(report["eigenvalues"]) == 19
    directions = np.array([q["direction"] for q in report["quads"]])
    tensions = np.array([q["tension"] for q in report["quads"]])
    np.testing.assert_allclose(tensions @ directions, m * G * E3, atol=1e-12)  # the load in balance
    # The closed loop under the mass error (ξ* ≠ 0) is Hurwitz, continuous and sampled.
    assert report["equilibrium_integral"] > 0.0
    assert max(re for re, _ in report["eigenvalues"]) < -0.2
    assert max(re for re, _ in report["sampled_eigenvalues"]) < -0.2 and report["spectral_radius"] < 1.0
    assert main(["analyze", "--team", "2", "--quad-masses", "1,2,3", "--out", str(tmp_path)]) == 2
    assert "quad_masses" in capsys.readouterr().err


def test_demo_team_command_writes_the_plot_and_metrics(tmp_path, capsys):
    import json

    from slungload_gym.cli import main

    assert main(["demo", "--team", "2", "--task", "hover", "--seed", "1", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((tmp_path / "team_metrics.json").read_text())
    assert "final_position_error_m" in printed and metrics["ended_by"] == "time_limit"
    assert metrics["simulated_s"] == pytest.approx(10.0)
    assert metrics["final_position_error_m"] < 0.05 < metrics["initial_position_error_m"]
    assert metrics["min_tension_N"] > 0.0
    png = (tmp_path / "team_demo.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
