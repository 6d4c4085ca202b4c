"""The end-link task kinds of :class:`~torch_manifold.tasks.ChainTask`: what each one's value holds, its residual rows
by name, the value of an end-link pose and the normalisation of a target (see :mod:`torch_manifold.tasks.chain`
for the table of kinds and their residuals)."""
from __future__ import annotations

from collections.abc import Sequence

import torch

from .. import so3
from ..errors import ManifoldError

Tensor = torch.Tensor

# kind -> (value size, residual row names)
KINDS: dict[str, tuple[int, tuple[str, ...]]] = {
    "position": (3, ("x", "y", "z")),
    "orientation": (4, ("rx", "ry", "rz")),
    "pose": (7, ("x", "y", "z", "rx", "ry", "rz")),
    "axis": (3, ("a1", "a2")),
    "position+axis": (6, ("x", "y", "z", "a1", "a2")),
}
TOOL_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
             "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0)}


def any_true(mask: Tensor) -> bool:
    """``bool(mask.any())``, or False while tracing under ``torch.func`` transforms."""
    try:
        return bool(mask.any())
    except RuntimeError:
        return False


def resolve_rows(kind: str, components: Sequence[str | int] | None) -> list[int]:
    """The residual rows of ``kind`` that ``components`` (names or indices, None for all) keeps."""
    names = KINDS[kind][1]
    if components is None:
        return list(range(len(names)))
    if isinstance(components, (str, int)):
        components = (components,)
    rows = []
    for c in components:
        if isinstance(c, str) and c in names:
            rows.append(names.index(c))
        elif isinstance(c, int) and not isinstance(c, bool) and 0 <= c < len(names):
            rows.append(c)
        else:
            raise ManifoldError(
                f"unknown component {c!r} for kind {kind!r}; choose from {names} or indices 0..{len(names) - 1}")
    if not rows or len(set(rows)) != len(rows):
        raise ManifoldError(f"components must be a non-empty selection without repeats, got {tuple(components)}")
    return rows


def tool_axis_vector(tool_axis: str | Sequence[float] | Tensor, dtype: torch.dtype) -> Tensor:
    """The unit tool axis ``u (3,)`` in the end-link frame of ``tool_axis=`` (a name of :data:`TOOL_AXES` or a
    3-vector)."""
    if isinstance(tool_axis, str) and tool_axis not in TOOL_AXES:
        raise ManifoldError(f"tool_axis must be one of {tuple(TOOL_AXES)} or a 3-vector, got {tool_axis!r}")
    u = torch.as_tensor(TOOL_AXES[tool_axis] if isinstance(tool_axis, str) else tool_axis, dtype=dtype)
    if u.shape != (3,) or not bool(torch.isfinite(u).all()) or float(u.norm()) < 1e-12:
        raise ManifoldError(f"tool_axis must be a finite nonzero 3-vector, got {u.tolist()}")
    return u / u.norm()


def value_from_pose(kind: str, tool_axis: Tensor, p: Tensor, R: Tensor) -> Tensor:
    """Task value of ``kind`` at end-link poses ``p: (B, 3)``, ``R: (B, 3, 3)`` -> ``(B, value_dim)``."""
    if kind == "position":
        return p
    if kind in ("axis", "position+axis"):
        a = R @ tool_axis.to(R.dtype)
        return a if kind == "axis" else torch.cat((p, a), -1)
    quat = so3.to_quaternion(R)
    return quat if kind == "orientation" else torch.cat((p, quat), -1)


def normalize_target(kind: str, target: Tensor) -> Tensor:
    """``target (B, value_dim)`` of ``kind`` with its quaternion or direction part scaled to unit norm (an error
    for a zero one)."""
    if kind == "position":
        return target
    start = 0 if kind in ("orientation", "axis") else 3
    part = target[:, start:]
    norm = part.norm(dim=-1, keepdim=True)
    what = "quaternion" if kind in ("orientation", "pose") else "direction"
    if any_true(norm < 1e-9):
        raise ManifoldError(f"target {what} must be nonzero")
    return torch.cat((target[:, :start], part / norm), -1)
