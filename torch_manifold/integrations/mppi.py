"""pytorch-mppi adapter: costs that drive a joint-velocity system to the manifold.

The system is ``q_{t+1} = q_t + dt * u_t`` (state ``q``, control = joint velocity). Use with
``pytorch_mppi.MPPI(dynamics, running_cost, nx=n, noise_sigma=..., terminal_state_cost=...)``;
:func:`make_mppi` builds one. Needs ``pytorch-mppi`` only for :func:`make_mppi`.
"""
from __future__ import annotations

from typing import Callable

import torch

from ..field import Field, check_field, query_finite, working_dtype
from ..validation import check_positive

Tensor = torch.Tensor


def joint_velocity_dynamics(dt: float = 0.05) -> Callable[[Tensor, Tensor], Tensor]:
    """``dynamics(state: (K, n), action: (K, n)) -> (K, n)``: ``q + dt * u``."""
    dt = check_positive(dt, "dt")

    def dynamics(state: Tensor, action: Tensor) -> Tensor:
        return state + dt * action

    return dynamics


class ManifoldMPPICost:
    """Running and terminal costs for MPPI from a field.

    ``running(state (K, n), action (K, n)) -> (K,)``: ``w_run * d(q)^2/2 + w_u * |u|^2/2``;
    ``terminal(states (M, K, T, n), actions) -> (M, K)``: ``w_term * d(q_T)^2/2``.
    Rows out of the field's reach cost ``far_cost`` (MPPI weighs samples by ``exp(-cost)``; inf would
    break the weighting).
    """

    def __init__(
        self,
        field: Field,
        running_weight: float = 10.0,
        terminal_weight: float = 100.0,
        control_weight: float = 0.01,
        far_cost: float = 1e6,
    ) -> None:
        self.n = check_field(field)
        self.field = field
        self.running_weight = float(running_weight)
        self.terminal_weight = float(terminal_weight)
        self.control_weight = float(control_weight)
        self.far_cost = float(far_cost)

    def _distance(self, q: Tensor) -> Tensor:
        """Field distance of ``q: (..., n)`` -> ``(...)`` in at least float32 (inf where the field cannot answer)."""
        flat = q.reshape(-1, self.n)
        return query_finite(self.field, flat.to(working_dtype(flat.dtype))).distance.reshape(q.shape[:-1])

    def _half_sq_distance(self, q: Tensor) -> Tensor:
        d = self._distance(q)
        c = 0.5 * d * d
        return torch.where(torch.isfinite(c), c, torch.full_like(c, self.far_cost)).to(q.dtype)

    def running(self, state: Tensor, action: Tensor) -> Tensor:
        return self.running_weight * self._half_sq_distance(state) + 0.5 * self.control_weight * action.square().sum(-1)

    def terminal(self, states: Tensor, actions: Tensor) -> Tensor:
        return self.terminal_weight * self._half_sq_distance(states[..., -1, :])

    def distance(self, q: Tensor) -> Tensor:
        """Field distance ``(K,)`` of ``q: (K, n)`` (for monitoring), in ``q``'s dtype."""
        return self._distance(q.reshape(-1, self.n)).to(q.dtype)


def make_mppi(
    field: Field,
    dt: float = 0.05,
    max_speed: float = 2.0,
    noise_sigma: float = 0.5,
    num_samples: int = 256,
    horizon: int = 10,
    lambda_: float = 1.0,
    cost: ManifoldMPPICost | None = None,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
):
    """``pytorch_mppi.MPPI`` on the joint-velocity system with the manifold costs.

    Call ``u = ctrl.command(q)`` in a loop and apply ``q = q + dt * u``.
    """
    from pytorch_mppi import MPPI

    n = check_field(field)
    cost = ManifoldMPPICost(field) if cost is None else cost
    sigma = (noise_sigma**2) * torch.eye(n, dtype=dtype, device=device)
    u_max = torch.full((n,), float(max_speed), dtype=dtype, device=device)
    return MPPI(
        joint_velocity_dynamics(dt), cost.running, nx=n, noise_sigma=sigma, num_samples=num_samples,
        horizon=horizon, device=device, terminal_state_cost=cost.terminal, lambda_=lambda_,
        u_min=-u_max, u_max=u_max,
    )
