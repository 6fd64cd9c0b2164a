"""The observation's layout: which slice holds what, the Box bounds and the dtype.

An observation is ``(e_p, e_v, n, w)`` (12 values: position and velocity error of the load,
cable direction n = (P − p)/L, relative velocity w = V − v), then the thrust direction r with the
attitude lag (15), then |P − p|/L with the hybrid cable (13 or 16). Every engine builds its
observation space from :func:`observation_bounds` and names the parts with
:func:`observation_slices`; :func:`split_observation` names them from the size alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "OBSERVATION_SLICES",
    "OBSERVATION_SLICES_LAG",
    "observation_slices",
    "split_observation",
    "parse_observation_dtype",
    "observation_bounds",
]

OBSERVATION_SLICES = {
    "position_error": slice(0, 3),
    "velocity_error": slice(3, 6),
    "cable_direction": slice(6, 9),
    "relative_velocity": slice(9, 12),
}
OBSERVATION_SLICES_LAG = dict(OBSERVATION_SLICES, thrust_direction=slice(12, 15))


def observation_slices(lagged: bool, hybrid: bool = False) -> dict[str, slice]:
    """OBSERVATION_SLICES, with ``thrust_direction`` when the attitude lag is on and
    ``cable_length_ratio`` (|P − p|/L, last) with the hybrid cable."""
    slices = dict(OBSERVATION_SLICES_LAG if lagged else OBSERVATION_SLICES)
    if hybrid:
        end = 15 if lagged else 12
        slices["cable_length_ratio"] = slice(end, end + 1)
    return slices


def split_observation(obs: Any) -> dict[str, np.ndarray]:
    """Name the parts of an observation (..., 12), (..., 15) with the attitude lag, (..., 13)
    or (..., 16) with the hybrid cable; views into `obs`."""
    obs = np.asarray(obs)
    if obs.ndim == 0 or obs.shape[-1] not in (12, 13, 15, 16):
        raise ValueError(f"observation must have a last axis of size 12, 13, 15 or 16, got shape {obs.shape}")
    size = obs.shape[-1]
    return {name: obs[..., s] for name, s in observation_slices(size >= 15, size in (13, 16)).items()}


def parse_observation_dtype(value: Any) -> np.dtype:
    """The ``observation_dtype`` option as a numpy dtype: float32 or float64, given as a numpy
    dtype, its name, or the torch dtype of the same name."""
    try:
        if type(value).__module__ == "torch" and str(value) in ("torch.float32", "torch.float64"):
            value = str(value)[len("torch."):]  # torch.float32 -> "float32"
        dtype = None if value is None else np.dtype(value)
    except TypeError:
        dtype = None
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"observation_dtype must be float32 or float64, got {value!r}")
    return dtype


def observation_bounds(config: Any) -> tuple[np.ndarray, np.ndarray]:
    """The observation Box's (low, high) for an :class:`~slungload_gym.config.EnvConfig`, in its
    observation dtype: e_p within ±observation_position_bound, e_v and w within
    ±observation_velocity_bound, the unit vectors n and r within ±1, |P − p|/L in [0, 1]."""
    high = np.ones(config.obs_dim)
    high[0:3] = config.observation_position_bound
    high[3:6] = config.observation_velocity_bound
    high[9:12] = config.observation_velocity_bound
    low = -high
    if config.hybrid:
        low[-1] = 0.0  # |P − p|/L in [0, 1]
    return low.astype(config.observation_dtype), high.astype(config.observation_dtype)
