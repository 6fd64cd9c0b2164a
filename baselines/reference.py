"""The paper's controller (13)–(15) as a policy with Stable-Baselines3's ``predict`` signature.

Evaluation code can treat it exactly like a trained SB3 model::

    policy = ReferencePolicy.from_env(env)
    obs, info = env.reset(seed=0)
    state, start = None, True
    while True:
        action, state = policy.predict(obs, state=state, episode_start=start)
        obs, reward, terminated, truncated, info = env.step(action)
        start = terminated or truncated
        ...

The integral state ξ of (15) travels in ``state`` (one entry per environment) and is reset to 0
wherever ``episode_start`` is true. The force is computed from the observation alone plus the
controller's nominal parameters, then mapped to the env's normalised action.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from slungload_gym.control import PaperController, PaperGains
from slungload_gym.control import controller_force, controller_integral_rate
from slungload_gym.dynamics import SlungLoadParams

__all__ = ["ReferencePolicy"]


class ReferencePolicy:
    """Law (14)–(15) over observations, integrating ξ̇ = −e_z (E6) at the control period.

    Args:
        controller: the control law with its gains and nominal parameters.
        dt: the env's control period [s]; ξ is integrated with forward Euler at this step.
        action_from_force: maps forces (..., 3) [N] to the env's normalised actions (..., 3).
        observation_size: expected observation length (12, or 15 with the attitude loop), used to
            tell a single observation from a batch.
    """

    def __init__(self, controller: PaperController, dt: float,
                 action_from_force: Callable[[np.ndarray], np.ndarray], observation_size: int = 12) -> None:
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be finite and positive, got {dt!r}")
        self.controller = controller
        self.dt = float(dt)
        self.action_from_force = action_from_force
        self.observation_size = int(observation_size)

    @classmethod
    def from_env(cls, env: Any, gains: PaperGains = PaperGains(), *, nominal: SlungLoadParams | None = None,
                 nominal_load_mass: float | None = None, anti_windup: bool = False) -> "ReferencePolicy":
        """Build the policy for a (single or vector) slungload env.

        The nominal parameters default to the env's ``nominal_params`` (what the controller believes),
        never to the env's sampled true load mass.
        """
        base = getattr(env, "unwrapped", env)
        nominal = nominal if nominal is not None else base.nominal_params
        controller = PaperController(gains, nominal, nominal_load_mass=nominal_load_mass, anti_windup=anti_windup)
        space = getattr(base, "single_observation_space", None) or base.observation_space
        return cls(controller, base.dt, base.action_from_force, observation_size=space.shape[-1])

    def force(self, observation: Any, integral: Any) -> np.ndarray:
        """The requested force u_ξ^cl (..., 3) [N] for observations (..., 12|15) and ξ (...)."""
        return controller_force(self.controller, observation, integral)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """SB3's signature: returns (action, state); ``state`` holds ξ per environment."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1] != self.observation_size or obs.ndim not in (1, 2):
            raise ValueError(
                f"observation must have shape ({self.observation_size},) or (n_envs, {self.observation_size}), "
                f"got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        single = obs.ndim == 1
        batch = obs.reshape(-1, self.observation_size)
        n = batch.shape[0]
        xi = np.zeros(n) if state is None else np.array(state, dtype=np.float64).reshape(-1)
        if xi.shape != (n,):
            raise ValueError(f"state must hold one integral per environment ({n}), got shape {np.shape(state)}")
        if episode_start is not None:
            xi = np.where(np.asarray(episode_start, dtype=bool).reshape(-1), 0.0, xi)
        force = self.force(batch, xi)
        action = np.asarray(self.action_from_force(force), dtype=np.float32)
        xi_next = xi + self.dt * controller_integral_rate(self.controller, batch, xi)
        if single:
            action = action.reshape(-1)
        return action, xi_next
