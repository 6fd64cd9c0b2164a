"""What every shell shares (the single env, and both batched engines through
:class:`~slungload_gym._batched.BatchedEngine`): :class:`ConfigAccessors`, the accessors of an
``EnvConfig`` kept in ``_cfg`` and the render mode, and ``TRAIL_LENGTH``, the rendered trail."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import logger

from . import _validate
from ._ops import FLOAT_OPS
from .config import EnvConfig
from .dynamics import SlungLoadParams
from .tasks import Task

__all__ = ["ConfigAccessors", "SingleReference", "TRAIL_LENGTH"]

TRAIL_LENGTH = 250  # load positions drawn behind sub-env 0 (a deque of this length)


class ConfigAccessors:
    """The accessors that the single and the vector envs share; each keeps an ``EnvConfig`` in ``_cfg``."""

    _cfg: EnvConfig
    metadata: dict[str, Any]
    render_mode: str | None

    @property
    def config(self) -> EnvConfig:
        return self._cfg

    @property
    def episode_state(self) -> Any:
        """The frozen :class:`~slungload_gym.functional.EpisodeState` of the current episode(s):
        Python floats, (N,) numpy rows, or (N,) tensors (whose step counter is a float tensor of
        the engine's dtype, so that k·dt keeps that precision)."""
        self._require_reset()
        return self._state

    @property
    def episode_params(self) -> Any:
        """The frozen :class:`~slungload_gym.functional.EpisodeParams` of the current episode(s)."""
        self._require_reset()
        return self._params

    def _open_renderer(self) -> None:
        """Create the pygame renderer on first use (imported lazily: the ``render`` extra)."""
        if self._renderer is None:
            from .render import SlungLoadRenderer

            self._renderer = SlungLoadRenderer(self._cfg.params.cable_length, human=self.render_mode == "human",
                                               fps=self.metadata["render_fps"])

    def _make_obs(self, obs_c: tuple, inside: bool) -> np.ndarray:
        """The observation as an array of the observation dtype: as computed inside the box (unless
        every observation is clipped), else clipped to the space in float64 before any float32
        cast (which could overflow)."""
        if inside and not self._clip_always:
            return np.array(obs_c, dtype=self._cfg.observation_dtype)
        clipped = np.clip(np.array(obs_c), self.observation_space.low, self.observation_space.high)
        return clipped.astype(self._cfg.observation_dtype)

    def _render_ready(self) -> bool:
        """render()'s preamble: False (with a warning) without a render_mode, else True once the
        env has been reset (a RuntimeError before)."""
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return False
        self._require_reset()
        return True

    def _require_reset(self) -> None:
        if self._state is None:
            raise RuntimeError("call reset() before using the environment's state")

    @property
    def time(self) -> Any:
        """t = k·dt of the current episode(s) [s] (the single env overrides it: 0 before reset)."""
        self._require_reset()
        return self._state.step * self._cfg.dt

    @property
    def task(self) -> Task:
        return self._cfg.task

    @property
    def dt(self) -> float:
        """The control period [s]."""
        return self._cfg.dt

    @property
    def nominal_params(self) -> SlungLoadParams:
        """The parameters the force box (and, by default, the reference controller) assume."""
        return self._cfg.nominal_params

    def force_from_action(self, action: Any) -> np.ndarray:
        return self._cfg.force_from_action(action)

    def action_from_force(self, force: Any) -> np.ndarray:
        return self._cfg.action_from_force(force)

    force_from_action.__doc__ = EnvConfig.force_from_action.__doc__
    action_from_force.__doc__ = EnvConfig.action_from_force.__doc__

    def _set_render_mode(self, render_mode: str | None, render_fps: float | None) -> None:
        """Validate and store the render mode; the frame rate defaults to one frame per control period."""
        modes = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
        self.render_mode = render_mode
        fps = (1.0 / self._cfg.dt if render_fps is None
               else _validate.number(render_fps, "render_fps", positive=True, maximum=_validate.MAX_FPS))
        self.metadata = dict(self.metadata, render_fps=fps)

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces are neither needed nor picklable
        return state


class SingleReference:
    """``reference()`` of the single envs (the single-quadrotor and the team one): Python floats."""

    def reference(self) -> tuple[np.ndarray, np.ndarray]:
        """(p_ref, v_ref) at the current time."""
        self._require_reset()
        p, v = self._cfg.task.reference(self.time, self._params.task_params, FLOAT_OPS)
        return np.array(p, dtype=np.float64), np.array(v, dtype=np.float64)
