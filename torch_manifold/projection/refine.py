"""Exact refinement of approximate manifold points with the task's own Gauss-Newton iteration (the shared solver)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..arrays import kernel_for
from ..errors import ManifoldTypeError
from ..field import check_device
from ..solvers import DampedStep, solve
from ..tasks.base import TaskMap
from ..validation import as_batch, check_positive
from .compat import renamed_argument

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
    damping_floor: float = 1e-12,
    *,
    damping: float | None = None,
) -> RefineResult:
    """Drive ``q: (B, n)`` onto ``f(q) = target`` with batched, safeguarded Gauss-Newton.

    Each iteration takes the minimum-norm step ``dq = -J^T (J J^T + lambda I)^{-1} r`` (so a point that
    is already close to the manifold moves as little as possible, staying near where the field put it),
    with ``lambda = damping_floor + |r|^2`` (error-proportional Levenberg-Marquardt damping). A step that
    does not reduce ``|r|`` is halved (per row) instead of being taken. Rows stop once ``|r| <= tol``; only
    the rows still above ``tol`` are evaluated in each iteration. This is the library's one solver
    (:func:`torch_manifold.solvers.solve`, rule ``"halving"``, active set), on the task's kernel
    (:func:`torch_manifold.arrays.kernel_for`: numpy arrays for a CPU float64 task with a numpy kernel).

    Runs in the task's dtype (float64 by default; ``tol`` near 1e-10 needs it) without autograd: this
    is a post-processing of the field's answer, not part of the differentiable projection. The result
    comes back in ``q``'s floating dtype (integer ``q``: the task's); where that dtype is coarser than the
    task's, the residual and ``converged`` are those of the rounded configurations that are returned.

    Args:
        task: the task map defining the manifold.
        target: ``(value_dim,)`` or ``(B, value_dim)``.
        q: ``(B, n)`` or ``(n,)`` starting configurations, on the task's device (``B = 0`` gives empty results).
        tol: residual norm at which a row is done.
        max_iterations: iteration cap.
        damping_floor: constant part of the Levenberg-Marquardt damping (``damping=`` is its deprecated name).
    """
    damping_floor = renamed_argument(damping, damping_floor, 1e-12, "damping", "damping_floor", "refine_to_task")
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    tol = check_positive(tol, "tol")
    q_in, single = as_batch(q, task.n)
    check_device(q_in, task.device, "q", "the task")
    out_dtype = q_in.dtype if q_in.is_floating_point() else task.dtype
    with torch.no_grad():
        x = q_in.detach().to(dtype=task.dtype)
        tgt = task.check_target(target, x.shape[0])
        if x.shape[0] == 0:
            r = x.new_zeros(0, task.m)
            return RefineResult(x.to(out_dtype), r, r.norm(dim=-1), r.new_zeros(0, dtype=torch.bool), 0)
        # step-halving Gauss-Newton with error-proportional damping; only rows above tol are evaluated
        kernel = kernel_for(task)  # numpy arrays where the task offers a numpy kernel (CPU float64)
        res = solve(kernel, kernel.array(x), kernel.array(tgt), tol, int(max_iterations),
                    DampedStep(damping=1.0, damping_floor=damping_floor), rule="halving", active_set=True)
        q_out, r = kernel.tensor(res.q, x).to(out_dtype), kernel.tensor(res.residual, x)
        rn, ok = kernel.tensor(res.residual_norm, x), kernel.tensor(res.converged, x)
        if torch.finfo(out_dtype).eps > torch.finfo(task.dtype).eps:  # rounded on return: judge what is returned
            r = task.linearize(q_out.to(task.dtype), tgt)[0]
            rn = torch.linalg.vector_norm(r, dim=-1)
            ok = rn <= tol
    out = RefineResult(q_out, r, rn, ok, res.iterations)
    if single:
        return RefineResult(out.q[0], out.residual[0], out.residual_norm[0], out.converged[0], out.iterations)
    return out
