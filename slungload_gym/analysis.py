"""The paper's stability analysis (Sections V–VI) reproduced from the package's own code.

Nothing here is a hand-typed matrix. The closed-loop Jacobian is obtained by differentiating
the package's vector fields (:func:`slungload_gym.dynamics.f_x`, :func:`~slungload_gym.dynamics.f_xbar`)
under the package's controller (:class:`slungload_gym.control.PaperController`) in the paper's
minimal coordinates, and everything else (chain polynomials, Routh columns, the critical
attitude gain, the root loci of Figs. 3–4) is derived from that Jacobian.

Coordinates (documented order of the Jacobian's rows and columns):

* no attitude loop, (16), 11 states: ``z = (p_x, p_y, p_z, v_x, v_y, v_z, φ, θ, ω_φ, ω_θ)`` then ``ξ``;
* first-order attitude loop, Section VI, 13 states: the same ten, then the angles ``(φ̄, θ̄)`` of
  the thrust direction r by the same chart (8) (E2), then ``ξ``.

At the equilibrium the three axes decouple (the similarity transform P of Section V):
x ↔ ``(p_x, v_x, θ, ω_θ[, θ̄])``, y ↔ ``(p_y, v_y, φ, ω_φ[, φ̄])``, z ↔ ``(p_z, v_z, ξ)``.

Sign conventions follow the package (see ``docs/ERRATA.md``): the k_θ term of (14) as printed
(E4), so the paper's (18)–(19), (26)–(27) read −k_θ; the integral as negative feedback (E6).

Hand-derived reference polynomials (used only to cross-check, and by the figures' captions):

* z chain (17): ``s³ + k_v,z s² + k_p,z s + k_i,z``;
* horizontal, no lag (E4): ``s⁴ + k_v s³ + (k_p − k_θ + w²) s² + (g/L) k_v s + (g/L) k_p``;
* horizontal, lag (E7): ``s⁵ + k̄ s⁴ + (w² + k̄ k_v) s³ + k̄ (w² + k_p − k_θ) s² + k̄ (g/L) k_v s + k̄ (g/L) k_p``.

matplotlib is imported lazily, only inside the plotting functions.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.polynomial import Polynomial

from . import dynamics
from .control import PaperController, PaperGains
from .dynamics import SlungLoadParams

__all__ = [
    "AXES",
    "chain_indices",
    "closed_loop_equilibrium_integral",
    "closed_loop_jacobian",
    "eigenvalues",
    "chain_polynomials",
    "hand_derived_polynomials",
    "attitude_gain_pencil",
    "routh_first_column",
    "routh_sign_changes",
    "hurwitz_determinants",
    "is_hurwitz",
    "AttitudeGainWindow",
    "critical_attitude_gain",
    "necessary_attitude_gain",
    "sampled_data_jacobian",
    "sampled_spectral_radius",
    "SampledAttitudeGainSet",
    "default_sampled_scan_range",
    "sampled_attitude_gain_set",
    "sampled_critical_attitude_gain",
    "plot_root_locus_k_theta",
    "plot_root_locus_attitude_gain",
    "analyze",
    "main",
]

AXES = ("x", "y", "z")

# Central-difference step in the minimal coordinates [m, m/s, rad, rad/s, m·s]. With one
# Richardson extrapolation (steps h and h/2) the truncation error is O(h⁴) ≈ 1e-12 relative
# (the field is analytic near the equilibrium and its derivatives are O(1)–O(10²)), while the
# round-off is ≈ ε·|f|/h ≈ 2e-16·15 N / 1e-3 ≈ 3e-12. Both are far below what any test or
# Routh entry needs.
_FD_STEP = 1e-3


# ---------------------------------------------------------------------------------------------
# Closed loop in minimal coordinates
# ---------------------------------------------------------------------------------------------


def chain_indices(attitude_gain: Any = None) -> dict[str, tuple[int, ...]]:
    """Indices of each axis' chain in the Jacobian's state order (see module docstring).

    Each tuple starts with the chain's position-like output (p_x, p_y and ξ, the paper's seeds
    of the similarity transform P).
    """
    if attitude_gain is None:
        return {"x": (0, 3, 7, 9), "y": (1, 4, 6, 8), "z": (10, 2, 5)}
    return {"x": (0, 3, 7, 9, 11), "y": (1, 4, 6, 8, 10), "z": (12, 2, 5)}


def _make_controller(params: SlungLoadParams, gains: PaperGains, nominal: SlungLoadParams | None,
                     controller: PaperController | None) -> PaperController:
    if controller is not None:
        return controller
    return PaperController(gains, params if nominal is None else nominal)


def _check_attitude_gain(attitude_gain: Any) -> float | None:
    if attitude_gain is None:
        return None
    try:
        k = float(attitude_gain)
    except (TypeError, ValueError):
        raise ValueError(f"attitude_gain must be a positive number or None, got {attitude_gain!r}") from None
    if not math.isfinite(k) or k <= 0.0:
        raise ValueError(f"attitude_gain must be finite and positive, got {attitude_gain!r}")
    return k


def closed_loop_equilibrium_integral(params: SlungLoadParams, controller: PaperController) -> float:
    """ξ* such that the controller holds the true hover force (M+m)g with the load at the target.

    Zero when the controller's nominal masses and gravity are the true ones. Otherwise (Remark 2,
    E8) σ(k_i,z ξ*, σ_i,z) = (M+m)g/(M̂+m̂) − ĝ, which exists only if that is below σ_i,z in
    magnitude; a ValueError says so when it is not.
    """
    gains = controller.gains
    needed = params.hover_force / controller.total_mass - controller.gravity
    if abs(needed) >= gains.sigma_i_z:
        raise ValueError(
            f"no equilibrium with the load at the target: the integral must supply {needed:+.4f} m/s², "
            f"beyond its authority σ_i,z = {gains.sigma_i_z} m/s² (E8)")
    # Inverse of σ(x, σ̄) = σ̄ x / √(σ̄² + x²).
    bound = gains.sigma_i_z
    return float(bound * needed / math.sqrt(bound * bound - needed * needed) / gains.ki_z)


def _closed_loop_x_rates(w: np.ndarray, params: SlungLoadParams, controller: PaperController,
                         attitude_gain: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For minimal states w = (z̄, ξ) (..., n): the physical state x, ẋ and ξ̇ of the closed loop."""
    z, xi = w[..., :-1], w[..., -1]
    x = dynamics.z_to_x(z, params)
    # The force from the state with the target at the origin (force_from_state, written over the
    # array namespace so that torch's autograd can differentiate it too).
    u = controller.force(x[..., 0:3], x[..., 3:6], dynamics.cable_direction(x), dynamics.relative_velocity(x), xi)
    if attitude_gain is None:
        x_dot = dynamics.f_x(x, u, params)
    else:
        x_dot = dynamics.f_xbar(x, u, attitude_gain, params)
    xi_dot = controller.integral_rate(x[..., 0:3], xi)
    if isinstance(x, np.ndarray):
        return x, x_dot, np.broadcast_to(np.asarray(xi_dot, dtype=np.float64), x.shape[:-1])
    return x, x_dot, xi_dot


def _central_jacobian(func, point: np.ndarray, step: float = _FD_STEP) -> np.ndarray:
    """d func / d point by Richardson-extrapolated central differences; func is batched."""
    n = point.shape[-1]
    eye = np.eye(n)

    def central(h: float) -> np.ndarray:
        plus = func(point + h * eye)  # (n, m): row j is func at point + h e_j
        minus = func(point - h * eye)
        return ((plus - minus) / (2.0 * h)).T

    coarse, fine = central(step), central(0.5 * step)
    return (4.0 * fine - coarse) / 3.0


def closed_loop_jacobian(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                         attitude_gain: Any = None, *, nominal: SlungLoadParams | None = None,
                         controller: PaperController | None = None, step: float = _FD_STEP,
                         method: str = "fd") -> np.ndarray:
    """The closed-loop Jacobian A of (16) (11×11) or Ā of Section VI (13×13) at the equilibrium.

    Built from the package's code: z̄ → x by ``dynamics.z_to_x``, the force by
    ``PaperController.force_from_state(x, 0, 0, ξ)`` (target at the origin), ẋ by ``f_x`` /
    ``f_xbar`` and ξ̇ by ``controller.integral_rate``; then ż̄ = d(x_to_z)(x)·ẋ. At the
    equilibrium ẋ = 0, so the product rule leaves A_z = d(x_to_z)(x*) · dẋ/dw exactly, and both
    factors are taken by Richardson central differences (step ``step``, see ``_FD_STEP``), or with
    ``method="autograd"`` by torch's reverse-mode autodiff through the same code (exact to
    rounding; imports torch).

    Args:
        params: the true physical parameters.
        gains: the controller gains (ignored when ``controller`` is given).
        attitude_gain: k̄ of (21); None for the model without attitude loop.
        nominal: the controller's nominal parameters (default: ``params``). With a mass error the
            linearization is taken at ξ* of :func:`closed_loop_equilibrium_integral`.
        controller: a ready controller (e.g. a subclass with another integral law).
        step: the finite-difference step.
        method: "fd" (default, numpy only) or "autograd" (torch.func.jacrev).

    Raises:
        ValueError: bad attitude gain, or no equilibrium at the target (E8), or the computed
            point is not an equilibrium of the package's closed loop.
    """
    k = _check_attitude_gain(attitude_gain)
    controller = _make_controller(params, gains, nominal, controller)
    if not (math.isfinite(step) and step > 0.0):
        raise ValueError(f"step must be finite and positive, got {step!r}")
    n_z = dynamics.MINIMAL_DIM + (0 if k is None else 2)
    w_star = np.zeros(n_z + 1)
    w_star[-1] = closed_loop_equilibrium_integral(params, controller)
    x_star, x_dot_star, xi_dot_star = _closed_loop_x_rates(w_star, params, controller, k)
    residual = float(max(np.max(np.abs(x_dot_star)), abs(float(xi_dot_star))))
    if residual > 1e-9:
        raise ValueError(f"the hover point is not an equilibrium of this closed loop (|f| = {residual:.3e})")

    def rates(w: np.ndarray) -> np.ndarray:
        _, x_dot, xi_dot = _closed_loop_x_rates(w, params, controller, k)
        xp = dynamics.namespace_of(x_dot)
        return xp.concat([x_dot, xi_dot[..., None]], axis=-1)

    if method == "autograd":
        import torch
        from torch.func import jacrev

        d_rates = jacrev(rates)(torch.as_tensor(w_star, dtype=torch.float64)).numpy()
        d_chart = jacrev(lambda x: dynamics.x_to_z(x, params))(torch.as_tensor(x_star, dtype=torch.float64)).numpy()
    elif method == "fd":
        d_rates = _central_jacobian(rates, w_star, step)  # (n_x + 1, n_z + 1)
        d_chart = _central_jacobian(lambda x: dynamics.x_to_z(x, params), x_star, step)  # (n_z, n_x)
    else:
        raise ValueError(f"method must be 'fd' or 'autograd', got {method!r}")
    jac = np.empty((n_z + 1, n_z + 1))
    jac[:n_z] = d_chart @ d_rates[:-1]
    jac[n_z] = d_rates[-1]
    return jac


def eigenvalues(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                attitude_gain: Any = None, *, nominal: SlungLoadParams | None = None,
                controller: PaperController | None = None) -> np.ndarray:
    """Eigenvalues of :func:`closed_loop_jacobian`, sorted by decreasing real part."""
    lam = np.linalg.eigvals(closed_loop_jacobian(params, gains, attitude_gain, nominal=nominal,
                                                 controller=controller))
    return lam[np.lexsort((-lam.imag, -lam.real))]


# ---------------------------------------------------------------------------------------------
# Chain polynomials
# ---------------------------------------------------------------------------------------------


def _faddeev_leverrier(a: np.ndarray) -> np.ndarray:
    """Characteristic polynomial coefficients (highest power first) without eigenvalues."""
    n = a.shape[0]
    coeffs = np.zeros(n + 1)
    coeffs[0] = 1.0
    m = np.zeros_like(a)
    for k in range(1, n + 1):
        m = a @ m + coeffs[k - 1] * np.eye(n)
        coeffs[k] = -np.trace(a @ m) / k
    return coeffs


def _chain_polynomial(block: np.ndarray) -> np.ndarray:
    """Characteristic polynomial of a chain block, via the paper's similarity transform.

    With the output e = e_1 (the chain's position), the observability (Krylov) basis
    O = [eᵀ; eᵀA; …; eᵀA^{n−1}] turns the block into the companion form of (17)/(18)/(24):
    eᵀAⁿ = Σ a_i eᵀA^i gives p⁽ⁿ⁾ = Σ a_i p⁽ⁱ⁾ and s^n − Σ a_i s^i. Falls back to
    Faddeev–LeVerrier if O is ill-conditioned (output not observable).
    """
    n = block.shape[0]
    rows = [np.eye(n)[0]]
    for _ in range(n):
        rows.append(rows[-1] @ block)
    basis = np.array(rows[:n])
    if np.linalg.cond(basis) > 1e8:
        return _faddeev_leverrier(block)
    a = np.linalg.solve(basis.T, rows[n])  # eᵀAⁿ = aᵀ O
    return np.concatenate([[1.0], -a[::-1]])


def chain_polynomials(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                      attitude_gain: Any = None, *, nominal: SlungLoadParams | None = None,
                      controller: PaperController | None = None, jacobian: np.ndarray | None = None,
                      coupling_tol: float = 1e-7) -> dict[str, np.ndarray]:
    """Characteristic polynomials of the x, y, z chains, from the package's Jacobian.

    Returns ``{"x": c_x, "y": c_y, "z": c_z}``, coefficient arrays with the highest power first
    (monic): degree 4 / 4 / 3 without attitude loop, 5 / 5 / 3 with one.

    Raises:
        ValueError: if the Jacobian does not decouple into the three chains (entries linking
            different axes larger than ``coupling_tol`` times its largest entry).
    """
    if jacobian is None:
        jacobian = closed_loop_jacobian(params, gains, attitude_gain, nominal=nominal, controller=controller)
    jacobian = np.asarray(jacobian, dtype=np.float64)
    k = None if jacobian.shape[0] == dynamics.MINIMAL_DIM + 1 else 1.0
    chains = chain_indices(k)
    scale = float(np.max(np.abs(jacobian)))
    out: dict[str, np.ndarray] = {}
    for axis, idx in chains.items():
        idx_list = list(idx)
        others = [i for i in range(jacobian.shape[0]) if i not in idx]
        coupling = max(float(np.max(np.abs(jacobian[np.ix_(idx_list, others)]))),
                       float(np.max(np.abs(jacobian[np.ix_(others, idx_list)]))))
        if coupling > coupling_tol * scale:
            raise ValueError(f"the {axis} chain does not decouple at this point (coupling {coupling:.3e})")
        out[axis] = _chain_polynomial(jacobian[np.ix_(idx_list, idx_list)])
    return out


def hand_derived_polynomials(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                             attitude_gain: Any = None) -> dict[str, np.ndarray]:
    """The hand-derived chain polynomials (17), E4 quartic and E7 quintic; for cross-checks."""
    k = _check_attitude_gain(attitude_gain)
    gl, w2 = params.g / params.L, params.pendulum_frequency_squared
    kp, kv, kt = gains.kp_h, gains.kv_h, gains.k_theta
    if k is None:
        horizontal = np.array([1.0, kv, kp - kt + w2, gl * kv, gl * kp])
    else:
        horizontal = np.array([1.0, k, w2 + k * kv, k * (w2 + kp - kt), k * gl * kv, k * gl * kp])
    vertical = np.array([1.0, gains.kv_z, gains.kp_z, gains.ki_z])
    return {"x": horizontal, "y": horizontal.copy(), "z": vertical}


def attitude_gain_pencil(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                         nominal: SlungLoadParams | None = None,
                         controller: PaperController | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The horizontal chain polynomials as exact affine functions of k̄: c(k̄) = α + k̄ β.

    Only the r-angle row of Ā depends on k̄, and it is proportional to k̄ (ṙ = k̄ Π(r) u/|u|),
    so the determinant is affine in k̄. α, β come from the Jacobian at k̄ = 1 and 2; the value
    at k̄ = 4 is checked against the affine prediction. Returns {"x": (α, β), "y": (α, β)}.
    """
    controller = _make_controller(params, gains, nominal, controller)
    polys = {k: chain_polynomials(params, gains, k, controller=controller) for k in (1.0, 2.0, 4.0)}
    out = {}
    for axis in ("x", "y"):
        beta = polys[2.0][axis] - polys[1.0][axis]
        alpha = polys[1.0][axis] - beta
        predicted = alpha + 4.0 * beta
        if not np.allclose(predicted, polys[4.0][axis], rtol=1e-7, atol=1e-7 * np.max(np.abs(predicted))):
            raise ValueError(f"the {axis} chain is not affine in the attitude gain (unexpected model)")
        out[axis] = (alpha, beta)
    return out


# ---------------------------------------------------------------------------------------------
# Routh and Hurwitz
# ---------------------------------------------------------------------------------------------


def _as_coeffs(coeffs: Any) -> np.ndarray:
    c = np.atleast_1d(np.asarray(coeffs, dtype=np.float64))
    if c.ndim != 1 or c.size < 2:
        raise ValueError(f"coefficients must be a 1-D array of at least 2 entries, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("coefficients must be finite")
    if c[0] == 0.0:
        raise ValueError("the leading coefficient must be nonzero")
    return c


def routh_first_column(coeffs: Any, epsilon: float = 1e-9) -> np.ndarray:
    """First column of the Routh table of a polynomial (highest power first), length degree + 1.

    A zero leading entry in a row that is not all zero is replaced by ``epsilon`` times the
    largest coefficient magnitude (the ε method, ε → 0⁺). An all-zero row (roots symmetric about
    the origin, e.g. an imaginary pair) is replaced by the derivative of the auxiliary polynomial
    built from the row above. The number of sign changes equals the number of roots with Re > 0.
    """
    c = _as_coeffs(coeffs)
    n = c.size - 1
    eps = epsilon * float(np.max(np.abs(c)))
    tol = 1e-12 * float(np.max(np.abs(c)))
    width = n // 2 + 1
    rows = [np.zeros(width), np.zeros(width)]
    rows[0][: len(c[0::2])] = c[0::2]
    rows[1][: len(c[1::2])] = c[1::2]
    for i in range(2, n + 1):
        above, prev = rows[i - 2], rows[i - 1]
        if np.all(np.abs(prev) <= tol):
            # Auxiliary polynomial of degree n − i + 2 from the row above; use its derivative.
            degree = n - i + 2
            powers = degree - 2 * np.arange(width)
            prev = np.where(powers > 0, above * np.maximum(powers, 0), 0.0)
            rows[i - 1] = prev
        if abs(prev[0]) <= tol:
            prev = prev.copy()
            prev[0] = eps
            rows[i - 1] = prev
        new = np.zeros(width)
        for j in range(width - 1):
            new[j] = (prev[0] * above[j + 1] - above[0] * prev[j + 1]) / prev[0]
        rows.append(new)
    if n >= 1 and abs(rows[n][0]) <= tol:
        rows[n][0] = eps
    return np.array([r[0] for r in rows[: n + 1]])


def routh_sign_changes(coeffs: Any) -> int:
    """Number of sign changes in the Routh first column (= roots in the open right half plane)."""
    column = routh_first_column(coeffs)
    signs = np.sign(column)
    return int(np.sum(signs[1:] != signs[:-1]))


def _hurwitz_matrix(coeffs: Sequence[Any]) -> list[list[Any]]:
    """H_ij = a_{2j−i} (1-based), a_k = 0 outside 0..n; entries may be numbers or Polynomials."""
    n = len(coeffs) - 1
    zero = coeffs[0] * 0
    return [[coeffs[2 * (j + 1) - (i + 1)] if 0 <= 2 * (j + 1) - (i + 1) <= n else zero
             for j in range(n)] for i in range(n)]


def _det(matrix: list[list[Any]]) -> Any:
    """Determinant by cofactor expansion; exact for Polynomial entries (sizes ≤ 5 here)."""
    size = len(matrix)
    if size == 1:
        return matrix[0][0]
    total = matrix[0][0] * 0
    for j in range(size):
        entry = matrix[0][j]
        if isinstance(entry, Polynomial) and not np.any(entry.coef):
            continue
        if not isinstance(entry, Polynomial) and entry == 0:
            continue
        minor = [row[:j] + row[j + 1:] for row in matrix[1:]]
        term = entry * _det(minor)
        total = total + term if j % 2 == 0 else total - term
    return total


def hurwitz_determinants(coeffs: Sequence[Any]) -> list[Any]:
    """Leading principal minors Δ_1 … Δ_n of the Hurwitz matrix (numbers or Polynomials)."""
    h = _hurwitz_matrix(list(coeffs))
    return [_det([row[:k] for row in h[:k]]) for k in range(1, len(h) + 1)]


def is_hurwitz(coeffs: Any) -> bool:
    """True iff every root has negative real part (checked with numpy.roots)."""
    c = _as_coeffs(coeffs)
    return bool(np.all(np.roots(c).real < 0.0))


# ---------------------------------------------------------------------------------------------
# The critical attitude gain (Section VI, Theorem 3, (26)–(27) with E7)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AttitudeGainWindow:
    """The set of attitude gains k̄ > 0 for which the closed loop with lag (21) is stable.

    Attributes:
        intervals: the stable set as disjoint open intervals (lo, hi), hi may be ``math.inf``.
            Empty when no k̄ > 0 stabilizes (or when the z chain is unstable).
        lower: inf of the stable set (``math.inf`` when it is empty).
        upper: sup of the stable set (``math.inf`` when unbounded, or when empty).
        z_chain_stable: whether (17) is Hurwitz (k_i,z < k_p,z k_v,z); it does not depend on k̄.
        horizontal_intervals: the stable set of the horizontal chains alone.
        necessary_lower: the corrected (27), (k_p,h − k_θ)/k_v,h: necessary, not sufficient.
    """

    lower: float
    upper: float
    intervals: tuple[tuple[float, float], ...] = ()
    z_chain_stable: bool = True
    horizontal_intervals: tuple[tuple[float, float], ...] = ()
    necessary_lower: float = 0.0

    @property
    def is_empty(self) -> bool:
        return not self.intervals

    def contains(self, attitude_gain: float) -> bool:
        """Whether k̄ lies in the stable set (open intervals)."""
        return any(lo < attitude_gain < hi for lo, hi in self.intervals)

    def as_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | str:
            return v if math.isfinite(v) else "inf"
        return {
            "lower": num(self.lower), "upper": num(self.upper),
            "intervals": [[num(a), num(b)] for a, b in self.intervals],
            "horizontal_intervals": [[num(a), num(b)] for a, b in self.horizontal_intervals],
            "z_chain_stable": self.z_chain_stable, "necessary_lower": num(self.necessary_lower),
        }


def necessary_attitude_gain(gains: PaperGains = PaperGains()) -> float:
    """(27) with bars restored and the (14) sign (E4, E7): k̄ > (k_p,h − k_θ)/k_v,h, from Δ_2 > 0."""
    return (gains.kp_h - gains.k_theta) / gains.kv_h


def _stable_set_from_pencil(alpha: np.ndarray, beta: np.ndarray, k_max: float) -> list[tuple[float, float]]:
    """Stable k̄ > 0 for c(k̄) = α + k̄ β, from the real roots of the coefficients and Δ_k in k̄."""
    coeffs = [Polynomial([a, b]) for a, b in zip(alpha, beta)]
    candidates = list(coeffs[1:]) + hurwitz_determinants(coeffs)
    breakpoints = set()
    for poly in candidates:
        poly = poly.trim(tol=1e-14 * max(1.0, float(np.max(np.abs(poly.coef)))))
        if poly.degree() < 1:
            continue
        for root in poly.roots():
            if abs(root.imag) <= 1e-9 * max(1.0, abs(root.real)) and root.real > 0.0:
                breakpoints.add(float(root.real))
    edges = [0.0] + sorted(breakpoints) + [math.inf]
    stable: list[tuple[float, float]] = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi - lo <= 1e-12 * max(1.0, lo):
            continue
        sample = max(k_max, 2.0 * lo, lo + 1.0) if math.isinf(hi) else 0.5 * (lo + hi)
        if np.all(np.roots(alpha + sample * beta).real < 0.0):
            if stable and stable[-1][1] == lo:
                stable[-1] = (stable[-1][0], hi)
            else:
                stable.append((lo, hi))
    return stable


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            lo, hi = max(lo1, lo2), min(hi1, hi2)
            if lo < hi:
                out.append((lo, hi))
    return sorted(out)


def critical_attitude_gain(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                           k_max: float = 1e3, nominal: SlungLoadParams | None = None,
                           controller: PaperController | None = None) -> AttitudeGainWindow:
    """The exact stable set of attitude gains k̄ > 0 (E7: from the quintic, not from (27)).

    The horizontal chains are exactly affine in k̄ (:func:`attitude_gain_pencil`), so each
    coefficient and each Hurwitz determinant Δ_k is a polynomial in k̄; its positive real roots
    are the only points where stability can change. Each interval between them is classified by
    the roots of the chain polynomial at its midpoint (the unbounded tail at max(k_max, 2·last)).
    The result is then checked on the full Jacobian's eigenvalues at every interval's sample.
    """
    if not (math.isfinite(k_max) and k_max > 0.0):
        raise ValueError(f"k_max must be finite and positive, got {k_max!r}")
    controller = _make_controller(params, gains, nominal, controller)
    pencil = attitude_gain_pencil(params, controller.gains, controller=controller)
    horizontal = _intersect(_stable_set_from_pencil(*pencil["x"], k_max), _stable_set_from_pencil(*pencil["y"], k_max))
    z_poly = chain_polynomials(params, controller.gains, controller=controller)["z"]
    z_stable = is_hurwitz(z_poly)
    intervals = horizontal if z_stable else []
    for lo, hi in intervals:  # independent check on the full 13×13 Jacobian
        sample = max(k_max, 2.0 * lo, lo + 1.0) if math.isinf(hi) else 0.5 * (lo + hi)
        lam = np.linalg.eigvals(closed_loop_jacobian(params, controller.gains, sample, controller=controller))
        if not np.all(lam.real < 0.0):
            raise RuntimeError(f"inconsistent stability at k̄ = {sample}: max Re λ = {lam.real.max():.3e}")
    lower = intervals[0][0] if intervals else math.inf
    upper = intervals[-1][1] if intervals else math.inf
    return AttitudeGainWindow(lower=lower, upper=upper, intervals=tuple(intervals), z_chain_stable=z_stable,
                              horizontal_intervals=tuple(horizontal),
                              necessary_lower=necessary_attitude_gain(controller.gains))


# ---------------------------------------------------------------------------------------------
# Sampled-data closed loop (what an environment stepping at dt with a held force sees)
# ---------------------------------------------------------------------------------------------


def sampled_data_jacobian(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                          attitude_gain: Any = None, *, dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                          controller: PaperController | None = None) -> np.ndarray:
    """Jacobian of the one-step map w_k → w_{k+1} at the equilibrium, same state order as A.

    One step: the force u(x_k, ξ_k) is held over dt (zero-order hold) while
    ``dynamics.integrate`` advances x (``substeps`` RK4 steps, then the projection), and
    ξ_{k+1} = ξ_k + dt·ξ̇_k (forward Euler). The hold acts like a delay of about dt/2, so the
    sampled loop's critical attitude gain is above the continuous one by O(dt).
    """
    k = _check_attitude_gain(attitude_gain)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and positive, got {dt!r}")
    controller = _make_controller(params, gains, None, controller)
    n_z = dynamics.MINIMAL_DIM + (0 if k is None else 2)
    w_star = np.zeros(n_z + 1)
    w_star[-1] = closed_loop_equilibrium_integral(params, controller)

    def step(w: np.ndarray) -> np.ndarray:
        z, xi = w[..., :-1], w[..., -1]
        x = dynamics.z_to_x(z, params)
        u = controller.force_from_state(x, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), xi)
        xi_next = xi + dt * np.asarray(controller.integral_rate(x[..., 0:3], xi), dtype=np.float64)
        x_next = dynamics.integrate(x, u, dt, params, substeps=substeps, attitude_gain=k)
        return np.concatenate([dynamics.x_to_z(x_next, params), xi_next[..., None]], axis=-1)

    return _central_jacobian(step, w_star)


# RK4's stability interval on the negative real axis: |R(z)| ≤ 1 for z ∈ [−2.7853, 0] with
# R(z) = 1 + z + z²/2 + z³/6 + z⁴/24. The thrust direction r relaxes at rate k̄ in (21), so
# the sampled loop's r modes grow once k̄·dt/substeps exceeds it.
RK4_REAL_STABILITY_LIMIT = 2.785293563405282


@dataclass(frozen=True)
class SampledAttitudeGainSet:
    """The set of attitude gains k̄ for which the sampled loop is stable (spectral radius < 1).

    Found by :func:`sampled_attitude_gain_set` over a finite scan, so it says nothing outside
    ``scan_range``: the first interval's lower end equals ``scan_range[0]`` only if the loop is
    stable there already (``stable_at_scan_start``), and the last interval's upper end equals
    ``scan_range[1]`` only if it is still stable at the end of the scan (``stable_at_scan_end``);
    every other end is a computed crossing of spectral radius 1.

    Attributes:
        intervals: the stable set as disjoint open intervals (lo, hi), increasing.
        scan_range: the scanned k̄ range [1/s].
        num: number of log-spaced scan points.
        dt: control period [s]; substeps: RK4 steps per period.
        stable_at_scan_start, stable_at_scan_end: whether the loop is stable at the scan's ends.
    """

    intervals: tuple[tuple[float, float], ...]
    scan_range: tuple[float, float]
    num: int
    dt: float
    substeps: int
    stable_at_scan_start: bool = False
    stable_at_scan_end: bool = False

    @property
    def is_empty(self) -> bool:
        return not self.intervals

    @property
    def lower(self) -> float:
        """inf of the stable set (``math.inf`` when empty)."""
        return self.intervals[0][0] if self.intervals else math.inf

    @property
    def upper(self) -> float:
        """sup of the stable set within the scan (``math.inf`` when empty)."""
        return self.intervals[-1][1] if self.intervals else math.inf

    def contains(self, attitude_gain: float) -> bool:
        """Whether k̄ lies in the stable set (open intervals)."""
        return any(lo < attitude_gain < hi for lo, hi in self.intervals)

    def as_dict(self) -> dict[str, Any]:
        return {
            "intervals": [[a, b] for a, b in self.intervals],
            "scan_range": list(self.scan_range), "num": self.num, "dt": self.dt, "substeps": self.substeps,
            "stable_at_scan_start": self.stable_at_scan_start, "stable_at_scan_end": self.stable_at_scan_end,
        }


def sampled_spectral_radius(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                            attitude_gain: Any = None, *, dt: float = 0.02,
                            substeps: int = dynamics.DEFAULT_SUBSTEPS, nominal: SlungLoadParams | None = None,
                            controller: PaperController | None = None) -> float:
    """max |μ| over the eigenvalues μ of :func:`sampled_data_jacobian` (< 1: the sampled loop is stable)."""
    controller = _make_controller(params, gains, nominal, controller)
    jac = sampled_data_jacobian(params, gains, attitude_gain, dt=dt, substeps=substeps, controller=controller)
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


def default_sampled_scan_range(dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS) -> tuple[float, float]:
    """(0.01, 2·2.785·substeps/dt) s⁻¹: up to twice the gain where RK4 stops resolving the r modes.

    Beyond k̄ = 2.785·substeps/dt the RK4 amplification of the r modes, ≈ R(−k̄ dt/substeps)^substeps,
    exceeds 1 and grows monotonically with k̄, so no stable interval lies above the scan.
    """
    return 0.01, 2.0 * RK4_REAL_STABILITY_LIMIT * int(substeps) / float(dt)


def _negative_set_by_scan(margin, lo: float, hi: float, num: int,
                          xtol: float) -> tuple[tuple[tuple[float, float], ...], bool, bool]:
    """Open intervals of [lo, hi] where the continuous function ``margin`` is negative.

    Scan on ``num`` log-spaced points; brentq on every sign change (relative tolerance ``xtol``);
    near-tangencies inside one cell (a parabola in log k through three neighbours whose vertex lies
    within a cell and has the opposite sign) are checked with ``minimize_scalar`` and, if the
    extremum does cross zero, both crossings are bracketed. Returns (intervals, margin(lo) < 0,
    margin(hi) < 0).
    """
    from scipy.optimize import brentq, minimize_scalar

    eps = 4 * np.finfo(float).eps

    def root(a: float, b: float) -> float:
        return float(brentq(margin, a, b, xtol=xtol * a, rtol=eps))

    ks = np.geomspace(lo, hi, num)
    ms = np.array([margin(float(k)) for k in ks])
    crossings: list[float] = []
    for i in range(len(ks) - 1):
        if (ms[i] < 0.0) != (ms[i + 1] < 0.0):
            crossings.append(root(ks[i], ks[i + 1]))
    logs = np.log(ks)
    for i in range(1, len(ks) - 1):
        a, b, c = ms[i - 1:i + 2]
        if (a < 0.0) != (b < 0.0) or (b < 0.0) != (c < 0.0):
            continue  # a sign change, already bracketed
        # Parabola through the three points in x = log k̄ (the grid is uniform there).
        h = logs[i + 1] - logs[i]
        curv = (a - 2.0 * b + c) / (h * h)
        slope = (c - a) / (2.0 * h)
        if curv == 0.0 or (b > 0.0) != (curv > 0.0):
            continue  # not an extremum pointing towards zero
        offset = -slope / curv
        vertex = b - 0.5 * slope * slope / curv
        if abs(offset) > h or (vertex < 0.0) == (b < 0.0):
            continue
        sign = 1.0 if b > 0.0 else -1.0
        res = minimize_scalar(lambda x: sign * margin(math.exp(x)), bounds=(logs[i - 1], logs[i + 1]),
                              method="bounded", options={"xatol": 1e-9})
        k_ext, m_ext = math.exp(res.x), sign * res.fun
        if (m_ext < 0.0) != (b < 0.0):
            for left, right in ((ks[i - 1], k_ext), (k_ext, ks[i + 1])):
                crossings.append(root(left, right))
    edges = [lo]
    for k in sorted(crossings):  # the same dip may be seen from two neighbouring cells
        if k - edges[-1] > 10.0 * xtol * edges[-1]:
            edges.append(k)
    edges.append(hi)
    intervals: list[tuple[float, float]] = []
    for a, b in zip(edges[:-1], edges[1:]):
        mid = math.sqrt(a * b)
        if margin(mid) < 0.0:
            if intervals and intervals[-1][1] == a:
                intervals[-1] = (intervals[-1][0], b)
            else:
                intervals.append((a, b))
    return tuple(intervals), bool(ms[0] < 0.0), bool(ms[-1] < 0.0)


def sampled_attitude_gain_set(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                              dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                              k_range: tuple[float, float] | None = None, num: int = 400, xtol: float = 1e-10,
                              nominal: SlungLoadParams | None = None,
                              controller: PaperController | None = None) -> SampledAttitudeGainSet:
    """Every interval of k̄ on which the sampled loop (force held over dt) is stable.

    The margin ρ(k̄) − 1, ρ the spectral radius of :func:`sampled_data_jacobian`, is evaluated on
    ``num`` log-spaced points of ``k_range`` (default :func:`default_sampled_scan_range`, i.e.
    [0.01, 835] s⁻¹ at dt = 0.02 s and 3 substeps). Every sign change between neighbours is then
    located by ``scipy.optimize.brentq`` (ρ is continuous in k̄). A pair of crossings inside one
    cell would leave no sign change; to catch a near-tangency, wherever a parabola (in log k̄)
    through three neighbours has its vertex in the cell with the sign opposite to the middle
    point, the extremum is located by ``minimize_scalar`` and, if it does cross, both crossings
    are bracketed. Narrower features than that are below the scan's resolution. ``xtol`` is the
    relative tolerance of each edge.
    """
    if not (math.isfinite(dt) and dt > 0.0) or int(substeps) < 1:
        raise ValueError(f"dt must be positive and substeps ≥ 1, got {dt!r}, {substeps!r}")
    lo, hi = default_sampled_scan_range(dt, substeps) if k_range is None else map(float, k_range)
    if not (0.0 < lo < hi and math.isfinite(hi)) or int(num) < 3:
        raise ValueError(f"k_range must satisfy 0 < lo < hi < ∞ and num ≥ 3, got {k_range!r}, {num!r}")
    controller = _make_controller(params, gains, nominal, controller)

    def margin(k: float) -> float:
        return sampled_spectral_radius(params, controller.gains, k, dt=dt, substeps=substeps,
                                       controller=controller) - 1.0

    intervals, at_start, at_end = _negative_set_by_scan(margin, lo, hi, int(num), xtol)
    return SampledAttitudeGainSet(intervals=intervals, scan_range=(lo, hi), num=int(num), dt=float(dt),
                                  substeps=int(substeps), stable_at_scan_start=at_start, stable_at_scan_end=at_end)


def sampled_critical_attitude_gain(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                                   *, dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                                   xtol: float = 1e-8) -> float:
    """The lower edge of the sampled loop's stable set only: ``sampled_attitude_gain_set(...).lower``.

    The set may be bounded above, or have several intervals (k_θ = +2: k̄ ∈ (0.93, 2.95)); use
    :func:`sampled_attitude_gain_set` for all of it. Raises ValueError if the set is empty.
    """
    stable = sampled_attitude_gain_set(params, gains, dt=dt, substeps=substeps, xtol=xtol)
    if stable.is_empty:
        lo, hi = stable.scan_range
        raise ValueError(f"the sampled loop (dt = {dt}) is not stable for any k̄ in [{lo:g}, {hi:g}]")
    return stable.lower


# ---------------------------------------------------------------------------------------------
# Figures 3 and 4
# ---------------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _upper_half(roots: np.ndarray) -> np.ndarray:
    return roots[roots.imag >= -1e-12]


def _save_figure(fig: Any, plt: Any, out_dir: str | Path, filename: str) -> Path:
    fig.tight_layout()
    path = Path(out_dir) / filename
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_root_locus_k_theta(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                            k_theta_range: tuple[float, float] = (-10.0, 4.0), num: int = 141,
                            out_dir: str | Path = "docs/figures",
                            filename: str = "fig3_root_locus_k_theta.png") -> Path:
    """Fig. 3: roots of the no-lag horizontal chain for a sweep of k_θ ((14) sign, E4).

    The roots come from the Jacobian's x chain. Conjugates are omitted (as in the paper); the
    value ``gains.k_theta`` and the stability boundary k_θ = (g/L)(m/M) (E5) are marked.
    """
    plt = _pyplot()
    from dataclasses import replace

    lo, hi = map(float, k_theta_range)
    if not lo < hi or num < 2:
        raise ValueError(f"k_theta_range must be increasing and num ≥ 2, got {k_theta_range!r}, {num!r}")
    sweep = np.linspace(lo, hi, int(num))
    fig, ax = plt.subplots(figsize=(7.5, 5.5), dpi=130)
    points = []
    for kt in sweep:
        roots = _upper_half(np.roots(chain_polynomials(params, replace(gains, k_theta=float(kt)))["x"]))
        points.extend((r.real, r.imag, kt) for r in roots)
    pts = np.array(points)
    sc = ax.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], cmap="viridis", s=9)
    fig.colorbar(sc, ax=ax, label=r"$k_\theta$ [s$^{-2}$]  (sign of (14) as printed)")
    boundary = params.g / params.L * params.m / params.M
    for kt, style, label in ((gains.k_theta, dict(marker="*", s=160, c="red"), f"$k_\\theta$ = {gains.k_theta:g} (Sec. VII)"),
                             (0.0, dict(marker="s", s=50, c="black"), r"$k_\theta$ = 0"),
                             (boundary, dict(marker="X", s=80, c="orange"),
                              f"$k_\\theta$ = (g/L)(m/M) = {boundary:.3f} (boundary, E5)")):
        if lo <= kt <= hi:
            roots = _upper_half(np.roots(chain_polynomials(params, replace(gains, k_theta=float(kt)))["x"]))
            ax.scatter(roots.real, roots.imag, edgecolors="k", linewidths=0.6, zorder=3, label=label, **style)
    ax.axvline(0.0, color="gray", lw=1.0, ls="--")
    ax.set_xlabel(r"Re $s$ [s$^{-1}$]")
    ax.set_ylabel(r"Im $s$ [s$^{-1}$]")
    ax.set_title("Fig. 3: roots of the horizontal chain (no attitude lag)\n"
                 rf"$k_\theta\in[{lo:g},{hi:g}]$, $k_p$={gains.kp_h:g}, $k_v$={gains.kv_h:g}, "
                 f"M={params.M:g}, m={params.m:g}, L={params.L:g}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return _save_figure(fig, plt, out_dir, filename)


def plot_root_locus_attitude_gain(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                                  k_theta_values: Sequence[float] = (0.0, -2.0, -5.0, 2.0),
                                  gain_range: tuple[float, float] = (0.1, 10.0), num: int = 200,
                                  dt: float | None = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                                  out_dir: str | Path = "docs/figures",
                                  filename: str = "fig4_root_locus_attitude_gain.png") -> Path:
    """Fig. 4: roots of the horizontal quintic for k̄ ∈ gain_range (log sweep), a few k_θ.

    Top: roots from the Jacobian's x chain (its exact affine dependence on k̄); each edge of
    :func:`critical_attitude_gain` inside the sweep is marked with its roots on the imaginary axis.
    Bottom: for each k_θ, the stable k̄ set of the continuous loop (:func:`critical_attitude_gain`)
    and, unless ``dt`` is None, of the sampled loop with the force held over ``dt``
    (:func:`sampled_attitude_gain_set`, over its whole scan).
    """
    plt = _pyplot()
    from dataclasses import replace

    lo, hi = map(float, gain_range)
    if not 0.0 < lo < hi or num < 2:
        raise ValueError(f"gain_range must satisfy 0 < lo < hi and num ≥ 2, got {gain_range!r}, {num!r}")
    sweep = np.geomspace(lo, hi, int(num))
    fig, (ax, bars) = plt.subplots(2, 1, figsize=(8.0, 8.4), dpi=130, gridspec_kw=dict(height_ratios=(3.0, 1.35)))
    markers = ["o", "^", "s", "D", "v", "P"]
    cmaps = ["Blues", "Oranges", "Greens", "Purples", "Reds", "Greys"]
    handles, notes = [], []
    bar_right = hi
    for i, kt in enumerate(k_theta_values):
        g_i = replace(gains, k_theta=float(kt))
        alpha, beta = attitude_gain_pencil(params, g_i)["x"]
        pts = np.array([(r.real, r.imag, k) for k in sweep for r in _upper_half(np.roots(alpha + k * beta))])
        cmap = plt.get_cmap(cmaps[i % len(cmaps)])
        marker = markers[i % len(markers)]
        ax.scatter(pts[:, 0], pts[:, 1], c=np.log10(pts[:, 2]), cmap=cmap, vmin=np.log10(lo) - 0.6,
                   vmax=np.log10(hi), s=7, marker=marker)
        handles.append(ax.scatter([], [], color=cmap(0.75), marker=marker, s=30, label=rf"$k_\theta$ = {kt:g}"))
        window = critical_attitude_gain(params, g_i)
        if window.is_empty:
            note = rf"$k_\theta$ = {kt:g}: unstable for every $\bar k$"
        else:
            note = rf"$k_\theta$ = {kt:g}: stable for " + " ∪ ".join(
                rf"$\bar k\in$({a:.3f}, {'∞' if math.isinf(b) else f'{b:.3f}'})" for a, b in window.intervals)
        for edge in (window.lower, window.upper):
            if math.isfinite(edge) and lo <= edge <= hi:
                roots = _upper_half(np.roots(alpha + edge * beta))
                crossing = roots[np.argmin(np.abs(roots.real))]
                ax.scatter([crossing.real], [crossing.imag], marker="*", s=190, color=cmap(0.75), edgecolors="red",
                           linewidths=1.2, zorder=4)
        row = len(k_theta_values) - 1 - i
        sampled = None
        if dt is not None:
            sampled = sampled_attitude_gain_set(params, g_i, dt=dt, substeps=substeps)
            bar_right = max(bar_right, sampled.scan_range[1])
            note += "; sampled: " + (" ∪ ".join(
                f"({a:.3f}, {b:.4g}{' (scan end)' if sampled.stable_at_scan_end and j == len(sampled.intervals) - 1 else ''})"
                for j, (a, b) in enumerate(sampled.intervals)) if sampled.intervals else "none")
        notes.append(note)
        for a, b in window.intervals:
            bars.plot([a, min(b, 1e6)], [row + 0.15] * 2, color=cmap(0.45), lw=5, solid_capstyle="butt")
        if sampled is not None:
            for a, b in sampled.intervals:
                bars.plot([a, b], [row - 0.15] * 2, color=cmap(0.9), lw=5, solid_capstyle="butt")
    ax.axvline(0.0, color="gray", lw=1.0, ls="--")
    handles.append(ax.scatter([], [], marker="*", s=120, color="white", edgecolors="red", label=r"critical $\bar k$"))
    ax.text(0.02, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=7, va="bottom",
            bbox=dict(boxstyle="round", facecolor="white", alpha=0.85))
    ax.set_xlabel(r"Re $s$ [s$^{-1}$]")
    ax.set_ylabel(r"Im $s$ [s$^{-1}$]")
    ax.set_title("Fig. 4: roots of the horizontal chain with attitude lag (21)\n"
                 rf"$\bar k\in[{lo:g},{hi:g}]$ s$^{{-1}}$ (light → dark = slow → fast), stars: critical $\bar k$",
                 fontsize=10)
    ax.set_xlim(left=max(ax.get_xlim()[0], -6.0))
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc="upper left", fontsize=8)
    bars.set_xscale("log")
    bars.set_xlim(lo, bar_right)
    bars.set_ylim(-0.6, len(k_theta_values) - 0.4)
    bars.set_yticks(range(len(k_theta_values)))
    bars.set_yticklabels([rf"$k_\theta$ = {kt:g}" for kt in reversed(k_theta_values)], fontsize=8)
    bars.set_xlabel(r"attitude gain $\bar k$ [s$^{-1}$]")
    bars.grid(True, axis="x", which="both", alpha=0.3)
    bar_handles = [bars.plot([], [], color="0.6", lw=5, label="continuous loop: all Re λ < 0 (bar to the edge: → ∞)")[0]]
    if dt is not None:
        bar_handles.append(bars.plot([], [], color="0.15", lw=5,
                                     label=f"sampled loop (dt = {dt:g} s, {substeps} RK4 substeps): spectral radius < 1")[0])
        rk4 = RK4_REAL_STABILITY_LIMIT * substeps / dt
        bar_handles.append(bars.axvline(rk4, color="red", lw=1.0, ls=":",
                                        label=rf"RK4 limit 2.785·substeps/dt = {rk4:.4g} s$^{{-1}}$"))
        bars.set_title(rf"stable sets in $\bar k$ (sampled loop scanned over $\bar k\in$[{sampled.scan_range[0]:g}, "
                       rf"{sampled.scan_range[1]:.4g}] s$^{{-1}}$)", fontsize=9)
    else:
        bars.set_title(r"stable sets in $\bar k$", fontsize=9)
    bars.legend(handles=bar_handles, loc="lower right", fontsize=7)
    return _save_figure(fig, plt, out_dir, filename)


# ---------------------------------------------------------------------------------------------
# Report and CLI (`slungload analyze`)
# ---------------------------------------------------------------------------------------------


def _complex_list(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in np.asarray(values, dtype=complex)]


def analyze(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
            attitude_gain: float = 10.0, *, nominal: SlungLoadParams | None = None,
            dt: float | None = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS) -> dict[str, Any]:
    """Everything `slungload analyze` prints, as a JSON-ready dict (``dt=None`` skips the sampled loop)."""
    controller = _make_controller(params, gains, nominal, None)
    report: dict[str, Any] = {
        "params": {f.name: getattr(params, f.name) for f in fields(params)},
        "gains": {f.name: getattr(gains, f.name) for f in fields(gains)},
        "nominal_load_mass": controller.load_mass,
        "pendulum_frequency_squared": params.pendulum_frequency_squared,
    }
    for label, k in (("no_lag", None), ("lag", attitude_gain)):
        jac = closed_loop_jacobian(params, gains, k, controller=controller)
        lam = np.linalg.eigvals(jac)
        lam = lam[np.lexsort((-lam.imag, -lam.real))]
        polys = chain_polynomials(jacobian=jac)
        report[label] = {
            "attitude_gain": k,
            "eigenvalues": _complex_list(lam),
            "max_real_part": float(lam.real.max()),
            "stable": bool(np.all(lam.real < 0.0)),
            "chain_polynomials": {a: polys[a].tolist() for a in AXES},
            "chain_roots": {a: _complex_list(np.roots(polys[a])) for a in AXES},
            "routh_first_column": {a: routh_first_column(polys[a]).tolist() for a in AXES},
            "routh_sign_changes": {a: routh_sign_changes(polys[a]) for a in AXES},
        }
    window = critical_attitude_gain(params, gains, controller=controller)
    report["attitude_gain_window"] = window.as_dict()
    if dt is not None:
        stable = sampled_attitude_gain_set(params, gains, dt=dt, substeps=substeps, controller=controller)
        report["sampled_data"] = {"dt": dt, "substeps": substeps,
                                  "critical_attitude_gain": None if stable.is_empty else stable.lower,
                                  "stable_set": stable.as_dict()}
    report["no_lag_k_theta_bound"] = params.g / params.L * params.m / params.M
    return report


def _format_poly(coeffs: Sequence[float]) -> str:
    n = len(coeffs) - 1
    terms = []
    for i, c in enumerate(coeffs):
        power = n - i
        var = "" if power == 0 else ("s" if power == 1 else f"s^{power}")
        terms.append(f"{c:+.6g}{('·' + var) if var else ''}")
    return " ".join(terms)


def _print_report(report: dict[str, Any], out=None) -> None:
    out = sys.stdout if out is None else out
    p = report["params"]
    print(f"slungload analyze — M={p['quad_mass']} kg, m={p['load_mass']} kg, L={p['cable_length']} m, "
          f"g={p['gravity']} m/s² (controller m̂={report['nominal_load_mass']} kg)", file=out)
    print("gains: " + ", ".join(f"{k}={v:g}" for k, v in report["gains"].items()), file=out)
    for label, title in (("no_lag", "Without attitude lag (16), state (z, ξ), 11×11"),
                         ("lag", f"With attitude lag (21), k̄ = {report['lag']['attitude_gain']:g} s⁻¹, "
                                 "state (z, φ̄, θ̄, ξ), 13×13")):
        sec = report[label]
        print(f"\n== {title}: {'STABLE' if sec['stable'] else 'UNSTABLE'} (max Re λ = {sec['max_real_part']:+.6f})",
              file=out)
        print("eigenvalues: " + ", ".join(f"{re:+.4f}{im:+.4f}j" for re, im in sec["eigenvalues"]), file=out)
        for axis in AXES:
            print(f"  {axis} chain: {_format_poly(sec['chain_polynomials'][axis])}", file=out)
            print("     roots: " + ", ".join(f"{re:+.4f}{im:+.4f}j" for re, im in sec["chain_roots"][axis]), file=out)
            print("     Routh first column: [" + ", ".join(f"{v:.6g}" for v in sec["routh_first_column"][axis])
                  + f"]  ({sec['routh_sign_changes'][axis]} sign changes)", file=out)
    w = report["attitude_gain_window"]
    print("\n== Critical attitude gain (exact, from the quintic; E7)", file=out)
    if not w["intervals"]:
        print("  no attitude gain k̄ > 0 stabilizes this closed loop"
              + ("" if w["z_chain_stable"] else " (z chain unstable: need k_i,z < k_p,z·k_v,z)"), file=out)
    else:
        print("  stable for k̄ ∈ " + " ∪ ".join(f"({a if isinstance(a, str) else f'{a:.6g}'}, "
                                               f"{b if isinstance(b, str) else f'{b:.6g}'})" for a, b in w["intervals"])
              + " s⁻¹", file=out)
    sd = report.get("sampled_data")
    if sd is not None:
        st = sd["stable_set"]
        scan_lo, scan_hi = st["scan_range"]
        parts = []
        for i, (a, b) in enumerate(st["intervals"]):
            left = f"≤ {a:.6g} (start of scan)" if i == 0 and st["stable_at_scan_start"] else f"{a:.6g}"
            last = i == len(st["intervals"]) - 1
            right = f"≥ {b:.6g} (end of scan)" if last and st["stable_at_scan_end"] else f"{b:.6g}"
            parts.append(f"({left}, {right})")
        head = f"  sampled loop (force held over dt = {sd['dt']:g} s, {sd['substeps']} RK4 substeps): "
        print(head + ("stable for k̄ ∈ " + " ∪ ".join(parts) + " s⁻¹" if parts else "unstable for every scanned k̄"),
              file=out)
        print(f"    (spectral radius < 1; scanned k̄ ∈ [{scan_lo:g}, {scan_hi:g}] s⁻¹ on {st['num']} log-spaced "
              f"points, edges by brentq; RK4 stops resolving r at k̄ = 2.785·substeps/dt = "
              f"{RK4_REAL_STABILITY_LIMIT * sd['substeps'] / sd['dt']:.6g} s⁻¹)", file=out)
    print(f"  (27) corrected, necessary only: k̄ > (k_p,h − k_θ)/k_v,h = {w['necessary_lower']:.6g} s⁻¹", file=out)
    print(f"  no-lag horizontal stability needs k_θ < (g/L)(m/M) = {report['no_lag_k_theta_bound']:.6g} s⁻² (E5)",
          file=out)


def _build_parser(prog: str = "slungload analyze") -> argparse.ArgumentParser:
    from .cli import HelpFormatter

    parser = argparse.ArgumentParser(
        prog=prog, formatter_class=HelpFormatter,
        description="Linearization, chain polynomials, Routh tables and the critical attitude gain of the "
                    "paper's closed loop, computed from the package's dynamics and controller.")
    defaults = PaperGains()
    for f in fields(PaperGains):
        parser.add_argument("--" + f.name.replace("_", "-"), type=float, default=getattr(defaults, f.name),
                            help=f"PaperGains.{f.name} (default {getattr(defaults, f.name):g})")
    p_defaults = SlungLoadParams()
    for f in fields(SlungLoadParams):
        parser.add_argument("--" + f.name.replace("_", "-"), type=float, default=getattr(p_defaults, f.name),
                            help=f"SlungLoadParams.{f.name} (default {getattr(p_defaults, f.name):g})")
    parser.add_argument("--nominal-load-mass", type=float, default=None,
                        help="load mass the controller assumes (default: the true one)")
    parser.add_argument("--attitude-gain", type=float, default=10.0,
                        help="k̄ of (21) for the lag section [1/s] (default 10)")
    parser.add_argument("--dt", type=float, default=0.02,
                        help="control period of the sampled-data check [s] (default 0.02, the env's); 0 skips it")
    parser.add_argument("--substeps", type=int, default=dynamics.DEFAULT_SUBSTEPS, help=f"RK4 substeps per period (default {dynamics.DEFAULT_SUBSTEPS}, as the env)")
    parser.add_argument("--out", default="outputs/analysis", help="output directory (default outputs/analysis)")
    parser.add_argument("--no-plots", action="store_true", help="skip the root-locus PNGs")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "slungload analyze") -> int:
    """`slungload analyze`: print the analysis, write analysis.json and the Fig. 3/4 PNGs.

    Returns 0 on success, 2 on bad input (message on stderr naming the problem) or when the
    plots need matplotlib and it is missing (analysis.json is still written).
    """
    args = _build_parser(prog).parse_args(argv)
    try:
        gains = PaperGains(**{f.name: getattr(args, f.name) for f in fields(PaperGains)})
        params = SlungLoadParams(**{f.name: getattr(args, f.name) for f in fields(SlungLoadParams)})
        nominal = None
        if args.nominal_load_mass is not None:
            if not (math.isfinite(args.nominal_load_mass) and args.nominal_load_mass > 0.0):
                raise ValueError(f"--nominal-load-mass must be positive, got {args.nominal_load_mass!r}")
            nominal = SlungLoadParams(params.quad_mass, args.nominal_load_mass, params.cable_length, params.gravity)
        _check_attitude_gain(args.attitude_gain)
        if not (math.isfinite(args.dt) and args.dt >= 0.0) or args.substeps < 1:
            raise ValueError(f"--dt must be ≥ 0 and --substeps ≥ 1, got {args.dt!r}, {args.substeps!r}")
        report = analyze(params, gains, args.attitude_gain, nominal=nominal,
                         dt=args.dt if args.dt > 0.0 else None, substeps=args.substeps)
    except ValueError as exc:
        print(f"slungload analyze: error: {exc}", file=sys.stderr)
        return 2
    _print_report(report)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    status = 0
    if not args.no_plots:
        k_theta_values = tuple(dict.fromkeys((0.0, gains.k_theta, -5.0, 2.0)))
        try:
            report["figures"] = [
                str(plot_root_locus_k_theta(params, gains, out_dir=out)),
                str(plot_root_locus_attitude_gain(params, gains, out_dir=out, k_theta_values=k_theta_values,
                                                  dt=args.dt if args.dt > 0.0 else None, substeps=args.substeps)),
            ]
        except ImportError:
            print(f"{prog}: the plots need matplotlib (pip install -e '.[plot]'), or pass --no-plots",
                  file=sys.stderr)
            status = 2
    with open(out / "analysis.json", "w", encoding="utf-8") as fh:
        json.dump(report, fh, indent=2)
    print(f"\nwrote {out / 'analysis.json'}" + (" and " + ", ".join(report["figures"]) if "figures" in report else ""))
    return status


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
