"""Batched, chunked evaluation of ``phi(e) = sum_i alpha_i k(x_i, e)`` and its derivatives.

All functions work on *centred features* ``e: (B, D)`` (see :class:`~torch_manifold.gp.kernels.SEKernel`)
and a :class:`FieldConstants` bundle cast to the query's dtype. ``phi`` and ``grad phi`` come out of one
pass with two matmuls over the ``(B, N)`` kernel block:

* ``arg = [e, |e|^2, 1] @ [X / l^2, -1 / (2 l^2), -|x|^2 / (2 l^2)]^T`` (the ``|x|^2 + |e|^2 - 2 x.e``
  expansion folded into one GEMM), ``k = exp(arg)``;
* ``[s, phi] = k @ [alpha * X / l^2, alpha]``, ``grad = s - phi e / l^2`` (paper eq. for ``grad phi``:
  ``sum_i alpha_i k_i (x_i - q) / l^2``).

:class:`FieldFunction` is the autograd node: its first backward reuses the gradient computed in the
forward pass (no second pass over the samples) and Hessian-vector products use the closed form
``H v = ((ka * S) @ X - sum(ka * S) e) / l^4 - phi v / l^2`` with ``S_bi = (x_i - e_b) . v_b``; with
``create_graph=True`` it recomputes through plain differentiable ops, so any order is exact.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

Tensor = torch.Tensor


class FieldConstants(NamedTuple):
    """Sample data in one dtype/device: ``X (N, D)`` centred features, ``Xs = X / l^2``,
    ``bias = -|x|^2 / (2 l^2)  (N,)``, ``alpha (N,)``, ``il2 = 1 / l^2``, ``chunk`` rows per block,
    ``arg_min``: exponents are clamped to ``[arg_min, 0]`` so that ``exp`` never returns a subnormal
    (subnormal arithmetic is ~10x slower on CPUs; the clamped tail, ``< 1e-34``, is negligible)."""

    X: Tensor
    Xs: Tensor
    bias: Tensor
    alpha: Tensor
    il2: float
    chunk: int
    arg_min: float = -690.0
    lhs: Tensor | None = None  # (D + 2, N): [X / l^2, -1 / (2 l^2), bias]^T
    rhs: Tensor | None = None  # (N, D + 1): [alpha X / l^2, alpha]


def make_constants(X: Tensor, x_sq: Tensor, alpha: Tensor, il2: float, chunk: int, dtype: torch.dtype) -> FieldConstants:
    """Build :class:`FieldConstants` in ``dtype`` from float64 ``X (N, D)``, ``x_sq (N,)``, ``alpha (N,)``."""
    import math

    Xs = X * il2
    bias = x_sq * (-0.5 * il2)
    lhs = torch.cat((Xs, torch.full_like(bias, -0.5 * il2).unsqueeze(1), bias.unsqueeze(1)), 1).t()
    rhs = torch.cat((Xs * alpha.unsqueeze(1), alpha.unsqueeze(1)), 1)
    cast = lambda t: t.to(dtype).contiguous()  # noqa: E731
    return FieldConstants(
        X=cast(X), Xs=cast(Xs), bias=cast(bias), alpha=cast(alpha), il2=il2, chunk=chunk,
        arg_min=math.log(torch.finfo(dtype).tiny) + 12.0, lhs=cast(lhs), rhs=cast(rhs),
    )


def _kernel_block(e: Tensor, c: FieldConstants) -> Tensor:
    """``k(e, X): (b, N)``, fused: one GEMM, clamp (no subnormals), exp."""
    aug = torch.cat((e, (e * e).sum(-1, keepdim=True), torch.ones_like(e[:, :1])), 1)
    return torch.mm(aug, c.lhs).clamp_(c.arg_min, 0.0).exp_()


def _weighted_kernel(e: Tensor, c: FieldConstants) -> Tensor:
    """``ka = alpha * k(e, X): (b, N)`` for one chunk, fused in place."""
    arg = torch.addmm(c.bias.unsqueeze(0), e, c.Xs.transpose(0, 1))
    arg.sub_((e * e).sum(-1, keepdim=True), alpha=0.5 * c.il2)
    return arg.clamp_(c.arg_min, 0.0).exp_().mul_(c.alpha)


def phi_and_grad(e: Tensor, c: FieldConstants, need_grad: bool = True) -> tuple[Tensor, Tensor | None]:
    """``phi (B,)`` and ``grad_e phi (B, D)`` (or ``None``) without autograd, chunked over rows."""
    B = e.shape[0]
    if B <= c.chunk:
        k = _kernel_block(e, c)
        if not need_grad:
            return torch.mv(k, c.alpha), None
        out = torch.mm(k, c.rhs)
        phi = out[:, -1]
        grad = torch.add(out[:, :-1], e * phi.unsqueeze(-1), alpha=-c.il2)
        return phi, grad
    phis, grads = [], []
    for s in range(0, B, c.chunk):
        p, g = phi_and_grad(e[s:s + c.chunk], c, need_grad)
        phis.append(p)
        grads.append(g)
    return torch.cat(phis), (torch.cat(grads) if need_grad else None)


def hessian_vector(e: Tensor, v: Tensor, c: FieldConstants) -> Tensor:
    """``H(e) v: (B, D)`` for ``v: (B, D)`` without autograd, chunked."""
    out = []
    for s in range(0, e.shape[0], c.chunk):
        eb, vb = e[s:s + c.chunk], v[s:s + c.chunk]
        ka = _weighted_kernel(eb, c)
        phi = ka.sum(-1, keepdim=True)
        S = (vb @ c.X.transpose(0, 1)).sub_((eb * vb).sum(-1, keepdim=True))
        kaS = ka.mul_(S)
        hv = (kaS @ c.X - kaS.sum(-1, keepdim=True) * eb) * (c.il2 * c.il2) - phi * vb * c.il2
        out.append(hv)
    return torch.cat(out)


def _reference(e: Tensor, c: FieldConstants) -> tuple[Tensor, Tensor]:
    """Plain differentiable ops (used for higher-order derivatives); no in-place ops on the graph."""
    arg = c.bias.unsqueeze(0) + e @ c.Xs.transpose(0, 1) - 0.5 * c.il2 * (e * e).sum(-1, keepdim=True)
    ka = torch.exp(torch.clamp(arg, c.arg_min, 0.0)) * c.alpha
    phi = ka.sum(-1)
    grad = ka @ c.Xs - c.il2 * e * phi.unsqueeze(-1)
    return phi, grad


def _reference_hvp(e: Tensor, v: Tensor, c: FieldConstants) -> Tensor:
    arg = c.bias.unsqueeze(0) + e @ c.Xs.transpose(0, 1) - 0.5 * c.il2 * (e * e).sum(-1, keepdim=True)
    ka = torch.exp(torch.clamp(arg, c.arg_min, 0.0)) * c.alpha
    phi = ka.sum(-1, keepdim=True)
    S = v @ c.X.transpose(0, 1) - (e * v).sum(-1, keepdim=True)
    kaS = ka * S
    return (kaS @ c.X - kaS.sum(-1, keepdim=True) * e) * (c.il2 * c.il2) - phi * v * c.il2


class FieldFunction(torch.autograd.Function):
    """``(phi, grad_e phi) = FieldFunction.apply(e, c)``, differentiable in ``e`` to any order."""

    @staticmethod
    def forward(ctx, e: Tensor, c: FieldConstants):  # type: ignore[override]
        phi, grad = phi_and_grad(e, c, True)
        ctx.c = c
        ctx.save_for_backward(e, grad)
        ctx.set_materialize_grads(False)
        return phi, grad

    @staticmethod
    def backward(ctx, gphi: Tensor | None, ggrad: Tensor | None):  # type: ignore[override]
        e, grad = ctx.saved_tensors
        c = ctx.c
        if torch.is_grad_enabled():  # create_graph: differentiable recomputation
            out = None
            if gphi is not None:
                out = gphi.unsqueeze(-1) * _reference(e, c)[1]
            if ggrad is not None:
                hv = _reference_hvp(e, ggrad, c)
                out = hv if out is None else out + hv
            return out, None
        out = None
        if gphi is not None:
            out = gphi.unsqueeze(-1) * grad
        if ggrad is not None:
            hv = hessian_vector(e, ggrad, c)
            out = hv if out is None else out + hv
        return out, None
