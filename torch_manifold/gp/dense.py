"""Exact dense GP fit: ``K = k(X, X) + sigma^2 I``, ``alpha = K^{-1} 1`` by Cholesky (float64).

The factorisation retries with escalating diagonal jitter (and a warning naming the jitter used)
when ``K`` is numerically not positive definite, e.g. for duplicate samples with tiny noise.
No explicit inverse is ever formed.
"""
from __future__ import annotations

import warnings

import torch

from .kernels import squared_distance

Tensor = torch.Tensor

#: relative jitters tried after a failed Cholesky, as multiples of the kernel diagonal (1).
JITTER_LADDER = (1e-10, 1e-8, 1e-6, 1e-4, 1e-2)


def kernel_matrix(features: Tensor, lengthscale: float, noise: float) -> Tensor:
    """Dense ``K = exp(-D2 / (2 l^2)) + noise I`` of ``features: (N, D)``, built in place ``(N, N)``."""
    K = squared_distance(features, features)
    K.mul_(-0.5 / lengthscale**2).exp_()
    K.diagonal().fill_(1.0 + noise)
    return K


#: smallest accepted squared pivot of the factor, relative to the kernel diagonal (1): a factor that
#: "succeeds" with pivots below this (exact duplicates, tiny noise) would give a meaningless alpha.
MIN_PIVOT_SQ = 1e-13


def _usable(L: Tensor, info: Tensor) -> bool:
    return int(info) == 0 and float(L.diagonal().min()) ** 2 > MIN_PIVOT_SQ


def jitter_warning(name: str, jitter: float, stacklevel: int) -> None:
    """The warning of a factorisation that needed ``jitter`` on the diagonal of ``name``."""
    warnings.warn(
        f"{name} is not numerically positive definite (duplicate or very close samples with small noise); "
        f"added jitter {jitter:g} to its diagonal",
        RuntimeWarning,
        stacklevel=stacklevel,
    )


def cholesky_with_jitter(K: Tensor, name: str = "K") -> tuple[Tensor, float]:
    """Lower Cholesky factor of ``K: (N, N)`` and the extra diagonal jitter that was needed (0 if none).

    Tries ``K`` first, then ``K + j I`` for ``j`` in :data:`JITTER_LADDER`; an attempt fails when the
    factorisation fails or a squared pivot is below :data:`MIN_PIVOT_SQ`. Warns when jitter is used
    and raises ``RuntimeError`` if every attempt fails.
    """
    L, info = torch.linalg.cholesky_ex(K)
    if _usable(L, info):
        return L, 0.0
    for jitter in JITTER_LADDER:
        L, info = torch.linalg.cholesky_ex(K + jitter * torch.eye(K.shape[0], dtype=K.dtype, device=K.device))
        if _usable(L, info):
            jitter_warning(name, jitter, stacklevel=4)
            return L, jitter
    raise RuntimeError(f"Cholesky of {name} failed even with jitter {JITTER_LADDER[-1]:g}; increase the noise")


def fit_dense(features: Tensor, lengthscale: float, noise: float) -> tuple[Tensor, Tensor, float]:
    """Exact fit. ``features: (N, D)`` float64 -> ``alpha (N,)``, lower factor ``L (N, N)``, jitter."""
    K = kernel_matrix(features, lengthscale, noise)
    L, jitter = cholesky_with_jitter(K)
    del K
    y = torch.ones(features.shape[0], 1, dtype=features.dtype, device=features.device)
    alpha = torch.cholesky_solve(y, L).reshape(-1)
    return alpha, L, jitter


def folded_kernel_matrix(Xc: Tensor, images: Tensor, source: Tensor, lengthscale: float, noise: float) -> Tensor:
    """Periodised ``K (N, N)``: kernel of the samples ``Xc (N, D)`` against their images ``(N', D)``,
    summed onto each image's ``source`` sample, symmetrised, plus ``noise`` on the diagonal."""
    Ki = squared_distance(Xc, images).mul_(-0.5 / lengthscale**2).exp_()
    K = torch.zeros(Xc.shape[0], Xc.shape[0], dtype=Xc.dtype, device=Xc.device).index_add_(1, source, Ki)
    K = 0.5 * (K + K.transpose(0, 1))
    K.diagonal().add_(noise)
    return K


def fit_dense_images(
    Xc: Tensor, images: Tensor, source: Tensor, lengthscale: float, noise: float
) -> tuple[Tensor, Tensor, float]:
    """Exact fit with the periodised kernel (wrap mode): ``alpha (N,)`` per sample, ``L (N, N)``, jitter."""
    K = folded_kernel_matrix(Xc, images, source, lengthscale, noise)
    L, jitter = cholesky_with_jitter(K)
    y = torch.ones(Xc.shape[0], 1, dtype=Xc.dtype, device=Xc.device)
    return torch.cholesky_solve(y, L).reshape(-1), L, jitter
