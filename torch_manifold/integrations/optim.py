"""Plain ``torch.optim``: optimise joint-space trajectories that end on (or stay on) the manifold."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from ..costs import ManifoldDistanceCost, manifold_distance, smoothness_cost
from ..errors import ManifoldError, ManifoldTypeError
from ..field import Field, check_device, field_batch, working_dtype
from ..validation import check_finite, check_positive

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


OPTIMIZERS = ("lbfgs", "adam")


def _initial_waypoints(q0: Tensor, init: Tensor | None, horizon: int, dtype: torch.dtype) -> Tensor:
    """``(B, H, n)`` starting waypoints in ``dtype``: ``init`` checked against ``q0: (B, n)``, or ``q0`` repeated."""
    shape = (q0.shape[0], horizon, q0.shape[1])
    if init is None:
        return q0.detach().unsqueeze(1).expand(shape).to(dtype)
    if not isinstance(init, torch.Tensor):
        raise ManifoldTypeError(f"init must be a torch.Tensor, got {type(init).__name__}")
    if tuple(init.shape) != shape:
        raise ManifoldError(f"init must have shape {shape}, got {tuple(init.shape)}")
    check_device(init, q0.device, "init", "start")
    check_finite(init, "init")
    return init.detach().to(dtype)


def minimise(total: Callable[[], Tensor], traj: Tensor, optimizer: str = "lbfgs", iterations: int = 10,
             lr: float | None = None) -> None:
    """Run ``iterations`` steps of a torch optimiser (``"lbfgs"`` or ``"adam"``) on the leaf ``traj`` (in place),
    minimising ``total().sum()``: the loop of :func:`optimize_trajectory`, for callers with their own cost."""
    if optimizer == "lbfgs":
        opt: torch.optim.Optimizer = torch.optim.LBFGS(
            [traj], lr=1.0 if lr is None else lr, max_iter=20, line_search_fn="strong_wolfe"
        )

        def closure() -> Tensor:
            opt.zero_grad()
            loss = total().sum()
            loss.backward()
            return loss

        for _ in range(iterations):
            opt.step(closure)  # type: ignore[arg-type]  # LBFGS takes a closure returning the loss tensor
        return
    opt = torch.optim.Adam([traj], lr=0.05 if lr is None else lr)
    for _ in range(iterations):
        opt.zero_grad()
        total().sum().backward()
        opt.step()


def optimize_trajectory(
    field: Field,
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
    float16/bfloat16 starts are optimised in float32 and returned in their dtype; integer starts in the
    field's dtype; an empty batch gives an empty result.

    Args:
        optimizer: ``"lbfgs"`` (``torch.optim.LBFGS`` with strong-Wolfe line search) or ``"adam"``.
        iterations: outer optimiser iterations (LBFGS: ``step`` calls of up to 20 evaluations each).
        lr: learning rate (default 1.0 for LBFGS, 0.05 for Adam).
    """
    q0, single, n = field_batch(field, start, "start")
    horizon, iterations = int(horizon), int(iterations)
    if horizon < 1:
        raise ManifoldError(f"horizon must be >= 1, got {horizon}")
    if iterations < 0:
        raise ManifoldError(f"iterations must be >= 0, got {iterations}")
    if optimizer not in OPTIMIZERS:
        raise ManifoldError(f"optimizer must be 'lbfgs' or 'adam', got {optimizer!r}")
    check_positive(manifold_weight, "manifold_weight")
    if not 0.0 <= float(smoothness_weight) < float("inf"):
        raise ManifoldError(f"smoothness_weight must be a finite number >= 0, got {smoothness_weight}")
    work = working_dtype(q0.dtype)
    traj = _initial_waypoints(q0, init, horizon, work).clone().requires_grad_(True)
    cost_fn = ManifoldDistanceCost(field, waypoints=waypoints, weight=manifold_weight)
    x0 = q0.detach().to(work)

    def total() -> Tensor:
        return cost_fn(traj) + smoothness_weight * smoothness_cost(traj, x0)

    if q0.shape[0] > 0:
        minimise(total, traj, optimizer, iterations, lr)
    with torch.no_grad():
        out = traj.detach()
        cost = total().detach() if q0.shape[0] > 0 else out.new_zeros(0)
        dT = manifold_distance(field, out[:, -1])
    out, cost, dT = out.to(q0.dtype), cost.to(q0.dtype), dT.to(q0.dtype)
    if single:
        return TrajectoryOptimResult(out[0], cost[0], dT[0], iterations)
    return TrajectoryOptimResult(out, cost, dT, iterations)
