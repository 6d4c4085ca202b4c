"""MPPI rollouts for :func:`~torch_manifold.planning.plan_to_manifold` (``method="mppi"``).

The pytorch-mppi adapter (:func:`torch_manifold.integrations.mppi.make_mppi`) on the joint-velocity
system, its running cost extended by the planner's collision and joint-limit hinges
(:class:`~torch_manifold.planning.to_manifold.ReachCost`); the controller is stepped from the start until
the field distance is within reach of the manifold or the steps run out.
"""
from __future__ import annotations

from typing import Any

import torch

from ..field import query_finite
from ..integrations.mppi import ManifoldMPPICost, make_mppi

Tensor = torch.Tensor


class _ReachMPPICost(ManifoldMPPICost):
    """The adapter's manifold cost plus ``ReachCost``'s collision and limit hinges on every state."""

    def __init__(self, field, reach: Any, **weights: float) -> None:
        super().__init__(field, **weights)
        self.reach = reach

    def running(self, state: Tensor, action: Tensor) -> Tensor:
        base = super().running(state, action)
        x = state.reshape(-1, 1, state.shape[-1])
        with torch.no_grad():
            extra = self.reach.wc * self._hinge(x) + self.reach.wl * self.reach.limits(x)
        return base + extra.reshape(base.shape).to(base.dtype)

    def _hinge(self, x: Tensor) -> Tensor:
        r = self.reach
        if not r.clearance.active or r.wc == 0.0:
            return x.new_zeros(x.shape[0])
        c = r.clearance.smooth_distance(x[:, 0], r.temperature)
        return torch.relu(r.safety + r.clearance.margin - c).square()


def rollout(field, reach: Any, start: Tensor, horizon: int, steps: int, options: dict) -> Tensor:
    """States of one MPPI run from ``start: (n,)`` resampled to ``horizon`` waypoints ``(H, n)`` (start excluded)."""
    opts = {"dt": 0.05, "num_samples": 128, "horizon": 8, "noise_sigma": 0.5, **options}
    cost = _ReachMPPICost(field, reach)
    ctrl = make_mppi(field, cost=cost, dtype=start.dtype, device=start.device, **opts)
    q = start.clone()
    states = [q]
    for _ in range(steps):
        u = ctrl.command(q)
        q = q + opts["dt"] * u.to(q.dtype).reshape(-1)
        states.append(q)
        if float(query_finite(field, q[None]).distance[0]) < 1e-3:
            break
    path = torch.stack(states[1:]) if len(states) > 1 else start[None]
    idx = torch.linspace(0, path.shape[0] - 1, horizon).round().long()
    return path[idx]
