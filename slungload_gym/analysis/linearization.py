"""Linearization of the paper's closed loop (16) and its Section VI extension at the hover
equilibrium, from the package's own vector fields and controller, and the chain polynomials
derived from that Jacobian (see :mod:`slungload_gym.analysis`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import dynamics
from ..control import PaperController, PaperGains
from ..dynamics import SlungLoadParams

__all__ = ["chain_indices", "closed_loop_equilibrium_integral", "closed_loop_jacobian", "eigenvalues", "chain_polynomials", "hand_derived_polynomials", "attitude_gain_pencil", "AXES"]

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


def make_controller(params: SlungLoadParams, gains: PaperGains, nominal: SlungLoadParams | None,
                     controller: PaperController | None) -> PaperController:
    if controller is not None:
        return controller
    return PaperController(gains, params if nominal is None else nominal)


def check_attitude_gain(attitude_gain: Any) -> float | None:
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


def central_jacobian(func, point: np.ndarray, step: float = _FD_STEP) -> np.ndarray:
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
    k = check_attitude_gain(attitude_gain)
    controller = make_controller(params, gains, nominal, controller)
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
        d_rates = central_jacobian(rates, w_star, step)  # (n_x + 1, n_z + 1)
        d_chart = central_jacobian(lambda x: dynamics.x_to_z(x, params), x_star, step)  # (n_z, n_x)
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
    k = check_attitude_gain(attitude_gain)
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
    controller = make_controller(params, gains, nominal, controller)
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


