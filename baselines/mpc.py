"""Linear MPC on the package's hover model, solved with OSQP (the ``mpc`` extra).

Same discrete LQI model and weights as :mod:`slungload_baselines.lqr`. At each control period,
with the state s₀ read off the observation (the reference's current position as origin) and the
task's reference previewed over the horizon H (:mod:`slungload_baselines.reference_preview`):

    min_U  Σ_{k=1}^{H−1} ‖s_k − s_ref,k‖²_Q + ‖s_H − s_ref,H‖²_P + Σ_{k=0}^{H−1} ‖u_k − u_ff,k‖²_R
    s.t.   s_{k+1} = A_d s_k + B_d u_k + c_k            (ZOH model, c_k: the integral's reference term)
           u_lo − F̂e₃ ≤ u_k ≤ u_hi − F̂e₃                (the env's force box)
           |φ_k|, |θ_k| ≤ θ_max/√2, k = 1 … H           (the cable-angle limit, linearised: the box
                                                          inscribed in the cone of max_cable_angle)

P is the LQR's Riccati solution, so without active constraints the MPC's first move is the LQR's
(for a zero reference). The problem is condensed (U the only unknown: s = Φ s₀ + Γ U + Γ_c c),
built once in OSQP; each step only the linear term and the bounds change (``update``) and OSQP
warm-starts from the previous solution (one solver per environment of a batch). A step first
evaluates the unconstrained minimiser U* = −H⁻¹g (one batched product); where U* already
satisfies every constraint it *is* the QP's solution (convex problem), and OSQP runs only for the
others. (The dense products are small: on a shared machine run with OPENBLAS_NUM_THREADS=1, which
was 6× faster than two BLAS threads here.) Where OSQP reports the problem infeasible (a state already beyond the angle box), the
step falls back to the unconstrained minimiser's first move, clipped to the box (for a reference
at rest that is the LQR's move); ``fallbacks`` counts those.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse

from slungload_baselines.linear_model import ANGLE_INDICES, POSITION_INDICES
from slungload_baselines.lqr import ModelBasedBase, ModelBasedWeights
from slungload_gym.dynamics import SlungLoadParams

__all__ = ["CondensedMPC", "MPCPolicy", "OSQP_SETTINGS"]

OSQP_SETTINGS = {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 4000, "polishing": False, "verbose": False,
                 "warm_starting": True}


def _import_osqp():
    try:
        import osqp
    except ImportError:
        raise ImportError("the MPC baseline needs osqp: pip install 'slungload-gym[mpc]'") from None
    return osqp


class CondensedMPC:
    """The condensed QP of the module docstring for one (A, B, Q, R, P) and horizon."""

    def __init__(self, a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, terminal: np.ndarray,
                 horizon: int, input_low: np.ndarray, input_high: np.ndarray, angle_rows: tuple[int, ...],
                 angle_limit: float, settings: dict | None = None) -> None:
        if int(horizon) < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if not (math.isfinite(angle_limit) and angle_limit > 0.0):
            raise ValueError(f"angle_limit must be finite and positive, got {angle_limit!r}")
        self.n, self.m, self.h = a.shape[0], b.shape[1], int(horizon)
        self.phi, self.gamma, self.gamma_c = self._prediction(a, b)
        weights = [q] * (self.h - 1) + [terminal]
        self.q_bar = scipy.linalg.block_diag(*weights)
        self.r_bar = scipy.linalg.block_diag(*([r] * self.h))
        self.q_gamma = self.q_bar @ self.gamma  # Q̄Γ, the gradient's map (Hn × Hm)
        hessian = self.gamma.T @ self.q_gamma + self.r_bar
        self.hessian = 0.5 * (hessian + hessian.T)
        self.hessian_factor = scipy.linalg.cho_factor(self.hessian)
        self.input_low = np.tile(np.asarray(input_low, dtype=np.float64), self.h)
        self.input_high = np.tile(np.asarray(input_high, dtype=np.float64), self.h)
        rows = [k * self.n + i for k in range(self.h) for i in angle_rows]
        self.angle_select = rows
        self.angle_limit = float(angle_limit)
        self.constraint_matrix = np.vstack([np.eye(self.h * self.m), self.gamma[rows]])
        self.settings = {**OSQP_SETTINGS, **(settings or {})}
        self._solvers: dict[int, Any] = {}

    def _prediction(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Φ (Hn × n), Γ (Hn × Hm), Γ_c (Hn × Hn) with s_{1…H} = Φ s₀ + Γ U + Γ_c c."""
        n, m, h = self.n, self.m, self.h
        powers = [np.eye(n)]
        for _ in range(h):
            powers.append(a @ powers[-1])
        phi = np.vstack(powers[1:])
        gamma = np.zeros((h * n, h * m))
        gamma_c = np.zeros((h * n, h * n))
        for k in range(h):  # row block k is s_{k+1}
            for j in range(k + 1):
                gamma[k * n:(k + 1) * n, j * m:(j + 1) * m] = powers[k - j] @ b
                gamma_c[k * n:(k + 1) * n, j * n:(j + 1) * n] = powers[k - j]
        return phi, gamma, gamma_c

    def free_response(self, s0: np.ndarray, offsets: np.ndarray | None) -> np.ndarray:
        """Φ s₀ + Γ_c c for (N, n) states and (N, Hn) affine terms (or None): (N, Hn)."""
        free = s0 @ self.phi.T
        return free if offsets is None else free + offsets @ self.gamma_c.T

    def gradient(self, free: np.ndarray, s_ref: np.ndarray | None, u_ref: np.ndarray | None) -> np.ndarray:
        """g = Γᵀ Q̄ (free − S_ref) − R̄ U_ref, (N, Hm)."""
        error = free if s_ref is None else free - s_ref
        g = error @ self.q_gamma
        return g if u_ref is None else g - u_ref @ self.r_bar

    def unconstrained(self, g: np.ndarray) -> np.ndarray:
        """U* = −H⁻¹ g, (N, Hm)."""
        return -scipy.linalg.cho_solve(self.hessian_factor, g.T).T

    def bounds(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(l, u) of OSQP's constraints for each row of ``free`` (N, Hm + H·len(angles))."""
        angle_free = free[:, self.angle_select]
        low = np.concatenate([np.broadcast_to(self.input_low, (free.shape[0], self.input_low.size)),
                              -self.angle_limit - angle_free], axis=1)
        high = np.concatenate([np.broadcast_to(self.input_high, (free.shape[0], self.input_high.size)),
                               self.angle_limit - angle_free], axis=1)
        return low, high

    def feasible(self, u: np.ndarray, low: np.ndarray, high: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Whether each row of U satisfies every constraint to ``tol``, (N,) bool."""
        values = u @ self.constraint_matrix.T
        return np.all((values >= low - tol) & (values <= high + tol), axis=1)

    def solver(self, key: int):
        """The OSQP solver of environment ``key``, built on first use (same matrices for all)."""
        if key not in self._solvers:
            osqp = _import_osqp()
            solver = osqp.OSQP()
            n_c = self.constraint_matrix.shape[0]
            solver.setup(P=scipy.sparse.csc_matrix(np.triu(self.hessian)), q=np.zeros(self.h * self.m),
                         A=scipy.sparse.csc_matrix(self.constraint_matrix), l=-np.ones(n_c), u=np.ones(n_c),
                         **self.settings)
            self._solvers[key] = solver
        return self._solvers[key]

    def solve_qp(self, key: int, g: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray | None, str]:
        """OSQP on one problem; returns (U or None, status)."""
        solver = self.solver(key)
        solver.update(q=g, l=low, u=high)
        result = solver.solve(raise_error=False)
        status = str(result.info.status)
        if result.x is None or "solved" not in status or "inaccurate" in status or not np.all(np.isfinite(result.x)):
            return None, status
        return np.asarray(result.x, dtype=np.float64), status


class MPCPolicy(ModelBasedBase):
    """The MPC of the module docstring with SB3's ``predict`` (state as :class:`LQRPolicy`'s)."""

    def __init__(self, *args: Any, max_cable_angle: float = math.radians(60.0), always_solve: bool = False,
                 settings: dict | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        hover = self.model.hover_force
        self.qp = CondensedMPC(self.a_aug, self.b_aug, self.q, self.r, self.riccati, self.weights.horizon,
                               self.force_low - hover, self.force_high - hover, ANGLE_INDICES,
                               max_cable_angle / math.sqrt(2.0), settings)
        self.always_solve = bool(always_solve)
        self.fallbacks = 0
        self.qp_solves = 0

    @classmethod
    def from_env(cls, env: Any, weights: ModelBasedWeights | None = None, *, nominal: SlungLoadParams | None = None,
                 **kwargs: Any) -> "MPCPolicy":
        base = getattr(env, "unwrapped", env)
        return cls(**cls.env_parts(env, weights, nominal), max_cable_angle=base.config.termination.max_cable_angle, **kwargs)

    def preview_terms(self, steps: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None,
                                                         np.ndarray | None]:
        """For step counts (N,): the velocity of the reference now (to shift s₀ into the frame of
        p_ref(t₀)), S_ref (N, Hn), U_ref (N, Hm) and the integral's affine terms c (N, Hn); all
        None for a task without motion."""
        if not self.preview.moving:
            return None, None, None, None
        h, n_z, dt = self.qp.h, self.model.n_z, self.model.dt
        times = (steps[:, None] + np.arange(h + 1)[None, :]) * dt  # t₀ … t_H
        order = self.u_maps.shape[0] - 1
        derivs = self.preview.derivatives(times.reshape(-1), order).reshape(len(steps), h + 1, order + 1, 3)
        derivs[:, :, 0] -= derivs[:, :1, 0]  # positions relative to p_ref(t₀)
        z_ref = np.einsum("jnk,thjk->thn", self.z_maps, derivs)  # (N, H+1, n_z)
        u_ref = np.einsum("jmk,thjk->thm", self.u_maps, derivs)
        s_ref = np.zeros((len(steps), h, self.qp.n))
        s_ref[:, :, :n_z] = z_ref[:, 1:]
        offsets = np.zeros((len(steps), h, self.qp.n))
        for column, axis in enumerate(self.model.integral_axes):  # ξ_{k+1} = ξ_k + dt (s_p,k − Δp_ref,k)
            offsets[:, :, n_z + column] = -dt * derivs[:, :h, 0, POSITION_INDICES[axis]]
        offsets = offsets.reshape(len(steps), -1) if np.any(offsets) else None  # the suite's heights are constant
        return derivs[:, 0, 1], s_ref.reshape(len(steps), -1), u_ref[:, :h].reshape(len(steps), -1), offsets

    def first_moves(self, s0: np.ndarray, steps: np.ndarray, keys: np.ndarray) -> np.ndarray:
        """The optimal first input deviation δu₀ (N, 3) for states (N, n) in error coordinates."""
        v_ref, s_ref, u_ref, offsets = self.preview_terms(steps)
        if v_ref is not None:
            s0 = s0.copy()
            s0[:, 3:6] += v_ref  # the frame of p_ref(t₀): absolute load velocity
        free = self.qp.free_response(s0, offsets)
        g = self.qp.gradient(free, s_ref, u_ref)
        low, high = self.qp.bounds(free)
        u = self.qp.unconstrained(g)
        pending = np.ones(len(s0), dtype=bool) if self.always_solve else ~self.qp.feasible(u, low, high)
        for i in np.flatnonzero(pending):
            solution, _ = self.qp.solve_qp(int(keys[i]), g[i], low[i], high[i])
            self.qp_solves += 1
            if solution is None:
                self.fallbacks += 1
                solution = u[i]  # clipped to the box by the caller, as the LQR's move
            u[i] = solution
        return u[:, :3]

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        batch, memory, single = self.check_inputs(observation, state, episode_start)
        s0 = self.error_state(batch, memory)
        move = self.first_moves(s0, memory[:, -1], np.arange(len(batch)))
        return self.finish(batch, memory, self.model.hover_force + move, single)
