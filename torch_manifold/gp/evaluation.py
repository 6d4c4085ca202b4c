"""Batched, chunked evaluation of ``phi(e) = sum_i alpha_i k(x_i, e)`` and its derivatives.

All functions work on *centred features* ``e: (B, D)`` (see :class:`~torch_manifold.gp.kernels.SEKernel`)
and a :class:`SampleConstants` bundle cast to the computation dtype. ``phi`` and ``grad phi`` come out of
one pass with two matmuls over the ``(B, N)`` kernel block:

* ``arg = [e, |e|^2, 1] @ [X / l^2, -1 / (2 l^2), -|x|^2 / (2 l^2)]^T`` (the ``|x|^2 + |e|^2 - 2 x.e``
  expansion folded into one GEMM), ``k = exp(arg)``;
* ``[s, phi] = k @ [alpha * X / l^2, alpha]``, ``grad = s - phi e / l^2`` (paper eq. for ``grad phi``:
  ``sum_i alpha_i k_i (x_i - q) / l^2``).

:class:`PhiAndGradient` is the autograd node (``setup_context`` style, so ``torch.func.grad``, ``jacrev`` and
``vmap`` work through it): its first backward reuses the gradient computed in the forward pass (no second
pass over the samples) and Hessian-vector products use the closed form
``H v = ((ka * S) @ X - sum(ka * S) e) / l^4 - phi v / l^2`` with ``S_bi = (x_i - e_b) . v_b``; with
``create_graph=True`` (which ``torch.func``'s transforms use) it recomputes through plain out-of-place ops
(:func:`reference_phi_and_grad`, :func:`reference_hessian_vector`, the twins of the fast kernels), so any
order is exact.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import torch

Tensor = torch.Tensor

#: batch size from which a :class:`LeafIndex` (when present) is used.
LOCAL_QUERY_MIN_BATCH = 64


def transforms_active() -> bool:
    """Whether a ``torch.func`` transform (grad, vmap, jacrev, ...) is tracing the current call."""
    active = getattr(torch._C, "_are_functorch_transforms_active", None)
    return bool(active()) if active is not None else False


class SampleConstants(NamedTuple):
    """Sample data in one dtype/device.

    ``X (N, D)`` centred features, ``Xs = X / l^2``, ``bias = -|x|^2 / (2 l^2)  (N,)``, ``alpha (N,)``,
    ``il2 = 1 / l^2``, ``chunk`` rows per block, ``arg_min``: exponents are clamped to ``[arg_min, 0]`` so
    that ``exp`` never returns a subnormal (subnormal arithmetic is much slower on CPUs; the clamped tail is
    below ``1e-30``), ``lhs (D + 2, N) = [X / l^2, -1 / (2 l^2), bias]^T``, ``rhs (N, D + 1) = [alpha X / l^2,
    alpha]``, ``lhs_t``, ``rhs_t`` their transposed views (the single-query kernel), ``one (1,)``, ``leaves``: a
    :class:`LeafIndex` for local batched queries (or ``None``).
    """

    X: Tensor
    Xs: Tensor
    bias: Tensor
    alpha: Tensor
    il2: float
    chunk: int
    arg_min: float
    lhs: Tensor
    rhs: Tensor
    lhs_t: Tensor
    rhs_t: Tensor
    one: Tensor
    leaves: LeafIndex | None = None


class LeafIndex:
    """k-d leaves of the samples for *local* queries: each group of queries that shares a nearest leaf
    only meets the samples of leaves whose bounding box is within ``radius`` of the group's box.

    Kernel values dropped are ``< exp(-radius^2 / (2 l^2))`` each; with ``radius = max_distance + 2 l``
    this is below ``phi_floor * exp(-2)``, so values, gradients and distances agree with the dense sum to
    round-off up to the distance cap.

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

    def candidates(self, lo: Tensor, hi: Tensor) -> Tensor:
        """Sample positions (leaf order) of the leaves within ``radius`` of the box ``[lo, hi]``."""
        gap = (self.lo - hi).clamp_min(0) + (lo - self.hi).clamp_min(0)
        near = ((gap * gap).sum(-1) <= self.radius**2).nonzero().reshape(-1).tolist()
        dev = self.lhs.device
        return torch.cat([torch.arange(self.starts[i], self.ends[i], device=dev) for i in near])


def make_constants(
    X: Tensor, x_sq: Tensor, alpha: Tensor, il2: float, chunk: int, dtype: torch.dtype,
    local_radius: float | None = None,
) -> SampleConstants:
    """:class:`SampleConstants` in ``dtype`` from float64 ``X (N, D)``, ``x_sq (N,)``, ``alpha (N,)``;
    with ``local_radius`` a :class:`LeafIndex` for local batched queries."""
    Xs = X * il2
    bias = x_sq * (-0.5 * il2)
    lhs = torch.cat((Xs, torch.full_like(bias, -0.5 * il2).unsqueeze(1), bias.unsqueeze(1)), 1).t()
    rhs = torch.cat((Xs * alpha.unsqueeze(1), alpha.unsqueeze(1)), 1)

    def cast(t: Tensor) -> Tensor:
        return t.to(dtype).contiguous()

    lhs_c, rhs_c = cast(lhs), cast(rhs)
    index = LeafIndex(X, lhs_c, rhs_c, local_radius) if local_radius is not None else None
    return SampleConstants(
        X=cast(X), Xs=cast(Xs), bias=cast(bias), alpha=cast(alpha), il2=il2, chunk=chunk,
        arg_min=math.log(torch.finfo(dtype).tiny) + 12.0, lhs=lhs_c, rhs=rhs_c, lhs_t=lhs_c.t(), rhs_t=rhs_c.t(),
        one=torch.ones(1, dtype=dtype, device=X.device), leaves=index,
    )


def _kernel_block(e: Tensor, c: SampleConstants) -> Tensor:
    """``k(e, X): (b, N)``, fused: one GEMM, clamp (no subnormals), exp."""
    aug = torch.cat((e, (e * e).sum(-1, keepdim=True), torch.ones_like(e[:, :1])), 1)
    arg = torch.mm(aug, c.lhs)
    if transforms_active():  # vmap has batching rules for the one-sided in-place clamps only
        return arg.clamp_min_(c.arg_min).clamp_max_(0.0).exp_()
    return arg.clamp_(c.arg_min, 0.0).exp_()


def _phi_and_grad_block(e: Tensor, c: SampleConstants, need_grad: bool) -> tuple[Tensor, Tensor | None]:
    k = _kernel_block(e, c)
    if not need_grad:
        return torch.mv(k, c.alpha), None
    out = torch.mm(k, c.rhs)
    phi = out[:, -1]
    return phi, torch.add(out[:, :-1], e * phi.unsqueeze(-1), alpha=-c.il2)


def _local_phi_and_grad(e: Tensor, c: SampleConstants, need_grad: bool) -> tuple[Tensor, Tensor | None]:
    """Queries grouped by nearest leaf centre, each group evaluated against its neighbouring leaves only."""
    idx = c.leaves
    assert idx is not None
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
            out = torch.mm(torch.mm(aug, lhs).clamp_(c.arg_min, 0.0).exp_(), rhs)
            r = rows[s:s + step]
            phi[r] = out[:, -1]
            if grad is not None:
                grad[r] = torch.add(out[:, :-1], eb * out[:, -1:], alpha=-c.il2)
    return phi, grad


def phi_and_grad(e: Tensor, c: SampleConstants, need_grad: bool = True) -> tuple[Tensor, Tensor | None]:
    """``phi (B,)`` and ``grad_e phi (B, D)`` (or ``None``) without autograd, chunked over rows."""
    B = e.shape[0]
    if c.leaves is not None and B >= LOCAL_QUERY_MIN_BATCH and not transforms_active():
        return _local_phi_and_grad(e, c, need_grad)
    if B <= c.chunk:
        return _phi_and_grad_block(e, c, need_grad)
    parts = [_phi_and_grad_block(e[s:s + c.chunk], c, need_grad) for s in range(0, B, c.chunk)]
    phi = torch.cat([p for p, _ in parts])
    return phi, (torch.cat([g for _, g in parts if g is not None]) if need_grad else None)


def phi_and_grad_single(e: Tensor, c: SampleConstants) -> tuple[Tensor, Tensor]:
    """Latency kernel for one centred feature vector ``e: (D,)``: ``phi ()`` and ``grad_e phi (D,)``.

    The same sums as :func:`phi_and_grad` with matrix-vector products (fewest ops for ``B = 1``)."""
    aug = torch.cat((e, torch.dot(e, e).reshape(1), c.one))
    k = torch.mv(c.lhs_t, aug).clamp_(c.arg_min, 0.0).exp_()
    out = torch.mv(c.rhs_t, k)
    phi = out[-1]
    return phi, torch.addcmul(out[:-1], e, phi, value=-c.il2)


def hessian_vector(e: Tensor, v: Tensor, c: SampleConstants) -> Tensor:
    """``H(e) v: (B, D)`` for ``v: (B, D)`` without autograd, chunked (in-place fused)."""
    out = []
    for s in range(0, e.shape[0], c.chunk):
        eb, vb = e[s:s + c.chunk], v[s:s + c.chunk]
        ka = _kernel_block(eb, c).mul_(c.alpha)
        phi = ka.sum(-1, keepdim=True)
        S = (vb @ c.X.transpose(0, 1)).sub_((eb * vb).sum(-1, keepdim=True))
        kaS = ka.mul_(S)
        out.append((kaS @ c.X - kaS.sum(-1, keepdim=True) * eb) * (c.il2 * c.il2) - phi * vb * c.il2)
    return torch.cat(out) if out else torch.zeros_like(e)


def _reference_weighted_kernel(e: Tensor, c: SampleConstants) -> Tensor:
    arg = c.bias.unsqueeze(0) + e @ c.Xs.transpose(0, 1) - 0.5 * c.il2 * (e * e).sum(-1, keepdim=True)
    return torch.exp(torch.clamp(arg, c.arg_min, 0.0)) * c.alpha


def reference_phi_and_grad(e: Tensor, c: SampleConstants) -> tuple[Tensor, Tensor]:
    """Plain differentiable twin of :func:`phi_and_grad` (no in-place ops, no chunks, no index)."""
    ka = _reference_weighted_kernel(e, c)
    phi = ka.sum(-1)
    return phi, ka @ c.Xs - c.il2 * e * phi.unsqueeze(-1)


def reference_hessian_vector(e: Tensor, v: Tensor, c: SampleConstants) -> Tensor:
    """Plain differentiable twin of :func:`hessian_vector`."""
    ka = _reference_weighted_kernel(e, c)
    phi = ka.sum(-1, keepdim=True)
    S = v @ c.X.transpose(0, 1) - (e * v).sum(-1, keepdim=True)
    kaS = ka * S
    return (kaS @ c.X - kaS.sum(-1, keepdim=True) * e) * (c.il2 * c.il2) - phi * v * c.il2


class PhiAndGradient(torch.autograd.Function):
    """``(phi, grad_e phi) = PhiAndGradient.apply(e, c)``, differentiable in ``e`` to any order.

    ``e: (B, D)`` centred features, ``c``: :class:`SampleConstants` -> ``phi (B,)``, ``grad (B, D)``.
    """

    generate_vmap_rule = True

    @staticmethod
    def forward(e: Tensor, c: SampleConstants) -> tuple[Tensor, Tensor]:
        phi, grad = phi_and_grad(e, c, True)
        assert grad is not None
        return phi, grad

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Any, ...], output: tuple[Tensor, Tensor]) -> None:
        e, c = inputs
        ctx.c = c
        ctx.save_for_backward(e, output[1])
        ctx.set_materialize_grads(False)

    @staticmethod
    def backward(ctx: Any, gphi: Tensor | None, ggrad: Tensor | None) -> tuple[Tensor | None, None]:
        e, grad = ctx.saved_tensors
        c = ctx.c
        plain = torch.is_grad_enabled()  # create_graph (torch.func's vjp included): differentiable out-of-place ops
        out = None
        if gphi is not None:
            out = gphi.unsqueeze(-1) * (reference_phi_and_grad(e, c)[1] if plain else grad)
        if ggrad is not None:
            hv = reference_hessian_vector(e, ggrad, c) if plain else hessian_vector(e, ggrad, c)
            out = hv if out is None else out + hv
        return out, None
