"""Trajectory costs built on a field: distance to the manifold (terminal or along the path) and smoothness.

Trajectories are ``(B, H, n)`` (``B`` trajectories of ``H`` waypoints); a single ``(H, n)`` is accepted.
Costs return ``(B,)`` and are differentiable in the waypoints. The distance gradient is the field's own
analytic ``distance_gradient`` (first order: enough for Adam, LBFGS, Gauss-Newton), which stays finite
on the manifold where autograd through ``sqrt`` of the clamped distance would give NaN.
"""
from __future__ import annotations

import torch
from torch import nn

from .errors import ManifoldError, ManifoldTypeError
from .field import Field, check_device, check_field, field_device, field_dtype, query_finite, working_dtype
from .validation import check_finite, check_positive

Tensor = torch.Tensor

WAYPOINTS = ("terminal", "all")


def _as_trajectories(traj: Tensor, field: Field | None = None, name: str = "trajectory") -> tuple[Tensor, bool]:
    """``traj`` as ``(B, H, n)`` and whether it was a single ``(H, n)``; integer input in the field's dtype
    (float64 without a field), checked against the field's dimension and device."""
    if not isinstance(traj, torch.Tensor):
        raise ManifoldTypeError(f"{name} must be a torch.Tensor, got {type(traj).__name__}")
    if traj.dim() == 2:
        traj, single = traj.unsqueeze(0), True
    elif traj.dim() == 3:
        single = False
    else:
        raise ManifoldError(f"{name} must have shape (B, H, n) or (H, n), got {tuple(traj.shape)}")
    if traj.shape[1] == 0:
        raise ManifoldError(f"{name} must have at least one waypoint (H >= 1), got shape {tuple(traj.shape)}")
    if field is not None:
        n = check_field(field)
        if traj.shape[-1] != n:
            raise ManifoldError(
                f"{name} has {traj.shape[-1]} joints per waypoint but the field is defined on dimension {n}"
            )
        check_device(traj, field_device(field), name)
    if traj.is_complex():
        raise ManifoldTypeError(f"{name} must be a real tensor, got dtype {traj.dtype}")
    if not traj.is_floating_point():
        traj = traj.to(torch.float64 if field is None else field_dtype(field))
    check_finite(traj, name)
    return traj, single


def manifold_distance(field: Field, q: Tensor, squared: bool = False) -> Tensor:
    """Field distance of ``q: (..., n)`` -> ``(...)``, differentiable with the field's analytic gradient.

    ``squared=True`` returns ``d^2 / 2`` (gradient ``d * grad d``), smooth at the manifold and the usual
    choice for a cost. Rows the field cannot answer (``phi <= 0``) raise :class:`ManifoldError`: a cost of
    inf would silently break an optimiser. float16/bfloat16 ``q`` are queried in float32 and the result is
    returned in ``q``'s dtype; integer ``q`` in the field's dtype; an empty ``q`` gives an empty result.
    """
    n = check_field(field)
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"q must be a torch.Tensor, got {type(q).__name__}")
    if q.dim() == 0 or q.shape[-1] != n:
        raise ManifoldError(f"q must have shape (..., {n}) (the field's dimension), got {tuple(q.shape)}")
    check_device(q, field_device(field), "q")
    if not q.is_floating_point():
        q = q.to(field_dtype(field))
    check_finite(q, "q")
    flat = q.reshape(-1, n)
    with torch.no_grad():
        res = query_finite(field, flat.detach().to(working_dtype(q.dtype)))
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
    ``start: (B, n)`` or ``(n,)`` the fixed start is prepended first, so the first waypoint is tied to it
    (``start`` is cast to ``traj``'s dtype and must be on its device). Computed in at least float32 and
    returned in ``traj``'s dtype (integer ``traj``: float64).
    """
    traj, single = _as_trajectories(traj)
    if order not in (1, 2):
        raise ManifoldError(f"order must be 1 or 2, got {order}")
    if start is not None:
        if not isinstance(start, torch.Tensor):
            raise ManifoldTypeError(f"start must be a torch.Tensor, got {type(start).__name__}")
        check_device(start, traj.device, "start", "the trajectory")
        if start.shape[-1:] != traj.shape[-1:] or start.numel() not in (traj.shape[-1], traj.shape[0] * traj.shape[-1]):
            raise ManifoldError(f"start must have shape ({traj.shape[-1]},) or ({traj.shape[0]}, {traj.shape[-1]}), "
                                f"got {tuple(start.shape)}")
        s = start.reshape(-1, 1, traj.shape[-1]).to(traj.dtype).expand(traj.shape[0], 1, -1)
        traj = torch.cat((s, traj), dim=1)
    diff = torch.diff(traj.to(working_dtype(traj.dtype)), n=order, dim=1)  # float16 squares would overflow
    out = diff.square().sum(dim=(-1, -2)).to(traj.dtype)
    return out[0] if single else out


class ManifoldDistanceCost(nn.Module):
    """Distance-to-manifold cost of trajectories: ``forward(traj: (B, H, n)) -> (B,)``.

    ``waypoints="terminal"``: ``weight * d(q_H)^2 / 2`` (reach the manifold at the end);
    ``waypoints="all"``: ``weight * sum_t d(q_t)^2 / 2`` (hold the task along the path).
    ``squared=False`` uses ``d`` instead of ``d^2 / 2`` (an L1-like penalty, non-smooth at the manifold).
    """

    def __init__(self, field: Field, waypoints: str = "terminal", weight: float = 1.0, squared: bool = True) -> None:
        super().__init__()
        if waypoints not in WAYPOINTS:
            raise ManifoldError(f"waypoints must be one of {WAYPOINTS}, got {waypoints!r}")
        self.n = check_field(field)
        self.field = field
        self.waypoints = waypoints
        self.weight = check_positive(weight, "weight")
        self.squared = bool(squared)

    def forward(self, traj: Tensor) -> Tensor:
        traj, single = _as_trajectories(traj, self.field)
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
        field: Field,
        waypoints: str = "terminal",
        manifold_weight: float = 1.0,
        smoothness_weight: float = 1.0,
        order: int = 1,
    ) -> None:
        super().__init__()
        self.manifold = ManifoldDistanceCost(field, waypoints=waypoints, weight=manifold_weight)
        self.smoothness_weight = float(smoothness_weight)
        if not 0.0 <= self.smoothness_weight < float("inf"):
            raise ManifoldError(f"smoothness_weight must be a finite number >= 0, got {smoothness_weight}")
        self.order = int(order)

    def forward(self, traj: Tensor, start: Tensor | None = None) -> Tensor:
        return self.manifold(traj) + self.smoothness_weight * smoothness_cost(traj, start, self.order)
