"""Discretized motions from distant configurations to the manifold (the paper's Fig. 5 red lines)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator

import torch

from .._validation import check_positive
from ..tasks.base import TaskMap
from ._field import field_batch, query_finite, select_query

Tensor = torch.Tensor
_EPS = 1e-12


@dataclass
class ManifoldPath:
    """Paths of :func:`path_to_manifold`, one per start, padded to a common length.

    Attributes:
        points: ``(B, T, n)`` waypoints; row ``b`` is valid up to ``lengths[b]`` and repeats its final
            point after that.
        lengths: ``(B,)`` long, number of waypoints per path (start included): ``steps + 1``.
        distance: ``(B,)`` field distance at each path's final point.
        converged: ``(B,)`` bool, final field distance ``<= tol``.
        residual_norm: ``(B,)`` task residual norm at the final point when a task was given.
    """

    points: Tensor
    lengths: Tensor
    distance: Tensor
    converged: Tensor
    residual_norm: Tensor | None = None

    @property
    def steps(self) -> Tensor:
        """``(B,)`` number of steps taken per path."""
        return self.lengths - 1

    @property
    def end(self) -> Tensor:
        """``(B, n)`` final point of each path."""
        return self.points[:, -1]

    def path(self, i: int) -> Tensor:
        """Path ``i`` as a ``(T_i, n)`` tensor."""
        return self.points[i, : int(self.lengths[i])]

    def as_list(self) -> list[Tensor]:
        """All paths as a list of ``(T_i, n)`` tensors."""
        return [self.path(i) for i in range(len(self))]

    def __len__(self) -> int:
        return self.points.shape[0]

    def __iter__(self) -> Iterator[Tensor]:
        return iter(self.as_list())


def path_to_manifold(
    field: Any,
    q0: Tensor,
    step_size: float = 0.05,
    tol: float = 1e-4,
    max_steps: int = 1000,
    task: TaskMap | None = None,
    target: Tensor | None = None,
) -> ManifoldPath:
    """Follow the field from ``q0: (B, n)`` (or ``(n,)``) to the manifold with fixed joint-space steps.

    Each step moves ``min(step_size, s)`` along the unit direction that increases ``phi``
    (``g / |g|``, equivalently ``-grad d / |grad d|``), where ``s = d / |grad d|`` is the
    Gauss-Newton distance estimate of :mod:`torch_manifold.projection.step`: far away the path advances
    at constant speed, and the last step lands on the field's zero level instead of overshooting. A
    path ends when its field distance is ``<= tol``, when a step stops reducing it, or after
    ``max_steps``.

    Returns a :class:`ManifoldPath`; its ``points`` are waypoints in joint space, suitable as a
    joint-space trajectory whose consecutive waypoints are at most ``step_size`` apart.
    """
    step_size = check_positive(step_size, "step_size")
    tol = check_positive(tol, "tol")
    max_steps = int(max_steps)
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if (task is None) != (target is None):
        raise ValueError("task and target must be given together")
    q, _, n = field_batch(field, q0, "q0")
    if task is not None and task.n != n:
        raise ValueError(f"task has n={task.n} joints but the field is defined on dimension {n}")
    with torch.no_grad():
        q = q.detach()
        res = query_finite(field, q)
        d = res.distance
        done = d <= tol
        lengths = torch.ones(q.shape[0], dtype=torch.long, device=q.device)
        points = [q]
        for _ in range(max_steps):
            if bool(done.all()):
                break
            gd = res.distance_gradient
            gnorm = gd.norm(dim=-1)
            movable = ~done & (gnorm > torch.finfo(gnorm.dtype).tiny) & torch.isfinite(d)
            direction = -gd / torch.where(movable, gnorm, torch.ones_like(gnorm)).unsqueeze(-1)
            remaining = d / torch.where(movable, gnorm, torch.ones_like(gnorm))
            length = torch.where(movable, torch.clamp(remaining, max=step_size), torch.zeros_like(d))
            q_try = q + length.unsqueeze(-1) * direction
            res_try = query_finite(field, q_try)
            accept = movable & (res_try.distance < d)
            q = torch.where(accept.unsqueeze(-1), q_try, q)
            res = select_query(accept, res_try, res)
            d = res.distance
            lengths = lengths + accept.long()
            done = done | ~accept | (d <= tol)
            points.append(q)
        pts = torch.stack(points, dim=1)
        residual_norm = None
        if task is not None:
            residual_norm = task.residual(q, target).norm(dim=-1)
    return ManifoldPath(pts, lengths, d, d <= tol, residual_norm)
