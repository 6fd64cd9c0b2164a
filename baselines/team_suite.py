"""Evaluation of team policies on the team scenarios (issue 22, ``baselines.suite.TEAM_SUITE``).

``slungload evaluate --policy reference --suite team-hover,team-square,team-unknown-mass`` (or
:func:`baselines.evaluate.evaluate`) sends a team scenario here: its episodes run one at a time
on the single ``SlungLoadTeam-v0`` env, ``reset(seed=s)`` per held-out seed as every other
scenario (``Scenario.episode_plan``), and are scored by the suite's one metric function
(:func:`baselines.metrics.episode_metrics`) with these team readings of its inputs:

* e_p — the load's position error (the observation's first three entries), as for one quadrotor;
* the swing — the largest angle over the quadrotors between cable i's direction n_i and its
  formation direction f_i (arccos of min_i n_iᵀf_i; for n = 1, f = e3: the single env's swing);
* the effort — of the team's resultant force: mean_t ‖Σ_i u_i − (Σ_i M_i + m) g e3‖², u_i the
  force commanded to quadrotor i after the clip into its force box, m the true load mass
  (zero at the static equilibrium of any formation); ``mean_force`` = mean_t ‖Σ_i u_i‖.

Policies: ``reference`` is :class:`TeamReferencePolicy`, the reference team controller
(:class:`slungload_gym.team.control.TeamController`, nominal parameters from the env: masses,
lengths, formation and ``nominal_load_mass``, never the sampled true mass) with SB3's ``predict``;
ξ of (15) by forward Euler at the control period (E6), carried in ``state``. Any other policy
with ``predict`` that maps team observations to (n, 3) actions runs the same way
(``LoadedPolicy.kind`` ``"apg"``); a single-quadrotor model is refused with
``ObservationMismatch`` (the evaluator then skips it).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from slungload_baselines.metrics import EpisodeMetrics, episode_metrics
from slungload_baselines.suite import Scenario
from slungload_gym import termination_name
from slungload_gym.team.control import TeamController

__all__ = ["TeamReferencePolicy", "evaluate_team_scenario", "team_predictor", "swing_cosine"]


class TeamReferencePolicy:
    """The reference team law over team observations with SB3's ``predict`` signature.

    Args:
        controller: the team law with its nominal parameters.
        dt: the control period [s] (ξ by forward Euler at this step).
        action_from_force: the env's map of forces (..., n, 3) [N] to actions.
        observation_size: 6 + 6n (6 + 9n with the attitude loop).
    """

    def __init__(self, controller: TeamController, dt: float, action_from_force: Any, observation_size: int) -> None:
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be finite and positive, got {dt!r}")
        self.controller, self.dt, self.action_from_force = controller, float(dt), action_from_force
        self.observation_size = int(observation_size)

    @classmethod
    def from_env(cls, env: Any) -> "TeamReferencePolicy":
        base = getattr(env, "unwrapped", env)
        space = getattr(base, "single_observation_space", None) or base.observation_space
        return cls(TeamController.from_env(base), base.config.dt, base.action_from_force, space.shape[-1])

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(action (n, 3) or (N, n, 3), ξ after this step (N,)); ξ restarts at 0 where ``episode_start``."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1] != self.observation_size or obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape ({self.observation_size},) or "
                             f"(n_envs, {self.observation_size}), got {obs.shape}")
        batch = obs.reshape(-1, self.observation_size)
        xi = np.zeros(batch.shape[0]) if state is None else np.array(state, dtype=np.float64).reshape(-1)
        if xi.shape != (batch.shape[0],):
            raise ValueError(f"state must hold one integral per environment ({batch.shape[0]}), got {np.shape(state)}")
        if episode_start is not None:
            xi = np.where(np.asarray(episode_start, dtype=bool).reshape(-1), 0.0, xi)
        action = np.asarray(self.action_from_force(self.controller.force_from_observation(batch, xi)), dtype=np.float32)
        xi_next = xi + self.dt * self.controller.integral_rate(batch[:, 0:3])
        return (action[0] if obs.ndim == 1 else action), xi_next


def team_predictor(policy: Any, env: Any) -> Any:
    """The predictor of a ``LoadedPolicy`` on a team env: the reference team law, or the policy's
    own model when it takes the env's observation; ``ObservationMismatch`` otherwise."""
    from slungload_baselines.evaluate import ObservationMismatch

    if policy.kind == "reference":
        return TeamReferencePolicy.from_env(env)
    model = getattr(policy, "model", None)
    space = getattr(model, "observation_space", None)
    if space is None or tuple(space.shape) != tuple(env.observation_space.shape):
        raise ObservationMismatch(f"policy {policy.label} does not take the team observation "
                                  f"{tuple(env.observation_space.shape)}; not a team policy")
    return model


def swing_cosine(observation: np.ndarray, formation: np.ndarray) -> float:
    """min_i n_iᵀf_i over the quadrotors of a team observation (module docstring)."""
    k = formation.shape[0]
    per_quad = np.asarray(observation, dtype=np.float64)[6:].reshape(k, -1)
    return float(np.min(np.sum(per_quad[:, 0:3] * formation, axis=1)))


def evaluate_team_scenario(policy: Any, scenario: Scenario, episodes: int | None = None,
                           seeds: Sequence[int] | None = None, batched: bool = True,
                           ) -> list[tuple[int, EpisodeMetrics]]:
    """The scenario's episodes (``seeds``: one seeded episode per listed seed instead) under the
    policy; returns [(seed, metrics)] in order. ``batched``: every episode at once on the team
    vector env (SAME_STEP autoreset), each sub-env started from the state, load mass and task
    parameters the single env's ``reset(seed=s)`` draws; otherwise one at a time on the single env."""
    plan = [(int(seed), True) for seed in seeds] if seeds is not None else scenario.episode_plan(episodes)
    env = scenario.make_env()
    try:
        predictor = team_predictor(policy, env)
        if not batched:
            return [(seed, _episode(env, predictor, scenario, seed, seeded)) for seed, seeded in plan]
        starts = []
        for seed, seeded in plan:
            env.reset(seed=seed) if seeded else env.reset()
            base = env.unwrapped
            starts.append((seed, base.state, float(base.load_mass), np.asarray(base.episode_params.task_params)))
    finally:
        env.close()
    return _run_batch(policy, scenario, starts)


def _score(scenario: Scenario, config: Any, load_mass: float, errors: np.ndarray, cosines: np.ndarray,
           forces: np.ndarray, rewards: np.ndarray, terminated: bool, code: int) -> EpisodeMetrics:
    """:func:`baselines.metrics.episode_metrics` with the team's readings (module docstring)."""
    hover_force = (float(np.sum(config.quad_masses)) + load_mass) * config.gravity
    return episode_metrics(errors, cosines, forces, rewards, dt=config.dt, hover_force=hover_force,
                           success_threshold=scenario.success_threshold, terminated=terminated,
                           termination=termination_name(int(code)))


def _episode(env: Any, predictor: Any, scenario: Scenario, seed: int, seeded: bool) -> EpisodeMetrics:
    base = env.unwrapped
    config, formation = base.config, np.asarray(base.formation, dtype=np.float64)
    obs, info = env.reset(seed=seed) if seeded else env.reset()
    errors, cosines, forces, rewards = [], [], [], []
    state, start = None, np.ones(1, dtype=bool)
    terminated = truncated = False
    while not (terminated or truncated):
        action, state = predictor.predict(np.asarray(obs)[None], state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool)
        action = np.asarray(action, dtype=np.float32).reshape(config.num_quads, 3)
        errors.append(np.asarray(obs[0:3], dtype=np.float64))
        cosines.append(swing_cosine(obs, formation))
        forces.append(np.sum(base.force_from_action(np.clip(action, -1.0, 1.0)), axis=0))
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(float(reward))
    errors.append(np.asarray(obs[0:3], dtype=np.float64))
    cosines.append(swing_cosine(obs, formation))
    return _score(scenario, config, float(info["load_mass"]), np.array(errors), np.array(cosines), np.array(forces),
                  np.array(rewards), bool(terminated), int(info["termination"]))


def _run_batch(policy: Any, scenario: Scenario, starts: list[tuple]) -> list[tuple[int, EpisodeMetrics]]:
    from gymnasium.vector import AutoresetMode

    n = len(starts)
    env = scenario.make_vec_env(n, autoreset_mode=AutoresetMode.SAME_STEP)
    base = env.unwrapped
    config, formation = base.config, np.asarray(base.config.formation, dtype=np.float64)
    try:
        predictor = TeamReferencePolicy.from_env(base) if policy.kind == "reference" else policy.model
        options: dict[str, Any] = {"state": np.stack([s[1] for s in starts]), "load_mass": np.array([s[2] for s in starts])}
        if config.task.supports_target:
            options["target"] = np.stack([s[3][:3] for s in starts])
        obs, _ = env.reset(options=options)
        horizon = int(base.max_episode_steps)
        obs_log = np.zeros((horizon + 1, n, obs.shape[1]))
        forces, rewards = np.zeros((horizon, n, 3)), np.zeros((horizon, n))
        length, ended, codes = np.full(n, -1), np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int64)
        state, start, active, t = None, np.ones(n, dtype=bool), np.ones(n, dtype=bool), 0
        obs_log[0] = obs
        while active.any():
            if t >= horizon:
                raise RuntimeError(f"{scenario.name}: episodes ran past max_episode_steps={horizon}")
            action, state = predictor.predict(np.asarray(obs, dtype=np.float64), state=state, episode_start=start,
                                              deterministic=True)
            action = np.asarray(action, dtype=np.float32).reshape(n, config.num_quads, 3)
            forces[t] = np.sum(base.force_from_action(np.clip(action, -1.0, 1.0)), axis=1)
            obs, reward, terminated, truncated, info = env.step(action)
            rewards[t] = reward
            obs_log[t + 1] = obs  # an ended sub-env's row: its final observation, below (not the next episode's)
            start = np.asarray(terminated) | np.asarray(truncated)
            for i in np.flatnonzero(start & active):
                obs_log[t + 1, i] = info["final_obs"][i]
                length[i], ended[i], codes[i] = t + 1, bool(terminated[i]), int(info["final_info"]["termination"][i])
            active &= ~start
            t += 1
    finally:
        env.close()
    results = []
    for i, (seed, _, load_mass, _) in enumerate(starts):
        steps = int(length[i])
        cosines = np.min(np.einsum("tkj,kj->tk", obs_log[:steps + 1, i, 6:].reshape(steps + 1, config.num_quads, -1)
                                   [..., 0:3], formation), axis=1)
        results.append((seed, _score(scenario, config, load_mass, obs_log[:steps + 1, i, 0:3], cosines,
                                     forces[:steps, i], rewards[:steps, i], bool(ended[i]), int(codes[i]))))
    return results
