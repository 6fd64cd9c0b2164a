"""The numpy team engine's RK4 of the cable vectors on stacked (n, 3, N) arrays, in buffers it
keeps (:class:`CableWorkspace`): the same operations, in the same order on every element, as
:func:`slungload_gym.team.model.advance`'s component loop (``rk4_step`` over
``_relative_field``), so the result is bitwise the same; it makes ~3× fewer numpy calls per
stage and allocates no (n, 3, N) temporary (those, above glibc's mmap threshold at N = 4096,
cost page faults every step when allocated afresh).

The vector env (:class:`~slungload_gym.team.vector_env.TeamVectorEnv`) owns one and passes it
through :class:`~slungload_gym.team.step.TeamParams`; the single env and the torch engine keep
the component code.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .linalg import solve_spd

__all__ = ["CableWorkspace"]

_STAGE_BUFFERS = ("d_stage", "w2", "w3", "w4", "a1", "a2", "a3", "scratch")


class CableWorkspace:
    """Buffers for ``substeps`` RK4 steps of the n cable vectors (d_i, w_i) of N rows."""

    def __init__(self, num_quads: int, rows: int) -> None:
        self.shape = (num_quads, 3, rows)
        self.d, self.w, self.q = np.empty(self.shape), np.empty(self.shape), np.empty(self.shape)
        self._buffers = {name: np.empty(self.shape) for name in _STAGE_BUFFERS}

    def rk4(self, d: Sequence[tuple], w: Sequence[tuple], q: Sequence[tuple], c: Any, h: float,
            substeps: int) -> tuple[list, list]:
        """(d_i, w_i) after ``substeps`` RK4 steps of length h under the constant inputs q_i
        (components in; rows out, views of this workspace's buffers, valid until its next call)."""
        n = c.num_quads
        D, W, Q = self.d, self.w, self.q
        for i in range(n):
            for k in range(3):
                D[i, k], W[i, k], Q[i, k] = d[i][k], w[i][k], q[i][k]
        ratio = _column(c.mass_ratios, self.shape[2])
        for _ in range(substeps):
            self._step(Q, ratio, c.scaled_diagonal, h)
        return _rows(D), _rows(W)

    def _step(self, Q: np.ndarray, ratio: np.ndarray, diagonal: tuple, h: float) -> None:
        """One RK4 step of (d, w), in place: rk4_step's stages (ḋ = w, ẇ of the field), its
        sums k2 + k3 formed as soon as k3 is known (so 8 buffers, not 14)."""
        b = self._buffers
        D, W, scratch, d_stage = self.d, self.w, b["scratch"], b["d_stage"]
        half, sixth = 0.5 * h, h / 6.0
        _field(D, W, Q, ratio, diagonal, b["a1"], scratch)
        stages = ((half, b["w2"], b["a1"], b["a2"]), (half, b["w3"], b["a2"], b["a3"]), (h, b["w4"], b["a3"], b["a3"]))
        w_previous = W
        for step, w_stage, a_previous, a_out in stages:  # z + (h/2 or h)·k, then k of it
            np.add(D, np.multiply(step, w_previous, out=scratch), out=d_stage)
            np.add(W, np.multiply(step, a_previous, out=scratch), out=w_stage)
            if w_stage is b["w4"]:  # k2 + k3 (d: w2 + w3, w: a2 + a3), before a4 takes a3's buffer
                np.add(b["w2"], b["w3"], out=b["w2"])
                np.add(b["a2"], b["a3"], out=b["a2"])
            _field(d_stage, w_stage, Q, ratio, diagonal, a_out, scratch)
            w_previous = w_stage
        for base, k1, k23, k4 in ((D, W, b["w2"], b["w4"]), (W, b["a1"], b["a2"], b["a3"])):
            # a + sixth·(b1 + 2·(b2 + b3) + b4)
            np.multiply(2.0, k23, out=scratch)
            np.add(k1, scratch, out=scratch)
            np.add(scratch, k4, out=scratch)
            np.multiply(sixth, scratch, out=scratch)
            np.add(base, scratch, out=base)


def _column(values: tuple, rows: int) -> np.ndarray:
    """(n,) floats or (N,) rows -> an (n, 1, 1) or (n, 1, N) array."""
    if all(np.ndim(v) == 0 for v in values):
        return np.array(values, dtype=np.float64).reshape(-1, 1, 1)
    return np.stack([np.broadcast_to(v, (rows,)) for v in values])[:, None, :]


def _field(D: np.ndarray, W: np.ndarray, Q: np.ndarray, ratio: np.ndarray, diagonal: tuple, out: np.ndarray,
           scratch: np.ndarray) -> None:
    """ẇ_i = q_i − σ_i(m/M_i)d_i − Σ_j σ_j d_j into ``out`` (model._accelerations on stacks)."""
    n = D.shape[0]
    b = Q[:, 0] * D[:, 0] + Q[:, 1] * D[:, 1] + Q[:, 2] * D[:, 2] + (W[:, 0] * W[:, 0] + W[:, 1] * W[:, 1]
                                                                      + W[:, 2] * W[:, 2])
    sigma = np.stack(solve_spd(_gram(D, diagonal), list(b)))
    pull = np.multiply(sigma[:, None, :], D, out=scratch)  # σ_j d_j, then Σ_j in order
    Fm = pull[0] + pull[1] if n > 1 else pull[0].copy()
    for j in range(2, n):
        Fm += pull[j]
    np.multiply((sigma[:, None, :] * ratio), D, out=scratch)
    np.subtract(Q, scratch, out=out)
    np.subtract(out, Fm, out=out)


def _rows(stack: np.ndarray) -> list:
    return [tuple(stack[i, k] for k in range(3)) for i in range(stack.shape[0])]


def _gram(U: np.ndarray, diagonal: tuple) -> list:
    """The lower triangle [u_iᵀu_j for j < i] + [diagonal_i] of the stacked (n, 3, R) vectors."""
    rows = [[diagonal[0]]]
    for i in range(1, U.shape[0]):
        t = U[:i] * U[i]
        rows.append(list(t[:, 0] + t[:, 1] + t[:, 2]) + [diagonal[i]])
    return rows
