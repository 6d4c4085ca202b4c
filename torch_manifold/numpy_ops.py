"""The numpy half of :mod:`torch_manifold.arrays`' vocabulary: :class:`NumpyOps` (the small-batch fast path) and
:func:`solve_vector`, on numpy's LAPACK gufuncs where this numpy has them (without ``np.linalg``'s Python-level
checks) and ``np.linalg`` otherwise. Its torch twin is :class:`torch_manifold.torch_ops.TorchOps` (the same methods,
in the same order)."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

try:  # numpy's batched LAPACK solve without the Python-level checks of np.linalg.solve (3x less overhead)
    from numpy.linalg import _umath_linalg

    _gufunc_solve: Any = _umath_linalg.solve
    _gufunc_solve1: Any = _umath_linalg.solve1
    _gufunc_svd: Any = _umath_linalg.svd_f  # the full SVD behind np.linalg.svd (NaN rows give NaN, not an error)
except (ImportError, AttributeError):  # pragma: no cover - a numpy without it falls back to np.linalg
    _gufunc_solve = _gufunc_solve1 = _gufunc_svd = None

# the ufunc behind np.clip, without its Python wrapper (np.clip costs 2.5x more on a small row); None: np.clip
_clip_ufunc: Any = getattr(getattr(getattr(np, "_core", None), "umath", None), "clip", None)


def solve_vector(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A x = b`` for one ``A: (m, m)`` and ``b: (m,)`` (LAPACK, without ``np.linalg.solve``'s checks; run inside
    ``np.errstate`` so that a singular ``A`` gives NaN silently)."""
    if _gufunc_solve1 is not None:
        return _gufunc_solve1(A, b)
    try:  # pragma: no cover - a numpy without the gufunc
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:  # pragma: no cover
        return np.full(b.shape, np.nan)


class NumpyOps:
    """The vocabulary on numpy arrays (the small-batch fast path)."""

    name = "numpy"
    where = staticmethod(np.where)
    cos = staticmethod(np.cos)
    sin = staticmethod(np.sin)
    sqrt = staticmethod(np.sqrt)
    isfinite = staticmethod(np.isfinite)
    sign = staticmethod(np.sign)

    @staticmethod
    def concat(xs, axis: int = 0):
        return np.concatenate(tuple(xs), axis)

    @staticmethod
    def stack(xs, axis: int = 0):
        return np.stack(tuple(xs), axis)

    @staticmethod
    def zeros(shape, like, dtype=None):
        return np.zeros(shape, dtype=like.dtype if dtype is None else dtype)

    @staticmethod
    def flags(shape, like, value: bool = False):
        return np.full(shape, value, dtype=bool)

    @staticmethod
    def indices(shape, like):
        """Zeros of the index dtype (counts, labels)."""
        return np.zeros(shape, dtype=np.int64)

    @staticmethod
    def arange(n: int, like):
        return np.arange(n)

    @staticmethod
    def eye(m: int, like):
        return np.eye(m, dtype=like.dtype)

    @staticmethod
    def norm(x):
        return np.sqrt((x * x).sum(-1))

    @staticmethod
    def mT(x):
        return np.swapaxes(x, -1, -2)

    @staticmethod
    def swapaxes(x, a: int, b: int):
        return np.swapaxes(x, a, b)

    @staticmethod
    def solve(A, b):
        """Batched ``A x = b``: ``x`` and ``ok (B,)``; singular rows get NaN and ``ok = False``.

        Run inside :meth:`quiet` so that a singular row gives NaN silently instead of a floating-point warning.
        """
        if _gufunc_solve is not None:
            x = _gufunc_solve(A, b)
            return x, np.isfinite(x).all((-2, -1))
        try:
            return np.linalg.solve(A, b), np.ones(A.shape[0], dtype=bool)
        except np.linalg.LinAlgError:
            x = np.full(b.shape, np.nan, dtype=b.dtype)
            ok = np.zeros(A.shape[0], dtype=bool)
            for i in range(A.shape[0]):
                try:
                    x[i] = np.linalg.solve(A[i], b[i])
                    ok[i] = True
                except np.linalg.LinAlgError:
                    pass
            return x, ok

    @staticmethod
    def solve_values(A, b):
        """Batched ``A x = b``, the solution only (run inside :meth:`quiet`; singular rows become NaN)."""
        if _gufunc_solve is not None:
            return _gufunc_solve(A, b)
        return NumpyOps.solve(A, b)[0]

    @staticmethod
    def add_diagonal(A, lam):
        """``A[b] += lam[b] I`` in place (``A: (B, m, m)``, ``lam: (B,)``); returns ``A``."""
        np.einsum("...ii->...i", A)[...] += lam[:, None]
        return A

    @staticmethod
    def quiet():
        """Context of a hot loop: floating-point warnings off (singular rows become NaN and are tested for)."""
        return np.errstate(all="ignore")

    @staticmethod
    def null_basis(J, k: int):
        return np.swapaxes(NumpyOps.svd(J)[1][:, -k:, :], -1, -2)

    @staticmethod
    def svd(J):
        """Singular values ``(B, m)`` (descending) and right singular vectors ``Vh (B, n, n)`` (run inside
        :meth:`quiet` where a row may hold NaN)."""
        _, S, Vh = np.linalg.svd(J, full_matrices=True) if _gufunc_svd is None else _gufunc_svd(J)
        return S, Vh

    @staticmethod
    def remainder(x, m: float):
        return np.mod(x, m)

    @staticmethod
    def clip(x, lo, hi):
        if _clip_ufunc is None or lo is None or hi is None:
            return np.clip(x, lo, hi)
        return _clip_ufunc(x, lo, hi)

    @staticmethod
    def nonzero(mask):
        return np.nonzero(mask)[0]

    @staticmethod
    def copy(x):
        return x.copy()

    @staticmethod
    def nan_to_num(x):
        return np.nan_to_num(x)

    @staticmethod
    def repeat(x, r: int, axis: int = 0):
        return np.repeat(x, r, axis)

    @staticmethod
    def flip(x, axis: int):
        return np.flip(x, axis)

    @staticmethod
    def astype_like(x, like):
        return x.astype(like.dtype)

    @staticmethod
    def argmax(x, axis: int):
        return np.argmax(x, axis)

    @staticmethod
    def amin(x, axis: int):
        return np.amin(x, axis)

    @staticmethod
    def take(x, idx, axis: int):
        return np.take_along_axis(x, idx, axis)

    @staticmethod
    def cumsum(x, axis: int):
        return np.cumsum(x, axis)

    @staticmethod
    def bincount(x, minlength: int = 0):
        return np.bincount(x, minlength=minlength)

    @staticmethod
    def to_torch(x, like: torch.Tensor) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(x))
        return t if like.is_cpu else t.to(like.device)

    @staticmethod
    def from_torch(t: torch.Tensor):
        return t.detach().cpu().numpy()
