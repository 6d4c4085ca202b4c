"""Plain ``torch.optim``: optimise joint-space trajectories that end on (or stay on) the manifold."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from ..costs import ManifoldDistanceCost, manifold_distance, smoothness_cost
from ..errors import ManifoldError
from ..field import field_batch
from ..validation import check_positive

Tensor = torch.Tensor


@dataclass
class TrajectoryOptimResult:
    """Output of :func:`optimize_trajectory`.

    Attributes:
        trajectory: ``(B, H, n)`` optimised waypoints (the fixed start not included).
        cost: ``(B,)`` final total cost.
        terminal_distance: ``(B,)`` field distance of the last waypoint.
        iterations: optimiser iterations run.
    """

    trajectory: Tensor
    cost: Tensor
    terminal_distance: Tensor
    iterations: int


def optimize_trajectory(
    field: Any,
    start: Tensor,
    horizon: int = 10,
    init: Tensor | None = None,
    manifold_weight: float = 100.0,
    smoothness_weight: float = 1.0,
    waypoints: str = "terminal",
    optimizer: str = "lbfgs",
    iterations: int = 50,
    lr: float | None = None,
) -> TrajectoryOptimResult:
    """Optimise ``H`` waypoints after a fixed ``start: (B, n)`` with a torch optimiser.

    Minimises ``manifold_weight * d(q_H)^2/2 + smoothness_weight * sum_t |q_t - q_{t-1}|^2`` (or the
    distance at every waypoint with ``waypoints="all"``), summed over the batch (trajectories are
    independent, so the sum optimises each one). ``init: (B, H, n)`` defaults to the start repeated.

    Args:
        optimizer: ``"lbfgs"`` (``torch.optim.LBFGS`` with strong-Wolfe line search) or ``"adam"``.
        iterations: outer optimiser iterations (LBFGS: ``step`` calls of up to 20 evaluations each).
        lr: learning rate (default 1.0 for LBFGS, 0.05 for Adam).
    """
    q0, single, n = field_batch(field, start, "start")
    horizon = int(horizon)
    if horizon < 1:
        raise ManifoldError(f"horizon must be >= 1, got {horizon}")
    check_positive(manifold_weight, "manifold_weight")
    if init is None:
        init = q0.detach().unsqueeze(1).expand(-1, horizon, -1)
    elif init.shape != (q0.shape[0], horizon, n):
        raise ManifoldError(f"init must have shape {(q0.shape[0], horizon, n)}, got {tuple(init.shape)}")
    traj = init.detach().clone().requires_grad_(True)
    cost_fn = ManifoldDistanceCost(field, waypoints=waypoints, weight=manifold_weight)
    q0 = q0.detach()

    def total() -> Tensor:
        return cost_fn(traj) + smoothness_weight * smoothness_cost(traj, q0)

    if optimizer == "lbfgs":
        opt = torch.optim.LBFGS([traj], lr=1.0 if lr is None else lr, max_iter=20, line_search_fn="strong_wolfe")

        def closure() -> Tensor:
            opt.zero_grad()
            loss = total().sum()
            loss.backward()
            return loss

        for _ in range(iterations):
            opt.step(closure)
    elif optimizer == "adam":
        opt = torch.optim.Adam([traj], lr=0.05 if lr is None else lr)
        for _ in range(iterations):
            opt.zero_grad()
            total().sum().backward()
            opt.step()
    else:
        raise ManifoldError(f"optimizer must be 'lbfgs' or 'adam', got {optimizer!r}")
    with torch.no_grad():
        out = traj.detach()
        cost = total().detach()
        dT = manifold_distance(field, out[:, -1])
    if single:
        return TrajectoryOptimResult(out[0], cost[0], dT[0], iterations)
    return TrajectoryOptimResult(out, cost, dT, iterations)
