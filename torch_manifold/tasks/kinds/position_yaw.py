"""Kind ``position_yaw``: the end-link position and its yaw about the world vertical, ``(x, y, z, psi)`` (4).

The yaw is the heading of the end-link x axis ``a = R e_x`` in the base frame's horizontal plane,
``psi = atan2(a_y, a_x)`` (the ``Z`` angle of a ``ZYX`` Euler decomposition); the tilt of the end link is left free
(a 4-D task, three free degrees of freedom on a 7-joint arm). Residual rows ``x y z yaw``: ``p - p*`` and
``wrap(psi - psi*)`` in ``[-pi, pi)``; targets are normalised with ``psi*`` wrapped to ``[-pi, pi)``.

Jacobian form: with ``d a / d q_j = omega_j x a``, ``d psi = g . omega`` where
``g = (-a_x a_z, -a_y a_z, h^2) / h^2``, ``h^2 = a_x^2 + a_y^2``; so ``J_r = [[I, 0], [0, g^T]] J`` for the
geometric Jacobian ``J (6, n)``. The yaw is undefined where the end-link x axis is vertical (``h = 0``).

Families (task paths) are unwrapped: each target's yaw is moved by whole turns to within ``pi`` of the one before,
so the interpolated heading turns the short way. No array form: the torch path serves every call.
"""
from __future__ import annotations

import math

import torch

from .base import EndKind, register_kind

Tensor = torch.Tensor


def wrap_angle(x: Tensor) -> Tensor:
    """``x`` wrapped to ``[-pi, pi)``, elementwise (any shape)."""
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


@register_kind
class PositionYaw(EndKind):
    """``value = (p, psi)``; ``r = (p - p*, wrap(psi - psi*))``, ``J_r = [[I, 0], [0, g^T]] J`` (module docstring)."""

    name = "position_yaw"
    value_dim = 4
    components = ("x", "y", "z", "yaw")

    def value(self, p: Tensor, R: Tensor, tool_axis: Tensor) -> Tensor:
        return torch.cat((p, torch.atan2(R[:, 1, 0], R[:, 0, 0]).unsqueeze(-1)), -1)

    def normalize(self, target: Tensor) -> Tensor:
        return torch.cat((target[:, :3], wrap_angle(target[:, 3:])), -1)

    def error(self, T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor,
              module: torch.nn.Module | None) -> tuple[Tensor, Tensor | None]:
        a = T[:, :3, 0]  # (B, 3) the end-link x axis in the base frame
        yaw = torch.atan2(a[:, 1], a[:, 0])
        r = torch.cat((T[:, :3, 3] - target[:, :3], wrap_angle(yaw - target[:, 3]).unsqueeze(-1)), -1)
        if J is None:
            return r, None
        h2 = a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1]
        g = torch.stack((-a[:, 0] * a[:, 2], -a[:, 1] * a[:, 2], h2), -1) / h2.unsqueeze(-1)  # (B, 3)
        J_yaw = (g.unsqueeze(-1) * J[:, 3:]).sum(-2, keepdim=True)  # (B, 1, n)
        return r, torch.cat((J[:, :3], J_yaw), -2)

    def align_family(self, targets: Tensor) -> Tensor:
        """``targets (T, 4)`` with each yaw moved by whole turns to within ``pi`` of the one before."""
        if targets.shape[0] < 2:
            return targets
        steps = wrap_angle(torch.diff(targets[:, 3]))
        yaw = torch.cat((targets[:1, 3], targets[0, 3] + torch.cumsum(steps, 0)))
        return torch.cat((targets[:, :3], yaw.unsqueeze(-1)), -1)
