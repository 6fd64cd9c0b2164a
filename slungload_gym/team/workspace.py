"""The numpy team engine's RK4 of the cable vectors on stacked (n, 3, N) arrays, as a recorded
program of ufunc calls into buffers it keeps (:class:`CableWorkspace`): the same operations, in
the same order on every element, as :func:`slungload_gym.team.model.advance`'s component loop
(``rk4_step`` over ``_relative_field``), so the result is bitwise the same.

The period's calls (per substep 4 field evaluations and the stage combinations, ~210 calls for
n = 3) are built once per step size and float constants, as a list of ufunc calls with their
operands and ``out`` buffers bound (``functools.partial``), and replayed: no temporary is
allocated and no Python code runs between the calls but the loop (at N = 64, where the calls'
overhead is all, 0.43 against 0.8 ms per period). The LDLᵀ solve of the tension system is
recorded by running :func:`~slungload_gym.team.linalg.solve_spd` itself on symbolic rows
(:class:`_RecordedRow`), its temporaries assigned to a few reused rows, so it stays the
single env's solve.

The vector env (:class:`~slungload_gym.team.vector_env.TeamVectorEnv`) owns one and passes it
through :class:`~slungload_gym.team.step.TeamParams`; the single env and the torch engine keep
the component code.
"""

from __future__ import annotations

from functools import partial
from typing import Any, Sequence

import numpy as np

from .linalg import solve_spd

__all__ = ["CableWorkspace"]

_VECTOR_BUFFERS = ("D", "W", "Q", "d_stage", "w2", "w3", "w4", "a1", "a2", "a3", "products")


def _recording(ufunc: Any, reflected: bool = False) -> Any:
    """The arithmetic method of :class:`_RecordedRow` that records ``ufunc`` (``reflected``: the
    row is the right operand)."""
    def method(self: "_RecordedRow", other: Any) -> "_RecordedRow":
        result = _RecordedRow(self.calls)
        self.calls.append((ufunc, other, self, result) if reflected else (ufunc, self, other, result))
        return result
    return method


class _RecordedRow:
    """A row of the recorded solve: arithmetic on it appends ``(ufunc, a, b, result)`` to the
    recording (operands: recorded rows or Python floats) and returns the result's row
    (``+ − × /``, unary ``−`` and ``** 0.5``: the model's arithmetic)."""

    __slots__ = ("calls",)

    def __init__(self, calls: list) -> None:
        self.calls = calls

    __add__, __radd__ = _recording(np.add), _recording(np.add, True)
    __sub__, __rsub__ = _recording(np.subtract), _recording(np.subtract, True)
    __mul__, __rmul__ = _recording(np.multiply), _recording(np.multiply, True)
    __truediv__, __rtruediv__ = _recording(np.divide), _recording(np.divide, True)

    def __neg__(self) -> "_RecordedRow":
        result = _RecordedRow(self.calls)
        self.calls.append((np.negative, self, None, result))
        return result

    def __pow__(self, exponent: Any) -> "_RecordedRow":  # _kernel.sqrt's ``v ** 0.5``: numpy's sqrt
        if exponent != 0.5:
            raise NotImplementedError("a recorded row takes only ** 0.5")
        result = _RecordedRow(self.calls)
        self.calls.append((np.sqrt, self, None, result))
        return result


def _record(function: Any, inputs: Sequence[np.ndarray], output: Any = None) -> tuple[list, list]:
    """(calls, results) of ``function(*rows)`` run once on recorded rows standing for the (R,)
    arrays ``inputs``: the calls as ``(ufunc, operands…, out)``, each temporary on an (R,) row
    that is free again after its last use (a few rows in all), and the flattened results (the
    k-th, when computed, written into ``output(k)``, a new row by default)."""
    calls: list = []
    symbols = [_RecordedRow(calls) for _ in inputs]
    arrays = {id(sym): value for sym, value in zip(symbols, inputs)}  # recorded row -> its array
    flat = _leaves(function(*symbols))
    new_row = (lambda _: np.empty(np.shape(inputs[0]))) if output is None else output
    kept = {id(r): new_row(k) for k, r in enumerate(flat) if isinstance(r, _RecordedRow) and id(r) not in arrays}
    last_use = {}
    for k, call in enumerate(calls):
        last_use.update({id(v): k for v in call[1:3] if isinstance(v, _RecordedRow)})
    free: list = []
    replay = []
    for k, (ufunc, a, b, result) in enumerate(calls):
        operands = [arrays[id(v)] if isinstance(v, _RecordedRow) else v for v in (a, b) if v is not None]
        target = kept.get(id(result))
        if target is None:
            target = free.pop() if free else np.empty(np.shape(inputs[0]))
        for key in {id(v) for v in (a, b) if isinstance(v, _RecordedRow)}:
            if last_use[key] == k and key not in kept and all(key != id(sym) for sym in symbols):
                free.append(arrays[key])
        arrays[id(result)] = target
        replay.append((ufunc, *operands, target))
    return replay, [arrays[id(r)] if isinstance(r, _RecordedRow) else r for r in flat]


def _leaves(value: Any) -> list:
    if isinstance(value, (tuple, list)):
        return [leaf for v in value for leaf in _leaves(v)]
    return [value]


def _rebuilt(value: Any, leaves: Any) -> Any:
    """``value``'s nesting (tuples, lists, NamedTuples) with its leaves taken from the iterator
    ``leaves`` in order."""
    if isinstance(value, (tuple, list)):
        parts = [_rebuilt(v, leaves) for v in value]
        return type(value)._make(parts) if hasattr(type(value), "_make") else type(value)(parts)
    return next(leaves)


def _solve_calls(lower: Sequence[Sequence[Any]], rhs: Sequence[np.ndarray], out: Sequence[np.ndarray]) -> list:
    """The calls of ``solve_spd(lower, rhs)``, x_i written into ``out[i]`` (``lower``: floats
    and (R,) rows, ``rhs``: (R,) rows)."""
    rows = [v for row in lower for v in row if isinstance(v, np.ndarray)]

    def solve(*symbols: Any) -> tuple:
        given = iter(symbols)
        return solve_spd([[next(given) if isinstance(v, np.ndarray) else v for v in row] for row in lower],
                         list(given))

    return _record(solve, rows + list(rhs), lambda k: out[k])[0]


class CableWorkspace:
    """Buffers and the recorded calls for ``substeps`` RK4 steps of the n cable vectors
    (d_i, w_i) of N rows."""

    def __init__(self, num_quads: int, rows: int) -> None:
        n = num_quads
        self.shape = (n, 3, rows)
        self._buffers = {name: np.empty(self.shape) for name in _VECTOR_BUFFERS}
        pairs = max(n * (n - 1) // 2, 1)
        self._buffers.update(b=np.empty((n, rows)), b_rate=np.empty((n, rows)), sigma=np.empty((n, 1, rows)),
                             scaled=np.empty((n, 1, rows)), pull=np.empty((3, rows)), ratio=np.empty((n, 1, rows)),
                             diagonal=np.empty((n, rows)), pair_products=np.empty((pairs, 3, rows)),
                             gram=np.empty((pairs, rows)))
        self._programs: dict = {}
        self._cable_rows = (_rows(self._buffers["D"]), _rows(self._buffers["W"]))  # what rk4 returns

    def rk4(self, d: Sequence[tuple], w: Sequence[tuple], q: Sequence[tuple], c: Any, h: float,
            substeps: int) -> tuple[list, list]:
        """(d_i, w_i) after ``substeps`` RK4 steps of length h under the constant inputs q_i
        (components in; rows out, views of this workspace's buffers, valid until its next call)."""
        buffers, n = self._buffers, c.num_quads
        for name, vectors in (("D", d), ("W", w), ("Q", q)):
            stack = buffers[name]
            for i in range(n):
                for k in range(3):
                    stack[i, k] = vectors[i][k]
        diagonal = tuple(float(v) if np.ndim(v) == 0 else None for v in c.scaled_diagonal)
        ratio = tuple(float(v) for v in c.mass_ratios) if all(np.ndim(v) == 0 for v in c.mass_ratios) else None
        for i in range(n):
            if diagonal[i] is None:
                buffers["diagonal"][i] = c.scaled_diagonal[i]
            if ratio is None:
                buffers["ratio"][i, 0] = c.mass_ratios[i]
        for call in self._program(float(h), substeps, diagonal, ratio):
            call()
        return self._cable_rows

    def replay(self, function: Any, *args: Any) -> Any:
        """``function(*args)`` (arithmetic on (N,) rows and floats, nested in tuples, lists and
        NamedTuples such as the model's constants) from its calls, recorded once per function
        and float leaves, on rows this workspace keeps: no array is allocated (the numpy
        engine's component code allocates ~50 (N,) temporaries in a tension solve, and the
        heap's regrowth after glibc trims it costs page faults every step). The rows of
        ``args`` are copied in (the cable vectors :meth:`rk4` returned are read where they
        are). Returns ``function``'s results flattened, valid until this function's next replay."""
        leaves = _leaves(args)
        key = (function, tuple(None if type(v) is np.ndarray else v for v in leaves))
        program = self._programs.get(key)
        if program is None:
            program = self._new_program(key, lambda: self._record_replay(function, args, leaves))
        calls, results, bound = program
        for target, value in zip(bound, [v for v in leaves if type(v) is np.ndarray]):
            if target is not None and target is not value:
                np.copyto(target, value)
        for call in calls:
            call()
        return results

    def _record_replay(self, function: Any, args: tuple, leaves: list) -> tuple:
        own = {id(row) for row in _leaves(self._cable_rows)}
        bound = [v if id(v) in own else np.empty(self.shape[2]) for v in leaves if type(v) is np.ndarray]

        def lifted(*symbols: Any) -> Any:
            given = iter(symbols)
            return function(*_rebuilt(args, (next(given) if type(v) is np.ndarray else v for v in leaves)))

        calls, results = _record(lifted, bound)
        read = {id(a) for call in calls for a in call[1:]}
        return ([partial(ufunc, *operands) for ufunc, *operands in calls], results,
                [v if id(v) in read and id(v) not in own else None for v in bound])  # None: nothing to copy

    def _new_program(self, key: Any, record: Any) -> Any:
        if len(self._programs) >= 16:  # float constants that keep changing: start afresh
            self._programs.clear()
        self._programs[key] = program = record()
        return program

    def _program(self, h: float, substeps: int, diagonal: tuple, ratio: tuple | None) -> list:
        """The period's calls, recorded once per (h, substeps, float constants)."""
        key = (h, substeps, diagonal, ratio)
        calls = self._programs.get(key)
        return self._new_program(key, lambda: self._record_period(h, substeps, diagonal, ratio)) \
            if calls is None else calls

    def _record_period(self, h: float, substeps: int, diagonal: tuple, ratio: tuple | None) -> list:
        b = self._buffers
        ratio_column = b["ratio"] if ratio is None else np.array(ratio).reshape(-1, 1, 1)
        lower, o = [], 0
        for i in range(self.shape[0]):
            lower.append([b["gram"][o + j] for j in range(i)]
                         + [b["diagonal"][i] if diagonal[i] is None else diagonal[i]])
            o += i
        solve = _solve_calls(lower, list(b["b"]), [b["sigma"][i, 0] for i in range(self.shape[0])])
        calls: list = []
        for _ in range(substeps):
            self._step_calls(calls, ratio_column, solve, h)
        return [partial(ufunc, *operands) for ufunc, *operands in calls]

    def _step_calls(self, calls: list, ratio: np.ndarray, solve: list, h: float) -> None:
        """One RK4 step of (d, w), in place: rk4_step's stages (ḋ = w, ẇ of the field), its
        sums k2 + k3 formed as soon as k3 is known (so a4 takes a3's buffer)."""
        b = self._buffers
        D, W, d_stage = b["D"], b["W"], b["d_stage"]
        half, sixth = 0.5 * h, h / 6.0
        self._field_calls(calls, D, W, ratio, solve, b["a1"])
        stages = ((half, b["w2"], b["a1"], b["a2"]), (half, b["w3"], b["a2"], b["a3"]), (h, b["w4"], b["a3"], b["a3"]))
        w_previous = W
        for step, w_stage, a_previous, a_out in stages:  # z + (h/2 or h)·k (as (h/2 or h)·k + z), then k of it
            calls += [(np.multiply, step, w_previous, d_stage), (np.add, d_stage, D, d_stage),
                      (np.multiply, step, a_previous, w_stage), (np.add, w_stage, W, w_stage)]
            if w_stage is b["w4"]:  # k2 + k3 (d: w2 + w3, w: a2 + a3), before a4 takes a3's buffer
                calls += [(np.add, b["w2"], b["w3"], b["w2"]), (np.add, b["a2"], b["a3"], b["a2"])]
            self._field_calls(calls, d_stage, w_stage, ratio, solve, a_out)
            w_previous = w_stage
        for base, k1, k23, k4 in ((D, W, b["w2"], b["w4"]), (W, b["a1"], b["a2"], b["a3"])):
            # a + sixth·(b1 + 2·(b2 + b3) + b4), in the buffer of b2 + b3 (each write in place:
            # no buffer is written that was not just read)
            calls += [(np.multiply, 2.0, k23, k23), (np.add, k1, k23, k23), (np.add, k23, k4, k23),
                      (np.multiply, sixth, k23, k23), (np.add, base, k23, base)]

    def _field_calls(self, calls: list, D: np.ndarray, W: np.ndarray, ratio: np.ndarray, solve: list,
                     out: np.ndarray) -> None:
        """ẇ_i = q_i − σ_i(m/M_i)d_i − Σ_j σ_j d_j into ``out`` (model._accelerations on stacks:
        b_i = q_iᵀd_i + |w_i|², the Gram entries d_iᵀd_j (j < i), σ by the recorded solve)."""
        b = self._buffers
        n, products, rhs, rate = D.shape[0], b["products"], b["b"], b["b_rate"]
        calls += [(np.multiply, b["Q"], D, products), (np.add, products[:, 0], products[:, 1], rhs),
                  (np.add, rhs, products[:, 2], rhs), (np.multiply, W, W, products),
                  (np.add, products[:, 0], products[:, 1], rate), (np.add, rate, products[:, 2], rate),
                  (np.add, rhs, rate, rhs)]
        pairs, gram, o = b["pair_products"], b["gram"], 0
        for i in range(1, n):  # d_iᵀd_j, j < i: the rows of the lower triangle in order
            calls.append((np.multiply, D[:i], D[i], pairs[o:o + i]))
            o += i
        if n > 1:
            calls += [(np.add, pairs[:, 0], pairs[:, 1], gram), (np.add, gram, pairs[:, 2], gram)]
        calls += solve
        sigma, pull = b["sigma"], b["pull"]
        calls.append((np.multiply, sigma, D, products))  # σ_j d_j, then Σ_j in order
        if n > 1:
            calls.append((np.add, products[0], products[1], pull))
            calls += [(np.add, pull, products[j], pull) for j in range(2, n)]
        else:
            calls.append((np.multiply, products[0], 1.0, pull))  # an exact copy
        calls += [(np.multiply, sigma, ratio, b["scaled"]), (np.multiply, b["scaled"], D, products),
                  (np.subtract, b["Q"], products, out), (np.subtract, out, pull, out)]


def _rows(stack: np.ndarray) -> list:
    return [tuple(stack[i, k] for k in range(3)) for i in range(stack.shape[0])]
