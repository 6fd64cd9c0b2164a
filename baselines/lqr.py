"""Discrete-time LQR with integral action (LQI) on the package's linear hover model.

Model (:mod:`slungload_baselines.linear_model`): the ZOH discretisation of the open-loop
linearisation of (5) (or (21) with the attitude lag), s = (z, ξ) with ξ_{k+1} = ξ_k + dt·e_{p,z}.
Gain: K = (R + B_dᵀPB_d)⁻¹B_dᵀPA_d with P the stabilising solution of the discrete algebraic
Riccati equation P = A_dᵀPA_d − A_dᵀPB_d(R + B_dᵀPB_d)⁻¹B_dᵀPA_d + Q (scipy's solver).

Law, per control period (time t = k·dt, k counted in the policy's state since the episode start):

    u = (M̂ + m̂)ĝ e₃ + u_ff(t) − K [z − z_ref(t); ξ],   clipped to the env's force box,

where z is the minimal error state read off the observation (e_p, e_v, the chart (8) angles of
n and their rates (10), and the angles of r with the lag), and z_ref(t), u_ff(t) the linear
model's flat inversion of the task's reference (zero for hover and the square's piecewise
constant waypoints; the circle's acceleration, jerk, … otherwise). ξ stops integrating while
u_z is clipped (conditional-integration anti-windup). The controller observes what the env's
observation holds; beyond it, it uses the nominal model (M̂, m̂, L̂, ĝ, the env's nominal
attitude gain) and the task's reference as a function of time, as the MPC's preview does.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np
import scipy.linalg

from slungload_baselines.linear_model import (LinearModel, flat_reference_maps, hover_linearization,
                                              minimal_state_from_observation)
from slungload_baselines.reference_preview import ReferencePreview
from slungload_gym.dynamics import SlungLoadParams

__all__ = ["ModelBasedWeights", "dlqr", "riccati_residual", "finite_horizon_gains", "LQRPolicy",
           "WEIGHTS_PATH", "load_weights", "env_linear_model", "ModelBasedBase"]

#: the tuned weights (``python -m slungload_baselines.tune_model_based``), loaded by default
WEIGHTS_PATH = Path(__file__).resolve().parent / "model_based_weights.json"


@dataclass(frozen=True)
class ModelBasedWeights:
    """Diagonal LQR/MPC weights in SI units (Q entries per m², (m/s)², rad², …; R per N²)."""

    position: float = 10.0  # horizontal load position p_x, p_y
    position_z: float = 10.0  # vertical load position p_z
    velocity: float = 1.0  # load velocity, each axis
    angle: float = 1.0  # cable angles φ, θ
    angle_rate: float = 0.1  # ω_φ, ω_θ
    thrust_angle: float = 0.1  # thrust-direction angles φ̄, θ̄ (lag model only)
    integral: float = 1.0  # ξ [per (m·s)²]
    effort: float = 0.01  # R = effort·I₃ [1/N²]
    horizon: int = 50  # MPC horizon H [steps]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "horizon":
                if isinstance(value, bool) or int(value) != value or int(value) < 1:
                    raise ValueError(f"ModelBasedWeights.horizon must be a positive integer, got {value!r}")
                object.__setattr__(self, f.name, int(value))
                continue
            number = float(value)
            if not np.isfinite(number) or number < 0.0 or (f.name == "effort" and number == 0.0):
                raise ValueError(f"ModelBasedWeights.{f.name} must be finite and ≥ 0 (effort > 0), got {value!r}")
            object.__setattr__(self, f.name, number)

    def q_matrix(self, model: LinearModel) -> np.ndarray:
        diag = [self.position, self.position, self.position_z, self.velocity, self.velocity, self.velocity,
                self.angle, self.angle, self.angle_rate, self.angle_rate]
        if model.attitude_gain is not None:
            diag += [self.thrust_angle, self.thrust_angle]
        diag += [self.integral] * len(model.integral_axes)
        return np.diag(diag)

    def r_matrix(self) -> np.ndarray:
        return self.effort * np.eye(3)


def load_weights(path: str | Path = WEIGHTS_PATH) -> ModelBasedWeights:
    """The weights stored in ``path`` (JSON with a ``"weights"`` object), defaults if absent."""
    path = Path(path)
    if not path.exists():
        return ModelBasedWeights()
    data = json.loads(path.read_text())
    return ModelBasedWeights(**data["weights"])


def dlqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, P): the infinite-horizon discrete LQR gain and the Riccati solution."""
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    p = 0.5 * (p + p.T)
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return k, p


def riccati_residual(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, p: np.ndarray) -> np.ndarray:
    """AᵀPA − P − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q (zero for the DARE's solution)."""
    gain_term = a.T @ p @ b @ np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return a.T @ p @ a - p - gain_term + q


def finite_horizon_gains(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, terminal: np.ndarray,
                         horizon: int) -> np.ndarray:
    """Gains K_0 … K_{H−1} of min Σ_{k<H} (x_kᵀQx_k + u_kᵀRu_k) + x_HᵀP_f x_H, u_k = −K_k x_k,
    by the backward Riccati recursion P_k = Q + AᵀP_{k+1}(A − BK_k), P_H = P_f; shape (H, m, n)."""
    p = np.asarray(terminal, dtype=np.float64)
    gains = []
    for _ in range(int(horizon)):
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        p = q + a.T @ p @ (a - b @ k)
        p = 0.5 * (p + p.T)
        gains.append(k)
    return np.array(gains[::-1])


def env_linear_model(env: Any, nominal: SlungLoadParams | None = None, attitude_gain: Any = "env",
                     integral_axes: tuple[int, ...] = (2,)) -> LinearModel:
    """The hover model for a (single or vector) env: its nominal parameters and control period; the
    attitude gain of its configuration (a range's midpoint) unless one is given."""
    base = getattr(env, "unwrapped", env)
    cfg = base.config
    if attitude_gain == "env":
        spec = cfg.attitude_gain_spec
        attitude_gain = None if spec is None else (spec if isinstance(spec, float) else 0.5 * (spec[0] + spec[1]))
    return hover_linearization(nominal or base.nominal_params, base.dt, attitude_gain, integral_axes)


class ModelBasedBase:
    """Shared machinery of the LQR and MPC policies: observation checks, the (ξ, step) state,
    the reference's flat inversion and the force box."""

    def __init__(self, model: LinearModel, weights: ModelBasedWeights, force_low: np.ndarray, force_high: np.ndarray,
                 action_from_force: Callable[[np.ndarray], np.ndarray], preview: ReferencePreview | None = None,
                 observation_size: int | None = None) -> None:
        self.model = model
        self.weights = weights
        self.force_low = np.asarray(force_low, dtype=np.float64)
        self.force_high = np.asarray(force_high, dtype=np.float64)
        if self.force_low.shape != (3,) or np.any(self.force_low >= self.force_high):
            raise ValueError(f"force_low must be 3 values below force_high, got {force_low!r}, {force_high!r}")
        self.action_from_force = action_from_force
        self.lagged = model.attitude_gain is not None
        self.observation_size = observation_size or (15 if self.lagged else 12)
        self.preview = preview if preview is not None else ReferencePreview(None, model.dt)
        self.z_maps, self.u_maps = flat_reference_maps(model.a, model.b, order=5 if self.lagged else 4)
        self.a_aug, self.b_aug = model.augmented()
        self.q, self.r = weights.q_matrix(model), weights.r_matrix()
        self.gain, self.riccati = dlqr(self.a_aug, self.b_aug, self.q, self.r)

    @classmethod
    def env_parts(cls, env: Any, weights: ModelBasedWeights | None, nominal: SlungLoadParams | None) -> dict:
        base = getattr(env, "unwrapped", env)
        space = getattr(base, "single_observation_space", None) or base.observation_space
        return {"model": env_linear_model(env, nominal), "weights": weights or load_weights(),
                "force_low": base.force_from_action(-np.ones(3)), "force_high": base.force_from_action(np.ones(3)),
                "action_from_force": base.action_from_force, "preview": ReferencePreview(base.task, base.dt),
                "observation_size": space.shape[-1]}

    def check_inputs(self, observation: Any, state: Any, episode_start: Any) -> tuple[np.ndarray, np.ndarray, bool]:
        """(N, obs) float64 observations, the (N, n_i + 1) state (ξ…, step) reset where episodes
        start, and whether a single observation was given."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim not in (1, 2) or obs.shape[-1] != self.observation_size:
            raise ValueError(f"observation must have shape ({self.observation_size},) or (n_envs, "
                             f"{self.observation_size}), got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        batch = obs.reshape(-1, self.observation_size)
        n, width = batch.shape[0], len(self.model.integral_axes) + 1
        memory = np.zeros((n, width)) if state is None else np.array(state, dtype=np.float64).reshape(n, -1)
        if memory.shape != (n, width) or not np.all(np.isfinite(memory)):
            raise ValueError(f"state must hold {width} finite values (integrals, step) per environment, "
                             f"got shape {np.shape(state)}")
        if episode_start is not None:
            memory[np.asarray(episode_start, dtype=bool).reshape(-1)] = 0.0
        return batch, memory, obs.ndim == 1

    def error_state(self, batch: np.ndarray, memory: np.ndarray) -> np.ndarray:
        """s = (z, ξ) (N, n_state) in error coordinates from the observations and the integrals."""
        z = minimal_state_from_observation(batch, self.model.params, self.lagged)
        return np.concatenate([z, memory[:, :-1]], axis=1)

    def reference_offset(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(z_ref − (p_ref, v_ref) part, u_ff) at ``times`` (N,): the reference's non-kinematic states
        (cable and thrust angles, rates) and the feedforward force, in error coordinates."""
        derivatives = self.preview.derivatives(times, self.u_maps.shape[0] - 1)  # (N, order+1, 3)
        derivatives[:, 0:2] = 0.0  # error coordinates: e_p, e_v of the reference are 0
        z_ref = np.einsum("jnk,tjk->tn", self.z_maps, derivatives)
        u_ff = np.einsum("jmk,tjk->tm", self.u_maps, derivatives)
        return z_ref, u_ff

    def finish(self, batch: np.ndarray, memory: np.ndarray, force: np.ndarray, single: bool
               ) -> tuple[np.ndarray, np.ndarray]:
        """Clip to the box, integrate ξ where u_z is not clipped, advance the step counter."""
        clipped = np.clip(force, self.force_low, self.force_high)
        free = np.abs(clipped[:, 2] - force[:, 2]) == 0.0
        nxt = memory.copy()
        for column, axis in enumerate(self.model.integral_axes):
            nxt[:, column] = np.where(free, memory[:, column] + self.model.dt * batch[:, axis], memory[:, column])
        nxt[:, -1] = memory[:, -1] + 1.0
        action = np.asarray(self.action_from_force(clipped), dtype=np.float32)
        return (action.reshape(3) if single else action), nxt


class LQRPolicy(ModelBasedBase):
    """The LQI law of the module docstring with SB3's ``predict``; ``state`` is (N, n_i + 1):
    the integrals ξ then the step count since the episode's start."""

    @classmethod
    def from_env(cls, env: Any, weights: ModelBasedWeights | None = None, *,
                 nominal: SlungLoadParams | None = None) -> "LQRPolicy":
        return cls(**cls.env_parts(env, weights, nominal))

    def force(self, error_state: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The unclipped force (N, 3) [N] for error states (N, n_state) at times (N,)."""
        z_ref, u_ff = self.reference_offset(times)
        deviation = error_state.copy()
        deviation[:, :self.model.n_z] -= z_ref
        return self.model.hover_force + u_ff - deviation @ self.gain.T

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        batch, memory, single = self.check_inputs(observation, state, episode_start)
        force = self.force(self.error_state(batch, memory), memory[:, -1] * self.model.dt)
        return self.finish(batch, memory, force, single)
