"""Exact refinement of approximate manifold points with the task's own Gauss-Newton iteration (the shared solver)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..arrays import kernel_for
from ..errors import ManifoldTypeError
from ..field import check_device
from ..solvers import DampedStep, limit_aware, solve
from ..space import JointSpace, resolve_space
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
        converged: ``(B,)`` bool, ``residual_norm <= tol`` and ``q`` inside the enforced joint limits (``q`` is
            always wrapped and inside them: every iterate is kept there).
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
    respect_limits: bool | None = None,
    periodic: Tensor | bool | None = None,
) -> RefineResult:
    """Drive ``q: (B, n)`` onto ``f(q) = target`` with batched, safeguarded Gauss-Newton inside the joint space.

    Each iteration takes the minimum-norm step ``dq = -J^T (J J^T + lambda I)^{-1} r`` (so a point that
    is already close to the manifold moves as little as possible, staying near where the field put it),
    with ``lambda = damping_floor + |r|^2`` (error-proportional Levenberg-Marquardt damping). A step that
    does not reduce ``|r|`` is halved (per row) instead of being taken. Rows stop once ``|r| <= tol``; only
    the rows still above ``tol`` are evaluated in each iteration. This is the library's one solver
    (:func:`torch_manifold.solvers.solve`, rule ``"halving"``, active set), on the task's kernel
    (:func:`torch_manifold.arrays.kernel_for`: numpy arrays for a CPU float64 task with a numpy kernel).

    The joint space is the task's (:func:`torch_manifold.space.resolve_space` with ``respect_limits`` and
    ``periodic``, as in :func:`~torch_manifold.solve_ik`): the starting rows and every iterate are wrapped on
    periodic joints and clipped into the enforced limits, and a joint held at a limit drops out of the step
    (projected Gauss-Newton, :class:`~torch_manifold.solvers.LimitAware`). Every returned row is therefore
    wrapped to ``[-pi, pi)`` and inside the enforced limits, and ``converged`` means on the manifold from there;
    a row whose solution lies only outside the limits is not converged.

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
        respect_limits, periodic: the configuration space (the rule of :mod:`torch_manifold.space`; default the
            task's own: its ``periodic`` joints wrap, finite limits enforced where a limited joint does not wrap).
    """
    damping_floor = renamed_argument(damping, damping_floor, 1e-12, "damping", "damping_floor", "refine_to_task")
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    tol = check_positive(tol, "tol")
    q_in, single = as_batch(q, task.n)
    check_device(q_in, task.device, "q", "the task")
    out_dtype = q_in.dtype if q_in.is_floating_point() else task.dtype
    space = resolve_space(task, periodic, respect_limits)
    with torch.no_grad():
        x = space.constrain(q_in.detach().to(dtype=task.dtype))
        tgt = task.check_target(target, x.shape[0])
        if x.shape[0] == 0:
            r = x.new_zeros(0, task.m)
            return RefineResult(x.to(out_dtype), r, r.norm(dim=-1), r.new_zeros(0, dtype=torch.bool), 0)
        out = _solve_in_space(task, tgt, x, tol, int(max_iterations), damping_floor, space, out_dtype)
    if single:
        return RefineResult(out.q[0], out.residual[0], out.residual_norm[0], out.converged[0], out.iterations)
    return out


def _solve_in_space(task: TaskMap, tgt: Tensor, x: Tensor, tol: float, max_iterations: int, damping_floor: float,
                    space: JointSpace, out_dtype: torch.dtype) -> RefineResult:
    """The refinement of constrained rows ``x: (B, n)`` (task dtype) against checked ``tgt``, returned in
    ``out_dtype`` and judged there (on the manifold and inside ``space``)."""
    kernel = kernel_for(task)  # numpy arrays where the task offers a numpy kernel (CPU float64)
    xspace = space.for_arrays(kernel.xp)
    res = solve(limit_aware(kernel, xspace), kernel.array(x), kernel.array(tgt), tol, max_iterations,
                DampedStep(damping=1.0, damping_floor=damping_floor), rule="halving", wrap=xspace.constrain,
                active_set=True)
    q_task = kernel.tensor(res.q, x)
    r, rn = kernel.tensor(res.residual, x), kernel.tensor(res.residual_norm, x)
    ok = kernel.tensor(res.converged, x)
    q_out = space.round_to(q_task, out_dtype)
    if q_out.dtype != q_task.dtype:  # rounded on return: judge what is returned
        q_task = q_out.to(task.dtype)
        r = task.linearize(q_task, tgt)[0]
        rn = torch.linalg.vector_norm(r, dim=-1)
        ok = rn <= tol
    return RefineResult(q_out, r, rn, ok & space.inside(q_task), res.iterations)
