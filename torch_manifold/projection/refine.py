"""Exact refinement of approximate manifold points with the task's own Gauss-Newton iteration."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import ManifoldTypeError
from ..sampling.linalg import damped_step
from ..tasks.base import TaskMap
from ..validation import as_batch, check_positive

Tensor = torch.Tensor


@dataclass
class RefineResult:
    """Output of :func:`refine_to_task`.

    Attributes:
        q: ``(B, n)`` refined configurations (in the caller's dtype).
        residual: ``(B, m)`` task residual at ``q``.
        residual_norm: ``(B,)`` Euclidean norm of ``residual``.
        converged: ``(B,)`` bool, ``residual_norm <= tol``.
        iterations: number of Gauss-Newton iterations run (for the slowest row).
    """

    q: Tensor
    residual: Tensor
    residual_norm: Tensor
    converged: Tensor
    iterations: int


def refine_to_task(
    task: TaskMap,
    target: Tensor,
    q: Tensor,
    tol: float = 1e-10,
    max_iterations: int = 30,
    damping: float = 1e-12,
) -> RefineResult:
    """Drive ``q: (B, n)`` onto ``f(q) = target`` with batched, safeguarded Gauss-Newton.

    Each iteration takes the minimum-norm step ``dq = -J^T (J J^T + lambda I)^{-1} r`` (so a point that
    is already close to the manifold moves as little as possible, staying near where the field put it),
    with ``lambda = damping + |r|^2`` (error-proportional Levenberg-Marquardt damping). A step that does
    not reduce ``|r|`` is halved (per row) instead of being taken. Rows stop once ``|r| <= tol``; only
    the rows still above ``tol`` are evaluated in each iteration.

    Runs in the task's dtype (float64 by default; ``tol`` near 1e-10 needs it) without autograd: this
    is a post-processing of the field's answer, not part of the differentiable projection.

    Args:
        task: the task map defining the manifold.
        target: ``(value_dim,)`` or ``(B, value_dim)``.
        q: ``(B, n)`` or ``(n,)`` starting configurations.
        tol: residual norm at which a row is done.
        max_iterations: iteration cap.
        damping: constant part of the Levenberg-Marquardt damping.
    """
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    tol = check_positive(tol, "tol")
    q_in, single = as_batch(q, task.n)
    out_dtype = q_in.dtype
    with torch.no_grad():
        x = q_in.detach().to(device=task.device, dtype=task.dtype).clone()
        tgt = task.check_target(target, x.shape[0])
        r, J = task.linearize(x, tgt)
        rn = r.norm(dim=-1)
        scale = torch.ones_like(rn)
        # active set: only rows above tol are iterated (a few slow rows do not make the batch pay)
        idx = torch.nonzero(rn > tol).reshape(-1)
        it = 0
        while idx.numel() > 0 and it < max_iterations:
            it += 1
            xa, ra, Ja, rna, sa = x[idx], r[idx], J[idx], rn[idx], scale[idx]
            ta = tgt if tgt.shape[0] == 1 else tgt[idx]
            x_try = xa + sa.unsqueeze(-1) * damped_step(Ja, ra, mu=1.0, min_damping=damping)
            r_try, J_try = task.linearize(x_try, ta)
            rn_try = r_try.norm(dim=-1)
            ok = torch.isfinite(rn_try) & (rn_try < rna)
            x[idx] = torch.where(ok.unsqueeze(-1), x_try, xa)
            r[idx] = torch.where(ok.unsqueeze(-1), r_try, ra)
            J[idx] = torch.where(ok.view(-1, 1, 1), J_try, Ja)
            rn[idx] = torch.where(ok, rn_try, rna)
            scale[idx] = torch.where(ok, torch.clamp(sa * 2.0, max=1.0), sa * 0.5)
            idx = idx[rn[idx] > tol]
        x = x.to(out_dtype)
        conv = rn <= tol
    if single:
        return RefineResult(x[0], r[0], rn[0], conv[0], it)
    return RefineResult(x, r, rn, conv, it)
