"""Batched Gauss-Newton / Levenberg-Marquardt inverse kinematics on any :class:`TaskMap`."""
from __future__ import annotations

from typing import NamedTuple

import torch

from ..errors import ManifoldError
from ..tasks.base import TaskMap
from ..validation import as_batch, check_positive
from ..solvers.linalg import clamp_norm, damped_step

Tensor = torch.Tensor


class IKResult(NamedTuple):
    """Outcome of :func:`solve_ik`.

    Attributes:
        q: ``(B, n)`` final configurations (periodic joints wrapped).
        residual_norm: ``(B,)`` final ``||r(q)||``.
        converged: ``(B,)`` bool, ``residual_norm <= tol``.
        iterations: number of iterations run.
    """

    q: Tensor
    residual_norm: Tensor
    converged: Tensor
    iterations: int


def gauss_newton(
    task: TaskMap,
    q: Tensor,
    target: Tensor,
    tol: float,
    max_iter: int,
    mu: float = 1e-3,
    max_step: float = 0.5,
    groups: int | None = None,
    wrap=None,
    need: int = 1,
) -> IKResult:
    """Unvalidated batched solver loop (the samplers' hot path).

    ``q: (B, n)``, ``target: (1 or B, value_dim)`` from ``task.check_target``. Converged rows are
    frozen. With ``groups = G`` the rows are seen as ``(G, B // G)`` seeds per target and the loop
    stops as soon as every group has ``need`` converged rows; otherwise it stops when all rows
    converged.
    ``wrap`` maps ``(B, n) -> (B, n)`` after each update (default ``task.wrap``).
    """
    wrap = task.wrap if wrap is None else wrap
    rn = None
    conv = None
    it = 0
    for it in range(max_iter + 1):
        r, J = task.linearize(q, target)
        rn = torch.linalg.vector_norm(r, dim=-1)
        conv = rn <= tol
        if groups is None:
            done = conv.all()
        elif need == 1:
            done = conv.view(groups, -1).any(1).all()
        else:
            done = (conv.view(groups, -1).sum(1) >= need).all()
        if it == max_iter or bool(done):
            break
        dq = clamp_norm(damped_step(J, r, mu), max_step)
        q = wrap(torch.where(conv.unsqueeze(-1), q, q + dq))
    # rows that became NaN (a broken task map) must not count as converged
    conv = conv & torch.isfinite(rn)
    return IKResult(q, rn, conv, it)


def solve_ik(
    task: TaskMap,
    target: Tensor,
    q0: Tensor,
    tol: float = 1e-6,
    max_iter: int = 100,
    damping: float = 1e-3,
    max_step: float = 0.5,
) -> IKResult:
    """Solve ``f(q) = target`` from every row of ``q0`` at once (batched damped Gauss-Newton).

    Each iteration takes the Levenberg-Marquardt step ``dq = -J^T (J J^T + lam I)^{-1} r`` with
    ``lam = damping * ||r||^2`` (quadratic convergence near a solution, well-posed near
    singularities), clipped to ``max_step`` radians, and wraps periodic joints.

    Args:
        task: the task map.
        target: ``(value_dim,)`` or ``(B, value_dim)``.
        q0: ``(B, n)`` or ``(n,)`` initial configurations.
        tol: convergence threshold on ``||r||``.
        max_iter: iteration budget.
        damping: the ``mu`` of ``lam = mu ||r||^2``.
        max_step: largest joint-space step norm per iteration.

    Returns:
        :class:`IKResult` (without the batch dimension if ``q0`` was a single vector). Rows that
        did not converge are reported through ``converged``; no exception is raised.
    """
    q, single = as_batch(q0, task.n, "q0")
    q = task.wrap(q.to(device=task.device, dtype=task.dtype))
    t = task.check_target(target, q.shape[0])
    check_positive(tol, "tol")
    check_positive(max_step, "max_step")
    if int(max_iter) < 0:
        raise ManifoldError(f"max_iter must be >= 0, got {max_iter}")
    res = gauss_newton(task, q, t, tol, int(max_iter), float(damping), float(max_step))
    if single:
        return IKResult(res.q[0], res.residual_norm[0], res.converged[0], res.iterations)
    return res


def random_configurations(task: TaskMap, count: int, generator: torch.Generator | None = None) -> Tensor:
    """``(count, n)`` configurations uniform within the task's joint limits."""
    device = generator.device if generator is not None else task.device
    u = torch.rand(count, task.n, dtype=task.dtype, device=device, generator=generator).to(task.device)
    return task.lower + (task.upper - task.lower) * u
