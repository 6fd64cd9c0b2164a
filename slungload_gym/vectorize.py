"""The registered ``vector_entry_point``: :func:`make_vector_env` builds the numpy or the torch
vector env, so that neither engine imports the other (the torch one is imported only when asked)."""

from __future__ import annotations

from typing import Any

from gymnasium.vector import VectorEnv

from .vector_env import SlungLoadVectorEnv

__all__ = ["make_vector_env", "BACKENDS", "TORCH_ONLY_OPTIONS", "reject_torch_options"]

BACKENDS = ("numpy", "torch")
TORCH_ONLY_OPTIONS = ("device", "dtype", "compile", "differentiable")


def reject_torch_options(kwargs: Any) -> None:
    """The numpy backend (single or team): a ValueError naming the torch engine's own keywords given."""
    given = [key for key in TORCH_ONLY_OPTIONS if key in kwargs]
    if given:
        raise ValueError(f"{', '.join(given)} need backend='torch' (got backend='numpy')")


def make_vector_env(num_envs: int = 1, *, backend: str = "numpy", **kwargs: Any) -> VectorEnv:
    """The registered ``vector_entry_point``: ``backend="numpy"`` (default) builds
    :class:`SlungLoadVectorEnv`; ``backend="torch"`` builds
    :class:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv` (imports torch; keywords
    ``device``, ``dtype``, ``compile``, ``differentiable``). Every other keyword is the envs'."""
    if backend == "numpy":
        reject_torch_options(kwargs)
        return SlungLoadVectorEnv(num_envs, **kwargs)
    if backend == "torch":
        try:
            from .torch_env import TorchSlungLoadVectorEnv
        except ModuleNotFoundError as error:
            if error.name != "torch":
                raise
            raise ModuleNotFoundError("backend='torch' needs torch: pip install -c constraints.txt torch",
                                      name="torch") from None
        return TorchSlungLoadVectorEnv(num_envs, **kwargs)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
