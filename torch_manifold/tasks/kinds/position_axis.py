"""Kind ``position+axis``: position and world tool axis ``(p, R u)`` (6); residual ``p - p*`` and the axis error
(rows ``x y z a1 a2``, :mod:`.axis`)."""
from __future__ import annotations

import torch

from .axis import axis_rows
from .base import ArrayForm, EndKind, register_kind

Tensor = torch.Tensor


@register_kind
class PositionAxis(EndKind):
    """``value = (p, R u)``; ``r = (p - p*, axis error)``."""

    name = "position+axis"
    value_dim = 6
    components = ("x", "y", "z", "a1", "a2")
    unit_start = 3
    arrays = ArrayForm(position=True, angular="axis")

    def value(self, p: Tensor, R: Tensor, tool_axis: Tensor) -> Tensor:
        return torch.cat((p, R @ tool_axis.to(R.dtype)), -1)

    def error(self, T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor,
              module: torch.nn.Module | None) -> tuple[Tensor, Tensor | None]:
        ra, Ja = axis_rows(T, J, target, tool_axis)
        r = torch.cat((T[:, :3, 3] - target[:, :3], ra), -1)
        return r, None if J is None or Ja is None else torch.cat((J[:, :3], Ja), -2)
