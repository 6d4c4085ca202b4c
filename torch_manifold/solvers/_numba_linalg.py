"""The compiled twin of :func:`torch_manifold.solvers.linalg.damped_step` on float64 arrays (imported only when
numba is installed): per row ``J J^T + lam I`` (its lower triangle mirrored), an LU factorisation with partial
pivoting (LAPACK ``getrf``'s algorithm, as ``numpy.linalg.solve``), the two triangular solves and ``-J^T y``."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def damped_rows(J, r, lam):
    """``-J^T (J J^T + lam I)^{-1} r``: ``J (B, m, n)``, ``r (B, m)``, ``lam (B,)`` -> ``(B, n)``."""
    B, m, n = J.shape
    out = np.empty((B, n))
    A = np.empty((m, m))
    y = np.empty(m)
    piv = np.empty(m, dtype=np.int64)
    for b in range(B):
        for i in range(m):
            for j in range(i + 1):
                acc = 0.0
                for k in range(n):
                    acc += J[b, i, k] * J[b, j, k]
                A[i, j] = acc
                A[j, i] = acc
            A[i, i] += lam[b]
        for j in range(m):  # LU with partial pivoting, in place
            p = j
            for i in range(j + 1, m):
                if abs(A[i, j]) > abs(A[p, j]):
                    p = i
            piv[j] = p
            if p != j:
                for k in range(m):
                    A[j, k], A[p, k] = A[p, k], A[j, k]
            inv = 1.0 / A[j, j]
            for i in range(j + 1, m):
                A[i, j] *= inv
                for k in range(j + 1, m):
                    A[i, k] -= A[i, j] * A[j, k]
        for i in range(m):
            y[i] = r[b, i]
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
        for k in range(n):
            acc = 0.0
            for i in range(m):
                acc += J[b, i, k] * y[i]
            out[b, k] = -acc
    return out
