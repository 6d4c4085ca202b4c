"""Trajectory costs built on a field: distance to the manifold (terminal or along the path) and smoothness.

Trajectories are ``(B, H, n)`` (``B`` trajectories of ``H`` waypoints); a single ``(H, n)`` is accepted.
Costs return ``(B,)`` and are differentiable in the waypoints. The distance gradient is the field's own
analytic ``distance_gradient`` (first order: enough for Adam, LBFGS, Gauss-Newton), which stays finite
on the manifold where autograd through ``sqrt`` of the clamped distance would give NaN.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from .errors import ManifoldError, ManifoldTypeError
from .field import check_field, query_finite
from .validation import check_finite, check_positive

Tensor = torch.Tensor

WAYPOINTS = ("terminal", "all")


def _as_trajectories(traj: Tensor, n: int | None = None, name: str = "trajectory") -> tuple[Tensor, bool]:
    if not isinstance(traj, torch.Tensor):
        raise ManifoldTypeError(f"{name} must be a torch.Tensor, got {type(traj).__name__}")
    if traj.dim() == 2:
        traj, single = traj.unsqueeze(0), True
    elif traj.dim() == 3:
        single = False
    else:
        raise ManifoldError(f"{name} must have shape (B, H, n) or (H, n), got {tuple(traj.shape)}")
    if n is not None and traj.shape[-1] != n:
        raise ManifoldError(f"{name} has {traj.shape[-1]} joints per waypoint but the field is defined on dimension {n}")
    check_finite(traj, name)
    return traj, single


def manifold_distance(field: Any, q: Tensor, squared: bool = False) -> Tensor:
    """Field distance of ``q: (..., n)`` -> ``(...)``, differentiable with the field's analytic gradient.

    ``squared=True`` returns ``d^2 / 2`` (gradient ``d * grad d``), smooth at the manifold and the usual
    choice for a cost. Rows the field cannot answer (``phi <= 0``) raise ``ValueError``: a cost of inf
    would silently break an optimiser.
    """
    n = check_field(field)
    if q.shape[-1] != n:
        raise ManifoldError(f"q has {q.shape[-1]} columns but the field is defined on dimension {n}")
    flat = q.reshape(-1, n)
    with torch.no_grad():
        res = query_finite(field, flat.detach())
    d, gd = res.distance, res.distance_gradient
    if not bool(torch.isfinite(d).all()):
        raise ManifoldError("some configurations are out of the field's reach (phi <= 0): no distance to penalise")
    if squared:
        value, grad = 0.5 * d * d, d.unsqueeze(-1) * gd
    else:
        value, grad = d, gd
    # value with gradient `grad`: value + grad . (q - stop_grad(q))
    out = value.to(q.dtype) + (grad.to(q.dtype) * (flat - flat.detach())).sum(-1)
    return out.reshape(q.shape[:-1])


def smoothness_cost(traj: Tensor, start: Tensor | None = None, order: int = 1) -> Tensor:
    """Sum of squared finite differences of ``traj: (B, H, n)`` -> ``(B,)``.

    ``order=1`` penalises joint-space path length squared (velocity), ``order=2`` acceleration. With
    ``start: (B, n)`` or ``(n,)`` the fixed start is prepended first, so the first waypoint is tied to it.
    """
    traj, single = _as_trajectories(traj)
    if order not in (1, 2):
        raise ManifoldError(f"order must be 1 or 2, got {order}")
    if start is not None:
        s = start.reshape(-1, 1, traj.shape[-1]).to(traj.dtype).expand(traj.shape[0], 1, -1)
        traj = torch.cat((s, traj), dim=1)
    diff = torch.diff(traj, n=order, dim=1)
    out = diff.square().sum(dim=(-1, -2))
    return out[0] if single else out


class ManifoldDistanceCost(nn.Module):
    """Distance-to-manifold cost of trajectories: ``forward(traj: (B, H, n)) -> (B,)``.

    ``waypoints="terminal"``: ``weight * d(q_H)^2 / 2`` (reach the manifold at the end);
    ``waypoints="all"``: ``weight * sum_t d(q_t)^2 / 2`` (hold the task along the path).
    ``squared=False`` uses ``d`` instead of ``d^2 / 2`` (an L1-like penalty, non-smooth at the manifold).
    """

    def __init__(self, field: Any, waypoints: str = "terminal", weight: float = 1.0, squared: bool = True) -> None:
        super().__init__()
        if waypoints not in WAYPOINTS:
            raise ManifoldError(f"waypoints must be one of {WAYPOINTS}, got {waypoints!r}")
        self.n = check_field(field)
        self.field = field
        self.waypoints = waypoints
        self.weight = check_positive(weight, "weight")
        self.squared = bool(squared)

    def forward(self, traj: Tensor) -> Tensor:
        traj, single = _as_trajectories(traj, self.n)
        pts = traj[:, -1:] if self.waypoints == "terminal" else traj
        out = self.weight * manifold_distance(self.field, pts, squared=self.squared).sum(-1)
        return out[0] if single else out

    def extra_repr(self) -> str:
        return f"waypoints={self.waypoints!r}, weight={self.weight}, squared={self.squared}"


class TrajectoryCost(nn.Module):
    """Manifold cost plus smoothness: ``forward(traj: (B, H, n), start=None) -> (B,)``.

    ``cost = manifold(traj) + smoothness_weight * smoothness_cost(traj, start, order)``.
    """

    def __init__(
        self,
        field: Any,
        waypoints: str = "terminal",
        manifold_weight: float = 1.0,
        smoothness_weight: float = 1.0,
        order: int = 1,
    ) -> None:
        super().__init__()
        self.manifold = ManifoldDistanceCost(field, waypoints=waypoints, weight=manifold_weight)
        self.smoothness_weight = float(smoothness_weight)
        if self.smoothness_weight < 0:
            raise ManifoldError(f"smoothness_weight must be >= 0, got {smoothness_weight}")
        self.order = int(order)

    def forward(self, traj: Tensor, start: Tensor | None = None) -> Tensor:
        return self.manifold(traj) + self.smoothness_weight * smoothness_cost(traj, start, self.order)
