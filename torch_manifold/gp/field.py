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
    index: "LeafIndex | None" = None  # spatial index for large N (local queries)


class LeafIndex:
    """k-d leaves of the samples for *local* queries: each group of queries that shares a nearest leaf
    only meets the samples of leaves whose bounding box is within ``radius`` of the group's box.

    Kernel values dropped are ``< exp(-radius^2 / (2 l^2))`` each; with ``radius = max_distance + 2 l``
    this is below ``phi_floor * exp(-2)`` (``exp(-50)`` by default), so values, gradients and distances
    agree with the dense sum to round-off up to the distance cap.

    ``lhs (D + 2, N)`` and ``rhs (N, D + 1)`` are stored in leaf order; ``centers (C, D)``, ``lo, hi (C, D)``.
    """

    def __init__(self, X: Tensor, lhs: Tensor, rhs: Tensor, radius: float, leaf_size: int = 256) -> None:
        from .sparse import kd_leaves

        perm, ranges = kd_leaves(X, leaf_size)
        Xp = X[perm]
        self.lhs = lhs[:, perm].contiguous()
        self.rhs = rhs[perm].contiguous()
        self.starts = [a for a, _ in ranges]
        self.ends = [b for _, b in ranges]
        self.lo = torch.stack([Xp[a:b].min(0).values for a, b in ranges]).to(lhs.dtype)
        self.hi = torch.stack([Xp[a:b].max(0).values for a, b in ranges]).to(lhs.dtype)
        self.centers = 0.5 * (self.lo + self.hi)
        self.radius = float(radius)

    def to(self, device: torch.device) -> "LeafIndex":
        for name in ("lhs", "rhs", "lo", "hi", "centers"):
            setattr(self, name, getattr(self, name).to(device))
        return self

    def candidates(self, lo: Tensor, hi: Tensor) -> Tensor:
        """Sample positions (leaf order) of the leaves within ``radius`` of the box ``[lo, hi]``."""
        gap = (self.lo - hi).clamp_min(0) + (lo - self.hi).clamp_min(0)
        near = ((gap * gap).sum(-1) <= self.radius**2).nonzero().reshape(-1).tolist()
        dev = self.lhs.device
        return torch.cat([torch.arange(self.starts[i], self.ends[i], device=dev) for i in near])


def _local_phi_and_grad(e: Tensor, c: FieldConstants, need_grad: bool) -> tuple[Tensor, Tensor | None]:
    idx = c.index
    # group queries by nearest leaf centre, then evaluate each group against its neighbouring leaves only
    d2 = (e * e).sum(-1, keepdim=True) - 2.0 * e @ idx.centers.t() + (idx.centers * idx.centers).sum(-1)
    label = d2.argmin(-1)
    order = torch.argsort(label)
    counts = torch.bincount(label, minlength=idx.centers.shape[0]).tolist()
    phi = e.new_empty(e.shape[0])
    grad = e.new_empty(e.shape) if need_grad else None
    start = 0
    for cnt in counts:
        if cnt == 0:
            continue
        rows = order[start:start + cnt]
        start += cnt
        eg = e[rows]
        cand = idx.candidates(eg.min(0).values, eg.max(0).values)
        lhs, rhs = idx.lhs[:, cand], idx.rhs[cand]
        step = max(1, c.chunk * max(1, c.X.shape[0]) // max(1, cand.numel()))
        for s in range(0, cnt, step):
            eb = eg[s:s + step]
            aug = torch.cat((eb, (eb * eb).sum(-1, keepdim=True), torch.ones_like(eb[:, :1])), 1)
            k = torch.mm(aug, lhs).clamp_(c.arg_min, 0.0).exp_()
            out = torch.mm(k, rhs)
            r = rows[s:s + step]
            phi[r] = out[:, -1]
            if need_grad:
                grad[r] = torch.add(out[:, :-1], eb * out[:, -1:], alpha=-c.il2)
    return phi, grad


def make_constants(
    X: Tensor, x_sq: Tensor, alpha: Tensor, il2: float, chunk: int, dtype: torch.dtype, local_radius: float | None = None
) -> FieldConstants:
    """Build :class:`FieldConstants` in ``dtype`` from float64 ``X (N, D)``, ``x_sq (N,)``, ``alpha (N,)``;
    with ``local_radius`` a :class:`LeafIndex` for local batched queries."""
    import math

    Xs = X * il2
    bias = x_sq * (-0.5 * il2)
    lhs = torch.cat((Xs, torch.full_like(bias, -0.5 * il2).unsqueeze(1), bias.unsqueeze(1)), 1).t()
    rhs = torch.cat((Xs * alpha.unsqueeze(1), alpha.unsqueeze(1)), 1)
    cast = lambda t: t.to(dtype).contiguous()  # noqa: E731
    lhs_c, rhs_c = cast(lhs), cast(rhs)
    index = LeafIndex(X, lhs_c, rhs_c, local_radius) if local_radius is not None else None
    return FieldConstants(
        X=cast(X), Xs=cast(Xs), bias=cast(bias), alpha=cast(alpha), il2=il2, chunk=chunk,
        arg_min=math.log(torch.finfo(dtype).tiny) + 12.0, lhs=lhs_c, rhs=rhs_c, index=index,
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
    if c.index is not None and B >= 64:
        return _local_phi_and_grad(e, c, need_grad)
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
