"""The PettingZoo ``ParallelEnv`` of the team lift: one agent per quadrotor over one
:class:`~slungload_gym.team.env.SlungLoadTeamEnv` (needs the ``pettingzoo`` extra).

* Agents ``"quad_0"`` … ``"quad_{n-1}"``; agent i commands quadrotor i's force with an action
  in ``Box(-1, 1, (3,), float32)`` (row i of the team env's action).
* Agent i observes ``(e_p, e_v, n_i, w_i[, r_i], f_i)``: the load's position and velocity
  errors, its own cable direction and relative velocity (and thrust direction with the attitude
  loop), and its formation direction f_i (a constant that tells a shared policy which place in
  the formation it holds). Nothing of the other quadrotors; the centralised state is
  ``state()`` (the team env's observation, ``state_space``).
* The reward is shared: every agent gets the team env's reward. All agents terminate together
  (any of the team env's termination codes) and truncate together at ``max_episode_steps``
  (default the task's, 500 for hover).
* ``reset(options=...)`` takes the team env's reset options; other keys are ignored with a
  warning (PettingZoo's API test passes an arbitrary one).
* infos: each agent gets the team env's info plus its own ``agent_tension``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .. import _validate
from .config import RESET_OPTION_KEYS
from .env import SlungLoadTeamEnv

__all__ = ["TeamParallelEnv", "parallel_env"]


class TeamParallelEnv(ParallelEnv):
    """See the module docstring; keywords are :class:`SlungLoadTeamEnv`'s plus ``max_episode_steps``."""

    metadata = {"name": "slungload_team_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, max_episode_steps: int | None = None, render_mode: str | None = None, **options: Any) -> None:
        self.team = SlungLoadTeamEnv(render_mode=render_mode, **options)
        cfg = self.team.config
        self.render_mode = render_mode
        self.max_episode_steps = _validate.integer(cfg.task.max_episode_steps if max_episode_steps is None
                                                   else max_episode_steps, "max_episode_steps", minimum=1)
        self.possible_agents = [f"quad_{i}" for i in range(cfg.num_quads)]
        self.agents: list[str] = []
        low, high = cfg.observation_bounds()
        per = cfg.per_quad_obs
        self._slices = [np.r_[0:6, 6 + per * i:6 + per * (i + 1)] for i in range(cfg.num_quads)]
        own_low = np.concatenate([low[self._slices[0]], -np.ones(3, dtype=low.dtype)])
        own_high = np.concatenate([high[self._slices[0]], np.ones(3, dtype=high.dtype)])
        self._observation_spaces = {a: spaces.Box(own_low, own_high, dtype=cfg.observation_dtype)
                                    for a in self.possible_agents}
        self._action_spaces = {a: spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32) for a in self.possible_agents}
        self.state_space = self.team.observation_space
        self._formation = np.array(cfg.formation, dtype=cfg.observation_dtype)
        self._steps = 0
        self._team_obs: np.ndarray | None = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: np.concatenate([obs[self._slices[i]], self._formation[i]])
                for i, a in enumerate(self.possible_agents)}

    def _infos(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        return {a: dict(info, agent_tension=info["tension"][i]) for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        options = _validate.mapping(options, "reset options")
        ignored = sorted(str(key) for key in options if key not in RESET_OPTION_KEYS)
        if ignored:  # PettingZoo's API test passes an arbitrary option: ignored, with a warning
            gym.logger.warn(f"reset options {ignored} are not the team env's ({list(RESET_OPTION_KEYS)}): ignored")
        obs, info = self.team.reset(seed=seed, options={k: v for k, v in options.items() if k in RESET_OPTION_KEYS})
        self.agents = list(self.possible_agents)
        self._steps = 0
        self._team_obs = obs
        return self._split(obs), self._infos(info)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("every agent is done: call reset() before step()")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(f"actions must hold one action per live agent {self.agents} "
                             f"(missing {missing}, unknown {unknown})")
        joint = np.stack([_validate.real_array(actions[a], f"actions[{a!r}]").reshape(3)
                          for a in self.possible_agents])
        obs, reward, terminated, _, info = self.team.step(joint)
        self._steps += 1
        self._team_obs = obs
        truncated = not terminated and self._steps >= self.max_episode_steps
        agents = self.agents
        out = (self._split(obs), {a: reward for a in agents}, {a: terminated for a in agents},
               {a: truncated for a in agents}, self._infos(info))
        if terminated or truncated:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """The centralised state: the team env's observation (``state_space``)."""
        if self._team_obs is None:
            raise RuntimeError("call reset() before state()")
        return self._team_obs.copy()

    def render(self) -> np.ndarray | None:
        return self.team.render()

    def close(self) -> None:
        self.team.close()


def parallel_env(**kwargs: Any) -> TeamParallelEnv:
    """``slungload_gym.team.parallel_env(num_quads=3, ...)``: the PettingZoo ParallelEnv."""
    return TeamParallelEnv(**kwargs)
