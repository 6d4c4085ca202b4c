"""Task families: targets that vary along a line or over a grid (the paper's Section IV-D tasks)."""
from __future__ import annotations

from collections.abc import Sequence

import torch

from ..errors import ManifoldError

Tensor = torch.Tensor

#: End effector pointing vertically down: rotation ``diag(1, -1, -1)`` (flange z-axis along -z
#: of the world), as a unit quaternion ``(w, x, y, z)``.
DOWN_QUATERNION = (0.0, 1.0, 0.0, 0.0)


def line_targets(start: Sequence[float] | Tensor, end: Sequence[float] | Tensor, count: int,
                 dtype: torch.dtype = torch.float64) -> Tensor:
    """``count`` evenly spaced points from ``start`` to ``end`` (inclusive): ``(count, d)``."""
    a = torch.as_tensor(start, dtype=dtype).reshape(-1)
    b = torch.as_tensor(end, dtype=dtype).reshape(-1)
    if a.shape != b.shape:
        raise ManifoldError(f"start and end must have the same size, got {tuple(a.shape)} and {tuple(b.shape)}")
    if int(count) < 1:
        raise ManifoldError(f"count must be >= 1, got {count!r}")
    w = torch.linspace(0.0, 1.0, int(count), dtype=dtype).unsqueeze(-1)
    return a + w * (b - a)


def grid_targets(lower: Sequence[float] | Tensor, upper: Sequence[float] | Tensor, counts: Sequence[int],
                 dtype: torch.dtype = torch.float64) -> Tensor:
    """Regular grid over the box ``[lower, upper]`` with ``counts[i]`` points along axis ``i``
    (an axis with ``lower == upper`` takes count 1): ``(prod(counts), d)``, last axis fastest."""
    lo = torch.as_tensor(lower, dtype=dtype).reshape(-1)
    hi = torch.as_tensor(upper, dtype=dtype).reshape(-1)
    if lo.shape != hi.shape or len(counts) != lo.numel():
        raise ManifoldError("lower, upper and counts must have the same length")
    if any(int(c) < 1 for c in counts):
        raise ManifoldError(f"counts must be >= 1, got {list(counts)}")
    axes = [torch.linspace(float(lo[i]), float(hi[i]), int(counts[i]), dtype=dtype) for i in range(lo.numel())]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, lo.numel())


def pose_values(positions: Tensor, quaternion: Sequence[float] | Tensor = DOWN_QUATERNION) -> Tensor:
    """Pose-task targets ``(T, 7) = [xyz, quaternion wxyz]`` from ``positions: (T, 3)`` and one
    quaternion ``(4,)`` or one per row ``(T, 4)`` (normalised)."""
    p = torch.as_tensor(positions)
    if p.dim() != 2 or p.shape[-1] != 3:
        raise ManifoldError(f"positions must have shape (T, 3), got {tuple(p.shape)}")
    quat = torch.as_tensor(quaternion, dtype=p.dtype)
    if quat.shape[-1] != 4:
        raise ManifoldError(f"quaternion must have 4 entries (w, x, y, z), got shape {tuple(quat.shape)}")
    quat = quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True)
    return torch.cat((p, quat.expand(p.shape[0], 4)), -1)


def paper_line_targets(count: int = 30, dtype: torch.dtype = torch.float64) -> Tensor:
    """The paper's line task: ``y = 0.6``, ``-0.5 <= x <= 0.5``, ``z = 0.3``, end effector pointing
    down, ``count`` points: ``(count, 7)`` pose values."""
    return pose_values(line_targets((-0.5, 0.6, 0.3), (0.5, 0.6, 0.3), count, dtype))


def paper_rectangle_targets(nx: int = 4, ny: int = 15, dtype: torch.dtype = torch.float64) -> Tensor:
    """The paper's rectangle task: ``0.4 <= x <= 0.5``, ``-0.4 <= y <= 0.4``, ``z = 0.3``, end
    effector pointing down, on an ``nx x ny`` grid: ``(nx * ny, 7)`` pose values.

    The paper does not give its grid. The default 4 x 15 (0.033 m x 0.057 m spacing) yields 8360
    samples on the Panda at ``step = 0.1`` against the paper's 8738 (its line task, 30 points,
    gives 3444 against 3532 at the same step).
    """
    return pose_values(grid_targets((0.4, -0.4, 0.3), (0.5, 0.4, 0.3), (nx, ny, 1), dtype))
