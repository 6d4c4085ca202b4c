"""The torch half of :mod:`torch_manifold.arrays`' vocabulary: :class:`TorchOps` (autograd, CUDA, float32, large
batches). Its numpy twin is :class:`torch_manifold.numpy_ops.NumpyOps` (the same methods, in the same order)."""
from __future__ import annotations

import contextlib

import torch


class TorchOps:
    """The vocabulary on torch tensors."""

    name = "torch"
    where = staticmethod(torch.where)
    cos = staticmethod(torch.cos)
    sin = staticmethod(torch.sin)
    sqrt = staticmethod(torch.sqrt)
    isfinite = staticmethod(torch.isfinite)
    sign = staticmethod(torch.sign)

    @staticmethod
    def concat(xs, axis: int = 0):
        return torch.cat(tuple(xs), axis)

    @staticmethod
    def stack(xs, axis: int = 0):
        return torch.stack(tuple(xs), axis)

    @staticmethod
    def zeros(shape, like, dtype=None):
        return torch.zeros(shape, dtype=like.dtype if dtype is None else dtype, device=like.device)

    @staticmethod
    def flags(shape, like, value: bool = False):
        return torch.full(shape, value, dtype=torch.bool, device=like.device)

    @staticmethod
    def indices(shape, like):
        """Zeros of the index dtype (counts, labels) on ``like``'s device."""
        return torch.zeros(shape, dtype=torch.long, device=like.device)

    @staticmethod
    def arange(n: int, like):
        return torch.arange(n, device=like.device)

    @staticmethod
    def eye(m: int, like):
        return torch.eye(m, dtype=like.dtype, device=like.device)

    @staticmethod
    def norm(x):
        return torch.linalg.vector_norm(x, dim=-1)

    @staticmethod
    def mT(x):
        return x.mT

    @staticmethod
    def swapaxes(x, a: int, b: int):
        return x.transpose(a, b)

    @staticmethod
    def solve(A, b):
        """Batched ``A x = b``: ``x`` and ``ok (B,)`` (False where ``A`` is singular)."""
        x, info = torch.linalg.solve_ex(A, b)
        return x, info == 0

    @staticmethod
    def solve_values(A, b):
        """Batched ``A x = b``, the solution only (rows of a singular ``A`` are NaN or inf)."""
        return torch.linalg.solve_ex(A, b)[0]

    @staticmethod
    def add_diagonal(A, lam):
        """``A[b] += lam[b] I`` in place (``A: (B, m, m)``, ``lam: (B,)``); returns ``A``."""
        A.diagonal(dim1=-2, dim2=-1).add_(lam[:, None])
        return A

    @staticmethod
    def quiet():
        """Context of a hot loop (nothing to set for torch)."""
        return contextlib.nullcontext()

    @staticmethod
    def null_basis(J, k: int):
        return torch.linalg.svd(J, full_matrices=True)[2][:, -k:, :].mT

    @staticmethod
    def svd(J):
        """Singular values ``(B, m)`` (descending) and right singular vectors ``Vh (B, n, n)``."""
        _, S, Vh = torch.linalg.svd(J, full_matrices=True)
        return S, Vh

    @staticmethod
    def remainder(x, m: float):
        return torch.remainder(x, m)

    @staticmethod
    def clip(x, lo, hi):
        return torch.clamp(x, lo, hi)

    @staticmethod
    def nonzero(mask):
        return mask.nonzero().reshape(-1)

    @staticmethod
    def copy(x):
        return x.clone()

    @staticmethod
    def nan_to_num(x):
        return torch.nan_to_num(x)

    @staticmethod
    def repeat(x, r: int, axis: int = 0):
        return x.repeat_interleave(r, axis)

    @staticmethod
    def flip(x, axis: int):
        return x.flip(axis)

    @staticmethod
    def astype_like(x, like):
        return x.to(like.dtype)

    @staticmethod
    def argmax(x, axis: int):
        return x.argmax(axis)

    @staticmethod
    def amin(x, axis: int):
        return torch.amin(x, axis)

    @staticmethod
    def take(x, idx, axis: int):
        return x.gather(axis, idx)

    @staticmethod
    def cumsum(x, axis: int):
        return x.cumsum(axis)

    @staticmethod
    def bincount(x, minlength: int = 0):
        return torch.bincount(x, minlength=minlength)

    @staticmethod
    def to_torch(x, like: torch.Tensor) -> torch.Tensor:
        return x

    @staticmethod
    def from_torch(t: torch.Tensor):
        return t
