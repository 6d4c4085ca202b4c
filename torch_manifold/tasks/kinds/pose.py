"""Kind ``pose``: position and unit quaternion ``(x, y, z, w, qx, qy, qz)`` (7); residual ``p - p*`` and
``log(R R*^T)`` (rows ``x y z rx ry rz``) in one fused pass
(:class:`~torch_manifold.kinematics.orientation.EndPoseError`)."""
from __future__ import annotations

import torch

from ... import so3
from ...kinematics.orientation import EndPoseError
from .base import ArrayForm, EndKind, register_kind

Tensor = torch.Tensor


@register_kind
class Pose(EndKind):
    """``value = (p, quat(R))``; ``r = (p - p*, log(R R*^T))``, ``J_r = blockdiag(I, J_l^{-1}(e)) J``."""

    name = "pose"
    value_dim = 7
    components = ("x", "y", "z", "rx", "ry", "rz")
    unit_start, unit_name = 3, "quaternion"
    quaternion = slice(3, 7)
    arrays = ArrayForm(position=True, angular="log")

    def value(self, p: Tensor, R: Tensor, tool_axis: Tensor) -> Tensor:
        return torch.cat((p, so3.to_quaternion(R)), -1)

    def torch_module(self, dtype: torch.dtype) -> torch.nn.Module | None:
        return EndPoseError(True, dtype)

    def error(self, T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor,
              module: torch.nn.Module | None) -> tuple[Tensor, Tensor | None]:
        assert module is not None
        return module(T, target, J)
