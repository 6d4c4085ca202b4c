"""Uncertainty and conditioning of a fitted :class:`~torch_manifold.gp.ManifoldGP`.

* :func:`posterior_variance` - ``1 - k^T K^{-1} k`` of the latent ``phi`` (exact through the stored Cholesky
  factor, or conditioned on the nearest samples when the fit kept none);
* :func:`distance_variance` - the delta method carried through the single-scale kernel inversion;
* :func:`conditioning` - eigenvalue report of ``K``.

All of them compute in float64 (the model's buffers are cast when the model was moved to float32) and
take queries already validated by the model (``q: (B, n)`` on the model's device).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch

from ..errors import ManifoldError, NotFittedError
from .dense import folded_kernel_matrix, kernel_matrix
from .distance import DistanceRule, invert, squared_distance_slope
from .kernels import squared_distance
from .plan import feature_bound

if TYPE_CHECKING:
    from .model import ManifoldGP

Tensor = torch.Tensor
F64 = torch.float64

#: ``conditioning`` builds ``K`` densely up to this many samples (above it refuses).
CONDITIONING_MAX_SAMPLES = 20000

#: power / inverse-power iterations of the estimated eigenvalues.
POWER_ITERATIONS = 50


def _features64(gp: ManifoldGP, q: Tensor) -> Tensor:
    """Centred kernel features of ``q: (B, n)`` in float64, clamped like the model's queries: ``(B, D)``."""
    e = gp.kernel.features(q.to(F64)) - gp.center.to(F64)
    bound = feature_bound(gp)
    return e.clamp(-bound, bound)


def _local_variance(gp: ManifoldGP, k: Tensor, neighbours: int) -> Tensor:
    """``1 - k_m^T K_m^{-1} k_m`` on the ``neighbours`` samples with the largest kernel values: ``(b,)``."""
    m = min(neighbours, k.shape[1])
    kn, idx = k.topk(m, dim=-1)
    Xn = gp.X[: k.shape[1]].to(F64)[idx]  # (b, m, D); wrap mode: nearest-image distances are approximate
    Kn = torch.exp(torch.cdist(Xn, Xn).square() * (-0.5 / gp.lengthscale**2))
    Kn = Kn + (float(gp.noise) + float(gp.jitter)) * torch.eye(m, dtype=F64, device=Kn.device)
    Ln = torch.linalg.cholesky_ex(Kn)[0]
    v = torch.linalg.solve_triangular(Ln, kn.unsqueeze(-1), upper=False).squeeze(-1)
    return 1.0 - (v * v).sum(-1)


def posterior_variance(gp: ManifoldGP, q: Tensor, neighbours: int = 64) -> Tensor:
    """Posterior variance of ``phi`` at ``q: (B, n)``: ``(B,)`` float64, clamped at 0.

    Exact fit: through the stored Cholesky factor (``O(N^2)`` per query). Without a factor (sparse fit,
    ``keep_factor=False``): conditioned on the ``neighbours`` nearest samples only (an upper bound that is
    tight when the neighbours cover a few length-scales)."""
    if neighbours < 1:
        raise ManifoldError(f"neighbours must be >= 1, got {neighbours!r}")
    e = _features64(gp, q)
    X, x_sq = gp.X.to(F64), gp.x_sq.to(F64)
    L = gp.L.to(F64)
    scale = -0.5 / gp.lengthscale**2
    rows = max(1, gp.chunk_elements // max(1, X.shape[0]))
    out = [e.new_zeros(0)]
    for s in range(0, e.shape[0], rows):
        k = torch.exp(squared_distance(e[s:s + rows], X, None, x_sq) * scale)
        if gp.source.numel():  # fold periodic images onto their samples
            k = k.new_zeros(k.shape[0], gp.num_samples).index_add_(1, gp.source, k)
        if L.numel():
            v = torch.linalg.solve_triangular(L, k.transpose(0, 1), upper=False)
            out.append(1.0 - (v * v).sum(0))
        else:
            out.append(_local_variance(gp, k, neighbours))
    return torch.cat(out).clamp_min(0.0)


def distance_variance(gp: ManifoldGP, q: Tensor, neighbours: int = 64) -> Tensor:
    """Variance of the single-scale distance at ``q: (B, n)`` by a regularised delta method: ``(B,)`` float64.

    With ``v2 = (d(d^2)/dphi)^2 var(phi) = (2 l^2 / phi)^2 var(phi)`` the delta-method variance of ``d^2``,
    returns ``v2 / (4 d^2 + 2 sqrt(v2))``: the usual ``(dd/dphi)^2 var(phi) = var(d^2) / (4 d^2)`` away from
    the manifold, and ``sqrt(var(d^2)) / 2`` (the spread of ``sqrt`` of a zero-mean ``d^2``) on it. A
    two-scale model reports the variance of its single-scale distance (the same posterior ``phi``).
    """
    var = posterior_variance(gp, q, neighbours)
    rule = DistanceRule.single(gp.lengthscale, float(gp.max_distance), F64, q.device)
    phi = gp.forward(q).to(F64)
    d = invert(rule, phi).distance
    v2 = var * squared_distance_slope(rule, phi).square()
    den = 4.0 * d * d + 2.0 * torch.sqrt(v2)
    return torch.where(den > 0, v2 / torch.where(den > 0, den, 1.0), 0.0)


def _extreme_eigenvalues(K: Tensor, L: Tensor | None) -> tuple[float, float]:
    """``(lambda_min, lambda_max)`` of SPD ``K (N, N)`` by inverse-power and power iteration (seeded)."""
    N = K.shape[0]
    g = torch.Generator(device="cpu").manual_seed(0)
    v = torch.randn(N, 1, generator=g, dtype=K.dtype).to(K.device)
    hi = 0.0
    for _ in range(POWER_ITERATIONS):
        v = K @ v
        hi = float(v.norm())
        v = v / hi
    L = L if L is not None else torch.linalg.cholesky_ex(K)[0]
    w = torch.randn(N, 1, generator=g, dtype=K.dtype).to(K.device)
    inv = 1.0
    for _ in range(POWER_ITERATIONS):
        w = torch.cholesky_solve(w, L)
        inv = float(w.norm())
        w = w / inv
    return 1.0 / inv, hi


def conditioning(gp: ManifoldGP, exact_up_to: int = 3000) -> dict[str, Any]:
    """Report on ``K = k(X, X) + (sigma^2 + jitter) I``: ``cond``, ``lambda_min``, ``lambda_max``, ``jitter``,
    ``noise``, ``lengthscale``, ``n_samples``, ``method``, ``estimated``. Eigenvalues are exact for
    ``N <= exact_up_to``, otherwise estimated by power / inverse-power iteration (``estimated=True``)."""
    if not gp.is_fitted:
        raise NotFittedError("ManifoldGP is not fitted")
    N = gp.num_samples
    if N > max(exact_up_to, CONDITIONING_MAX_SAMPLES):
        raise ManifoldError(f"conditioning() builds K densely; N = {N} > {CONDITIONING_MAX_SAMPLES} is too large")
    s2 = float(gp.noise) + float(gp.jitter)
    X = gp.X.to(F64)
    if gp.source.numel():
        K = folded_kernel_matrix(X[:N], X, gp.source, gp.lengthscale, s2)
    else:
        K = kernel_matrix(X, gp.lengthscale, s2)
    estimated = N > exact_up_to
    if estimated:
        lo, hi = _extreme_eigenvalues(K, gp.L.to(F64) if gp.L.numel() else None)
    else:
        ev = torch.linalg.eigvalsh(K)
        lo, hi = float(ev[0]), float(ev[-1])
    return {
        "cond": hi / lo, "lambda_min": lo, "lambda_max": hi, "jitter": float(gp.jitter), "noise": float(gp.noise),
        "lengthscale": gp.lengthscale, "n_samples": N, "method": gp.method, "estimated": estimated,
    }
