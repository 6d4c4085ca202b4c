"""The compiled twins of :func:`torch_manifold.solvers.linalg.damped_step` and of the bordered solve of
:func:`~torch_manifold.solvers.linalg.null_direction` on float64 arrays (imported only when numba is installed):
per row ``J J^T + lam I`` (its lower triangle mirrored) or ``[J; v^T]``, an LU factorisation with partial
pivoting (LAPACK ``getrf``'s algorithm, as ``numpy.linalg.solve``) and the two triangular solves."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import leaf


@leaf(error_model="numpy")
def _lu_solve(A, y, piv):
    """``y <- A^{-1} y`` of a square ``A`` (overwritten by its LU factors, partial pivoting); False when a pivot
    is exactly zero (``y`` is then left unfinished)."""
    m = A.shape[0]
    for j in range(m):
        p = j
        for i in range(j + 1, m):
            if abs(A[i, j]) > abs(A[p, j]):
                p = i
        piv[j] = p
        if p != j:
            for k in range(m):
                A[j, k], A[p, k] = A[p, k], A[j, k]
        if A[j, j] == 0.0:
            return False
        inv = 1.0 / A[j, j]
        for i in range(j + 1, m):
            A[i, j] *= inv
            for k in range(j + 1, m):
                A[i, k] -= A[i, j] * A[j, k]
    for j in range(m):
        p = piv[j]
        if p != j:
            y[j], y[p] = y[p], y[j]
    for i in range(m):  # L (unit diagonal)
        acc = y[i]
        for k in range(i):
            acc -= A[i, k] * y[k]
        y[i] = acc
    for i in range(m - 1, -1, -1):  # U
        acc = y[i]
        for k in range(i + 1, m):
            acc -= A[i, k] * y[k]
        y[i] = acc / A[i, i]
    return True


@leaf(error_model="numpy")
def damped_row(J, r, lam, A, y, piv, out):
    """``out <- -J^T (J J^T + lam I)^{-1} r`` of one row: ``J (m, n)``, ``r (m,)``; ``A (m, m)``, ``y (m,)``,
    ``piv (m,)`` scratch."""
    m, n = J.shape
    for i in range(m):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += J[i, k] * J[j, k]
            A[i, j] = acc
            A[j, i] = acc
        A[i, i] += lam
        y[i] = r[i]
    if not _lu_solve(A, y, piv):
        y[:] = math.nan
    for k in range(n):
        acc = 0.0
        for i in range(m):
            acc += J[i, k] * y[i]
        out[k] = -acc


@njit(cache=True)
def damped_rows(J, r, lam):
    """``-J^T (J J^T + lam I)^{-1} r``: ``J (B, m, n)``, ``r (B, m)``, ``lam (B,)`` -> ``(B, n)``."""
    B, m, n = J.shape
    out = np.empty((B, n))
    A, y, piv = np.empty((m, m)), np.empty(m), np.empty(m, dtype=np.int64)
    for b in range(B):
        damped_row(J[b], r[b], lam[b], A, y, piv, out[b])
    return out


@leaf(error_model="numpy")
def bordered_null_row(J, v_ref, A, out, piv):
    """The unit null direction of ``J (n - 1, n)`` with ``v_ref . out > 0``: ``[J; v_ref^T] y = e_n``,
    ``out = y / |y|``; False where that system is singular or the answer is not finite (the caller falls back to
    the SVD). ``A (n, n)``, ``piv (n,)`` scratch."""
    m, n = J.shape
    for i in range(m):
        for k in range(n):
            A[i, k] = J[i, k]
    for k in range(n):
        A[m, k] = v_ref[k]
        out[k] = 0.0
    out[n - 1] = 1.0
    if not _lu_solve(A, out, piv):
        return False
    norm = 0.0
    for k in range(n):
        norm += out[k] * out[k]
    norm = math.sqrt(norm)
    if not math.isfinite(norm):
        return False
    for k in range(n):
        out[k] /= norm
    return True
