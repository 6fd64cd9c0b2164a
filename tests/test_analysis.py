"""Tests of slungload_gym.analysis: the paper's linear theory against independent computations.

References used here are independent of the code under test: numpy.roots of hand-derived
polynomials (E4, E6, E7, (17)), scipy's brentq on those polynomials, a stand-alone RK4 of the
seed's printed tension (E1), and nonlinear simulations with dynamics.integrate.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from slungload_baselines import analysis_report
from slungload_gym import analysis, dynamics
from slungload_gym.analysis import attitude_gain as attitude_gain_module
from slungload_gym.analysis import (
    chain_polynomials,
    closed_loop_jacobian,
    critical_attitude_gain,
    eigenvalues,
    routh_first_column,
    routh_sign_changes,
)
from slungload_gym.control import PaperController, PaperGains
from slungload_gym.dynamics import SlungLoadParams

PARAMS = SlungLoadParams()
GAINS = PaperGains()


def hand_quartic(params, gains, k_theta_sign=-1.0):
    """E4 quartic; k_theta_sign=+1 gives the seed's (18) convention."""
    gl, w2 = params.g / params.L, params.pendulum_frequency_squared
    return np.array([1.0, gains.kv_h, gains.kp_h + k_theta_sign * gains.k_theta + w2, gl * gains.kv_h, gl * gains.kp_h])


def hand_quintic(params, gains, k):
    """E7 quintic, derived by hand: (s + k̄)(s⁴ + w²s²) + k̄[(k_p + k_v s)(g/L + s²) − k_θ s²]."""
    gl, w2 = params.g / params.L, params.pendulum_frequency_squared
    kp, kv, kt = gains.kp_h, gains.kv_h, gains.k_theta
    return np.array([1.0, k, w2 + k * kv, k * (w2 + kp - kt), k * gl * kv, k * gl * kp])


def max_real(coeffs):
    return float(np.max(np.roots(coeffs).real))


def assert_multiset_close(actual, expected, atol):
    """Every expected complex value is matched by a distinct actual one within atol."""
    remaining = list(np.asarray(actual, dtype=complex))
    for value in np.asarray(expected, dtype=complex):
        distances = [abs(value - r) for r in remaining]
        i = int(np.argmin(distances))
        assert distances[i] < atol, f"{value} not found in {remaining}"
        remaining.pop(i)


def random_cases(seed, count):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        params = SlungLoadParams(rng.uniform(0.5, 3.0), rng.uniform(0.02, 0.8), rng.uniform(0.3, 2.0), 9.81)
        gains = replace(GAINS, kp_h=rng.uniform(0.3, 8.0), kv_h=rng.uniform(0.5, 8.0), k_theta=rng.uniform(-8.0, 1.0),
                        kp_z=rng.uniform(0.3, 3.0), kv_z=rng.uniform(0.5, 3.0), ki_z=rng.uniform(0.05, 0.5))
        yield params, gains


# --------------------------------------------------------------------------------------------
# The Jacobian
# --------------------------------------------------------------------------------------------


def _minimal_field(w, params, controller, attitude_gain, h=1e-6):
    """ż̄ = d(x_to_z)(x)·ẋ by a central directional difference, and ξ̇ (independent of the product rule)."""
    z, xi = w[:-1], w[-1]
    x = dynamics.z_to_x(z, params)
    u = controller.force_from_state(x, (0, 0, 0), (0, 0, 0), xi)
    x_dot = dynamics.f_x(x, u, params) if attitude_gain is None else dynamics.f_xbar(x, u, attitude_gain, params)
    z_dot = (dynamics.x_to_z(x + h * x_dot, params) - dynamics.x_to_z(x - h * x_dot, params)) / (2 * h)
    return np.append(z_dot, controller.integral_rate(x[:3], xi))


@pytest.mark.parametrize("attitude_gain", [None, 3.0])
def test_jacobian_predicts_the_minimal_vector_field(attitude_gain):
    """J·w ≈ f(w) for small w, with f from the directional derivative of x_to_z along ẋ (the paper's f_z)."""
    jac = closed_loop_jacobian(PARAMS, GAINS, attitude_gain)
    assert jac.shape == ((11, 11) if attitude_gain is None else (13, 13))
    controller = PaperController(GAINS, PARAMS)
    rng = np.random.default_rng(3)
    direction = rng.normal(size=jac.shape[0])
    for scale in (1e-3, 1e-4):
        w = scale * direction
        field = _minimal_field(w, PARAMS, controller, attitude_gain)
        # Second-order remainder ∝ scale²; relative error ∝ scale.
        assert np.linalg.norm(field - jac @ w) < 50 * scale * np.linalg.norm(jac @ w)
    assert np.all(np.isfinite(jac))


def test_section_vii_eigenvalues_match_errata_e4_and_17():
    lam = eigenvalues(PARAMS, GAINS)
    horizontal = [-4.2142, -0.7749, -0.2554 + 3.4083j, -0.2554 - 3.4083j]
    assert_multiset_close(lam, horizontal * 2 + list(np.roots([1, 1.2, 1.0, 0.25])), atol=1e-4)
    assert np.all(lam.real < 0)
    # The (18)-convention pair +0.0694 ± 3.2733j is NOT a root of the package's closed loop...
    assert np.min(np.abs(lam - (0.0694 + 3.2733j))) > 0.1
    # ...but it is what the seed's (18) gives for the same gain (hand quartic, numpy.roots).
    assert_multiset_close(np.roots(hand_quartic(PARAMS, GAINS, +1.0)), [0.0694 + 3.2733j, 0.0694 - 3.2733j], 1e-4)
    # And it is the package's loop with k_θ = +2: (18) is (14) with k_θ → −k_θ.
    flipped = eigenvalues(PARAMS, replace(GAINS, k_theta=2.0))
    assert np.min(np.abs(flipped - (0.0694 + 3.2733j))) < 1e-4


def test_chains_decouple_and_match_hand_polynomials_and_eigenvalues():
    for params, gains in random_cases(11, 6):
        for k in (None, float(np.random.default_rng(int(gains.kp_h * 1e6)).uniform(0.2, 20.0))):
            jac = closed_loop_jacobian(params, gains, k)
            polys = chain_polynomials(jacobian=jac)
            hand_h = hand_quartic(params, gains) if k is None else hand_quintic(params, gains, k)
            for axis in ("x", "y"):
                np.testing.assert_allclose(polys[axis], hand_h, rtol=1e-7, atol=1e-7)
            np.testing.assert_allclose(polys["z"], [1.0, gains.kv_z, gains.kp_z, gains.ki_z], rtol=1e-7, atol=1e-9)
            roots = np.concatenate([np.roots(polys[a]) for a in ("x", "y", "z")])
            lam = np.linalg.eigvals(jac)
            assert_multiset_close(lam, roots, atol=1e-5 * max(1.0, np.max(np.abs(lam))))


def test_e6_printed_integral_sign_gives_a_positive_real_root():
    class PrintedIntegral(PaperController):
        def integral_rate(self, load_position_error, integral=0.0):
            return np.asarray(load_position_error, dtype=np.float64)[..., 2]  # ξ̇ = +e3ᵀp as printed in (15)

    printed = eigenvalues(PARAMS, GAINS, controller=PrintedIntegral(GAINS, PARAMS))
    reference = np.roots([1.0, 1.2, 1.0, -0.25])  # s³ + k_v s² + k_p s − k_i
    positive = reference[(reference.real > 0) & (np.abs(reference.imag) < 1e-12)].real
    assert positive.size == 1 and abs(positive[0] - 0.196) < 1e-3
    assert np.min(np.abs(printed - positive[0])) < 1e-6
    assert np.sum(printed.real > 0) == 1
    assert np.all(eigenvalues(PARAMS, GAINS).real < 0)


def test_e5_no_lag_boundary_is_k_theta_equal_g_over_L_m_over_M():
    boundary = PARAMS.g / PARAMS.L * PARAMS.m / PARAMS.M
    assert np.all(eigenvalues(PARAMS, replace(GAINS, k_theta=boundary - 1e-3)).real < 0)
    assert np.any(eigenvalues(PARAMS, replace(GAINS, k_theta=boundary + 1e-3)).real > 0)
    # The seed's own claim (k_θ > −(g/L·m/M + k_p) in the (18) sign) would admit k_θ = +2 here; it is unstable.
    assert 2.0 < PARAMS.g / PARAMS.L * PARAMS.m / PARAMS.M + GAINS.kp_h
    assert np.any(eigenvalues(PARAMS, replace(GAINS, k_theta=2.0)).real > 0)


def test_remark2_mass_error_equilibrium_and_e8_authority():
    nominal = replace(PARAMS, load_mass=0.1)
    jac = closed_loop_jacobian(PARAMS, GAINS, nominal=nominal)
    # Independent: ρ = (M + m̂)/(M + m), σ'(y) = σ̄³/(σ̄² + y²)^{3/2} at y = k_i ξ* = σ⁻¹(g(m − m̂)/(M + m̂)).
    rho = (PARAMS.M + 0.1) / PARAMS.total_mass
    needed = PARAMS.g * (PARAMS.m - 0.1) / (PARAMS.M + 0.1)
    s = GAINS.sigma_i_z
    y = s * needed / math.sqrt(s * s - needed * needed)
    slope = s ** 3 / (s * s + y * y) ** 1.5
    z_poly = chain_polynomials(jacobian=jac)["z"]
    np.testing.assert_allclose(z_poly, [1, rho * GAINS.kv_z, rho * GAINS.kp_z, rho * GAINS.ki_z * slope], rtol=1e-7)
    # E8: the integral absorbs |m − m̂| up to ≈ 0.077 kg; beyond that there is no equilibrium at the target.
    limit = (PARAMS.m - s * PARAMS.M / PARAMS.g) / (1 + s / PARAMS.g)  # smallest m̂ with g(m − m̂)/(M + m̂) < σ_i,z
    assert 0.07 < PARAMS.m - limit < 0.08
    closed_loop_jacobian(PARAMS, GAINS, nominal=replace(PARAMS, load_mass=limit + 1e-3))
    for bad in (limit - 1e-3, 1e-3):  # m̂ ≈ 0 (SlungLoadParams needs m ≥ 1e-4)
        with pytest.raises(ValueError, match="authority"):
            closed_loop_jacobian(PARAMS, GAINS, nominal=replace(PARAMS, load_mass=bad))


# --------------------------------------------------------------------------------------------
# Routh
# --------------------------------------------------------------------------------------------


def test_routh_counts_right_half_plane_roots():
    rng = np.random.default_rng(5)
    for _ in range(300):
        degree = int(rng.integers(2, 7))
        roots = rng.normal(size=degree) + 1j * 0
        pairs = degree // 2 if rng.random() < 0.5 else 0
        roots[: 2 * pairs: 2] = rng.normal(size=pairs) + 1j * rng.uniform(0.2, 3, size=pairs)
        roots[1: 2 * pairs: 2] = np.conj(roots[: 2 * pairs: 2])
        coeffs = np.real(np.poly(roots))
        assert routh_sign_changes(coeffs) == int(np.sum(roots.real > 0))


def test_routh_special_cases():
    # Zero leading entry (ε method): s⁴ + s³ + 2s² + 2s + 3 has two RHP roots.
    coeffs = [1, 1, 2, 2, 3]
    assert np.sum(np.roots(coeffs).real > 0) == 2
    assert routh_sign_changes(coeffs) == 2
    # All-zero row (auxiliary polynomial): s³ + s² + s + 1 = (s + 1)(s² + 1), no RHP root.
    assert routh_sign_changes([1, 1, 1, 1]) == 0
    # (s² + 1)(s − 1)(s + 2): one RHP root, with a zero row.
    assert routh_sign_changes(np.real(np.poly([1j, -1j, 1.0, -2.0]))) == 1
    with pytest.raises(ValueError, match="leading"):
        routh_first_column([0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        routh_first_column([1.0, np.nan])


def test_routh_first_column_of_no_lag_quartic_matches_hand_table():
    """Hand Routh table of the E4 quartic: [1, k_v, k_p − k_θ + c, (g/L)k_v(c − k_θ)/(k_p − k_θ + c), (g/L)k_p], c = (g/L)(m/M).

    (19) is this table in the (18) sign and up to positive row scalings.
    """
    for params, gains in random_cases(7, 5):
        gl, c = params.g / params.L, params.g / params.L * params.m / params.M
        kp, kv, kt = gains.kp_h, gains.kv_h, gains.k_theta
        third = kp - kt + c
        expected = [1.0, kv, third, gl * kv * (c - kt) / third, gl * kp]
        column = routh_first_column(chain_polynomials(params, gains)["x"])
        np.testing.assert_allclose(column, expected, rtol=1e-6)
        seed_19 = [1, kv, kv * (c - kt + kp), gl * (c - kt) * kv ** 2, gl * kp]  # (19) with k_θ → −k_θ (E4)
        assert np.all(np.sign(column) == np.sign(seed_19))


# --------------------------------------------------------------------------------------------
# The critical attitude gain
# --------------------------------------------------------------------------------------------


def _brentq_boundary(params, gains, lo, hi):
    return brentq(lambda k: max_real(hand_quintic(params, gains, k)), lo, hi, xtol=1e-13)


def test_section_vii_critical_attitude_gain():
    window = critical_attitude_gain(PARAMS, GAINS)
    assert window.intervals == ((window.lower, math.inf),) and window.upper == math.inf and window.z_chain_stable
    reference = _brentq_boundary(PARAMS, GAINS, 1.0, 5.0)
    assert abs(window.lower - reference) < 1e-8
    assert abs(window.lower - 1.9804) < 1e-4
    assert np.any(eigenvalues(PARAMS, GAINS, window.lower * (1 - 1e-4)).real > 0)
    assert np.all(eigenvalues(PARAMS, GAINS, window.lower * (1 + 1e-4)).real < 0)
    assert np.all(eigenvalues(PARAMS, GAINS, 1e3).real < 0)


def test_theorem_3_lower_bound_is_kp_over_kv_for_zero_k_theta():
    rng = np.random.default_rng(17)
    for _ in range(6):
        params = SlungLoadParams(rng.uniform(0.5, 3.0), rng.uniform(0.02, 0.8), rng.uniform(0.3, 2.0), 9.81)
        gains = replace(GAINS, kp_h=rng.uniform(0.3, 8.0), kv_h=rng.uniform(0.5, 8.0), k_theta=0.0)
        window = critical_attitude_gain(params, gains)
        assert window.intervals == ((window.lower, math.inf),)
        assert window.lower == pytest.approx(gains.kp_h / gains.kv_h, rel=1e-7)
    assert critical_attitude_gain(PARAMS, replace(GAINS, k_theta=0.0)).lower == pytest.approx(0.6364, abs=1e-4)


def test_corrected_27_is_necessary_but_not_sufficient():
    necessary = analysis.necessary_attitude_gain(GAINS)
    assert necessary == pytest.approx((3.5 + 2.0) / 5.5)
    k = 1.5  # satisfies (27) (1.5 > 1.0) yet is below the exact boundary ≈ 1.98
    assert k > necessary
    assert np.any(eigenvalues(PARAMS, GAINS, k).real > 0)
    rng = np.random.default_rng(23)
    stable_seen = 0
    for _ in range(400):
        gains = replace(GAINS, kp_h=rng.uniform(0.2, 8.0), kv_h=rng.uniform(0.2, 8.0), k_theta=rng.uniform(-10, 3))
        k = float(np.exp(rng.uniform(np.log(0.05), np.log(30.0))))
        if max_real(hand_quintic(PARAMS, gains, k)) < 0:
            stable_seen += 1
            assert k > analysis.necessary_attitude_gain(gains)
    assert stable_seen > 50


def test_bounded_window_when_the_no_lag_loop_is_unstable():
    """k_θ = 2 (> (g/L)(m/M)): no-lag loop unstable, yet a bounded k̄ window is stable (lag as phase lead... of Fig. 4)."""
    gains = replace(GAINS, k_theta=2.0)
    window = critical_attitude_gain(PARAMS, gains)
    assert len(window.intervals) == 1 and math.isfinite(window.upper)
    assert window.lower == pytest.approx(_brentq_boundary(PARAMS, gains, 0.5, 1.5), abs=1e-8)
    assert window.upper == pytest.approx(_brentq_boundary(PARAMS, gains, 2.0, 5.0), abs=1e-8)
    for k, stable in ((0.5 * window.lower, False), (0.5 * (window.lower + window.upper), True), (2 * window.upper, False)):
        assert bool(np.all(eigenvalues(PARAMS, gains, k).real < 0)) is stable
        assert window.contains(k) is stable
    # Beyond what any lag can fix: empty set, documented shape.
    empty = critical_attitude_gain(PARAMS, replace(GAINS, k_theta=5.0))
    assert empty.is_empty and empty.intervals == () and empty.lower == math.inf


def test_unstable_z_chain_empties_the_window():
    gains = replace(GAINS, ki_z=1.5)  # k_i,z > k_p,z k_v,z = 1.2
    assert max_real([1, gains.kv_z, gains.kp_z, gains.ki_z]) > 0
    window = critical_attitude_gain(PARAMS, gains)
    assert not window.z_chain_stable and window.is_empty and len(window.horizontal_intervals) == 1


def test_bad_inputs_raise_with_names():
    with pytest.raises(ValueError, match="attitude_gain"):
        closed_loop_jacobian(PARAMS, GAINS, -1.0)
    with pytest.raises(ValueError, match="attitude_gain"):
        closed_loop_jacobian(PARAMS, GAINS, "fast")
    with pytest.raises(ValueError, match="k_max"):
        critical_attitude_gain(PARAMS, GAINS, k_max=math.nan)


# --------------------------------------------------------------------------------------------
# Theory against nonlinear simulation
# --------------------------------------------------------------------------------------------


def _simulate(z0, duration, attitude_gain=None, dt=0.02, substeps=2):
    """Nonlinear closed loop: dynamics.integrate (ZOH force) and forward-Euler ξ, both at dt."""
    controller = PaperController(GAINS, PARAMS)
    x, xi = dynamics.z_to_x(z0[:-1], PARAMS), float(z0[-1])
    history = []
    for _ in range(int(round(duration / dt))):
        history.append(np.append(dynamics.x_to_z(x, PARAMS), xi))
        u = controller.force_from_state(x, (0, 0, 0), (0, 0, 0), xi)
        rate = float(controller.integral_rate(x[:3], xi))
        x = dynamics.integrate(x, u, dt, PARAMS, substeps=substeps, attitude_gain=attitude_gain)
        xi += dt * rate
    return np.arange(len(history)) * dt, np.array(history)


def _envelope_slope(t, signal, t_start):
    a = np.abs(signal)
    peaks = [i for i in range(1, len(a) - 1) if a[i] > a[i - 1] and a[i] >= a[i + 1] and t[i] > t_start]
    assert len(peaks) >= 8
    return float(np.polyfit(t[peaks], np.log(a[peaks]), 1)[0])


def test_small_perturbation_decays_at_the_dominant_eigenvalue_rate():
    z0 = np.zeros(11)
    z0[0], z0[7] = 0.03, 0.02
    t, history = _simulate(z0, 30.0)
    slope = _envelope_slope(t, history[:, 0], 5.0)
    dominant = float(eigenvalues(PARAMS, GAINS).real.max())
    assert dominant == pytest.approx(-0.2554, abs=1e-4)
    assert slope == pytest.approx(dominant, rel=0.10)
    assert np.all(np.isfinite(history))


def test_attitude_gain_just_below_critical_diverges_just_above_converges():
    critical = critical_attitude_gain(PARAMS, GAINS).lower
    for factor, grows in ((0.85, True), (1.15, False)):
        k = factor * critical
        z0 = np.zeros(13)
        z0[0] = 0.01
        t, history = _simulate(z0, 30.0, attitude_gain=k)
        slope = _envelope_slope(t, history[:, 0], 5.0)
        assert (slope > 0) is grows, (factor, slope)
        assert (float(eigenvalues(PARAMS, GAINS, k).real.max()) > 0) is grows
        early = np.abs(history[(t > 5) & (t < 10), 0]).max()
        late = np.abs(history[t > 25, 0]).max()
        assert (late > 2 * early) if grows else (late < 0.8 * early), (factor, early, late)
        # The rate itself is that of the sampled loop (force held over dt), not of the continuous one.
        mu = np.linalg.eigvals(analysis.sampled_data_jacobian(PARAMS, GAINS, k, dt=0.02, substeps=2))
        assert slope == pytest.approx(float(np.log(np.abs(mu)).max()) / 0.02, rel=0.10)


def test_sampled_loop_needs_a_slightly_faster_attitude_loop():
    """The zero-order hold acts like a dt/2 delay: the sampled critical k̄ exceeds the continuous one by O(dt)."""
    continuous = critical_attitude_gain(PARAMS, GAINS).lower
    sampled = {dt: analysis.sampled_critical_attitude_gain(PARAMS, GAINS, dt=dt, xtol=1e-9) for dt in (0.02, 0.01)}
    assert continuous < sampled[0.01] < sampled[0.02]
    excess_ratio = (sampled[0.02] - continuous) / (sampled[0.01] - continuous)
    assert 1.8 < excess_ratio < 2.2  # first order in dt
    # Between the two edges the continuous theory says stable, the dt = 0.02 loop grows, and so does the simulation.
    k = 0.5 * (continuous + sampled[0.02])
    assert np.all(eigenvalues(PARAMS, GAINS, k).real < 0)
    z0 = np.zeros(13)
    z0[0] = 0.01
    t, history = _simulate(z0, 30.0, attitude_gain=k)
    assert _envelope_slope(t, history[:, 0], 5.0) > 0
    # The no-lag sampled map agrees with the continuous spectrum to O(dt): |μ| = exp(Re λ dt).
    mu = np.linalg.eigvals(analysis.sampled_data_jacobian(PARAMS, GAINS, None, dt=0.02))
    assert float(np.log(np.abs(mu)).max()) / 0.02 == pytest.approx(-0.2554, rel=0.05)


def _sampled_radius(params, gains, k, dt=0.02, substeps=dynamics.DEFAULT_SUBSTEPS):
    """Spectral radius of the one-step map, straight from sampled_data_jacobian."""
    jac = analysis.sampled_data_jacobian(params, gains, k, dt=dt, substeps=substeps)
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


SAMPLED_CASES = [
    pytest.param(PARAMS, -2.0, dynamics.DEFAULT_SUBSTEPS, id="paper-k_theta=-2"),
    pytest.param(PARAMS, 0.0, dynamics.DEFAULT_SUBSTEPS, id="paper-k_theta=0"),
    pytest.param(PARAMS, 2.0, dynamics.DEFAULT_SUBSTEPS, id="paper-k_theta=+2"),
    pytest.param(PARAMS, -2.0, 2, id="paper-k_theta=-2-2substeps"),
    pytest.param(SlungLoadParams(quad_mass=1.0, load_mass=0.3, cable_length=0.5), 2.0, dynamics.DEFAULT_SUBSTEPS,
                 id="M=1,m=0.3,L=0.5-k_theta=+2"),
    pytest.param(SlungLoadParams(quad_mass=2.5, load_mass=0.6, cable_length=1.6), 1.5, dynamics.DEFAULT_SUBSTEPS,
                 id="M=2.5,m=0.6,L=1.6-k_theta=1.5"),
]


@pytest.mark.parametrize("params, k_theta, substeps", SAMPLED_CASES)
def test_sampled_stable_set_agrees_with_the_spectral_radius_on_a_grid(params, k_theta, substeps):
    """Every k̄ inside a reported interval has spectral radius < 1, every k̄ outside has ≥ 1.

    The check grid (130 points, offset from the scan's 400) spans the whole scanned range; points
    within 0.2 % of an edge are skipped, where the radius is 1 to within the check's resolution.
    """
    gains = replace(GAINS, k_theta=k_theta)
    stable = analysis.sampled_attitude_gain_set(params, gains, substeps=substeps)
    lo, hi = stable.scan_range
    assert lo <= 0.01 and hi >= 2.785 * substeps / 0.02  # the scan covers the RK4 limit of the r modes
    assert not stable.is_empty
    edges = [e for iv in stable.intervals for e in iv]
    assert all(lo <= a < b <= hi for a, b in stable.intervals) and edges == sorted(edges)
    grid = np.geomspace(lo, hi, 131)[:-1] * 1.0037
    checked = 0
    for k in grid:
        if any(abs(k - e) < 2e-3 * e for e in edges):
            continue
        radius = _sampled_radius(params, gains, float(k), substeps=substeps)
        assert (radius < 1.0) == stable.contains(float(k)), (k, radius, stable.intervals)
        checked += 1
    assert checked > 120
    for a, b in stable.intervals:  # each reported edge inside the scan is a crossing of radius 1
        for edge in (a, b):
            if lo < edge < hi:
                assert _sampled_radius(params, gains, edge * (1 - 1e-4), substeps=substeps) != pytest.approx(
                    _sampled_radius(params, gains, edge * (1 + 1e-4), substeps=substeps), abs=0.0)
                below = _sampled_radius(params, gains, edge * (1 - 1e-3), substeps=substeps) < 1.0
                above = _sampled_radius(params, gains, edge * (1 + 1e-3), substeps=substeps) < 1.0
                assert below != above, edge


def test_sampled_stable_set_is_bounded_for_positive_k_theta():
    """k_θ = +2: the sampled loop is unstable at k̄ = 3, 3.5, 10 (radius > 1), so the set must end below 3."""
    gains = replace(GAINS, k_theta=2.0)
    stable = analysis.sampled_attitude_gain_set(PARAMS, gains)
    for k in (3.0, 3.5, 10.0):
        assert _sampled_radius(PARAMS, gains, k) > 1.0
        assert not stable.contains(k)
    assert len(stable.intervals) == 1 and stable.upper < 3.0 and not stable.stable_at_scan_end
    # Inside the continuous window (0.850, 3.036), shifted by the hold as at its lower edge.
    window = critical_attitude_gain(PARAMS, gains)
    assert window.lower < stable.lower < stable.upper < window.upper
    assert analysis.sampled_critical_attitude_gain(PARAMS, gains) == stable.lower


def test_sampled_stable_set_ends_at_the_rk4_limit_of_the_thrust_direction():
    """For k_θ = −2 the set is bounded above too: RK4 stops resolving ṙ = −k̄(·) at k̄·dt/substeps = 2.785."""
    for substeps in (2, 3):
        stable = analysis.sampled_attitude_gain_set(PARAMS, GAINS, substeps=substeps)
        rk4_limit = 2.785293563405282 * substeps / 0.02  # root of |1 + z + z²/2 + z³/6 + z⁴/24| = 1
        assert len(stable.intervals) == 1
        assert stable.upper == pytest.approx(rk4_limit, rel=1e-4)  # the r modes are −k̄ up to a small coupling
        assert _sampled_radius(PARAMS, GAINS, 1.01 * rk4_limit, substeps=substeps) > 1.0


def test_negative_set_scan_finds_crossings_inside_one_grid_cell():
    """A dip below zero narrower than a grid cell (no sign change on the grid) is still found."""
    ks = np.geomspace(0.1, 100.0, 50)
    centre = math.sqrt(ks[20] * ks[21])  # between two grid points
    half_width = 0.3 * math.log(ks[21] / ks[20])  # both crossings inside the same cell

    def margin(k):
        return (math.log(k / centre) ** 2 - half_width ** 2) * (1.0 if k < 50.0 else -1.0)

    intervals, at_start, at_end = attitude_gain_module._negative_set_by_scan(margin, 0.1, 100.0, 50, 1e-12)
    assert not at_start and at_end
    assert len(intervals) == 2
    (a, b), (c, d) = intervals
    assert a == pytest.approx(centre * math.exp(-half_width), rel=1e-9)
    assert b == pytest.approx(centre * math.exp(half_width), rel=1e-9)
    assert c == pytest.approx(50.0, rel=1e-9) and d == 100.0


def test_hover_lag_scenario_gain_is_unchanged_and_sampled_stable():
    """The hover-lag scenario (shipped checkpoints) keeps 1.15 × the continuous critical gain, 2.27742 s⁻¹."""
    from slungload_baselines.suite import HOVER_LAG_FACTOR, hover_lag_attitude_gain

    k = hover_lag_attitude_gain()
    assert k == HOVER_LAG_FACTOR * critical_attitude_gain(PARAMS, GAINS).lower
    assert k == pytest.approx(2.27742, abs=1e-5)
    assert _sampled_radius(PARAMS, GAINS, k) < 1.0  # the env's sampled loop is stable there


def test_printed_tension_drifts_corrected_does_not():
    """E1: a stand-alone RK4 of (5) with the seed's printed T = m/(M+m)(uᵀn + M L|V − v|²) leaves Ω_x."""
    M, m, L, g = PARAMS.M, PARAMS.m, PARAMS.L, PARAMS.g
    e3 = np.array([0.0, 0.0, 1.0])
    u = PARAMS.hover_force * e3

    def field(x, printed):
        p, v, P, V = x[:3], x[3:6], x[6:9], x[9:12]
        n = (P - p) / L
        w2 = float(np.sum((V - v) ** 2))
        T = m / (M + m) * (u @ n + (M * L if printed else M / L) * w2)
        return np.concatenate([v, T / m * n - g * e3, V, u / M - T / M * n - g * e3])

    z0 = np.zeros(10)
    z0[9] = 3.0  # cable vertical, swinging at 3 rad/s
    drift = {}
    for printed in (True, False):
        x, dt, lengths = dynamics.z_to_x(z0, PARAMS), 2e-3, []
        for _ in range(5000):  # 10 s
            k1 = field(x, printed)
            k2 = field(x + 0.5 * dt * k1, printed)
            k3 = field(x + 0.5 * dt * k2, printed)
            k4 = field(x + dt * k3, printed)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            lengths.append(np.linalg.norm(x[6:9] - x[:3]))
        drift[printed] = float(np.max(np.abs(np.array(lengths) - L)))
    assert drift[True] > 0.05  # ≈ 0.061 m: the cable stretches to ≈ 0.961 m
    assert drift[False] < 1e-8


# --------------------------------------------------------------------------------------------
# CLI and layering
# --------------------------------------------------------------------------------------------


def test_cli_writes_json_and_figures(tmp_path, capsys):
    assert analysis_report.main(["--out", str(tmp_path), "--attitude-gain", "3"]) == 0
    printed = capsys.readouterr().out
    assert "Critical attitude gain" in printed and "1.98" in printed
    report = json.loads((tmp_path / "analysis.json").read_text())
    assert report["attitude_gain_window"]["lower"] == pytest.approx(1.98037, abs=1e-4)
    assert report["attitude_gain_window"]["upper"] == "inf"
    assert report["no_lag"]["stable"] and report["lag"]["stable"]
    assert report["sampled_data"]["critical_attitude_gain"] > report["attitude_gain_window"]["lower"]
    stable_set = report["sampled_data"]["stable_set"]
    assert stable_set["intervals"][0][0] == report["sampled_data"]["critical_attitude_gain"]
    assert "sampled loop" in printed and f"scanned k̄ ∈ [{stable_set['scan_range'][0]:g}" in printed
    np.testing.assert_allclose(report["no_lag"]["chain_polynomials"]["z"], [1, 1.2, 1.0, 0.25], atol=1e-9)
    for name in ("fig3_root_locus_k_theta.png", "fig4_root_locus_attitude_gain.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_options_and_errors(tmp_path, capsys):
    assert analysis_report.main(["--no-plots", "--out", str(tmp_path), "--k-theta", "0", "--attitude-gain", "0.5",
                          "--dt", "0"]) == 0
    report = json.loads((tmp_path / "analysis.json").read_text())
    assert report["attitude_gain_window"]["lower"] == pytest.approx(3.5 / 5.5, rel=1e-7)
    assert not report["lag"]["stable"]  # 0.5 < k_p/k_v (Theorem 3)
    assert not (tmp_path / "fig3_root_locus_k_theta.png").exists() and "sampled_data" not in report
    assert analysis_report.main(["--no-plots", "--out", str(tmp_path), "--kv-h", "-1"]) == 2
    assert "argument --kv-h:" in capsys.readouterr().err  # the flag, not PaperGains.kv_h (issue 24)
    assert analysis_report.main(["--no-plots", "--out", str(tmp_path), "--nominal-load-mass", "0.01"]) == 2
    assert "authority" in capsys.readouterr().err


def test_import_pulls_no_plotting_or_learning_library():
    code = ("import sys, slungload_gym.analysis; "
            "bad = [m for m in ('matplotlib', 'torch', 'stable_baselines3') if m in sys.modules]; "
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def test_e2_printed_chart_is_not_the_inverse_of_the_parametrization():
    """θ̂(n) as printed, (−arcsin n_z, arctan(n_x/n_y)), fails to invert n̂ of (8); the package's chart does."""
    rng = np.random.default_rng(29)
    angles = rng.uniform(-1.2, 1.2, size=(50, 2))
    n = dynamics.direction_from_angles(angles)
    printed = np.stack([-np.arcsin(n[:, 2]), np.arctan(n[:, 0] / n[:, 1])], axis=-1)
    assert np.min(np.max(np.abs(printed - angles), axis=-1)) > 1e-3
    np.testing.assert_allclose(dynamics.cable_angles(n), angles, atol=1e-12)
    # At the hover direction e3 the printed chart is singular: φ = −π/2 and arctan(0/0).
    assert -np.arcsin(1.0) == pytest.approx(-math.pi / 2)


def test_cli_prints_every_sampled_interval_for_positive_k_theta(tmp_path, capsys):
    """`slungload analyze --k-theta 2` used to print only "k̄ > 0.927811"; it must print the bounded set."""
    assert analysis_report.main(["--no-plots", "--out", str(tmp_path), "--k-theta", "2"]) == 0
    printed = capsys.readouterr().out
    report = json.loads((tmp_path / "analysis.json").read_text())
    (lo, hi), = report["sampled_data"]["stable_set"]["intervals"]
    assert hi < 3.0 and _sampled_radius(PARAMS, replace(GAINS, k_theta=2.0), 0.5 * (lo + hi)) < 1.0
    assert f"stable for k̄ ∈ ({lo:.6g}, {hi:.6g}) s⁻¹" in printed
    assert "k̄ > 0.927811" not in printed


def test_fig4_draws_the_sampled_stable_sets(tmp_path, monkeypatch):
    """Fig. 4's lower panel has one continuous and one sampled bar per stable interval, at the computed edges."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    captured = {}
    monkeypatch.setattr(analysis_report, "_save_figure", lambda fig, plt_, out_dir, filename: captured.setdefault("fig", fig))
    analysis_report.plot_root_locus_attitude_gain(PARAMS, GAINS, k_theta_values=(2.0,), out_dir=tmp_path)
    fig = captured["fig"]
    try:
        bars = fig.axes[1]
        assert bars.get_xscale() == "log" and "bar k" in bars.get_xlabel()
        segments = sorted(tuple(line.get_xdata()) for line in bars.lines
                          if len(line.get_xdata()) == 2 and line.get_xdata()[0] != line.get_xdata()[1])
        window = critical_attitude_gain(PARAMS, replace(GAINS, k_theta=2.0))
        stable = analysis.sampled_attitude_gain_set(PARAMS, replace(GAINS, k_theta=2.0))
        assert segments == sorted([tuple(window.intervals[0]), tuple(stable.intervals[0])])
        labels = [t.get_text() for t in bars.get_legend().get_texts()]
        assert any("sampled loop" in t for t in labels) and any("continuous loop" in t for t in labels)
        assert all(h.get_linestyle() != "None" for h in bars.get_legend().legend_handles)
    finally:
        plt.close(fig)


@pytest.mark.parametrize("k_theta", [0.0, -0.5, -2.0])
def test_critical_attitude_gain_intervals_are_separated_by_unstable_gains(k_theta):
    """Each gap between two stable intervals holds an unstable gain on the full 13×13 Jacobian,
    and just below the window's lower edge the loop is unstable: at k_θ = 0 a double root of a
    Hurwitz determinant used to come back as two roots 8e-16 apart, cutting the stable set into
    two touching intervals with a 'gap' that was stable."""
    gains = replace(GAINS, k_theta=k_theta)
    window = critical_attitude_gain(PARAMS, gains)
    assert window.intervals
    for (_, hi), (lo, _) in zip(window.intervals[:-1], window.intervals[1:]):
        jac = closed_loop_jacobian(PARAMS, gains, 0.5 * (hi + lo))
        assert np.any(np.linalg.eigvals(jac).real >= 0.0), (hi, lo)
    below = window.lower * (1.0 - 1e-3)
    assert np.any(np.linalg.eigvals(closed_loop_jacobian(PARAMS, gains, below)).real > 0.0)
    inside = window.lower * (1.0 + 1e-3)
    assert np.all(np.linalg.eigvals(closed_loop_jacobian(PARAMS, gains, inside)).real < 0.0)
