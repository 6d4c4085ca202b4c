"""Default hyper-parameters of the manifold GP, tied to the sampling step.

Rule (used by :meth:`ManifoldGP.fit` when ``lengthscale`` / ``noise`` are omitted):

* ``l = LENGTHSCALE_PER_STEP * h`` (single-scale distance), or ``l = TWO_SCALE_LENGTHSCALE_PER_STEP * h`` with
  ``l_2 = TWO_SCALE_RATIO * l`` (two-scale distance, see :mod:`torch_manifold.gp.distance`), where ``h`` is the
  sampler's step ``beta`` (``samples.settings["step"]``) or, without one, the median nearest-neighbour
  spacing of the samples. Three effects set ``l / h``: neighbouring samples must overlap for the sum of
  kernels to be flat along the manifold (the ripple of a row of SE bumps at spacing ``h`` decays as
  ``exp(-2 pi^2 l^2 / h^2)``); a larger ``l`` blurs curvature (distance bias ``~ l^2 / R`` for a curvature
  radius ``R``) and makes ``K`` ill-conditioned (``cond ~ exp(pi^2 l^2 / (2 h^2))``). ``l`` of the order of
  ``h`` balances them. The two-scale distance cancels the curvature bias, so its rule affords a larger,
  ripple-free ``l`` than the single-scale rule, which trades ripple against curvature bias. With a periodic
  kernel other sheets of the manifold come closer (across the seam), so the periodic two-scale rule is
  tighter (``PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP``, ``PERIODIC_TWO_SCALE_RATIO``).
* ``noise = DEFAULT_NOISE`` (the variance ``sigma^2`` added to ``K``'s diagonal, GPyTorch's convention):
  samples are on the manifold to solver tolerance, so the noise is a regulariser that keeps
  ``cond(K) <~ 1 / sigma^2`` while lowering ``phi`` on the samples by only ``~ sigma^2 * alpha``.

Where the constants were tuned: the 3-link planar arm (links 0.3, 0.25, 0.2; Newton samples), target
``p* = (0.35, 0.25)``, by distance RMSE against dense analytic IK near the manifold. ``benchmarks/bench_gp.py``
measures them on a different target (figures in ``benchmarks/RESULTS.md``).
"""
from __future__ import annotations

import torch

from ..errors import ManifoldError
from ..validation import check_positive
from .kernels import squared_distance

Tensor = torch.Tensor

LENGTHSCALE_PER_STEP = 0.6
TWO_SCALE_LENGTHSCALE_PER_STEP = 0.8
TWO_SCALE_RATIO = 1.5
PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP = 0.7
PERIODIC_TWO_SCALE_RATIO = 1.25
DEFAULT_NOISE = 1e-4


def median_spacing(points: Tensor, max_queries: int = 512) -> float:
    """Median nearest-neighbour distance of ``points: (N, D)`` (a seeded subset of at most ``max_queries`` rows)."""
    N = points.shape[0]
    if N < 2:
        return float("nan")
    if N > max_queries:
        g = torch.Generator().manual_seed(0)
        idx = torch.randperm(N, generator=g)[:max_queries].to(points.device)
    else:
        idx = torch.arange(N, device=points.device)
    best = torch.full((idx.numel(),), float("inf"), dtype=points.dtype, device=points.device)
    sub = points[idx]
    for start in range(0, N, 4096):
        d2 = squared_distance(sub, points[start:start + 4096])
        own = (idx >= start) & (idx < start + 4096)
        if own.any():
            rows = torch.nonzero(own).reshape(-1)
            d2[rows, idx[rows] - start] = float("inf")
        d2[d2 == 0] = float("inf")  # duplicates do not define a spacing
        best = torch.minimum(best, d2.min(1).values)
    best = best[torch.isfinite(best)]
    return float(best.sqrt().median()) if best.numel() else float("nan")


def default_lengthscale(points: Tensor, step: float | None = None, per_step: float = LENGTHSCALE_PER_STEP) -> float:
    """``per_step * h`` with ``h = step`` or the median sample spacing; 1.0 for a lone sample."""
    h = float(step) if step is not None else median_spacing(points)
    if not (h > 0.0) or h != h or h == float("inf"):
        return 1.0
    return per_step * h


def checked_hyper_parameters(lengthscale: float, noise: float, max_distance: float | None, scale_ratio: float | None,
                             cap_in_lengthscales: float) -> tuple[float, float, float, float]:
    """Validated ``(l, sigma^2, cap, l_2 / l)``: the cap defaults to ``cap_in_lengthscales * l``, the ratio to 0
    (single-scale); a given ratio must exceed 1."""
    l = check_positive(lengthscale, "lengthscale")
    noise = check_positive(noise, "noise")
    cap = cap_in_lengthscales * l if max_distance is None else check_positive(max_distance, "max_distance")
    ratio = 0.0 if scale_ratio is None else check_positive(scale_ratio, "scale_ratio")
    if scale_ratio is not None and ratio <= 1.0:
        raise ManifoldError(f"scale_ratio must be > 1 (second length-scale larger), got {scale_ratio!r}")
    return l, noise, cap, ratio
