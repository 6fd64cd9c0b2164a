"""Small dense linear algebra in plain arithmetic, for every engine (components: Python floats,
(N,) numpy rows or (N,) torch tensors; differentiable and compilable)."""

from __future__ import annotations

from typing import Any, Sequence

__all__ = ["solve_spd"]


def solve_spd(A: Sequence[Sequence[Any]], b: Sequence[Any]) -> tuple:
    """x with A x = b for a symmetric positive definite A (only A[i][j], j ≤ i, is read), by
    an LDLᵀ factorisation in plain arithmetic (components: floats, (N,) arrays or tensors)."""
    n = len(b)
    if n == 1:
        return (b[0] / A[0][0],)
    # column j: scaled[i][j] = l_ij·D_j = A_ij − Σ_k<j l_ik·scaled[j][k], l_ij = scaled[i][j]/D_j
    lower = [[None] * n for _ in range(n)]
    scaled = [[None] * n for _ in range(n)]
    inv_diag: list = [None] * n
    for j in range(n):
        s = A[j][j]
        for k in range(j):
            s = s - lower[j][k] * scaled[j][k]
        inv_diag[j] = inv = 1.0 / s
        for i in range(j + 1, n):
            s = A[i][j]
            for k in range(j):
                s = s - lower[i][k] * scaled[j][k]
            scaled[i][j] = s
            lower[i][j] = s * inv
    y = list(b)
    for i in range(n):
        for k in range(i):
            y[i] = y[i] - lower[i][k] * y[k]
    x = [y[i] * inv_diag[i] for i in range(n)]
    for i in reversed(range(n)):
        for k in range(i + 1, n):
            x[i] = x[i] - lower[k][i] * x[k]
    return tuple(x)
