"""Elementwise helpers that the step is written against, for every engine.

* :data:`FLOAT_OPS`: Python floats, the single environment's fast path (``math``).
* :data:`NUMPY_FLOAT_OPS`: Python floats with numpy's transcendental functions, so that a row
  stepped on floats equals the numpy engine's row bitwise (the numpy vector env's small batches).
* :class:`ArrayOps`: any array namespace of the Python Array API standard. numpy ≥ 2 is one
  itself (:data:`ARRAY_OPS`); torch goes through ``array_api_compat`` (:func:`torch_ops`), so
  torch is imported only when a torch engine is built.

Only the few helpers the standard lacks are written here: ``select`` (first true condition
wins), ``clamp_finite`` (NaN → 0, ±inf → ±max), ``restore`` (keep the old row where the new one
is not finite), ``segment_index`` and ``take`` (the square task's waypoint lookup).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

__all__ = ["FLOAT_OPS", "NUMPY_FLOAT_OPS", "ARRAY_OPS", "ArrayOps", "FloatOps", "NumpyFloatOps", "TorchOps",
           "torch_ops", "FLOAT_MAX", "namespace_of"]

FLOAT_MAX = float(np.finfo(np.float64).max)


class FloatOps:
    """Python floats (the single environment)."""

    scalar = True  # one episode on Python numbers: the step decides with `if` (ArrayOps: False)
    xp = math
    exp = staticmethod(math.exp)
    cos = staticmethod(math.cos)
    sin = staticmethod(math.sin)
    atan2 = staticmethod(math.atan2)
    isfinite = staticmethod(math.isfinite)

    @staticmethod
    def asin(x: float) -> float:
        return math.asin(-1.0 if x < -1.0 else 1.0 if x > 1.0 else x)

    @staticmethod
    def maximum(a: float, b: float) -> float:
        return a if a > b else b

    @staticmethod
    def minimum(a: float, b: float) -> float:
        return a if a < b else b

    any = staticmethod(bool)

    @staticmethod
    def clip(x: float, low: float, high: float) -> float:
        return low if x < low else high if x > high else x

    @staticmethod
    def where(condition: bool, a: Any, b: Any) -> Any:
        return a if condition else b

    @staticmethod
    def all_finite(components: Sequence[float]) -> bool:
        return math.isfinite(sum(components)) or all(map(math.isfinite, components))

    @staticmethod
    def restore(finite: bool, new: tuple, old: tuple) -> tuple:
        return new if finite else old

    @staticmethod
    def clamp_finite(x: float) -> float:
        if math.isfinite(x):
            return x
        return 0.0 if math.isnan(x) else math.copysign(FLOAT_MAX, x)

    @staticmethod
    def segment_index(t: float, duration: float, count: int) -> int:
        index = int(t // duration)
        return index if index < count else count - 1

    @staticmethod
    def take(column: np.ndarray, index: int) -> float:
        return float(column[index])

    every = staticmethod(bool)

    @staticmethod
    def select(conditions: Sequence[bool], codes: Sequence[int]) -> int:
        for condition, code in zip(conditions, codes):
            if condition:
                return code
        return 0


class ArrayOps:
    """The same helpers over an Array API namespace ``xp`` on ``(N,)`` arrays.

    ``device`` and ``dtype`` place the constants it creates (waypoint tables); they default to
    the namespace's defaults (numpy: CPU, float64).
    """

    scalar = False

    def __init__(self, xp: Any, device: Any = None, dtype: Any = None) -> None:
        self.xp = xp
        self.device = device
        self.dtype = xp.float64 if dtype is None else dtype
        self.exp, self.cos, self.sin, self.atan2 = xp.exp, xp.cos, xp.sin, xp.atan2
        self.isfinite = xp.isfinite
        self.max_value = float(xp.finfo(self.dtype).max)
        self._constants: dict[int, Any] = {}

    def asin(self, x: Any) -> Any:
        return self.xp.asin(self.xp.clip(x, -1.0, 1.0))

    def maximum(self, a: Any, b: float) -> Any:
        return self.xp.clip(a, min=b)

    def minimum(self, a: Any, b: Any) -> Any:
        return self.xp.minimum(a, b)

    def any(self, x: Any) -> bool:
        """Host-side test (a sync on accelerators; a graph break under torch.compile)."""
        return x if isinstance(x, bool) else bool(self.xp.any(x))

    def clip(self, x: Any, low: float, high: float) -> Any:
        return self.xp.clip(x, low, high)

    def where(self, condition: Any, a: Any, b: Any) -> Any:
        if isinstance(condition, bool):  # a Python-level decision (e.g. a phase known for every row)
            return a if condition else b
        if isinstance(b, float) and (isinstance(a, float) or getattr(a, "ndim", None) == 0):
            # two numbers (a Python float or a 0-d array, a compiled step's input): this engine's dtype
            a = self.xp.asarray(a, dtype=self.dtype, device=self.device)
        return self.xp.where(condition, a, b)

    def all_finite(self, components: Sequence[Any]) -> Any:
        isfinite = self.xp.isfinite
        out = isfinite(components[0])
        for c in components[1:]:
            out = out & isfinite(c)
        return out

    def restore(self, finite: Any, new: tuple, old: tuple) -> tuple:
        where = self.xp.where
        return tuple(where(finite, a, b) for a, b in zip(new, old))

    def clamp_finite(self, x: Any) -> Any:
        xp = self.xp
        return xp.where(xp.isnan(x), 0.0, xp.clip(x, -self.max_value, self.max_value))

    def segment_index(self, t: Any, duration: float, count: int) -> Any:
        xp = self.xp
        return xp.clip(xp.astype(t // duration, xp.int64), max=count - 1)

    def constant(self, array: np.ndarray) -> Any:
        """A read-only numpy table on this namespace's device (cached by identity)."""
        key = id(array)
        if key not in self._constants:
            self._constants[key] = (array, self.xp.asarray(np.asarray(array), dtype=self.dtype, device=self.device))
        return self._constants[key][1]

    def take(self, column: Any, index: Any) -> Any:
        """column[index]: a numpy column as this namespace's constant, an array of it as it is."""
        table = self.constant(column) if isinstance(column, np.ndarray) else column
        return self.xp.take(table, index, axis=0)

    def every(self, x: Any) -> bool:
        return bool(self.xp.all(x))

    def select(self, conditions: Sequence[Any], codes: Sequence[int]) -> Any:
        """The first true condition's code, else 0 (as int64)."""
        xp = self.xp
        zero = xp.zeros_like(conditions[0], dtype=xp.int64)
        out = zero
        for condition, code in zip(conditions[::-1], codes[::-1]):
            out = xp.where(condition, zero + code, out)
        return out


class NumpyFloatOps(FloatOps):
    """:class:`FloatOps` whose exp, cos, sin, asin and atan2 are numpy's, evaluated on one float.

    numpy's SIMD loops (exp, arcsin, arctan2 on AVX-512) differ from libm's ``math`` functions
    in the last bit of about 5 % of the values, and numpy gives the same bits on one value as
    on an array; everything else the step uses (+, −, ×, /, √, comparisons) is correctly rounded
    in both. So a step on these floats equals the numpy engine's (N,) rows bitwise."""

    @staticmethod
    def exp(x: float) -> float:
        return float(np.exp(x))

    @staticmethod
    def cos(x: float) -> float:
        return float(np.cos(x))

    @staticmethod
    def sin(x: float) -> float:
        return float(np.sin(x))

    @staticmethod
    def atan2(y: float, x: float) -> float:
        return float(np.arctan2(y, x))

    @staticmethod
    def asin(x: float) -> float:
        return float(np.arcsin(-1.0 if x < -1.0 else 1.0 if x > 1.0 else x))


FLOAT_OPS = FloatOps()
NUMPY_FLOAT_OPS = NumpyFloatOps()
ARRAY_OPS = ArrayOps(np)


class TorchOps(ArrayOps):
    """:class:`ArrayOps` over torch, with arithmetic finiteness tests.

    Under ``torch.compile`` on CPU, inductor lowers ``isfinite``/``isnan`` and chains of boolean
    ``&`` to mask conversions and scalar fallbacks that stall the fused step (measured at N=4096:
    0.58 ms for the step's state against 0.15 ms with these forms). The results are identical:
    ``0·c`` is ±0 for finite c and NaN otherwise, and only NaN compares unequal to itself.
    """

    def all_finite(self, components: Sequence[Any]) -> Any:
        total = components[0] * 0.0
        for c in components[1:]:
            total = total + c * 0.0
        return total == 0.0

    def clamp_finite(self, x: Any) -> Any:
        xp = self.xp
        return xp.where(x == x, xp.clip(x, -self.max_value, self.max_value), 0.0)


def torch_ops(device: Any = None, dtype: Any = None) -> ArrayOps:
    """:class:`TorchOps` over torch through ``array_api_compat`` (imports torch)."""
    import array_api_compat.torch as torch_xp

    return TorchOps(torch_xp, device=device, dtype=dtype)


def namespace_of(*values: Any) -> Any:
    """The Array API namespace of the arrays among `values`: numpy for numbers, lists and numpy
    arrays (the common case, no import), else ``array_api_compat``'s (torch, ...)."""
    foreign = [v for v in values if v is not None
               and not isinstance(v, (int, float, list, tuple, np.ndarray, np.generic))]
    if not foreign:
        return np
    import array_api_compat

    return array_api_compat.array_namespace(*foreign)
