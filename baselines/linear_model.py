"""The open-loop linear model at hover that the LQR and MPC baselines are built on.

Everything here comes from the package's own code, as in :mod:`slungload_gym.analysis`: the
open-loop vector field ``dynamics.f_x`` (5) (or ``f_xbar`` (21) with the attitude lag), in the
paper's minimal coordinates of ``dynamics.x_to_z`` (11)–(12) (E2, E3), differentiated at the
hover equilibrium (load at rest, cable vertical, u = (M + m)g e₃, r = e₃) by the Richardson
central differences of :func:`slungload_gym.analysis.linearization.central_jacobian`.

States (same order as the analysis' Jacobian, without the paper's ξ):

* instant thrust, 10: ``(p_x, p_y, p_z, v_x, v_y, v_z, φ, θ, ω_φ, ω_θ)``;
* attitude lag (21), 12: the same, then the angles ``(φ̄, θ̄)`` of the thrust direction r;

then one LQI integral per axis in ``integral_axes`` (default z only): ξ_{k+1} = ξ_k + dt·e_p.
Input: the force deviation δu = u − (M̂ + m̂)ĝ e₃ [N].

The model is discretised by a zero-order hold over the control period (the env holds the force
over each period): A_d = e^{A dt}, B_d = ∫₀^dt e^{As} ds B, from one matrix exponential.

:func:`flat_reference_maps` inverts the model for a load-position reference y(t): the linear
model is flat with the load position as output, so every state and the input are fixed linear
combinations z = Σ_j Z_j y⁽ʲ⁾, u = Σ_j U_j y⁽ʲ⁾ of the reference and its derivatives (the
issue's "feedforward of the reference's acceleration through the linear model"; with instant
thrust θ = p̈_x/g and u_x = (M+m)p̈_x + (ML/g)p⁽⁴⁾_x, from p̈ = gθ and Lθ̈ = u_x/M − w²Lθ of E4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from slungload_gym import dynamics
from slungload_gym.analysis.linearization import central_jacobian
from slungload_gym.dynamics import SlungLoadParams

__all__ = ["LinearModel", "hover_linearization", "zero_order_hold", "flat_reference_maps",
           "minimal_state_from_observation", "ANGLE_INDICES", "POSITION_INDICES"]

POSITION_INDICES = (0, 1, 2)
VELOCITY_INDICES = (3, 4, 5)
ANGLE_INDICES = (6, 7)  # (φ, θ) of the cable, chart (8) (E2)
#: derivatives of the load position the flat inversion uses (the lag model needs the 5th)
FLAT_ORDER = 5


@dataclass(frozen=True)
class LinearModel:
    """ż = A z + B δu at hover, its ZOH discretisation, and the LQI augmentation.

    Attributes:
        a, b: continuous-time matrices (n_z × n_z, n_z × 3).
        ad, bd: the ZOH discretisation over ``dt``.
        dt: control period [s].
        params: the nominal parameters linearised at.
        attitude_gain: k̄ of (21) [1/s], or None (instant thrust).
        integral_axes: the load-position axes with an integral state.
    """

    a: np.ndarray
    b: np.ndarray
    ad: np.ndarray
    bd: np.ndarray
    dt: float
    params: SlungLoadParams
    attitude_gain: float | None
    integral_axes: tuple[int, ...]

    @property
    def n_z(self) -> int:
        return self.a.shape[0]

    @property
    def n_state(self) -> int:
        """States of the augmented (LQI) model: n_z plus one per integral axis."""
        return self.n_z + len(self.integral_axes)

    @property
    def hover_force(self) -> np.ndarray:
        """The nominal hover force (M̂ + m̂)ĝ e₃ [N]."""
        return np.array([0.0, 0.0, self.params.hover_force])

    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_aug, B_aug) of the discrete LQI model [z; ξ]: ξ_{k+1} = ξ_k + dt·p_axis,k."""
        n_z, n_i = self.n_z, len(self.integral_axes)
        a = np.zeros((n_z + n_i, n_z + n_i))
        a[:n_z, :n_z] = self.ad
        a[n_z:, n_z:] = np.eye(n_i)
        for row, axis in enumerate(self.integral_axes):
            a[n_z + row, POSITION_INDICES[axis]] = self.dt
        b = np.zeros((n_z + n_i, 3))
        b[:n_z] = self.bd
        return a, b


def _check_gain(attitude_gain: Any) -> float | None:
    if attitude_gain is None:
        return None
    gain = float(attitude_gain)
    if not math.isfinite(gain) or gain <= 0.0:
        raise ValueError(f"attitude_gain must be finite and positive or None, got {attitude_gain!r}")
    return gain


def _open_loop_rates(w: np.ndarray, params: SlungLoadParams, attitude_gain: float | None) -> np.ndarray:
    """For stacked (z, δu) rows: ẋ of (5) / (21) at x = z_to_x(z) under u = hover force + δu."""
    n_z = w.shape[-1] - 3
    x = dynamics.z_to_x(w[..., :n_z], params)
    u = w[..., n_z:] + np.array([0.0, 0.0, params.hover_force])
    if attitude_gain is None:
        return dynamics.f_x(x, u, params)
    return dynamics.f_xbar(x, u, attitude_gain, params)


def zero_order_hold(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) = (e^{A dt}, ∫₀^dt e^{As} ds B) from expm([[A, B], [0, 0]]·dt)."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and positive, got {dt!r}")
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    exp = scipy.linalg.expm(block * dt)
    return exp[:n, :n], exp[:n, n:]


def hover_linearization(params: SlungLoadParams = SlungLoadParams(), dt: float = 0.02, attitude_gain: Any = None,
                        integral_axes: tuple[int, ...] = (2,), coupling_tol: float = 1e-9) -> LinearModel:
    """The open-loop linear model at hover, from the package's vector field (see module docstring).

    Entries below ``coupling_tol`` times the largest are finite-difference round-off (the x, y, z
    chains decouple at hover, Section V) and are set to exactly 0.

    Raises:
        ValueError: bad dt, attitude gain or integral axes, or the hover point is not an
            equilibrium of the package's open loop.
    """
    gain = _check_gain(attitude_gain)
    axes = tuple(int(i) for i in integral_axes)
    if any(i not in (0, 1, 2) for i in axes) or len(set(axes)) != len(axes):
        raise ValueError(f"integral_axes must be distinct axes among 0, 1, 2, got {integral_axes!r}")
    n_z = dynamics.MINIMAL_DIM + (0 if gain is None else 2)
    w_star = np.zeros(n_z + 3)
    x_star = dynamics.z_to_x(w_star[:n_z], params)
    residual = float(np.max(np.abs(_open_loop_rates(w_star, params, gain))))
    if residual > 1e-9:
        raise ValueError(f"hover is not an equilibrium of the open loop (|f| = {residual:.3e})")
    d_rates = central_jacobian(lambda w: _open_loop_rates(w, params, gain), w_star)  # (n_x, n_z + 3)
    d_chart = central_jacobian(lambda x: dynamics.x_to_z(x, params), x_star)  # (n_z, n_x)
    # ż = d(x_to_z)·ẋ; at the equilibrium ẋ = 0, so the chart's second derivative drops out.
    jac = d_chart @ d_rates
    jac[np.abs(jac) < coupling_tol * np.max(np.abs(jac))] = 0.0
    a, b = jac[:, :n_z], jac[:, n_z:]
    ad, bd = zero_order_hold(a, b, dt)
    return LinearModel(a, b, ad, bd, float(dt), params, gain, axes)


def flat_reference_maps(a: np.ndarray, b: np.ndarray, order: int = FLAT_ORDER, tol: float = 1e-8
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(Z, U) with z = Σ_j Z[j] y⁽ʲ⁾ and u = Σ_j U[j] y⁽ʲ⁾ along any load-position path y(t).

    ż = A z + B u must hold identically, with y = C z (C picks p): matching the coefficients of
    y⁽ʲ⁾ gives Z[j−1] = A Z[j] + B U[j] (Z[−1] = Z[order+1] = 0), C Z[0] = I, C Z[j] = 0 (j > 0).
    Solved as one least-squares system (one right-hand side per output axis); a residual above
    ``tol`` means the model is not flat with this output up to ``order`` (ValueError), a rank
    deficit that the solution is not unique. Shapes (order+1, n, 3), (order+1, 3, 3).
    """
    n, m = b.shape
    k = order + 1
    width = n + m  # unknowns per order: one column of Z[j] (n) and of U[j] (m)
    select = np.zeros((3, n))
    select[:, POSITION_INDICES] = np.eye(3)
    rows, rhs = [], []
    for j in range(k + 1):  # coefficient of y^(j): Z[j−1] − A Z[j] − B U[j] = 0
        eq = np.zeros((n, k * width))
        if j >= 1:
            eq[:, (j - 1) * width:(j - 1) * width + n] = np.eye(n)
        if j < k:
            eq[:, j * width:j * width + n] -= a
            eq[:, j * width + n:(j + 1) * width] -= b
        rows.append(eq)
        rhs.append(np.zeros((n, 3)))
    for j in range(k):  # the output: C Z[0] = I, C Z[j] = 0
        eq = np.zeros((3, k * width))
        eq[:, j * width:j * width + n] = select
        rows.append(eq)
        rhs.append(np.eye(3) if j == 0 else np.zeros((3, 3)))
    system, target = np.vstack(rows), np.vstack(rhs)
    sol, _, rank, _ = np.linalg.lstsq(system, target, rcond=None)
    residual = float(np.max(np.abs(system @ sol - target)))
    if residual > tol:
        raise ValueError(f"the model is not flat in the load position up to order {order} (residual {residual:.2e})")
    if rank < system.shape[1]:
        raise ValueError(f"the flat inversion is not unique (rank {rank} < {system.shape[1]})")
    z_maps = np.stack([sol[j * width:j * width + n] for j in range(k)])
    u_maps = np.stack([sol[j * width + n:(j + 1) * width] for j in range(k)])
    return z_maps, u_maps


def minimal_state_from_observation(observation: np.ndarray, params: SlungLoadParams, lagged: bool) -> np.ndarray:
    """(N, 12|15) observations → (N, 10|12) minimal error states (e_p, e_v, φ, θ, ω_φ, ω_θ[, φ̄, θ̄]).

    The observation holds e_p, e_v, n, w = V − v (and r); the quad's error state is e_p + L̂n,
    e_v + w, so ``dynamics.x_to_z`` of that pseudo-state gives the chart (8) (E2) and the angle
    rates of (10) with the nominal L̂.
    """
    e_p, e_v, n, w = observation[:, 0:3], observation[:, 3:6], observation[:, 6:9], observation[:, 9:12]
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    parts = [e_p, e_v, e_p + params.cable_length * n, e_v + w]
    if lagged:
        parts.append(observation[:, 12:15])
    return dynamics.x_to_z(np.concatenate(parts, axis=-1), params)
