"""Small batched linear-algebra kernels of the solvers and the tracer: damped steps and null directions.

Damping has two parts, named apart: ``damping`` scales the squared residual (``lam = damping ||r||^2``,
Levenberg-Marquardt damping that vanishes at a solution, so the step becomes ``-J^+ r`` and converges
quadratically) and ``damping_floor`` is a constant added to ``lam`` that keeps ``J J^T + lam I`` solvable
at singular configurations.

Every kernel takes torch tensors or numpy arrays (:mod:`torch_manifold.arrays`) and returns the same type.
"""
from __future__ import annotations

import numpy as np

from ..arrays import Array, namespace
from ..jit import lazy_loop, numba_available

_damped_rows = lazy_loop("torch_manifold.compiled.linalg", "damped_rows")


def damped_step(J: Array, r: Array, damping: float = 1e-3, damping_floor: float = 1e-12) -> Array:
    """Levenberg-Marquardt step ``dq = -J^T (J J^T + lam I)^{-1} r`` with ``lam = damping ||r||^2 + damping_floor``.

    ``J: (B, m, n)``, ``r: (B, m)`` -> ``dq: (B, n)``. Float64 numpy rows take the compiled twin when numba is
    installed (:mod:`torch_manifold.jit`); :func:`damped_solve` is the plain one.
    """
    lam = damping * (r * r).sum(-1) + damping_floor  # (B,)
    if isinstance(J, np.ndarray) and J.dtype == np.float64 and r.dtype == np.float64 and numba_available():
        return _damped_rows()(np.ascontiguousarray(J), np.ascontiguousarray(r), lam)
    return damped_solve(J, r, lam)


def damped_solve(J: Array, r: Array, lam: Array) -> Array:
    """``-J^T (J J^T + lam I)^{-1} r`` of ``J: (B, m, n)``, ``r: (B, m)``, ``lam: (B,)`` in the arrays' own
    library (the reference twin of the compiled rows)."""
    xp = namespace(J)
    Jt = xp.mT(J)
    A = xp.add_diagonal(J @ Jt, lam)  # J J^T + lam I, in place on the fresh product
    return -(Jt @ xp.solve_values(A, r[..., None]))[..., 0]


def clamp_norm(dq: Array, max_norm: float) -> Array:
    """Scale rows of ``dq: (B, n)`` down to norm at most ``max_norm``."""
    xp = namespace(dq)
    scale = max_norm / (xp.norm(dq) + 1e-300)
    return dq * xp.clip(scale, None, 1.0)[..., None]


def null_basis(J: Array, k: int) -> Array:
    """Orthonormal basis of ``Null(J)``: ``J: (B, m, n)`` -> ``(B, n, k)`` (last ``k`` right singular vectors)."""
    return namespace(J).null_basis(J, k)


def canonical_null_direction(J: Array) -> Array:
    """Unit null direction ``(B, n)`` of ``J: (B, n - 1, n)``, oriented so its largest-magnitude entry is positive."""
    return start_direction(J)[0]


def start_direction(J: Array) -> tuple[Array, Array]:
    """:func:`canonical_null_direction` of ``J: (B, n - 1, n)`` and the conditioning ``sigma_min / sigma_max``
    ``(B,)`` of ``J`` (near 0 at a singular configuration), from one SVD."""
    xp = namespace(J)
    S, Vh = xp.svd(J)
    v = Vh[:, -1, :]
    lead = v[xp.arange(v.shape[0], v), xp.argmax(abs(v), -1)]  # the entry of largest magnitude, made positive
    return v * xp.sign(lead)[:, None], S[:, -1] / (S[:, 0] + 1e-300)


def null_direction(J: Array, v_ref: Array, care: Array | None = None) -> Array:
    """Unit null direction of ``J: (B, n - 1, n)`` on the side of ``v_ref: (B, n)`` (sign continuity).

    Solves the bordered system ``[J; v_ref^T] y = e_n``: ``y`` spans ``Null(J)`` and ``v_ref . y = 1 > 0``.
    Rows where that system is singular (``J`` lost rank) fall back to the SVD, sign-aligned with ``v_ref``;
    rows outside ``care: (B,)`` are not checked (their answer may be NaN).
    """
    xp = namespace(J)
    A = xp.concat((J, v_ref[..., None, :]), -2)
    e = xp.zeros(v_ref.shape, v_ref)
    e[:, -1] = 1.0
    y, ok = xp.solve(A, e[..., None])
    y = y[..., 0]
    norm = xp.norm(y)
    ok = ok & xp.isfinite(norm)
    v = y / norm[..., None]
    if bool((ok if care is None else ok | ~care).all()):
        return v
    w = null_basis(xp.nan_to_num(J), 1)[..., 0]
    w = w * xp.where((w * v_ref).sum(-1) < 0, -1.0, 1.0)[..., None]
    return xp.where(ok[..., None], v, w)
