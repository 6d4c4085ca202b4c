"""What a query of a fitted :class:`~torch_manifold.gp.ManifoldGP` needs, built once per dtype and device.

A :class:`QueryPlan` bundles the sample constants of the field (and of the two-scale second field) cast to
the computation dtype, the centre of the features, the inversion rule with its guards and the feature clamp.
The model caches one plan per ``(dtype, device)`` and rebuilds it when its buffers change. A float64 CPU plan
of a small model also carries the arrays of the compiled small-batch path (:mod:`.compiled_field`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import torch

from ..errors import ManifoldError, NotFittedError
from .compiled_field import CompiledField, compiled_field
from .distance import DistanceRule
from .evaluation import SampleConstants, make_constants
from .kernels import SEKernel

if TYPE_CHECKING:
    from .model import ManifoldGP

Tensor = torch.Tensor

#: sample count from which batched queries use the k-d leaf index (exact to round-off up to the cap).
LOCAL_QUERY_MIN_SAMPLES = 1024

_LOW_PRECISION = (torch.float16, torch.bfloat16)


class QueryPlan(NamedTuple):
    """Sample constants of the field (``c``) and of the two-scale second field (``c2``), ``center (D,)``, the
    inversion ``rule``, the feature clamp ``[neg_bound, bound]`` (0-d) and the ``kernel``, all in one
    computation dtype/device; ``compiled``: the same constants for the compiled kernels, or ``None``."""

    c: SampleConstants
    c2: SampleConstants | None
    center: Tensor
    rule: DistanceRule
    bound: Tensor
    neg_bound: Tensor
    kernel: SEKernel
    compiled: CompiledField | None = None


def compute_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype a query of ``dtype`` is computed in: float32 for float16/bfloat16, else ``dtype``."""
    return torch.float32 if dtype in _LOW_PRECISION else dtype


def feature_bound(gp: ManifoldGP) -> float:
    """Queries' centred features are clamped to ``[-bound, bound]``: farther than twice the cap (plus four
    length-scales) beyond every sample, where values are already at the far-field floor, and small enough that
    ``|e|^2`` cannot overflow (finite extremes such as ``3e38`` in float32 stay finite)."""
    reach = float(gp.max_distance) + 2.0 * gp.lengthscale * max(1.0, float(gp.scale_ratio))
    return float(gp.X.abs().max()) + 2.0 * reach


def distance_rule(gp: ManifoldGP, dtype: torch.dtype, device: torch.device) -> DistanceRule:
    """The model's inversion rule (single- or two-scale) with its constants in ``dtype`` on ``device``."""
    cap = float(gp.max_distance)
    if gp.two_scale:
        return DistanceRule.two_scale(gp.lengthscale, gp.lengthscale * float(gp.scale_ratio), cap, dtype, device)
    return DistanceRule.single(gp.lengthscale, cap, dtype, device)


def _sample_constants(gp: ManifoldGP, alpha: Tensor, lengthscale: float, dtype: torch.dtype) -> SampleConstants:
    N = gp.X.shape[0]
    local = None
    if gp.local_queries and N >= LOCAL_QUERY_MIN_SAMPLES:
        local = float(gp.max_distance) * (lengthscale / gp.lengthscale) + 2.0 * lengthscale
    chunk = max(1, gp.chunk_elements // max(1, N))
    return make_constants(gp.X.double(), gp.x_sq.double(), alpha.double(), 1.0 / lengthscale**2, chunk, dtype, local)


def build_plan(gp: ManifoldGP, dtype: torch.dtype, device: torch.device) -> QueryPlan:
    """The :class:`QueryPlan` of a fitted ``gp`` for queries computed in ``dtype`` on ``device``."""
    c = _sample_constants(gp, gp.alpha, gp.lengthscale, dtype)
    c2 = None
    if gp.two_scale:
        c2 = _sample_constants(gp, gp.alpha2, gp.lengthscale * float(gp.scale_ratio), dtype)
    bound = torch.tensor(feature_bound(gp), dtype=dtype, device=device)
    plan = QueryPlan(c, c2, gp.center.to(dtype), distance_rule(gp, dtype, device), bound, -bound, gp.kernel)
    return plan._replace(compiled=compiled_field(plan, gp.L))


#: query plans a model keeps (one per dtype and device; rebuilt when its buffers change).
MAX_CACHED_PLANS = 8


def cached_plan(gp: ManifoldGP, dtype: torch.dtype, device: torch.device) -> QueryPlan:
    """The model's cached :class:`QueryPlan` for queries computed in ``dtype`` on ``device``, built on first use and
    again after its buffers change (the key holds their data pointer and versions); refuses an unfitted model and a
    ``device`` other than the model's."""
    buffers: dict[str, Any] = gp._buffers  # direct dict reads: this runs on every query
    X = buffers["X"]
    key = (dtype, device, X.data_ptr(), X._version, buffers["alpha"]._version, buffers["max_distance"]._version)
    plan = gp._cache.get(key)
    if plan is not None:
        return plan
    if not gp.is_fitted:
        raise NotFittedError("ManifoldGP is not fitted: build it with ManifoldGP.fit(samples)")
    if device != X.device:
        raise ManifoldError(f"q is on {device} but the model is on {X.device}; move one with .to()")
    plan = build_plan(gp, dtype, device)
    if len(gp._cache) > MAX_CACHED_PLANS:
        gp._cache.clear()
    gp._cache[key] = plan
    return plan
