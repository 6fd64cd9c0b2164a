"""Boundary validation, written once: every constructor value, reset option and action of the
package passes through these functions, which raise a ValueError that names the parameter.

The magnitude limits keep every derived quantity (squares in the reward and the tension,
float32 observations, the cable constraint |P − p| = L resolved in float64) finite and
meaningful: a position of 1e4 m still resolves a 1 mm cable to 2e-9 relative, and squares of
the largest allowed values stay far below the float64 range.
"""

from __future__ import annotations

import math
import numbers
import sys
from typing import Any

import numpy as np

__all__ = [
    "MAX_POSITION", "MAX_SPEED", "MAX_FORCE", "MASS_RANGE", "CABLE_LENGTH_RANGE", "MAX_GRAVITY",
    "MAX_WEIGHT", "MAX_RATE", "CONTROL_PERIOD_RANGE", "MAX_SUBSTEPS", "MAX_FPS", "HOST_FLOAT_DTYPES",
    "MAX_NUM_ENVS", "number", "real_array", "vector3", "integer", "seed", "mapping", "is_tensor", "host_array",
    "UnknownOptionError",
]

MAX_POSITION = 1e4  # [m] targets, centres, waypoints, position ranges and limits, state positions
MAX_SPEED = 1e3  # [m/s] velocities, velocity ranges and bounds, kicks
MAX_FORCE = 1e5  # [N] wind forces
MASS_RANGE = (1e-4, 1e4)  # [kg] quad and load masses
CABLE_LENGTH_RANGE = (1e-3, 1e3)  # [m]
MAX_GRAVITY = 1e3  # [m/s²]
MAX_WEIGHT = 1e6  # reward weights and the alive bonus
HOST_FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))  # actions taken as they are (no validating copy)
MAX_RATE = 1e6  # [1/s] attitude gain, battery drain, Poisson kick rate
CONTROL_PERIOD_RANGE = (1e-6, 10.0)  # [s]
MAX_SUBSTEPS = 100_000
MAX_FPS = 1e4  # [frames/s]
# Sub-envs of one vector env: 2**26 (67M) rows already need about 40 GB for one reset's numpy
# temporaries; beyond it an allocation fails deep inside numpy or torch ("array is too big").
MAX_NUM_ENVS = 2 ** 26


def is_tensor(value: Any) -> bool:
    """Whether `value` is a torch tensor, without importing torch (a tensor exists only once
    torch has been imported)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(value, torch.Tensor)


def host_array(value: Any, name: str) -> Any:
    """A torch tensor as a numpy array on the host (detached, any device; bfloat16 and float16
    widened to float64), refusing bool and complex tensors by `name`; anything else unchanged.
    Numpy-side callers take tensors as they take arrays, including ones that require grad."""
    if not is_tensor(value):
        return value
    tensor = value.detach()
    if tensor.is_complex() or tensor.dtype == sys.modules["torch"].bool:
        raise ValueError(f"{name} must be real numbers (not {tensor.dtype}), got {value!r}")
    if tensor.is_floating_point() and tensor.element_size() < 4:  # bfloat16 has no numpy dtype
        tensor = tensor.double()
    return tensor.cpu().numpy()


def _contains_bool(value: Any) -> bool:
    """Whether a (nested) list or tuple holds a bool, which numpy would silently turn into 0/1
    next to numbers: ``np.asarray((True, 0, 0))`` is an integer array."""
    for item in value:
        if isinstance(item, (bool, np.bool_)):
            return True
        if isinstance(item, (list, tuple)):
            if _contains_bool(item):
                return True
        elif isinstance(item, np.ndarray) and item.dtype.kind == "b":
            return True
    return False


def _is_real_scalar(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_, np.timedelta64, np.datetime64)):  # numpy's timedelta64 is an integer type
        return False
    if isinstance(value, numbers.Real):
        return True
    return isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "fiu" \
        and not isinstance(value, np.ma.MaskedArray)


def number(value: Any, name: str, *, positive: bool = False, nonneg: bool = False,
           minimum: float | None = None, maximum: float | None = None) -> float:
    """A finite real number as a float (optionally > 0, ≥ 0, within [minimum, maximum]), or a
    ValueError naming `name`. Bools, strings, complex numbers and None are refused."""
    if not _is_real_scalar(value):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        out = float(value)
    except OverflowError:  # an int beyond the float range
        raise ValueError(f"{name} must be finite, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and out <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and out < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be >= {minimum:g}, got {value!r}")
    if maximum is not None and out > maximum:
        raise ValueError(f"{name} must be <= {maximum:g}, got {value!r}")
    return out


def real_array(value: Any, name: str, *, max_abs: float | None = None, allow_masked: bool = False) -> np.ndarray:
    """A float64 copy of a real, finite array (any shape), or a ValueError naming `name`.

    Refused: bools (also mixed into lists of numbers), strings, complex and object arrays, masked
    arrays with masked entries, and elements beyond ±max_abs. Integer and float arrays of any
    precision are converted to float64; torch tensors are read on the host (see host_array).
    """
    value = host_array(value, name)
    if isinstance(value, np.ma.MaskedArray):
        if np.ma.getmaskarray(value).any() and not allow_masked:
            raise ValueError(f"{name} must not be a masked array with masked entries")
        value = np.ma.getdata(value)
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be numeric, got {value!r}")
    if isinstance(value, (list, tuple)) and any(is_tensor(item) for item in value):
        value = [host_array(item, name) for item in value]  # rows as tensors (numpy cannot read those with a graph)
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{name} must be numeric, got {value!r}") from None
    if raw.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be real numbers (not {raw.dtype}), got {value!r}")
    if isinstance(value, (list, tuple)) and _contains_bool(value):
        raise ValueError(f"{name} must be real numbers, not bools, got {value!r}")
    out = np.array(raw, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if max_abs is not None and out.size and np.max(np.abs(out)) > max_abs:
        raise ValueError(f"{name} must have every entry within ±{max_abs:g}, got {value!r}")
    return out


def vector3(value: Any, name: str, max_abs: float) -> np.ndarray:
    """A real, finite 3-vector within ±max_abs (float64), or a ValueError naming `name`."""
    out = real_array(value, name, max_abs=max_abs)
    if out.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector of numbers, got shape {out.shape}: {value!r}")
    return out


def integer(value: Any, name: str, *, minimum: int = 1, maximum: int | None = None) -> int:
    """An int in [minimum, maximum], or a ValueError naming `name` (bools refused; numpy
    integers and 0-d integer arrays accepted)."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iu" \
            and not isinstance(value, np.ma.MaskedArray):
        value = value.item()
    if isinstance(value, (bool, np.bool_, np.timedelta64)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    out = int(value)
    if out < minimum or (maximum is not None and out > maximum):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name} must be an integer {bound}, got {value!r}")
    return out


def seed(value: Any, name: str = "seed") -> int | None:
    """A reset seed: None, or an integer >= 0 (Python or numpy; bools refused) as a Python int,
    which is what Gymnasium's seeding takes; else a ValueError naming `name`."""
    if value is None:
        return None
    return integer(value, name, minimum=0)


def mapping(value: Any, name: str) -> dict:
    """A dict copy of a Mapping (None -> {}), or a ValueError naming `name`."""
    from collections.abc import Mapping

    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a dict, got {type(value).__name__} {value!r}")
    return dict(value)


class UnknownOptionError(TypeError, ValueError):
    """An unknown keyword option: a ValueError by this package's rule, and a TypeError with
    Python's "unexpected keyword argument 'name'" wording, which clients (TorchRL's ``GymEnv``)
    catch to drop options an env does not take."""
