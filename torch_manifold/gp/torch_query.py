"""The torch path of a :class:`~torch_manifold.gp.ManifoldGP` query, the reference of every other path.

Given a :class:`~torch_manifold.gp.plan.QueryPlan` in the query's computation dtype: the centred, clamped features
(:func:`centred_features`), the kernel sums with or without autograd (:func:`phi_and_gradient`, through
:class:`~torch_manifold.gp.evaluation.PhiAndGradient` where ``e`` carries a graph, so ``torch.func`` works), the
whole answer of one or two fields and the inversion (:func:`field_answer`), and the matrix-vector latency path of
one ``(n,)`` configuration (:func:`single_query`). The compiled small-batch path (:mod:`.compiled_field`) is held
equal to these.
"""
from __future__ import annotations

import math

import torch

from ..errors import ManifoldError
from ..field import FieldQuery
from .distance import Inversion, invert
from .evaluation import PhiAndGradient, SampleConstants, phi_and_grad, phi_and_grad_single
from .kernels import SEKernel
from .plan import QueryPlan

Tensor = torch.Tensor


def centred_features(q: Tensor, plan: QueryPlan) -> Tensor:
    """Centred, clamped kernel features of ``q: (..., n)``: ``(..., D)``."""
    return torch.clamp(plan.kernel.features(q) - plan.center, plan.neg_bound, plan.bound)


def phi_and_gradient(
    kernel: SEKernel, q: Tensor, e: Tensor, c: SampleConstants, need_grad: bool
) -> tuple[Tensor, Tensor | None]:
    """``phi (B,)`` and ``grad_q phi (B, n)`` of one field at centred features ``e (B, D)``; autograd-aware."""
    if torch.is_grad_enabled() and e.requires_grad:  # torch.func.grad/jacrev too
        phi, ge = PhiAndGradient.apply(e, c)
    else:
        phi, ge = phi_and_grad(e, c, need_grad)
    return phi, (None if ge is None else kernel.pullback(q, ge))


def field_answer(plan: QueryPlan, q: Tensor, need_grad: bool) -> tuple[Tensor, Tensor | None, Inversion, Tensor | None]:
    """``phi (B,), grad phi (B, n), the inversion, grad phi_2`` for validated ``q: (B, n)`` in the plan's dtype."""
    e = centred_features(q, plan)
    phi, grad = phi_and_gradient(plan.kernel, q, e, plan.c, need_grad)
    if plan.c2 is None:
        return phi, grad, invert(plan.rule, phi), None
    phi2, grad2 = phi_and_gradient(plan.kernel, q, e, plan.c2, need_grad)
    return phi, grad, invert(plan.rule, phi, phi2), grad2


def single_query(plan: QueryPlan, q: Tensor) -> FieldQuery:
    """Latency path for one ``(n,)`` float32/float64 query without autograd: the same features, sums and
    :func:`~torch_manifold.gp.distance.invert` as the batched path, with matrix-vector kernels (0-d and ``(n,)``
    answers)."""
    kernel = plan.kernel
    if q.shape[0] != kernel.n:
        raise ManifoldError(f"q must have {kernel.n} columns (configuration dimension), got shape {tuple(q.shape)}")
    if not math.isfinite(float(q.sum())) and not bool(torch.isfinite(q).all()):  # a sum can overflow
        raise ManifoldError("q contains NaN or inf")
    e = torch.clamp(kernel.features(q) - plan.center, plan.neg_bound, plan.bound)
    phi, ge = phi_and_grad_single(e, plan.c)
    grad = kernel.pullback(q, ge)
    if plan.c2 is None:
        inv, grad2 = invert(plan.rule, phi), None
    else:
        phi2, ge2 = phi_and_grad_single(e, plan.c2)
        inv, grad2 = invert(plan.rule, phi, phi2), kernel.pullback(q, ge2)
    return FieldQuery(phi, inv.distance, grad, inv.gradient(grad, grad2))
