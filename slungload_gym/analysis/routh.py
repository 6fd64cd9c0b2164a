"""Routh arrays and Hurwitz determinants of real polynomials."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.polynomial import Polynomial

__all__ = ["routh_first_column", "routh_sign_changes", "hurwitz_determinants", "is_hurwitz"]

# ---------------------------------------------------------------------------------------------
# Routh and Hurwitz
# ---------------------------------------------------------------------------------------------


def _as_coeffs(coeffs: Any) -> np.ndarray:
    c = np.atleast_1d(np.asarray(coeffs, dtype=np.float64))
    if c.ndim != 1 or c.size < 2:
        raise ValueError(f"coefficients must be a 1-D array of at least 2 entries, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("coefficients must be finite")
    if c[0] == 0.0:
        raise ValueError("the leading coefficient must be nonzero")
    return c


def routh_first_column(coeffs: Any, epsilon: float = 1e-9) -> np.ndarray:
    """First column of the Routh table of a polynomial (highest power first), length degree + 1.

    A zero leading entry in a row that is not all zero is replaced by ``epsilon`` times the
    largest coefficient magnitude (the ε method, ε → 0⁺). An all-zero row (roots symmetric about
    the origin, e.g. an imaginary pair) is replaced by the derivative of the auxiliary polynomial
    built from the row above. The number of sign changes equals the number of roots with Re > 0.
    """
    c = _as_coeffs(coeffs)
    n = c.size - 1
    eps = epsilon * float(np.max(np.abs(c)))
    tol = 1e-12 * float(np.max(np.abs(c)))
    width = n // 2 + 1
    rows = [np.zeros(width), np.zeros(width)]
    rows[0][: len(c[0::2])] = c[0::2]
    rows[1][: len(c[1::2])] = c[1::2]
    for i in range(2, n + 1):
        above, prev = rows[i - 2], rows[i - 1]
        if np.all(np.abs(prev) <= tol):
            # Auxiliary polynomial of degree n − i + 2 from the row above; use its derivative.
            degree = n - i + 2
            powers = degree - 2 * np.arange(width)
            prev = np.where(powers > 0, above * np.maximum(powers, 0), 0.0)
            rows[i - 1] = prev
        if abs(prev[0]) <= tol:
            prev = prev.copy()
            prev[0] = eps
            rows[i - 1] = prev
        new = np.zeros(width)
        for j in range(width - 1):
            new[j] = (prev[0] * above[j + 1] - above[0] * prev[j + 1]) / prev[0]
        rows.append(new)
    if n >= 1 and abs(rows[n][0]) <= tol:
        rows[n][0] = eps
    return np.array([r[0] for r in rows[: n + 1]])


def routh_sign_changes(coeffs: Any) -> int:
    """Number of sign changes in the Routh first column (= roots in the open right half plane)."""
    column = routh_first_column(coeffs)
    signs = np.sign(column)
    return int(np.sum(signs[1:] != signs[:-1]))


def _hurwitz_matrix(coeffs: Sequence[Any]) -> list[list[Any]]:
    """H_ij = a_{2j−i} (1-based), a_k = 0 outside 0..n; entries may be numbers or Polynomials."""
    n = len(coeffs) - 1
    zero = coeffs[0] * 0
    return [[coeffs[2 * (j + 1) - (i + 1)] if 0 <= 2 * (j + 1) - (i + 1) <= n else zero
             for j in range(n)] for i in range(n)]


def _det(matrix: list[list[Any]]) -> Any:
    """Determinant by cofactor expansion; exact for Polynomial entries (sizes ≤ 5 here)."""
    size = len(matrix)
    if size == 1:
        return matrix[0][0]
    total = matrix[0][0] * 0
    for j in range(size):
        entry = matrix[0][j]
        if isinstance(entry, Polynomial) and not np.any(entry.coef):
            continue
        if not isinstance(entry, Polynomial) and entry == 0:
            continue
        minor = [row[:j] + row[j + 1:] for row in matrix[1:]]
        term = entry * _det(minor)
        total = total + term if j % 2 == 0 else total - term
    return total


def hurwitz_determinants(coeffs: Sequence[Any]) -> list[Any]:
    """Leading principal minors Δ_1 … Δ_n of the Hurwitz matrix (numbers or Polynomials)."""
    h = _hurwitz_matrix(list(coeffs))
    return [_det([row[:k] for row in h[:k]]) for k in range(1, len(h) + 1)]


def is_hurwitz(coeffs: Any) -> bool:
    """True iff every root has negative real part (checked with numpy.roots)."""
    c = _as_coeffs(coeffs)
    return bool(np.all(np.roots(c).real < 0.0))


