"""Residual reinforcement learning on top of the paper's controller (14)–(15).

The agent's action ``a ∈ [−1, 1]³`` is a *correction* added to the reference force:

    u = u_ref(obs, ξ) + residual_bound ⊙ a        [N]

where ``u_ref`` is :class:`~slungload_gym.control.PaperController` evaluated on the observation
(e_p, e_v, n, w) and ξ is the wrapper's own integral state of (15) (E6: ξ̇ = −e_z), integrated by
forward Euler over the control period and reset to 0 at every reset. The sum is converted to the
base env's action with ``env.unwrapped.action_from_force`` (the env clips it into its force box).
With ``a = 0`` the wrapped env therefore behaves exactly like the reference controller.

With ``augment_observation=True`` four entries are appended to the base observation:

=====  ===========================================================================
index  meaning
=====  ===========================================================================
+0:3   u_ref expressed as a base-env action, ``action_from_force(u_ref)`` ∈ [−1, 1]³
+3     ``k_i,z ξ / σ_i,z`` clipped to ±``XI_FEATURE_CLIP`` (|·| ≥ 1: integral saturated)
=====  ===========================================================================

The features are those the controller would use at the *next* step (ξ already updated), so the
agent sees exactly what its residual is added to.

The math is written once, batched over sub-envs (:class:`_ResidualCore`); the single-env
:class:`ResidualPaperControlWrapper` runs it with a batch of one, the vector
:class:`ResidualPaperControlVectorWrapper` on all sub-envs, resetting ξ of every sub-env that
finished (SAME_STEP autoreset: the returned observation is already the new episode's first).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .control import PaperController, PaperGains, controller_force, controller_integral_rate

__all__ = ["ResidualPaperControlWrapper", "ResidualPaperControlVectorWrapper", "XI_FEATURE_CLIP",
           "AUGMENTED_FEATURES"]

XI_FEATURE_CLIP = 10.0
AUGMENTED_FEATURES = 4


def _residual_bound_array(residual_bound: Any) -> np.ndarray:
    bound = np.broadcast_to(np.asarray(residual_bound, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(bound)) or np.any(bound < 0.0):
        raise ValueError(f"residual_bound must be finite and ≥ 0 newtons per axis, got {residual_bound!r}")
    return bound


class _ResidualCore:
    """Batched residual math shared by the single and vector wrappers (rows = sub-envs)."""

    def __init__(self, base: Any, num_envs: int, residual_bound: Any, gains: PaperGains,
                 nominal_load_mass: float | None, augment_observation: bool) -> None:
        for name in ("action_from_force", "force_from_action", "nominal_params", "dt"):
            if not hasattr(base, name):
                raise TypeError(f"the wrapped env's unwrapped env has no {name!r}; expected a SlungLoad env")
        self.base = base
        self.bound = _residual_bound_array(residual_bound)
        self.controller = PaperController(gains, base.nominal_params, nominal_load_mass=nominal_load_mass)
        self.dt = float(base.dt)
        self.augment = bool(augment_observation)
        self.xi = np.zeros(num_envs)
        self.last_obs = np.zeros((num_envs, 0))
        self.xi_scale = gains.ki_z / gains.sigma_i_z

    def reference_force(self, obs: np.ndarray, xi: np.ndarray) -> np.ndarray:
        return controller_force(self.controller, obs, xi)

    def features(self, obs: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """(…, 4) float32: reference force as base action, scaled ξ."""
        ref_action = np.clip(self.base.action_from_force(self.reference_force(obs, xi)), -1.0, 1.0)
        xi_feature = np.clip(self.xi_scale * np.asarray(xi, dtype=np.float64), -XI_FEATURE_CLIP, XI_FEATURE_CLIP)
        return np.concatenate([ref_action, xi_feature[..., None]], axis=-1).astype(np.float32)

    def observe(self, obs: np.ndarray, xi: np.ndarray) -> np.ndarray:
        if not self.augment:
            return obs
        return np.concatenate([np.asarray(obs, dtype=np.float32), self.features(obs, xi)], axis=-1)

    def check_action(self, action: Any, shape: tuple[int, ...]) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != shape:
            raise ValueError(f"residual action must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"residual action must be finite, got {action!r}")
        return np.clip(a, -1.0, 1.0)

    def forces(self, residual_action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(reference force, applied force) for the stored observation/ξ, (N, 3) [N]."""
        u_ref = self.reference_force(self.last_obs, self.xi)
        return u_ref, u_ref + self.bound * residual_action

    def advance_integral(self) -> None:
        """ξ ← ξ + dt·ξ̇(e_p) (E6), from the observation the force was computed on."""
        self.xi = self.xi + self.dt * controller_integral_rate(self.controller, self.last_obs, self.xi)


def _augmented_space(space: gym.spaces.Box, augment: bool) -> gym.spaces.Box:
    if not augment:
        return space
    low = np.concatenate([space.low.astype(np.float32), -np.ones(3, np.float32), [-XI_FEATURE_CLIP]]).astype(np.float32)
    high = np.concatenate([space.high.astype(np.float32), np.ones(3, np.float32), [XI_FEATURE_CLIP]]).astype(np.float32)
    return gym.spaces.Box(low, high, dtype=np.float32)


class ResidualPaperControlWrapper(gym.Wrapper):
    """Residual policy wrapper for the single env: u = u_ref(obs, ξ) + residual_bound·a.

    Args:
        env: a SlungLoad env (anything whose ``unwrapped`` has ``action_from_force``,
            ``force_from_action``, ``nominal_params`` and ``dt``).
        residual_bound: the largest correction per axis [N], scalar or 3-vector, ≥ 0.
        augment_observation: append the reference force (as base action) and the scaled ξ.
        gains: the reference controller's gains.
        nominal_load_mass: the load mass the reference controller assumes [kg]
            (default: the env's ``nominal_params.load_mass``).

    ``info`` gains ``"reference_force"``, ``"applied_force"`` (N, before the env's clip) and
    ``"integral"`` (ξ used for the step's force).
    """

    def __init__(self, env: gym.Env, residual_bound: Any = 3.0, augment_observation: bool = True,
                 gains: PaperGains = PaperGains(), nominal_load_mass: float | None = None) -> None:
        super().__init__(env)
        self._core = _ResidualCore(env.unwrapped, 1, residual_bound, gains, nominal_load_mass,
                                   augment_observation)
        self.residual_bound = self._core.bound.copy()
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = _augmented_space(env.observation_space, augment_observation)

    @property
    def integral(self) -> float:
        """The wrapper's integral state ξ [m·s]."""
        return float(self._core.xi[0])

    @property
    def controller(self) -> PaperController:
        return self._core.controller

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        core = self._core
        core.xi = np.zeros(1)
        core.last_obs = np.asarray(obs, dtype=np.float64)[None]
        return core.observe(obs, core.xi[0]), info

    def step(self, action: Any):
        core = self._core
        a = core.check_action(action, (3,))
        u_ref, u = core.forces(a[None])
        xi_used = float(core.xi[0])
        obs, reward, terminated, truncated, info = self.env.step(
            self.env.unwrapped.action_from_force(u[0]).astype(np.float32))
        core.advance_integral()
        core.last_obs = np.asarray(obs, dtype=np.float64)[None]
        info = dict(info)
        info["reference_force"] = u_ref[0]
        info["applied_force"] = u[0]
        info["integral"] = xi_used
        return core.observe(obs, core.xi[0]), reward, terminated, truncated, info


class ResidualPaperControlVectorWrapper(gym.vector.VectorWrapper):
    """The residual wrapper for a vector env with SAME_STEP autoreset (same math as the single one).

    ξ of every sub-env whose episode ended at a step is reset to 0 (its returned observation is
    the next episode's first). ``info["final_obs"]`` entries are augmented with the features the
    finished episode would have seen next (ξ after the last update), so bootstrapping at
    truncation sees the same observation layout. ``info["reference_force"]``,
    ``info["applied_force"]`` (N, 3) and ``info["integral"]`` (N,) are added.
    """

    def __init__(self, env: gym.vector.VectorEnv, residual_bound: Any = 3.0, augment_observation: bool = True,
                 gains: PaperGains = PaperGains(), nominal_load_mass: float | None = None) -> None:
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode")
        if mode is not None and getattr(mode, "name", str(mode)) not in ("SAME_STEP", "AutoresetMode.SAME_STEP"):
            raise ValueError(f"ResidualPaperControlVectorWrapper needs SAME_STEP autoreset, got {mode!r}")
        self._core = _ResidualCore(env.unwrapped, env.num_envs, residual_bound, gains, nominal_load_mass,
                                   augment_observation)
        self.residual_bound = self._core.bound.copy()
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, env.num_envs)
        self.single_observation_space = _augmented_space(env.single_observation_space, augment_observation)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, env.num_envs)

    @property
    def integral(self) -> np.ndarray:
        return self._core.xi.copy()

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        core = self._core
        core.xi = np.zeros(self.num_envs)
        core.last_obs = np.asarray(obs, dtype=np.float64)
        return core.observe(obs, core.xi), info

    def step(self, actions: Any):
        core = self._core
        a = core.check_action(actions, (self.num_envs, 3))
        u_ref, u = core.forces(a)
        xi_used = core.xi.copy()
        obs, rewards, terminated, truncated, info = self.env.step(
            self.env.unwrapped.action_from_force(u).astype(np.float32))
        core.advance_integral()
        done = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        info = dict(info)
        if core.augment and "final_obs" in info and np.any(done):
            info["final_obs"] = self._augment_final(info["final_obs"], done, core.xi)
        core.xi = np.where(done, 0.0, core.xi)
        core.last_obs = np.asarray(obs, dtype=np.float64)
        info["reference_force"] = u_ref
        info["applied_force"] = u
        info["integral"] = xi_used
        return core.observe(obs, core.xi), rewards, terminated, truncated, info

    def _augment_final(self, final_obs: Any, done: np.ndarray, xi: np.ndarray) -> Any:
        core = self._core
        if isinstance(final_obs, np.ndarray) and final_obs.dtype != object:
            return core.observe(final_obs, xi)  # a dense (N, dim) array: augment every row
        out = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(done):
            if final_obs[i] is not None:
                out[i] = core.observe(np.asarray(final_obs[i]), xi[i])
        return out

