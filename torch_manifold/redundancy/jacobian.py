"""The differentiable task Jacobian ``J(q)`` the manipulability criteria are built on.

``J(q)`` is the Jacobian of the task residual taken against the task's own value at ``q`` (held fixed): for a
Euclidean task (a position, a :class:`~torch_manifold.PlanarArm`, a :class:`~torch_manifold.FunctionTask`) that is
``df/dq``; for the orientation and pose kinds of a :class:`~torch_manifold.ChainTask` it is the world-frame geometric
Jacobian (the inverse left Jacobian of ``log`` is the identity at zero error). It is computed on the task's torch
path, so autograd gives its derivative in ``q``.
"""
from __future__ import annotations

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..tasks.base import TaskMap

Tensor = torch.Tensor


def task_jacobian(task: TaskMap, q: Tensor) -> Tensor:
    """``J (B, m, n)`` of ``task`` at ``q: (B, n)``, differentiable in ``q`` (module docstring)."""
    if q.dim() != 2 or q.shape[-1] != task.n:
        raise ManifoldError(f"q must have shape (B, {task.n}), got {tuple(q.shape)}")
    with torch.no_grad():
        value = task.forward(q.detach())
    return task.linearize(q, task.check_target(value))[1]


def check_task(task: object, who: str) -> TaskMap:
    """``task`` when it is a :class:`~torch_manifold.TaskMap`, else a :class:`ManifoldTypeError` naming ``who``."""
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"{who} needs a TaskMap, got {type(task).__name__}")
    return task


def select_rows(J: Tensor, rows: tuple[int, ...] | None) -> Tensor:
    """The rows ``rows`` of ``J: (B, m, n)`` (all when None)."""
    return J if rows is None else J[:, list(rows), :]


def check_rows(rows, m: int, who: str) -> tuple[int, ...] | None:
    """Validated Jacobian row indices ``0 <= i < m`` (distinct, at least one), or None."""
    if rows is None:
        return None
    out = tuple(int(i) for i in rows)
    if not out or len(set(out)) != len(out) or any(i < 0 or i >= m for i in out):
        raise ManifoldError(f"{who}: rows must be distinct indices in [0, {m}), got {list(rows)}")
    return out
