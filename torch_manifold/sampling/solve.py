"""``solve_ik``: validated, batched inverse kinematics on any :class:`~torch_manifold.TaskMap`."""
from __future__ import annotations

from typing import NamedTuple

import torch

from ..errors import ManifoldError
from ..solvers import DampedStep, solve
from ..space import resolve_space
from ..validation import as_batch, check_positive

Tensor = torch.Tensor


class IKResult(NamedTuple):
    """Outcome of :func:`solve_ik`.

    Attributes:
        q: ``(B, n)`` final configurations (periodic joints wrapped, enforced limits respected).
        residual_norm: ``(B,)`` final ``||r(q)||``.
        converged: ``(B,)`` bool, ``residual_norm <= tol`` (and, with enforced limits, inside them).
        iterations: number of iterations run.
    """

    q: Tensor
    residual_norm: Tensor
    converged: Tensor
    iterations: int


def solve_ik(task, target: Tensor, q0: Tensor, tol: float = 1e-6, max_iter: int = 100, damping: float = 1e-3,
             max_step: float = 0.5, respect_limits: bool | None = None, periodic: Tensor | bool | None = None
             ) -> IKResult:
    """Solve ``f(q) = target`` from every row of ``q0`` at once (batched damped Gauss-Newton).

    Each iteration takes the Levenberg-Marquardt step ``dq = -J^T (J J^T + lam I)^{-1} r`` with
    ``lam = damping * ||r||^2`` (quadratic convergence near a solution, well-posed near singularities),
    clipped to ``max_step`` radians; periodic joints wrap and, where the joint limits are enforced (the
    ``respect_limits`` rule of :mod:`torch_manifold.space`: by default whenever a joint has finite limits
    and does not wrap), every iterate is clipped to them (projected Gauss-Newton), so a solution is always
    inside the limits and a row that cannot reach the target from inside is reported as not converged.

    Args:
        task: the task map.
        target: ``(value_dim,)`` or ``(B, value_dim)``.
        q0: ``(B, n)`` or ``(n,)`` initial configurations.
        tol: convergence threshold on ``||r||``.
        max_iter: iteration budget.
        damping: the factor of ``lam = damping ||r||^2``.
        max_step: largest joint-space step norm per iteration.
        respect_limits, periodic: the configuration space (see :func:`~torch_manifold.sample_manifold`).

    Returns:
        :class:`IKResult` (without the batch dimension if ``q0`` was a single vector). Rows that did not
        converge are reported through ``converged``; no exception is raised.
    """
    q, single = as_batch(q0, task.n, "q0")
    check_positive(tol, "tol")
    check_positive(max_step, "max_step")
    if int(max_iter) < 0:
        raise ManifoldError(f"max_iter must be >= 0, got {max_iter}")
    space = resolve_space(task, periodic, respect_limits)
    q = space.constrain(q.to(device=task.device, dtype=task.dtype))
    t = task.check_target(target, q.shape[0])
    res = solve(task, q, t, tol, int(max_iter), DampedStep(damping=float(damping), max_step=float(max_step)),
                "freeze", wrap=space.constrain)
    out = IKResult(res.q, res.residual_norm, res.converged & space.inside(res.q), res.iterations)
    if single:
        return IKResult(out.q[0], out.residual_norm[0], out.converged[0], out.iterations)
    return out
