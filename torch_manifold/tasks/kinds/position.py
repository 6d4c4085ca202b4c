"""Kind ``position``: the end-link origin ``p (3)`` in the base frame; residual ``p(q) - p*`` (rows ``x y z``),
Jacobian the linear rows of the geometric Jacobian."""
from __future__ import annotations

import torch

from .base import ArrayForm, EndKind, register_kind

Tensor = torch.Tensor


@register_kind
class Position(EndKind):
    """``value = p``; ``r = p - p*``, ``J_r = J[:3]``."""

    name = "position"
    value_dim = 3
    components = ("x", "y", "z")
    needs_rotation = False
    arrays = ArrayForm(position=True, angular=None)

    def value(self, p: Tensor, R: Tensor, tool_axis: Tensor) -> Tensor:
        return p

    def error(self, T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor,
              module: torch.nn.Module | None) -> tuple[Tensor, Tensor | None]:
        return T[:, :3, 3] - target[:, :3], None if J is None else J[:, :3]
