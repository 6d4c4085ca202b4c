"""Kind ``axis``: the world direction ``a = R(q) u`` of the tool axis ``u`` (3); residual the two coordinates of the
shortest rotation from ``d`` to ``a`` in a basis of the plane perpendicular to ``d`` (rows ``a1 a2``,
:func:`~torch_manifold.tasks.axis.axis_alignment_error`), Jacobian from ``d a / d q_j = omega_j x a``."""
from __future__ import annotations

import torch

from ..axis import axis_alignment_error
from .base import ArrayForm, EndKind, register_kind

Tensor = torch.Tensor


def axis_rows(T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor) -> tuple[Tensor, Tensor | None]:
    """Axis residual ``(B, 2)`` and Jacobian ``(B, 2, n)`` of end poses ``T`` against the target's last three
    columns (unit directions)."""
    a = T[:, :3, :3] @ tool_axis
    da = None
    if J is not None:  # d a / d q_j = omega_j x a
        da = torch.linalg.cross(J[:, 3:], a.unsqueeze(-1).expand_as(J[:, 3:]), dim=-2)
    return axis_alignment_error(a, target[:, -3:].expand_as(a), da)


@register_kind
class Axis(EndKind):
    """``value = R u``; 2 residual rows, blind to rotations about ``d``."""

    name = "axis"
    value_dim = 3
    components = ("a1", "a2")
    needs_position = False
    unit_start = 0
    arrays = ArrayForm(position=False, angular="axis")

    def value(self, p: Tensor, R: Tensor, tool_axis: Tensor) -> Tensor:
        return R @ tool_axis.to(R.dtype)

    def error(self, T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor,
              module: torch.nn.Module | None) -> tuple[Tensor, Tensor | None]:
        return axis_rows(T, J, target, tool_axis)
