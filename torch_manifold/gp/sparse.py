"""Scalable fit: the *same* GP, solved with a truncated kernel operator and preconditioned CG.

Why this method. The SE kernel is numerically local (``k < 1.5e-8`` beyond ``6 l``) and samples lie on a
low-dimensional manifold, so a row of ``K`` has ``O((r / h)^dim)`` non-negligible entries instead of ``N``.
We keep the exact model (``alpha = (K + sigma^2 I)^{-1} 1`` with the full SE kernel at query time) and only
solve its linear system approximately:

1. order the samples by a k-d tree (median splits of the widest coordinate) into leaves of ``<= leaf_size``
   points, so that leaves are compact cells of the manifold;
2. build the truncated ``K`` (entries with ``||x_i - x_j|| <= cutoff * l``) as a CSR matrix, visiting only
   leaf pairs whose bounding boxes are within the cutoff (``O(N * neighbours)`` time and memory);
3. solve ``K alpha = 1`` by conjugate gradients preconditioned with the exact Cholesky factors of the
   leaf blocks (block Jacobi, batched), to relative residual ``tol``.

Compared with local GPs blended by a partition of unity (GPDF line of work), this keeps a single global
``alpha`` and the exact model's query code, gradient and distance; its error is controlled by ``cutoff``
and ``tol`` and vanishes as they tighten, instead of depending on blending weights. Compared with a sparse
Cholesky (CHOLMOD) of a compactly supported kernel, it needs no extra dependency and no fill-in.
It assumes ``l`` is small against the extent of the sample set: when the cutoff ball holds most samples
(very dense, strongly overlapping samples) ``K`` is effectively dense and the exact fit is the better choice.
The predictive variance of a sparse fit is local (``ManifoldGP.variance`` with ``neighbours``).
"""
from __future__ import annotations

import time
import warnings
from typing import Any, Callable

import torch

from .kernels import squared_distance

Tensor = torch.Tensor


def kd_leaves(points: Tensor, leaf_size: int) -> tuple[Tensor, list[tuple[int, int]]]:
    """Permutation ``perm (N,)`` that groups ``points: (N, D)`` into k-d leaves, and the leaves' ``[start, end)``."""
    N = points.shape[0]
    pending = [torch.arange(N, device=points.device)]
    leaves: list[Tensor] = []
    while pending:
        idx = pending.pop()
        if idx.numel() <= leaf_size:
            leaves.append(idx)
            continue
        p = points[idx]
        dim = int((p.max(0).values - p.min(0).values).argmax())
        order = torch.argsort(p[:, dim])
        half = idx.numel() // 2
        pending.append(idx[order[half:]])
        pending.append(idx[order[:half]])
    perm = torch.cat(leaves)
    ranges, start = [], 0
    for leaf in leaves:
        ranges.append((start, start + leaf.numel()))
        start += leaf.numel()
    return perm, ranges


def _box_gap(lo: Tensor, hi: Tensor) -> Tensor:
    """Squared distances ``(C, C)`` between axis-aligned boxes ``[lo_c, hi_c]``."""
    gap = (lo.unsqueeze(1) - hi.unsqueeze(0)).clamp_min(0) + (lo.unsqueeze(0) - hi.unsqueeze(1)).clamp_min(0)
    return (gap * gap).sum(-1)


def truncated_kernel(
    points: Tensor, ranges: list[tuple[int, int]], lengthscale: float, cutoff: float, noise: float
) -> Tensor:
    """CSR ``K (N, N)``: SE entries with distance ``<= cutoff * l`` plus ``noise`` on the diagonal.

    ``points`` must already be in leaf order (``ranges`` contiguous)."""
    N = points.shape[0]
    r2 = (cutoff * lengthscale) ** 2
    lo = torch.stack([points[a:b].min(0).values for a, b in ranges])
    hi = torch.stack([points[a:b].max(0).values for a, b in ranges])
    near = _box_gap(lo, hi) <= r2
    sq = (points * points).sum(-1)
    rows, cols, vals = [], [], []
    scale = -0.5 / lengthscale**2
    for c, (a, b) in enumerate(ranges):
        cand = torch.cat([torch.arange(s, e, device=points.device)
                          for (s, e), ok in zip(ranges, near[c].tolist()) if ok])
        d2 = squared_distance(points[a:b], points[cand], sq[a:b], sq[cand])
        i, j = torch.nonzero(d2 <= r2, as_tuple=True)
        rows.append(i + a)
        cols.append(cand[j])
        vals.append(torch.exp(d2[i, j] * scale))
    rows_t, cols_t, vals_t = torch.cat(rows), torch.cat(cols), torch.cat(vals)
    vals_t = torch.where(rows_t == cols_t, vals_t + noise, vals_t)
    # leaves are visited in order and candidates are ascending, so (row, col) is already sorted
    crow = torch.zeros(N + 1, dtype=torch.long, device=points.device)
    crow[1:] = torch.cumsum(torch.bincount(rows_t, minlength=N), 0)
    index_dtype = torch.int32 if vals_t.numel() < 2**31 else torch.long  # less memory traffic per matvec
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        return torch.sparse_csr_tensor(
            crow.to(index_dtype), cols_t.to(index_dtype), vals_t, (N, N), check_invariants=False
        )


def _point_box_gap(points: Tensor, lo: Tensor, hi: Tensor) -> Tensor:
    """Squared distance ``(P,)`` of ``points: (P, D)`` to the box ``[lo, hi]``."""
    gap = (lo - points).clamp_min(0) + (points - hi).clamp_min(0)
    return (gap * gap).sum(-1)


class AdditiveSchwarz:
    """Symmetric additive Schwarz preconditioner ``z = sum_c R_c^T K_c^{-1} R_c r``.

    Subdomain ``c`` is leaf ``c`` grown by every sample within ``overlap`` of its bounding box
    (``overlap = 0``: block Jacobi). The subdomain matrices are factorised exactly, padded to a common
    size and applied in one batched ``cholesky_solve``.
    """

    def __init__(
        self, points: Tensor, ranges: list[tuple[int, int]], lengthscale: float, noise: float, overlap: float
    ) -> None:
        N, dev = points.shape[0], points.device
        lo = torch.stack([points[a:b].min(0).values for a, b in ranges])
        hi = torch.stack([points[a:b].max(0).values for a, b in ranges])
        near = (_box_gap(lo, hi) <= overlap * overlap).tolist()
        members = []
        for c, (a, b) in enumerate(ranges):
            if overlap <= 0:
                members.append(torch.arange(a, b, device=dev))
                continue
            cand = torch.cat([torch.arange(s, e, device=dev) for (s, e), ok in zip(ranges, near[c]) if ok])
            keep = _point_box_gap(points[cand], lo[c], hi[c]) <= overlap * overlap
            members.append(cand[keep])
        M = max(m.numel() for m in members)
        pad = torch.full((len(ranges), M), N, dtype=torch.long, device=dev)
        for c, m in enumerate(members):
            pad[c, : m.numel()] = m
        self.pad, self.N = pad, N
        ext = torch.cat((points, torch.zeros(1, points.shape[1], dtype=points.dtype, device=dev)))
        P = ext[pad]  # (C, M, D)
        sq = (P * P).sum(-1)
        d2 = (sq.unsqueeze(2) + sq.unsqueeze(1) - 2.0 * P @ P.transpose(1, 2)).clamp_min_(0)
        real = pad < N
        Kb = torch.exp(d2 * (-0.5 / lengthscale**2)) * (real.unsqueeze(2) & real.unsqueeze(1))
        Kb.diagonal(dim1=1, dim2=2).copy_(torch.where(real, 1.0 + noise, 1.0))
        L, info = torch.linalg.cholesky_ex(Kb)
        if bool((info > 0).any()):
            Kb.diagonal(dim1=1, dim2=2).add_(1e-8)
            L, _ = torch.linalg.cholesky_ex(Kb)
        # Preconditioner only (its rounding affects the CG rate, not alpha): the small subdomain
        # inverses make each application one batched matmul instead of 2 C triangular solves.
        # Stored in float32: applying it is memory-bound, and a float32 rounding of an SPD inverse whose
        # condition number is <= (1 + noise) / noise stays SPD, which is all CG needs.
        real_f = real.to(points.dtype)
        inv = torch.cholesky_inverse(L) * (real_f.unsqueeze(2) * real_f.unsqueeze(1))
        self.inv = (0.5 * (inv + inv.transpose(1, 2))).to(torch.float32)
        self.subdomain_size = M

    def __call__(self, r: Tensor) -> Tensor:
        ext = torch.cat((r, r.new_zeros(1)))
        z = torch.bmm(self.inv, ext[self.pad].unsqueeze(-1).to(torch.float32)).squeeze(-1).to(r.dtype)
        out = r.new_zeros(self.N + 1)
        out.index_add_(0, self.pad.reshape(-1), z.reshape(-1))
        return out[: self.N]


def conjugate_gradient(
    matvec: Callable[[Tensor], Tensor], b: Tensor, precond: Callable[[Tensor], Tensor], tol: float, max_iter: int
) -> tuple[Tensor, int, float]:
    """Preconditioned CG for SPD systems: returns ``x``, iterations, final relative residual."""
    x = precond(b)
    r = b - matvec(x)
    z = precond(r)
    p = z.clone()
    rz = torch.dot(r, z)
    bnorm = float(b.norm())
    res = float(r.norm()) / bnorm
    it = 0
    while res > tol and it < max_iter:
        Ap = matvec(p)
        step = rz / torch.dot(p, Ap)
        x.add_(p, alpha=float(step))
        r.sub_(Ap, alpha=float(step))
        res = float(r.norm()) / bnorm
        it += 1
        if res <= tol:
            break
        z = precond(r)
        rz_new = torch.dot(r, z)
        p.mul_(float(rz_new / rz)).add_(z)
        rz = rz_new
    return x, it, res


def fit_sparse(
    features: Tensor,
    lengthscale: float,
    noise: float,
    cutoff: float = 5.0,
    tol: float = 1e-5,
    max_iter: int = 1000,
    leaf_size: int = 256,
    overlap: float = 1.0,
) -> tuple[Tensor, float, dict[str, Any]]:
    """``alpha (N,)`` of the GP on ``features: (N, D)`` (float64) by truncated-kernel PCG; jitter 0; info dict."""
    t0 = time.perf_counter()
    perm, ranges = kd_leaves(features, leaf_size)
    P = features[perm].contiguous()
    K = truncated_kernel(P, ranges, lengthscale, cutoff, noise)
    t1 = time.perf_counter()
    pre = AdditiveSchwarz(P, ranges, lengthscale, noise, overlap * lengthscale)
    t2 = time.perf_counter()
    b = torch.ones(P.shape[0], dtype=P.dtype, device=P.device)
    x, it, res = conjugate_gradient(lambda v: torch.mv(K, v), b, pre, tol, max_iter)
    t3 = time.perf_counter()
    if res > tol:
        warnings.warn(f"sparse GP fit: CG stopped after {it} iterations at relative residual {res:.2e} > tol {tol:g}",
                      RuntimeWarning, stacklevel=3)
    alpha = torch.empty_like(x)
    alpha[perm] = x
    info = {
        "nnz": int(K.values().numel()),
        "neighbours_per_sample": K.values().numel() / P.shape[0],
        "leaves": len(ranges),
        "cg_iterations": it,
        "relative_residual": res,
        "time_kernel_s": t1 - t0,
        "time_precond_s": t2 - t1,
        "time_cg_s": t3 - t2,
    }
    return alpha, 0.0, info
