"""The exact dense GP fit in machine code: the twin of :func:`torch_manifold.gp.dense.fit_dense` (and of the chordal
feature map and :func:`~torch_manifold.gp.hyper.median_spacing` it is fed with) for the sample counts of a single
manifold (tens to a few hundred).

``K = exp(-|x_i - x_j|^2 / (2 l^2)) + noise I`` of centred features ``X (N, D)``; its lower Cholesky factor, tried
on ``K`` and then on ``K + j I`` for each ``j`` of the jitter ladder, an attempt failing where a pivot is not
positive or a squared pivot is below ``min_pivot_sq`` (as :func:`~torch_manifold.gp.dense.cholesky_with_jitter`);
``alpha = K^{-1} 1`` by the two triangular solves.
"""
from __future__ import annotations

import math

from ..jit import leaf


@leaf(error_model="numpy")
def features_rows(Q, kind, X, center, x_sq):
    """Centred kernel features of the samples ``Q (N, n)``: ``X (N, D)``, their mean ``center (D,)`` and
    ``x_sq (N,) = |x|^2`` written in place; ``kind (n,)`` as :func:`torch_manifold.compiled.gp_query.features_row`
    (0 Euclidean, 1 chordal; wrap mode is left to the torch fit)."""
    N, n = Q.shape
    D = X.shape[1]
    free = 0
    for j in range(n):
        if kind[j] == 0:
            free += 1
    periodic = n - free
    for r in range(N):
        f = 0
        p = 0
        for j in range(n):
            if kind[j] == 1:
                X[r, free + p] = math.cos(Q[r, j])
                X[r, free + periodic + p] = math.sin(Q[r, j])
                p += 1
            else:
                X[r, f] = Q[r, j]
                f += 1
    for c in range(D):
        acc = 0.0
        for r in range(N):
            acc += X[r, c]
        center[c] = acc / N
    for r in range(N):
        acc = 0.0
        for c in range(D):
            X[r, c] -= center[c]
            acc += X[r, c] * X[r, c]
        x_sq[r] = acc


@leaf(error_model="numpy")
def median_spacing(X, best):
    """The median (the lower middle value, as ``torch.median``) nearest-neighbour distance of the rows of
    ``X (N, D)``, duplicates left out; NaN with fewer than two distinct rows. ``best (N,)`` scratch."""
    N, D = X.shape
    count = 0
    for i in range(N):
        low = math.inf
        for j in range(N):
            if j == i:
                continue
            d2 = 0.0
            for c in range(D):
                t = X[i, c] - X[j, c]
                d2 += t * t
            if d2 > 0.0 and d2 < low:
                low = d2
        if low < math.inf:
            best[count] = math.sqrt(low)
            count += 1
    if count == 0:
        return math.nan
    for i in range(1, count):  # insertion sort: N is small here
        v = best[i]
        k = i - 1
        while k >= 0 and best[k] > v:
            best[k + 1] = best[k]
            k -= 1
        best[k + 1] = v
    return best[(count - 1) // 2]


@leaf(error_model="numpy")
def kernel_matrix(X, lengthscale, noise, jitter, K):
    """``K (N, N) <- exp(-|x_i - x_j|^2 / (2 l^2))`` with ``1 + noise + jitter`` on the diagonal (lower triangle
    and diagonal only)."""
    N, D = X.shape
    scale = -0.5 / (lengthscale * lengthscale)
    for i in range(N):
        for j in range(i):
            d2 = 0.0
            for c in range(D):
                t = X[i, c] - X[j, c]
                d2 += t * t
            K[i, j] = math.exp(d2 * scale)
        K[i, i] = 1.0 + noise + jitter


@leaf(error_model="numpy")
def cholesky_lower(K, min_pivot_sq):
    """In place lower Cholesky factor of ``K (N, N)`` (read from its lower triangle; the strict upper triangle is
    zeroed); False where a pivot is not positive or its square is below ``min_pivot_sq``."""
    N = K.shape[0]
    for j in range(N):
        acc = K[j, j]
        for k in range(j):
            acc -= K[j, k] * K[j, k]
        if not acc > 0.0 or acc <= min_pivot_sq:
            return False
        pivot = math.sqrt(acc)
        K[j, j] = pivot
        for i in range(j + 1, N):
            acc = K[i, j]
            for k in range(j):
                acc -= K[i, k] * K[j, k]
            K[i, j] = acc / pivot
        for i in range(j):
            K[i, j] = 0.0
    return True


@leaf(error_model="numpy")
def solve_ones(L, alpha):
    """``alpha (N,) <- (L L^T)^{-1} 1`` of a lower factor ``L (N, N)``."""
    N = L.shape[0]
    for i in range(N):
        acc = 1.0
        for k in range(i):
            acc -= L[i, k] * alpha[k]
        alpha[i] = acc / L[i, i]
    for i in range(N - 1, -1, -1):
        acc = alpha[i]
        for k in range(i + 1, N):
            acc -= L[k, i] * alpha[k]
        alpha[i] = acc / L[i, i]


@leaf(error_model="numpy")
def fit_dense(X, lengthscale, noise, ladder, min_pivot_sq, L, alpha):
    """Exact fit of centred features ``X (N, D)``: ``L (N, N)`` the lower factor, ``alpha (N,)``; returns the
    index of the jitter of ``ladder`` that was needed (-1: none; ``len(ladder)``: every attempt failed)."""
    for attempt in range(ladder.shape[0] + 1):
        jitter = 0.0 if attempt == 0 else ladder[attempt - 1]
        kernel_matrix(X, lengthscale, noise, jitter, L)
        if cholesky_lower(L, min_pivot_sq):
            solve_ones(L, alpha)
            return attempt - 1
    return ladder.shape[0]


@leaf(error_model="numpy")
def fit_samples(Q, kind, lengthscale, second, noise, ladder, min_pivot_sq, X, center, x_sq, L, alpha, L2, alpha2):
    """The whole exact fit of samples ``Q (N, n)`` in one call: features (:func:`features_rows`), then
    :func:`fit_dense` at ``lengthscale`` (``L``, ``alpha``) and, where ``second > 0``, at ``second`` (``L2``
    scratch, ``alpha2``). Returns the two jitter indices of :func:`fit_dense` (the second -1 without it)."""
    features_rows(Q, kind, X, center, x_sq)
    used = fit_dense(X, lengthscale, noise, ladder, min_pivot_sq, L, alpha)
    used2 = -1
    if second > 0.0 and used < ladder.shape[0]:
        used2 = fit_dense(X, second, noise, ladder, min_pivot_sq, L2, alpha2)
    return used, used2
