"""Physics properties of slungload_gym.dynamics, each checked against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slungload_gym import _kernel as K
from slungload_gym import dynamics as D
from slungload_gym.dynamics import SlungLoadParams
from slungload_gym.bodies import Physics

PARAMS = SlungLoadParams()
E3 = np.array([0.0, 0.0, 1.0])


def random_states(rng, n, params=PARAMS, speed=1.0, max_tilt=1.2):
    """Random states on Ω_x with the cable in the upper hemisphere."""
    p = rng.normal(size=(n, 3))
    v = speed * rng.normal(size=(n, 3))
    tilt = rng.uniform(0.0, max_tilt, size=n)
    azimuth = rng.uniform(0.0, 2 * np.pi, size=n)
    d = np.stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], axis=1)
    w = speed * rng.normal(size=(n, 3))
    w -= np.sum(w * d, axis=1, keepdims=True) * d
    return np.concatenate([p, v, p + params.cable_length * d, v + w], axis=1)


def constrained_accelerations(x, u, params, load_force=np.zeros(3)):
    """Independent model: Newton's laws plus the cable as a holonomic constraint, solved as a
    7×7 linear (KKT) system for the two accelerations and the tension."""
    M, m, L, g = params.M, params.m, params.L, params.g
    p, v, P, V = x[0:3], x[3:6], x[6:9], x[9:12]
    d = P - p
    n = d / np.linalg.norm(d)
    w = V - v
    A = np.zeros((7, 7))
    b = np.zeros(7)
    # m p̈ − T n = f_load − m g e3 ; M P̈ + T n = u − M g e3 ; nᵀ(P̈ − p̈) = −|w|²/L
    A[0:3, 0:3] = m * np.eye(3)
    A[0:3, 6] = -n
    b[0:3] = load_force - m * params.g * E3
    A[3:6, 3:6] = M * np.eye(3)
    A[3:6, 6] = n
    b[3:6] = u - M * g * E3
    A[6, 0:3] = -n
    A[6, 3:6] = n
    b[6] = -np.dot(w, w) / L
    sol = np.linalg.solve(A, b)
    return sol[0:3], sol[3:6], sol[6]


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def test_params_defaults_are_section_vii():
    assert (PARAMS.M, PARAMS.m, PARAMS.L, PARAMS.g) == (1.442, 0.145, 0.9, 9.81)
    assert PARAMS.hover_force == pytest.approx((1.442 + 0.145) * 9.81)
    assert PARAMS.pendulum_frequency_squared == pytest.approx(9.81 / 0.9 * (1.442 + 0.145) / 1.442)


@pytest.mark.parametrize("field", ["quad_mass", "load_mass", "cable_length", "gravity"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "heavy"])
def test_params_reject_non_physical_values(field, bad):
    with pytest.raises(ValueError, match=field):
        SlungLoadParams(**{field: bad})


def test_params_frozen():
    with pytest.raises(AttributeError):
        PARAMS.load_mass = 1.0  # type: ignore[misc]


# --------------------------------------------------------------------------------------------
# The vector field
# --------------------------------------------------------------------------------------------


def test_vector_field_matches_constrained_newton_model():
    """f_x and T (E1) against the KKT solution of Newton's laws with the cable constraint."""
    rng = np.random.default_rng(1)
    params = SlungLoadParams(quad_mass=1.3, load_mass=0.4, cable_length=1.1, gravity=9.7)
    xs = random_states(rng, 20, params)
    us = rng.normal(size=(20, 3)) * 4 + [0, 0, 20]
    winds = rng.normal(size=(20, 3))
    f = D.f_x(xs, us, params, load_force=winds)
    T = D.tension(xs, us, params, load_force=winds)
    for x, u, wind, fi, Ti in zip(xs, us, winds, f, T):
        load_acc, quad_acc, T_ref = constrained_accelerations(x, u, params, wind)
        np.testing.assert_allclose(fi[3:6], load_acc, atol=1e-12)
        np.testing.assert_allclose(fi[9:12], quad_acc, atol=1e-12)
        np.testing.assert_allclose(fi[0:3], x[3:6])
        np.testing.assert_allclose(fi[6:9], x[9:12])
        assert Ti == pytest.approx(T_ref, abs=1e-12)


def test_vector_field_is_tangent_to_manifold():
    """(3): (P−p)ᵀ(δP−δp) = 0 and (δP−δp)ᵀ(V−v) + (P−p)ᵀ(δV−δv) = 0 at random states."""
    rng = np.random.default_rng(2)
    xs = random_states(rng, 200)
    us = rng.normal(size=(200, 3)) * 10
    f = D.f_x(xs, us, PARAMS)
    d = xs[:, 6:9] - xs[:, 0:3]
    w = xs[:, 9:12] - xs[:, 3:6]
    dd = f[:, 6:9] - f[:, 0:3]
    dw = f[:, 9:12] - f[:, 3:6]
    np.testing.assert_allclose(np.sum(d * dd, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(dd * w, axis=1) + np.sum(d * dw, axis=1), 0.0, atol=1e-11)


def test_printed_tension_is_not_tangent():
    """The seed's printed (6), T = m/(M+m)(uᵀn + M L|V−v|²), violates tangency (E1): the test above
    would catch it."""
    rng = np.random.default_rng(3)
    x = random_states(rng, 1)[0]
    u = np.array([1.0, -2.0, 16.0])
    M, m, L = PARAMS.M, PARAMS.m, PARAMS.L
    n = (x[6:9] - x[0:3]) / L
    w = x[9:12] - x[3:6]
    T_printed = m / (M + m) * (u @ n + M * L * (w @ w))
    relative_acc = u / M - T_printed * (M + m) / (M * m) * n
    residual = w @ w + (x[6:9] - x[0:3]) @ relative_acc
    assert abs(residual) > 1e-3
    assert D.tension(x, u, PARAMS) != pytest.approx(T_printed)


def test_hover_equilibrium_is_fixed_point():
    for load_position in ([0, 0, 0], [1.2, -0.7, 0.5]):
        x = D.hover_state(load_position, PARAMS)
        u = PARAMS.hover_force * E3
        np.testing.assert_allclose(D.f_x(x, u, PARAMS), 0.0, atol=1e-14)
        assert D.tension(x, u, PARAMS) == pytest.approx(PARAMS.hover_tension)
        x_next = x
        for _ in range(100):
            x_next = D.integrate(x_next, u, 0.02, PARAMS)
        np.testing.assert_allclose(x_next, x, atol=1e-12)
        xbar = D.hover_state(load_position, PARAMS, augmented=True)
        np.testing.assert_allclose(D.f_xbar(xbar, u, 2.0, PARAMS), 0.0, atol=1e-14)


def test_batched_evaluation_matches_rows_and_broadcasts_masses():
    rng = np.random.default_rng(4)
    xs = random_states(rng, 7)
    us = rng.normal(size=(7, 3)) + [0, 0, 15]
    masses = rng.uniform(0.05, 0.5, size=7)
    batched = D.f_x(xs, us, PARAMS, load_mass=masses)
    for x, u, m, row in zip(xs, us, masses, batched):
        single = D.f_x(x, u, SlungLoadParams(load_mass=m))
        np.testing.assert_allclose(row, single, rtol=0, atol=1e-13)
    # One force broadcast over a batch of states.
    np.testing.assert_allclose(D.f_x(xs, us[0], PARAMS)[3], D.f_x(xs[3], us[0], PARAMS))
    assert D.f_x(xs.reshape(7, 1, 12), us[0], PARAMS).shape == (7, 1, 12)


@pytest.mark.parametrize("bad_shape", [(11,), (4, 13), ()])
def test_wrong_state_shape_raises(bad_shape):
    with pytest.raises(ValueError, match="state"):
        D.f_x(np.zeros(bad_shape), np.zeros(3), PARAMS)


def test_wrong_force_shape_raises():
    with pytest.raises(ValueError, match="force"):
        D.f_x(D.hover_state(), np.zeros(2), PARAMS)


# --------------------------------------------------------------------------------------------
# Integration
# --------------------------------------------------------------------------------------------


def swinging_state():
    """A large swing with a moving centre of mass."""
    n = D.direction_from_angles([0.4, -0.5])
    w = np.cross([0.3, 1.2, 0.2], n)
    x = np.concatenate([[0.0, 0.0, 0.0], [0.2, -0.1, 0.3], PARAMS.L * n, [0.2, -0.1, 0.3] + w])
    return D.project_to_manifold(x, PARAMS)


def rk4_final_error(substeps, u, horizon=10.0, dt=0.02):
    x0 = swinging_state()
    x = x0
    for _ in range(int(round(horizon / dt))):
        x = D.integrate(x, u, dt, PARAMS, substeps=substeps)
    reference = solve_ivp(lambda t, y: D.f_x(y, u, PARAMS), (0.0, horizon), x0, method="DOP853",
                          rtol=1e-12, atol=1e-12).y[:, -1]
    return np.max(np.abs(x - reference))


def test_rk4_agrees_with_dop853_and_converges_at_fourth_order():
    """0.02 s with 1, 2 and 4 substeps (the default is 3) against solve_ivp(DOP853, rtol=1e-12) over 10 s.

    The tolerance, 1e-6 m, is justified by the convergence itself: the error halves 16× per halving
    of the step, and the 1-substep error is ~1e-5 m, so 2 substeps must sit below ~1e-6 m.
    """
    u = np.array([0.4, -0.3, PARAMS.hover_force + 0.5])
    errors = [rk4_final_error(s, u) for s in (1, 2, 4)]
    assert errors[1] < 1e-6
    for coarse, fine in zip(errors, errors[1:]):
        assert 12.0 < coarse / fine < 20.0  # 2⁴ = 16 for a fourth-order method


def test_energy_conserved_under_constant_force():
    """E = ½M|V|² + ½m|v|² + g(M P_z + m p_z) − uᵀP is a first integral under a constant u.

    The drift is measured against the swing energy (``swing_energy`` below, 0.350 J here), which
    does not depend on where the height origin is; dividing by max(|E₀|, kinetic energy), as this
    test once did, made the bound depend on it. The bound is the documented one (the env's
    ``substeps`` docstring, and docs/model.md's number to two digits).
    """
    import re
    from pathlib import Path

    from slungload_gym.env import SlungLoadEnv

    def swing_energy(x, u, params=PARAMS):
        """E minus its minimum over states with the same centre-of-mass position and velocity.

        With P = R + (m/(M+m)) L n and p = R − (M/(M+m)) L n, E splits exactly into
        ½(M+m)|Ṙ|² + g(M+m)R_z − uᵀR (the centre of mass, conserved on its own under the constant
        total force u − (M+m)g e3) and ½μL²|ṅ|² − (mL/(M+m)) uᵀn, μ = Mm/(M+m). The minimum of the
        second part, at rest with n = u/|u| (hanging along the effective gravity), is −(mL/(M+m))|u|.
        So the swing energy depends on n and ṅ only: not on the height origin, nor on a Galilean boost.
        """
        M, m, L = params.M, params.m, params.L
        R = (M * x[..., 6:9] + m * x[..., 0:3]) / (M + m)
        R_dot = (M * x[..., 9:12] + m * x[..., 3:6]) / (M + m)
        centre_of_mass = 0.5 * (M + m) * np.sum(R_dot ** 2, axis=-1) + params.g * (M + m) * R[..., 2] - R @ u
        return D.energy(x, u, params) - (centre_of_mass - m * L / (M + m) * np.linalg.norm(u))

    def energy_drift(substeps, u, horizon=10.0, dt=0.02):
        """max_t |E(t) − E(0)| over the run, divided by the initial swing energy."""
        x = swinging_state()
        e0 = D.energy(x, u, PARAMS)
        drift = 0.0
        for _ in range(int(round(horizon / dt))):
            x = D.integrate(x, u, dt, PARAMS, substeps=substeps)
            drift = max(drift, abs(D.energy(x, u, PARAMS) - e0))
        return drift / swing_energy(swinging_state(), u)

    u = np.array([0.6, 0.2, PARAMS.hover_force - 1.0])
    x = swinging_state()
    # The reference is a true minimum (zero when hanging at rest along u, positive otherwise) and
    # independent of the height origin and of a uniform velocity, while E itself is not.
    hanging = np.concatenate([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], PARAMS.L * u / np.linalg.norm(u), [0.3, -0.2, 0.1]])
    assert abs(swing_energy(hanging, u)) < 1e-12
    shift = np.concatenate([[0.0, 0.0, 100.0], [1.0, 2.0, -3.0]] * 2)
    assert abs(D.energy(x + shift, u, PARAMS) - D.energy(x, u, PARAMS)) > 10.0
    assert swing_energy(x + shift, u) == pytest.approx(swing_energy(x, u), rel=1e-12)
    rng = np.random.default_rng(8)
    assert np.all(swing_energy(random_states(rng, 200), u) > 0.0)
    swing = swing_energy(x, u)
    assert 0.1 < swing < 1.0  # a real swing, a sizeable fraction of a joule (the cable tilt is 36°)

    drifts = {s: energy_drift(s, u) for s in (2, 3, 4)}
    # Fourth order: 2 → 4 substeps shrinks the drift ≈ 16×.
    assert 10.0 < drifts[2] / drifts[4] < 25.0
    documented = float(re.search(r"energy drift ≤ ([0-9.e+-]+)", SlungLoadEnv.__doc__).group(1))
    assert drifts[D.DEFAULT_SUBSTEPS] <= documented
    page = Path(__file__).resolve().parents[1] / "docs" / "model.md"  # the README's section, moved there
    if page.exists():
        quoted = re.search(r"energy drift\s+([0-9.e+-]+) of the swing energy", page.read_text(encoding="utf-8"))
        assert quoted is not None
        assert float(quoted.group(1)) == pytest.approx(drifts[D.DEFAULT_SUBSTEPS], rel=0.05)


def test_manifold_preserved_for_60_seconds():
    rng = np.random.default_rng(5)
    xs = random_states(rng, 16, speed=0.5, max_tilt=0.8)
    us = rng.normal(size=(16, 3)) * 0.5 + [0, 0, PARAMS.hover_force]
    projected, raw = xs, xs
    worst_raw = 0.0
    for _ in range(3000):
        projected = D.integrate(projected, us, 0.02, PARAMS)
        raw = D.integrate(raw, us, 0.02, PARAMS, project=False)
        worst_raw = max(worst_raw, np.max(np.abs(D.manifold_residuals(raw, PARAMS)["cable_length"])))
    residuals = D.manifold_residuals(projected, PARAMS)
    # Constant forces carry the bodies hundreds of metres in 60 s; P − p then carries the rounding
    # of those coordinates, so the bound is a few ulps of the largest one.
    position_ulps = 8 * np.finfo(float).eps * max(1.0, np.max(np.abs(projected[:, 0:9])))
    velocity_ulps = 8 * np.finfo(float).eps * max(1.0, np.max(np.abs(projected[:, 3:12])))
    assert np.max(np.abs(residuals["cable_length"])) < position_ulps
    assert np.max(np.abs(residuals["cable_velocity"])) < PARAMS.L * velocity_ulps + position_ulps
    # Without projection RK4 alone drifts only slowly, which confirms the field is tangent.
    assert worst_raw < 1e-5


def test_projection_keeps_centre_of_mass_and_momentum():
    rng = np.random.default_rng(6)
    xs = random_states(rng, 10) + rng.normal(scale=0.05, size=(10, 12))
    out = D.project_to_manifold(xs, PARAMS)
    M, m = PARAMS.M, PARAMS.m
    np.testing.assert_allclose(M * out[:, 6:9] + m * out[:, 0:3], M * xs[:, 6:9] + m * xs[:, 0:3], atol=1e-13)
    np.testing.assert_allclose(M * out[:, 9:12] + m * out[:, 3:6], M * xs[:, 9:12] + m * xs[:, 3:6], atol=1e-13)
    residuals = D.manifold_residuals(out, PARAMS)
    np.testing.assert_allclose(residuals["cable_length"], 0.0, atol=1e-14)
    np.testing.assert_allclose(residuals["cable_velocity"], 0.0, atol=1e-14)
    np.testing.assert_allclose(D.project_to_manifold(out, PARAMS), out, atol=1e-14)  # idempotent


# --------------------------------------------------------------------------------------------
# Charts and the maps (12)
# --------------------------------------------------------------------------------------------


def test_angle_chart_inverts_parametrization():
    rng = np.random.default_rng(7)
    angles = rng.uniform(-1.5, 1.5, size=(100, 2))
    n = D.direction_from_angles(angles)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(n[:, 2] > 0)  # the chart covers the upper hemisphere (E2)
    np.testing.assert_allclose(D.cable_angles(n), angles, atol=1e-12)
    np.testing.assert_allclose(D.direction_from_angles([0.0, 0.0]), E3)


def test_direction_rate_matrix_is_jacobian_of_parametrization():
    rng = np.random.default_rng(8)
    for angles in rng.uniform(-1.2, 1.2, size=(10, 2)):
        J = D.direction_rate_matrix(angles)
        h = 1e-6
        for j in range(2):
            step = np.zeros(2)
            step[j] = h
            numeric = (D.direction_from_angles(angles + step) - D.direction_from_angles(angles - step)) / (2 * h)
            np.testing.assert_allclose(J[:, j], numeric, atol=1e-9)


def test_coordinate_maps_are_mutual_inverses():
    rng = np.random.default_rng(9)
    xs = random_states(rng, 50)
    np.testing.assert_allclose(D.z_to_x(D.x_to_z(xs, PARAMS), PARAMS), xs, atol=1e-12)
    zs = np.concatenate([rng.normal(size=(50, 6)), rng.uniform(-1.4, 1.4, (50, 2)), rng.normal(size=(50, 2))], 1)
    np.testing.assert_allclose(D.x_to_z(D.z_to_x(zs, PARAMS), PARAMS), zs, atol=1e-11)
    assert np.allclose(D.x_to_z(D.hover_state(params=PARAMS), PARAMS), 0.0)


def test_minimal_velocity_is_time_derivative_of_angles():
    """E3: V − v = L·dn/dt, and ω_θ = d(φ, θ)/dt along a real trajectory."""
    x = swinging_state()
    u = np.array([0.2, 0.1, PARAMS.hover_force])
    h = 1e-4
    z_minus = D.x_to_z(D.integrate(x, u, -h, PARAMS, substeps=1, project=False), PARAMS)
    z_plus = D.x_to_z(D.integrate(x, u, h, PARAMS, substeps=1, project=False), PARAMS)
    numeric_rates = (z_plus[6:8] - z_minus[6:8]) / (2 * h)
    np.testing.assert_allclose(D.x_to_z(x, PARAMS)[8:10], numeric_rates, atol=1e-7)


def test_augmented_maps_carry_thrust_direction_angles():
    rng = np.random.default_rng(10)
    x = random_states(rng, 5)
    r = D.direction_from_angles(rng.uniform(-0.8, 0.8, (5, 2)))
    xbar = np.concatenate([x, r], axis=1)
    zbar = D.x_to_z(xbar, PARAMS)
    assert zbar.shape == (5, 12)
    np.testing.assert_allclose(D.z_to_x(zbar, PARAMS), xbar, atol=1e-12)


# --------------------------------------------------------------------------------------------
# The attitude inner loop (21)
# --------------------------------------------------------------------------------------------


def test_thrust_direction_converges_as_section_vi_predicts():
    """With u constant, V = 1 − rᵀr* obeys V̇ = −k̄ V(2 − V), r* = u/|u|; its closed form is
    V(t) = 2V₀e^{−2k̄t} / (2 − V₀ + V₀e^{−2k̄t})."""
    gain = 1.7
    u = np.array([3.0, -2.0, 14.0])
    r_star = u / np.linalg.norm(u)
    xbar = D.hover_state(params=PARAMS, augmented=True)
    xbar[12:15] = D.direction_from_angles([0.9, -1.1])
    v0 = 1.0 - xbar[12:15] @ r_star
    t = 0.0
    for _ in range(150):
        xbar = D.integrate(xbar, u, 0.02, PARAMS, attitude_gain=gain)
        t += 0.02
        r = xbar[12:15]
        assert abs(np.linalg.norm(r) - 1.0) < 1e-14
        decay = math.exp(-2 * gain * t)
        expected = 2 * v0 * decay / (2 - v0 + v0 * decay)
        assert 1.0 - r @ r_star == pytest.approx(expected, rel=1e-6, abs=1e-12)
    assert np.linalg.norm(xbar[12:15] - r_star) < 0.01


def test_lag_model_applies_thrust_along_r():
    """f_xbar's mechanical part is f_x with the force (uᵀr)r."""
    rng = np.random.default_rng(11)
    x = random_states(rng, 4)
    r = D.direction_from_angles(rng.uniform(-0.5, 0.5, (4, 2)))
    u = rng.normal(size=(4, 3)) + [0, 0, 15]
    fbar = D.f_xbar(np.concatenate([x, r], 1), u, 3.0, PARAMS)
    thrust = np.sum(u * r, axis=1, keepdims=True) * r
    np.testing.assert_allclose(fbar[:, :12], D.f_x(x, thrust, PARAMS), atol=1e-13)
    np.testing.assert_allclose(np.sum(fbar[:, 12:15] * r, axis=1), 0.0, atol=1e-13)  # ṙ ⟂ r


def test_centre_of_mass_split_is_the_same_rk4_as_on_the_full_field():
    """integrate() runs RK4 on (centre of mass, cable vector); RK4 commutes with that linear change
    of variables, so it must match RK4 on the 12-dimensional field (5) to rounding, wind included."""
    rng = np.random.default_rng(12)
    xs = random_states(rng, 8)
    us = rng.normal(size=(8, 3)) * 3 + [0, 0, PARAMS.hover_force]
    wind = rng.normal(size=(8, 3))
    M, m, L, g = PARAMS.M, PARAMS.m, PARAMS.L, PARAMS.g
    for substeps in (1, 3):
        split = D.integrate(xs, us, 0.02, PARAMS, substeps=substeps, load_force=wind, project=False)
        physics = Physics(m, (M,), (L,), g, None, K.split(wind), None)
        full = K.rk4_components(K.split(xs), K.split(us), physics, 0.02, substeps)
        np.testing.assert_allclose(split, K.join(full, (8,)), atol=1e-13)
    r = D.direction_from_angles(rng.uniform(-0.6, 0.6, (8, 2)))
    xbar = np.concatenate([xs, r], axis=1)
    split = D.integrate(xbar, us, 0.02, PARAMS, attitude_gain=2.5, load_force=wind, project=False)
    full = K.rk4_components(K.split(xbar), K.split(us), Physics(m, (M,), (L,), g, (2.5,), K.split(wind), None), 0.02, 3)
    np.testing.assert_allclose(split, K.join(full, (8,)), atol=1e-13)


def test_wind_on_the_load_agrees_with_dop853():
    u = np.array([0.3, 0.0, PARAMS.hover_force])
    wind = np.array([0.4, -0.2, 0.1])
    x0 = swinging_state()
    x = x0
    for _ in range(250):
        x = D.integrate(x, u, 0.02, PARAMS, load_force=wind)
    reference = solve_ivp(lambda t, y: D.f_x(y, u, PARAMS, load_force=wind), (0.0, 5.0), x0, method="DOP853",
                          rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.max(np.abs(x - reference)) < 1e-6


def test_lag_model_agrees_with_dop853_and_converges_at_fourth_order():
    """integrate(..., attitude_gain) against solve_ivp(DOP853) on f_xbar (21) over 5 s."""
    u = np.array([1.5, -0.8, PARAMS.hover_force + 0.3])
    x0 = np.concatenate([swinging_state(), D.direction_from_angles([-0.3, 0.4])])
    reference = solve_ivp(lambda t, y: D.f_xbar(y, u, 2.0, PARAMS), (0.0, 5.0), x0, method="DOP853",
                          rtol=1e-12, atol=1e-12).y[:, -1]
    errors = []
    for substeps in (1, 2, 4):
        x = x0
        for _ in range(250):
            x = D.integrate(x, u, 0.02, PARAMS, substeps=substeps, attitude_gain=2.0)
        errors.append(np.max(np.abs(x - reference)))
    assert errors[1] < 1e-6
    for coarse, fine in zip(errors, errors[1:]):
        assert 12.0 < coarse / fine < 20.0


def test_wind_on_the_quad_agrees_with_dop853_with_and_without_lag():
    u = np.array([0.3, 0.1, PARAMS.hover_force])
    quad_wind = np.array([-0.5, 0.3, 0.2])
    x0 = swinging_state()
    x = x0
    for _ in range(250):
        x = D.integrate(x, u, 0.02, PARAMS, quad_force=quad_wind)
    reference = solve_ivp(lambda t, y: D.f_x(y, u + quad_wind, PARAMS), (0.0, 5.0), x0, method="DOP853",
                          rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.max(np.abs(x - reference)) < 1e-6
    xbar0 = np.concatenate([x0, D.direction_from_angles([0.2, -0.1])])
    xbar = xbar0
    for _ in range(250):
        xbar = D.integrate(xbar, u, 0.02, PARAMS, attitude_gain=3.0, quad_force=quad_wind)
    reference = solve_ivp(lambda t, y: D.f_xbar(y, u, 3.0, PARAMS, quad_force=quad_wind), (0.0, 5.0), xbar0,
                          method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.max(np.abs(xbar - reference)) < 1e-6
    # The wind is not steered by r: f_xbar's mechanical part is f_x under (uᵀr)r + wind.
    r = xbar0[12:15]
    np.testing.assert_allclose(D.f_xbar(xbar0, u, 3.0, PARAMS, quad_force=quad_wind)[:12],
                               D.f_x(x0, (u @ r) * r + quad_wind, PARAMS), atol=1e-13)


# --------------------------------------------------------------------------------------------
# The attitude-lag split: centre of mass + RK4 on (d, w, r), against the generic RK4 on (21)
# --------------------------------------------------------------------------------------------


def lag_batch(rng, n, wind=True):
    """n random augmented states on Ω_x × S², commands about hover, gains k̄ over 10⁻²…10² and
    (``wind``) external forces on both bodies: (flat components, command components, Physics)."""
    r = D.direction_from_angles(rng.uniform(-0.8, 0.8, (n, 2)))
    xbar = np.concatenate([random_states(rng, n, speed=1.5), r], axis=1)
    u = rng.normal(size=(n, 3)) * 4.0 + [0.0, 0.0, PARAMS.hover_force]
    gain = 10.0 ** rng.uniform(-2.0, 2.0, n)
    load_wind = tuple(rng.normal(size=(3, n))) if wind else None
    quad_wind = (tuple(rng.normal(size=(3, n))),) if wind else None
    physics = Physics(PARAMS.m, (PARAMS.M,), (PARAMS.L,), PARAMS.g, (gain,), load_wind, quad_wind)
    return K.split(xbar), K.split(u), physics


def generic_lag_period(s, u, physics, dt, substeps, projected):
    """The generic RK4 of (21) on the 15 flat components, then (``projected``) the projection."""
    out = K.rk4_components(s, u, physics, dt, substeps)
    return K.flatten(K.project(K.unflatten(out, 1, True), physics)) if projected else out


@pytest.mark.parametrize("wind", [False, True])
@pytest.mark.parametrize("substeps", [1, 3, 5])
@pytest.mark.parametrize("projected", [False, True])
def test_lag_split_is_the_generic_rk4_on_21(wind, substeps, projected):
    """advance_taut with the attitude loop runs RK4 on (d, w, r) and moves the centre of mass by
    the stage thrusts; RK4 commutes with that linear change of variables, so one period must
    equal the generic 15-component RK4 of (21) to rounding: 2000 numpy rows, then 100 of them
    one by one on Python floats (the single env's path)."""
    rng = np.random.default_rng(21 + substeps + 10 * wind)
    s, u, physics = lag_batch(rng, 2000, wind)
    split = K.flatten(K.advance_taut(K.unflatten(s, 1, True), u, physics, 0.02, substeps, projected))
    generic = generic_lag_period(s, u, physics, 0.02, substeps, projected)
    assert np.max(np.abs(K.join(split, (2000,)) - K.join(generic, (2000,)))) < 1e-13
    # the thrust direction does move (k̄ up to 10²), so a frozen or unscaled r would fail above
    assert np.max(np.abs(K.join(split[12:15], (2000,)) - K.join(s[12:15], (2000,)))) > 0.1
    for i in range(100):
        row = tuple(float(c[i]) for c in s)
        command = tuple(float(c[i]) for c in u)
        row_physics = physics._replace(attitude_gains=(float(physics.attitude_gains[0][i]),),
                                       load_force=None if not wind else tuple(float(c[i]) for c in physics.load_force),
                                       quad_forces=None if not wind else (tuple(float(c[i]) for c in
                                                                                physics.quad_forces[0]),))
        one = K.flatten(K.advance_taut(K.unflatten(row, 1, True), command, row_physics, 0.02, substeps, projected))
        assert all(type(c) is float for c in one)
        np.testing.assert_allclose(one, [c[i] for c in generic], rtol=0.0, atol=1e-13)


def test_lag_split_follows_the_generic_rk4_over_1000_periods():
    """Rounding differences stay at rounding level over 1000 projected periods (20 s) with a new
    command each period and wind on both bodies."""
    rng = np.random.default_rng(7)
    s, _, physics = lag_batch(rng, 64)
    physics = physics._replace(attitude_gains=(rng.uniform(1.0, 6.0, 64),),
                               load_force=tuple(0.05 * f for f in physics.load_force),
                               quad_forces=(tuple(0.05 * f for f in physics.quad_forces[0]),))
    split, generic = s, s
    for _ in range(1000):
        u = tuple(rng.normal(size=(3, 64)) * 0.5 + np.array([[0.0], [0.0], [PARAMS.hover_force]]))
        split = K.flatten(K.advance_taut(K.unflatten(split, 1, True), u, physics, 0.02, 3))
        generic = generic_lag_period(generic, u, physics, 0.02, 3, True)
    split, generic = K.join(split, (64,)), K.join(generic, (64,))
    assert np.all(np.isfinite(split))
    assert np.max(np.abs(split - generic)) < 1e-11


def independent_lag_field(y, u, gain, load_force, quad_force):
    """(21) from Newton's laws: the KKT solve of constrained_accelerations under the thrust
    (uᵀr)r plus the wind on the quad, and ṙ = k̄(u − (uᵀr)r)/|u|."""
    r = y[12:15]
    thrust = (u @ r) * r
    load_acc, quad_acc, _ = constrained_accelerations(y[:12], thrust + quad_force, PARAMS, load_force)
    return np.concatenate([y[3:6], load_acc, y[9:12], quad_acc, gain * (u - thrust) / np.linalg.norm(u)])


def test_lag_split_agrees_with_dop853_on_newtons_laws_and_keeps_omega():
    """250 projected periods (5 s) of the split against solve_ivp(DOP853, rtol 1e-12) of (21)
    built from Newton's laws (no package code), wind on both bodies, a swinging start and a
    tilted thrust; fourth order without the projection; |d| = L, dᵀw = 0 and |r| = 1 after each
    projection."""
    u = np.array([1.2, -0.9, PARAMS.hover_force + 0.4])
    load_wind, quad_wind, gain = np.array([0.3, -0.2, 0.1]), np.array([-0.4, 0.25, 0.15]), 2.5
    x0 = np.concatenate([swinging_state(), D.direction_from_angles([0.35, -0.45])])
    reference = solve_ivp(lambda t, y: independent_lag_field(y, u, gain, load_wind, quad_wind), (0.0, 5.0), x0,
                          method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    errors = []
    for substeps in (1, 2, 4):
        x = x0
        for _ in range(250):
            x = D.integrate(x, u, 0.02, PARAMS, substeps=substeps, attitude_gain=gain, load_force=load_wind,
                            quad_force=quad_wind)
            d, w = x[6:9] - x[0:3], x[9:12] - x[3:6]
            assert abs(np.linalg.norm(d) - PARAMS.L) < 1e-14
            assert abs(d @ w) < 1e-13
            assert abs(np.linalg.norm(x[12:15]) - 1.0) < 1e-15
        errors.append(np.max(np.abs(x - reference)))
    assert errors[1] < 1e-6
    unprojected = []
    for substeps in (1, 2, 4):  # one unprojected second: the RK4 error alone
        x = x0
        for _ in range(50):
            x = D.integrate(x, u, 0.02, PARAMS, substeps=substeps, attitude_gain=gain, load_force=load_wind,
                            quad_force=quad_wind, project=False)
        ref = solve_ivp(lambda t, y: independent_lag_field(y, u, gain, load_wind, quad_wind), (0.0, 1.0), x0,
                        method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
        unprojected.append(np.max(np.abs(x - ref)))
    for coarse, fine in zip(unprojected, unprojected[1:]):
        assert 12.0 < coarse / fine < 20.0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_integrate_rejects_a_non_positive_attitude_gain(bad):
    with pytest.raises(ValueError, match="attitude_gain"):
        D.integrate(np.concatenate([swinging_state(), E3]), [0.0, 0.0, PARAMS.hover_force], 0.02, PARAMS,
                    attitude_gain=bad)


def test_lag_split_runs_the_same_code_on_torch_tensors():
    """The split is plain arithmetic: on float64 torch tensors (eager, differentiable) it gives
    the numpy rows to rounding."""
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(5)
    s, u, physics = lag_batch(rng, 500)
    on_numpy = K.join(K.flatten(K.advance_taut(K.unflatten(s, 1, True), u, physics, 0.02, 3)), (500,))

    def tensors(components):
        return tuple(torch.as_tensor(c) for c in components)

    torch_physics = physics._replace(attitude_gains=(torch.as_tensor(physics.attitude_gains[0]),),
                                     load_force=tensors(physics.load_force),
                                     quad_forces=(tensors(physics.quad_forces[0]),))
    state = K.unflatten(tensors(s), 1, True)
    on_torch = torch.stack(K.flatten(K.advance_taut(state, tensors(u), torch_physics, 0.02, 3)), -1)
    assert np.max(np.abs(on_torch.numpy() - on_numpy)) < 1e-13
