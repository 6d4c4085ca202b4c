"""Kind ``orientation``: the end-link rotation as a unit quaternion ``(w, x, y, z)`` (4); residual ``log(R(q) R*^T)``
in the world frame (rows ``rx ry rz``), Jacobian ``J_l^{-1}(e) J_omega`` (the fused pass of
:class:`~torch_manifold.kinematics.orientation.EndPoseError`)."""
from __future__ import annotations

import torch

from ... import so3
from ...kinematics.orientation import EndPoseError
from .base import ArrayForm, EndKind, register_kind

Tensor = torch.Tensor


@register_kind
class Orientation(EndKind):
    """``value = quat(R)``; ``r = log(R R*^T)``; a ``(4, 4)`` input is four quaternions (pass matrices as
    ``(B, 4, 4)``)."""

    name = "orientation"
    value_dim = 4
    components = ("rx", "ry", "rz")
    needs_position = False
    unit_start, unit_name = 0, "quaternion"
    quaternion = slice(0, 4)
    arrays = ArrayForm(position=False, angular="log")

    def value(self, p: Tensor, R: Tensor, tool_axis: Tensor) -> Tensor:
        return so3.to_quaternion(R)

    def torch_module(self, dtype: torch.dtype) -> torch.nn.Module | None:
        return EndPoseError(False, dtype)

    def error(self, T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor,
              module: torch.nn.Module | None) -> tuple[Tensor, Tensor | None]:
        assert module is not None
        return module(T, target, J)
