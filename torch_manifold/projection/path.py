"""Discretized motions from distant configurations to the manifold (the paper's Fig. 5 red lines)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator

import torch

from ..errors import ManifoldError
from ..field import field_batch, query_finite, select_query
from ..tasks.base import TaskMap
from ..validation import check_positive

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
    min_step: float = 1e-6,
    task: TaskMap | None = None,
    target: Tensor | None = None,
) -> ManifoldPath:
    """Follow the field from ``q0: (B, n)`` (or ``(n,)``) to the manifold with fixed joint-space steps.

    Each step moves ``min(step_size, s)`` along the unit direction that increases ``phi``
    (``g / |g|``, equivalently ``-grad d / |grad d|``), where ``s = d / |grad d|`` is the
    Gauss-Newton distance estimate of :mod:`torch_manifold.projection.step`: far away the path advances
    at constant speed, and the last step lands on the field's zero level instead of overshooting.
    Beyond the field's distance cap (``ManifoldGP`` clamps ``d`` and zeroes ``grad d`` there) the path
    keeps following ``g`` at full steps while ``phi`` grows. A path ends when its field distance is
    ``<= tol``, or after ``max_steps``; a step that makes no progress (smaller ``d``, or larger ``phi``
    where ``d`` is capped) is retried at half the length, and the path also ends when that length falls
    below ``min_step``.

    Returns a :class:`ManifoldPath`; its ``points`` are waypoints in joint space, suitable as a
    joint-space trajectory whose consecutive waypoints are at most ``step_size`` apart.
    """
    step_size = check_positive(step_size, "step_size")
    tol = check_positive(tol, "tol")
    max_steps = int(max_steps)
    if max_steps < 1:
        raise ManifoldError(f"max_steps must be >= 1, got {max_steps}")
    if (task is None) != (target is None):
        raise ManifoldError("task and target must be given together")
    q, _, n = field_batch(field, q0, "q0")
    if task is not None and task.n != n:
        raise ManifoldError(f"task has n={task.n} joints but the field is defined on dimension {n}")
    with torch.no_grad():
        q = q.detach()
        res = query_finite(field, q)
        d = res.distance
        done = d <= tol
        lengths = torch.ones(q.shape[0], dtype=torch.long, device=q.device)
        h = torch.full_like(d, step_size)  # per-row step, halved after a step without progress
        points, moved = [q], [torch.ones_like(done)]
        for _ in range(max_steps):
            if bool(done.all()):
                break
            g, gd = res.gradient, res.distance_gradient
            gnorm, gdnorm = g.norm(dim=-1), gd.norm(dim=-1)
            movable = ~done & (gnorm > torch.finfo(gnorm.dtype).tiny) & torch.isfinite(d)
            direction = g / torch.where(movable, gnorm, torch.ones_like(gnorm)).unsqueeze(-1)
            # Gauss-Newton distance estimate; beyond the field's distance cap (grad d = 0) take full steps
            has_gd = gdnorm > torch.finfo(gdnorm.dtype).tiny
            remaining = torch.where(has_gd, d / torch.where(has_gd, gdnorm, torch.ones_like(gdnorm)),
                                    h)
            length = torch.where(movable, torch.minimum(remaining, h), torch.zeros_like(d))
            q_try = q + length.unsqueeze(-1) * direction
            res_try = query_finite(field, q_try)
            progress = (res_try.distance < d) | ((res_try.distance == d) & (res_try.phi > res.phi))
            accept = movable & progress
            q = torch.where(accept.unsqueeze(-1), q_try, q)
            res = select_query(accept, res_try, res)
            d = res.distance
            lengths = lengths + accept.long()
            h = torch.where(accept | ~movable, h, 0.5 * h)
            done = done | ~movable | (h < min_step) | (d <= tol)
            if bool(accept.any()):
                points.append(q)
                moved.append(accept)
        pts = _compact(torch.stack(points, dim=1), torch.stack(moved, dim=1), lengths)
        residual_norm = None
        if task is not None:
            residual_norm = task.residual(q, target).norm(dim=-1)
    return ManifoldPath(pts, lengths, d, d <= tol, residual_norm)


def _compact(points: Tensor, moved: Tensor, lengths: Tensor) -> Tensor:
    """Per row, keep the waypoints where the row moved (``moved: (B, T)``), in order, padded with the end."""
    order = torch.sort((~moved).to(torch.int8), dim=1, stable=True).indices  # moved entries first
    out = torch.gather(points, 1, order.unsqueeze(-1).expand_as(points))
    T = int(lengths.max())
    out = out[:, :T]
    end = torch.gather(out, 1, (lengths - 1).view(-1, 1, 1).expand(-1, 1, out.shape[-1]))
    valid = torch.arange(T, device=points.device).unsqueeze(0) < lengths.unsqueeze(1)
    return torch.where(valid.unsqueeze(-1), out, end)
