"""What the environment shells share around the configuration: the accessors of the single and
the vector envs (:class:`ConfigAccessors`), Gymnasium's ``call``/``get_attr``/``set_attr`` for the
native vector envs (:class:`SubEnvAttributes`) and the autoreset-mode parser.

The configuration itself is :mod:`slungload_gym.config`, the episode start
:mod:`slungload_gym.episode_start`, the observation layout :mod:`slungload_gym.observation`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from . import _validate
from ._validate import number as _number
from .config import EnvConfig
from .dynamics import SlungLoadParams
from .tasks import Task

__all__ = [
    "ConfigAccessors",
    "SubEnvAttributes",
    "parse_autoreset_mode",
]

_AUTORESET_NAMES = {"next_step": AutoresetMode.NEXT_STEP, "nextstep": AutoresetMode.NEXT_STEP,
                    "same_step": AutoresetMode.SAME_STEP, "samestep": AutoresetMode.SAME_STEP,
                    "disabled": AutoresetMode.DISABLED}


def parse_autoreset_mode(mode: Any) -> AutoresetMode:
    """An :class:`~gymnasium.vector.AutoresetMode` from itself or its name ("next_step",
    "same_step", "disabled", any case, or the enum's values "NextStep", "SameStep", "Disabled")."""
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str) and mode.lower() in _AUTORESET_NAMES:
        return _AUTORESET_NAMES[mode.lower()]
    raise ValueError(f"autoreset_mode must be an AutoresetMode or one of 'next_step', 'same_step', 'disabled'; "
                     f"got {mode!r}")


class SubEnvAttributes:
    """Gymnasium's ``VectorEnv.call`` / ``get_attr`` / ``set_attr`` for the native vector envs
    (skrl's trainer and other clients of Sync/AsyncVectorEnv use them). The sub-envs are rows of
    one env: an attribute holding one value per sub-env (a leading axis of size N) gives row i
    to sub-env i, any other value is every sub-env's."""

    num_envs: int

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """The attribute `name` (called with the arguments if it is a method), per sub-env."""
        value = getattr(self, self._public_name(name))
        return self._per_sub_env(value(*args, **kwargs) if callable(value) else value)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """The attribute `name` per sub-env (methods are not called)."""
        value = getattr(self, self._public_name(name))
        return (value,) * self.num_envs if callable(value) else self._per_sub_env(value)

    def _public_name(self, name: Any) -> str:
        if not isinstance(name, str) or name.startswith("_") or not hasattr(self, name):
            raise ValueError(f"name must be a public attribute of {type(self).__name__}, got {name!r}")
        return name

    def _per_sub_env(self, value: Any) -> tuple[Any, ...]:
        shape = getattr(value, "shape", None)
        if shape is not None and len(shape) >= 1 and shape[0] == self.num_envs:
            return tuple(value[i] for i in range(self.num_envs))
        return (value,) * self.num_envs

    def set_attr(self, name: str, values: Any) -> None:
        """Set the attribute `name`: one value, or a list/tuple of num_envs values that must all
        be equal (the sub-envs share one configuration)."""
        name = self._public_name(name)
        if isinstance(values, (list, tuple)):
            if len(values) != self.num_envs:
                raise ValueError(f"values must be one value or {self.num_envs} values, got {len(values)}")
            if any(value is not values[0] and value != values[0] for value in values[1:]):
                raise ValueError(f"values for {name!r} differ between sub-envs: the native vector env's "
                                 "sub-envs share one configuration")
            values = values[0]
        setattr(self, name, values)


class ConfigAccessors:
    """The accessors that the single and the vector env share; both keep an ``EnvConfig`` in ``_cfg``."""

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

    def _require_reset(self) -> None:
        if self._state is None:
            raise RuntimeError("call reset() before using the environment's state")

    @property
    def time(self) -> Any:
        """t = k·dt of the current episode(s) [s] (the single env overrides it: 0 before reset)."""
        self._require_reset()
        return self._state.step * self._cfg.dt

    def _pop_reset_mask(self, options: dict) -> np.ndarray:
        """A vector env's ``reset_mask`` option (array or tensor) as an (N,) bool numpy array,
        all True when absent."""
        n = self.num_envs
        mask = options.pop("reset_mask", None)
        if mask is None:
            return np.ones(n, dtype=bool)
        mask = mask.detach().cpu().numpy() if hasattr(mask, "detach") else np.asarray(mask)
        if mask.shape != (n,) or mask.dtype != np.bool_:
            raise ValueError(f"reset_mask must be a bool array of shape ({n},), got {mask.dtype} {mask.shape}")
        if self._state is None and not mask.all():
            raise ValueError("the first reset must reset every sub-env (reset_mask all True)")
        return mask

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
               else _number(render_fps, "render_fps", positive=True, maximum=_validate.MAX_FPS))
        self.metadata = dict(self.metadata, render_fps=fps)
